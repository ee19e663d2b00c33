"""Unit tests of contwrench_ros.nodes.messages (message classes only, no DDS)."""
from __future__ import annotations

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState

from contwrench_ros.nodes.messages import (MessageError, NameOrder, ns_to_stamp, stamp_to_ns,
                                           wrench_from_msg, wrench_to_msg)

NAMES = ["seg1_b1", "seg1_b2", "seg1_b3"]


@pytest.fixture
def order() -> NameOrder:
    return NameOrder(NAMES, "joint_forces", limit=1e4)


def test_names_in_any_order_give_canonical_order(order):
    msg = JointState(name=["seg1_b3", "seg1_b1", "seg1_b2"], effort=[3.0, 1.0, 2.0])
    np.testing.assert_array_equal(order.values(msg.name, msg.effort, "effort"), [1.0, 2.0, 3.0])


def test_message_without_names_is_canonical(order):
    msg = JointState(effort=[1.0, 2.0, 3.0])
    np.testing.assert_array_equal(order.values(msg.name, msg.effort, "effort"), [1.0, 2.0, 3.0])


@pytest.mark.parametrize("names, values, reason", [
    ([], [], "empty"),
    (NAMES, [], "empty"),
    ([], [1.0, 2.0], "wrong_length"),
    (NAMES, [1.0, 2.0], "wrong_length"),
    (["seg1_b1", "seg1_b1", "seg1_b3"], [1.0, 2.0, 3.0], "duplicate_name"),
    (["seg1_b1", "seg9_b2", "seg1_b3"], [1.0, 2.0, 3.0], "unknown_name"),
    (["seg1_b1", "seg1_b2"], [1.0, 2.0], "missing_name"),
    (NAMES, [1.0, float("nan"), 3.0], "non_finite"),
    (NAMES, [1.0, float("-inf"), 3.0], "non_finite"),
    (NAMES, [1.0, 1e300, 3.0], "out_of_range"),
])
def test_bad_messages_raise_with_reason(order, names, values, reason):
    msg = JointState(name=names, effort=values)
    with pytest.raises(MessageError) as info:
        order.values(msg.name, msg.effort, "effort")
    assert info.value.reason == reason
    assert "joint_forces" in info.value.detail


def test_permutation_is_cached_and_correct(order):
    names = ["seg1_b2", "seg1_b3", "seg1_b1"]
    first = order.permutation(names)
    assert order.permutation(list(names)) is first
    np.testing.assert_array_equal(first, [2, 0, 1])


def test_canonical_list_is_checked():
    with pytest.raises(ValueError, match="duplicate"):
        NameOrder(["a", "a"], "configuration", 1.0)
    with pytest.raises(ValueError, match="empty"):
        NameOrder([], "configuration", 1.0)


def test_stamps_round_trip():
    ns = 1_797_151_235_297_082_949
    stamp = ns_to_stamp(ns)
    assert (stamp.sec, stamp.nanosec) == (1_797_151_235, 297_082_949)
    assert stamp_to_ns(stamp) == ns
    assert stamp_to_ns(Time()) == 0


def test_wrench_round_trip():
    w = [0.1, -0.2, 0.3, 0.004, -0.005, 0.006]
    msg = wrench_to_msg(np.array(w), 123_000_000_456, "b1")
    assert msg.header.frame_id == "b1"
    assert stamp_to_ns(msg.header.stamp) == 123_000_000_456
    np.testing.assert_array_equal(wrench_from_msg(msg), w)
    with pytest.raises(ValueError, match="6 values"):
        wrench_to_msg([1.0, 2.0], 0, "b1")


def test_estimator_level_rules():
    from diagnostic_msgs.msg import DiagnosticStatus as S

    from contwrench_ros.nodes.diagnostics import estimator_level

    base = dict(joint_forces_age=0.01, joint_forces_timeout=0.5, needs_configuration=True,
                configuration_age=0.01, configuration_timeout=0.1, last_chi=1.0,
                chi_warning_threshold=5.0, last_rank=6, full_rank=6, new_rejections=0)
    assert estimator_level(**base)[0] == S.OK
    assert estimator_level(**{**base, "joint_forces_age": None})[0] == S.STALE
    assert estimator_level(**{**base, "joint_forces_age": 0.6})[0] == S.STALE
    level, message = estimator_level(**{**base, "configuration_age": 0.2})
    assert level == S.ERROR and "stale" in message
    assert estimator_level(**{**base, "configuration_age": 0.2,
                              "needs_configuration": False})[0] == S.OK
    level, message = estimator_level(**{**base, "last_chi": 6.0})
    assert level == S.WARN and "chi" in message
    level, message = estimator_level(**{**base, "last_rank": 2})
    assert level == S.WARN and "rank 2" in message
    assert estimator_level(**{**base, "new_rejections": 3})[0] == S.WARN


def test_rate_meter():
    from contwrench_ros.nodes.diagnostics import RateMeter

    meter = RateMeter(now_ns=0)
    assert meter.age(0) is None
    for k in range(50):
        meter.tick(k * 10_000_000)
    assert meter.rate(500_000_000) == pytest.approx(100.0)
    assert meter.rate(1_500_000_000) == 0.0
    assert meter.age(1_490_000_000) == pytest.approx(1.0)


def test_duration_stats():
    from contwrench_ros.nodes.diagnostics import DurationStats

    stats = DurationStats()
    assert stats.read() == (None, None)
    for ns in (1000, 3000, 2000):
        stats.add(ns)
    assert stats.read() == (2.0, 3.0)
    assert stats.read() == (None, None)


def test_fill_wrench_overwrites_in_place():
    from contwrench_ros.nodes.messages import fill_wrench

    msg = wrench_to_msg(np.zeros(6), 0, "b1")
    same = fill_wrench(msg, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 5 * 10**9 + 7)
    assert same is msg and msg.header.frame_id == "b1"
    assert stamp_to_ns(msg.header.stamp) == 5 * 10**9 + 7
    np.testing.assert_array_equal(wrench_from_msg(msg), [1.0, 2.0, 3.0, 4.0, 5.0, 6.0])


def test_bags_and_nodes_match_names_by_one_rule():
    from contwrench_ros.io.bags import reorder

    canonical = ["seg1_b1", "seg1_b2", "seg1_b3"]
    given = ["seg1_b3", "seg1_b1", "seg1_b2"]
    order = NameOrder(canonical, "joint_forces", 1e3)
    assert reorder(given, canonical).tolist() == order.permutation(given).tolist() == [1, 2, 0]
    bad = ["seg1_b3", "bogus", "seg1_b2"]
    with pytest.raises(MessageError) as from_node:
        order.permutation(bad)
    with pytest.raises(ValueError) as from_bag:
        reorder(bad, canonical)
    # one rule: both name the unknown and the missing name, with the same reason
    for exc in (from_node.value, from_bag.value):
        assert exc.reason == "unknown_name"
        assert "unknown names ['bogus']" in str(exc) and "missing names ['seg1_b1']" in str(exc)
