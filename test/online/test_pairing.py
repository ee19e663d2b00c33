"""Unit tests of contwrench_ros.online.pairing (no ROS): stamps, pairing, tare, filter."""
from __future__ import annotations

import math

import numpy as np
import pytest

from contwrench_ros.online.pairing import (NS_PER_S, TIME_JUMP, ConfigurationBuffer, LowPassFilter,
                                    Pairing, ReasonCounter, StampGate, TareAverager,
                                    wrench_is_plausible)

MS = 1_000_000
T0 = 1_700_000_000 * NS_PER_S


def psi(value: float) -> np.ndarray:
    return np.full(6, value)


def test_stamp_gate_rejects_zero_duplicate_and_backwards_stamps():
    gate = StampGate(jump_threshold=1.0)
    assert gate.check(0) == "zero_stamp"
    assert gate.check(T0) == ""
    assert gate.check(T0) == "duplicate_stamp"
    assert gate.check(T0 - 5 * MS) == "backwards_stamp"
    assert gate.last_ns == T0          # rejected stamps leave the state alone
    assert gate.check(T0 + MS) == ""


def test_stamp_gate_reports_a_large_backwards_step_as_time_jump_and_restarts():
    gate = StampGate(jump_threshold=0.5)
    assert gate.check(T0 + 10 * NS_PER_S) == ""
    assert gate.check(T0) == TIME_JUMP
    assert gate.jumps == 1
    assert gate.check(T0 + MS) == ""   # the stream continues from the new time


def test_buffer_nearest_picks_the_closest_sample_on_either_side():
    buf = ConfigurationBuffer(capacity=10)
    for k in range(5):
        buf.append(T0 + k * 10 * MS, psi(k))
    assert buf.nearest(T0 + 21 * MS)[0] == T0 + 20 * MS
    assert buf.nearest(T0 + 26 * MS)[0] == T0 + 30 * MS
    assert buf.nearest(T0 - 100 * MS)[0] == T0
    assert buf.nearest(T0 + 999 * MS)[0] == T0 + 40 * MS
    with pytest.raises(ValueError, match="not newer"):
        buf.append(T0, psi(0))


def test_buffer_is_bounded_and_discards_newer_samples():
    buf = ConfigurationBuffer(capacity=3)
    for k in range(10):
        buf.append(T0 + k * MS, psi(k))
    assert len(buf) == 3
    assert buf.discard_newer_than(T0 + 8 * MS) == 1
    assert buf.newest_stamp_ns == T0 + 8 * MS


def test_pairing_within_max_time_difference_only():
    pairing = Pairing(max_time_difference=0.002, configuration_timeout=0.1)
    now = T0
    assert pairing.pair(T0, now).reason == "no_configuration"
    assert pairing.add_configuration(T0, psi(1.0), now) == ""
    assert pairing.add_configuration(T0 + 10 * MS, psi(2.0), now) == ""
    result = pairing.pair(T0 + 11 * MS, now)
    assert result.ok and result.configuration_stamp_ns == T0 + 10 * MS
    np.testing.assert_array_equal(result.psi, psi(2.0))
    assert pairing.pair(T0 + 13 * MS, now).reason == "no_matching_configuration"
    assert pairing.pair(T0 + 5 * MS, now).reason == "no_matching_configuration"


def test_configuration_goes_stale_after_timeout_on_the_receive_clock():
    pairing = Pairing(max_time_difference=1.0, configuration_timeout=0.1)
    pairing.add_configuration(T0, psi(1.0), now_ns=T0)
    assert pairing.pair(T0, now_ns=T0 + 100 * MS).ok
    assert pairing.pair(T0, now_ns=T0 + 101 * MS).reason == "stale_configuration"
    assert math.isclose(pairing.configuration_age(T0 + 250 * MS), 0.25)


def test_configuration_stamp_rejections():
    pairing = Pairing(0.01, 0.1)
    assert pairing.add_configuration(0, psi(0), T0) == "zero_stamp"
    assert pairing.configuration_age(T0) is None
    assert pairing.add_configuration(T0, psi(0), T0) == ""
    assert pairing.add_configuration(T0, psi(1), T0) == "duplicate_stamp"
    assert pairing.add_configuration(T0 - MS, psi(1), T0) == "backwards_stamp"
    assert len(pairing.buffer) == 1


def test_time_jump_of_configuration_empties_the_buffer():
    pairing = Pairing(0.01, 10.0, jump_threshold=1.0)
    for k in range(5):
        pairing.add_configuration(T0 + 30 * NS_PER_S + k * MS, psi(k), T0)
    assert pairing.add_configuration(T0, psi(9), T0) == TIME_JUMP
    assert len(pairing.buffer) == 1
    result = pairing.pair(T0, T0)
    assert result.ok and result.psi[0] == 9
    assert pairing.time_jumps == 1


def test_time_jump_of_joint_forces_drops_configurations_from_before_the_jump():
    pairing = Pairing(0.01, 10.0, jump_threshold=1.0)
    pairing.check_joint_forces(T0 + 30 * NS_PER_S)
    pairing.add_configuration(T0 + 30 * NS_PER_S, psi(1), T0)
    assert pairing.check_joint_forces(T0) == TIME_JUMP
    assert len(pairing.buffer) == 0
    assert pairing.pair(T0, T0).reason == "no_configuration"
    assert pairing.check_joint_forces(T0 - MS) == "backwards_stamp"


def test_negative_or_nan_durations_are_rejected_with_the_parameter_name():
    with pytest.raises(ValueError, match="configuration_timeout"):
        Pairing(0.01, 0.0)
    with pytest.raises(ValueError, match="max_time_difference"):
        Pairing(float("nan"), 0.1)


def test_tare_averages_the_next_samples_then_subtracts():
    tare = TareAverager()
    np.testing.assert_array_equal(tare.apply(np.ones(6)), np.ones(6))
    tare.start(3)
    assert tare.active
    assert not tare.add(np.full(6, 1.0))
    assert not tare.add(np.full(6, 2.0))
    assert tare.add(np.full(6, 6.0))
    assert not tare.active
    np.testing.assert_allclose(tare.offset, np.full(6, 3.0))
    np.testing.assert_allclose(tare.apply(np.full(6, 3.5)), np.full(6, 0.5))
    assert not tare.add(np.full(6, 100.0))   # no tare running: offset unchanged
    assert not tare.zero
    tare.clear()
    np.testing.assert_array_equal(tare.offset, np.zeros(6))
    assert tare.zero
    w = np.array([-0.0, 1e-300, -2.5, np.inf, 7.0, 0.0])
    np.testing.assert_array_equal(tare.apply(w), w - np.zeros(6))  # skipping the subtraction of zeros: same
    tare.start(2)  # a tare that averages to zeros leaves the offset zero
    tare.add(np.full(6, 1.0))
    assert tare.add(np.full(6, -1.0)) and tare.zero
    with pytest.raises(ValueError, match="tare_samples"):
        tare.start(0)


def test_low_pass_step_response_matches_first_order_exponential():
    fc = 5.0
    lp = LowPassFilter(fc)
    dt_ns = MS
    lp.update(T0, np.zeros(6))
    y = None
    n = 100
    for k in range(1, n + 1):
        y = lp.update(T0 + k * dt_ns, np.ones(6))
    expected = 1.0 - math.exp(-2 * math.pi * fc * n * 1e-3)
    np.testing.assert_allclose(y, expected, rtol=1e-12)


def test_low_pass_zero_cutoff_passes_through_and_reset_restarts():
    lp = LowPassFilter(0.0)
    np.testing.assert_array_equal(lp.update(T0, np.arange(6.0)), np.arange(6.0))
    lp.cutoff = 1.0
    lp.update(T0 + MS, np.zeros(6))
    lp.reset()
    np.testing.assert_array_equal(lp.update(T0, np.full(6, 7.0)), np.full(6, 7.0))
    before = lp.update(T0, np.zeros(6))       # same stamp: state unchanged
    np.testing.assert_array_equal(before, np.full(6, 7.0))
    with pytest.raises(ValueError, match="filter_cutoff"):
        lp.cutoff = -1.0


def test_reason_counter_and_plausibility():
    counter = ReasonCounter()
    for reason in ["non_finite", "empty", "non_finite"]:
        counter.count(reason)
    assert counter.items() == [("non_finite", 2), ("empty", 1)]
    assert counter["missing"] == 0 and counter.total == 3
    assert wrench_is_plausible(np.array([3.0, 4.0, 0, 0, 0, 0.1]), 5.0, 0.1)
    assert not wrench_is_plausible(np.array([3.0, 4.1, 0, 0, 0, 0]), 5.0, 0.1)
    assert not wrench_is_plausible(np.array([0, 0, 0, 0, 0, 0.2]), 5.0, 0.1)
    assert not wrench_is_plausible(np.array([np.nan, 0, 0, 0, 0, 0]), 5.0, 0.1)
    assert not wrench_is_plausible(np.array([1e300, 1e300, 0, 0, 0, 0]), 1e300, 1.0)
    assert not wrench_is_plausible(np.array([0, 0, 0, np.inf, 0, 0]), 5.0, 0.1)


def test_should_wait_while_every_configuration_is_older_than_the_sample():
    pairing = Pairing(0.01, 1.0)
    assert not pairing.should_wait(T0)          # nothing stored: waiting cannot help
    pairing.add_configuration(T0, psi(0), T0)
    assert pairing.should_wait(T0 + MS)
    assert not pairing.should_wait(T0)
    pairing.add_configuration(T0 + MS, psi(1), T0)
    assert not pairing.should_wait(T0 + MS)


def test_a_held_sample_waits_at_most_configuration_timeout():
    """Issue 23: joint forces newer than every configuration are held no longer than configuration_timeout."""
    ms = 1_000_000
    pairing = Pairing(0.01, 0.1)
    assert pairing.hold_remaining_ns(0, 0) == 0  # no configuration yet: nothing to wait for
    pairing.add_configuration(1000 * ms, psi(1.0), now_ns=1000 * ms)
    assert pairing.should_wait(1005 * ms)  # newer than every configuration
    assert pairing.hold_remaining_ns(1001 * ms, 1001 * ms) == 99 * ms  # the configuration's freshness bounds it
    assert pairing.hold_remaining_ns(1001 * ms, 1100 * ms) == 0
    pairing.add_configuration(1050 * ms, psi(2.0), now_ns=1050 * ms)
    assert pairing.hold_remaining_ns(1060 * ms, 1100 * ms) == 50 * ms  # the stream goes on: 0.1 s from the hold
    assert pairing.hold_remaining_ns(1060 * ms, 1160 * ms) == 0
    # a stopped configuration stream is reported at the end of the hold, not later
    assert pairing.pair(1200 * ms, now_ns=1160 * ms).reason == "stale_configuration"
