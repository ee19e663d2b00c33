"""wrench_stddev / wrench_covariance messages (contwrench_ros.nodes.covariance_messages)."""
from __future__ import annotations

import time

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray

from contwrench_ros.estimation.covariance import estimate_with_covariance
from contwrench_ros.models.constant_curvature.kinematics import THETA_0
from contwrench_ros.nodes.covariance_messages import (CovariancePublisher, covariance_to_msg, fill_covariance,
                                                      stddev_to_msg)
from contwrench_ros.core.robot import load_preset

ROBOT = load_preset()
PSI = [1.0, 0.3, 0.9, -1.0, 1.2, 2.0]
TAU = [1.0, 2.0, 3.0, -1.0, 0.5, 0.2, 1.0, 1.0, 1.0]


def test_stddev_message_fields():
    _, cov = estimate_with_covariance(ROBOT, PSI, TAU, joint_force_std=0.05)
    msg = stddev_to_msg(cov.stddev, 1_700_000_000_123_456_789, "b1")
    assert msg.header.frame_id == "b1"
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1_700_000_000, 123_456_789)
    f, t = msg.wrench.force, msg.wrench.torque
    assert [f.x, f.y, f.z, t.x, t.y, t.z] == pytest.approx(np.sqrt(np.diag(cov.covariance)).tolist(), rel=1e-15)
    with pytest.raises(ValueError, match="stddev"):
        stddev_to_msg([0.1, -0.1, 0, 0, 0, 0], 0, "b1")
    with pytest.raises(ValueError, match="stddev"):
        stddev_to_msg([0.1] * 5, 0, "b1")


def test_covariance_message_layout_and_data():
    P = np.arange(36.0).reshape(6, 6)
    msg = covariance_to_msg(P)
    assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == [("row", 6, 36), ("col", 6, 6)]
    assert msg.layout.data_offset == 0 and len(msg.data) == 36
    # element (i, j) at data_offset + stride(col) * i + j, as the layout says
    i, j = 4, 1
    assert msg.data[msg.layout.dim[1].stride * i + j] == P[i, j]
    fill_covariance(msg, P.T)
    assert list(msg.data) == P.T.reshape(-1).tolist() and msg.layout.dim[0].label == "row"
    for bad in (np.ones((5, 6)), np.full((6, 6), np.nan)):
        with pytest.raises(ValueError, match="covariance"):
            covariance_to_msg(bad)


@pytest.fixture
def node():
    rclpy.init()
    made = []

    def make(**params):
        n = Node("cov_test", parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
        made.append(n)
        return n

    yield make
    for n in made:
        n.destroy_node()
    rclpy.shutdown()


def test_publisher_off_by_default_publishes_nothing(node):
    n = node()
    pub = CovariancePublisher.declare(n, ROBOT, "b1", 10)
    assert not pub.enabled and pub.stddev_pub is None
    assert n.get_parameter("joint_force_std").value == 0.0
    est, cov = pub.estimate(PSI, TAU)
    assert cov is None and est.valid and not pub.publish(cov, 5)
    assert "wrench_covariance" not in [t for t, _ in n.get_topic_names_and_types()]


def test_publisher_sends_stddev_then_covariance(node):
    n = node(joint_force_std=0.05, configuration_std=[1e-3] * 6)
    pub = CovariancePublisher.declare(n, ROBOT, "b1", 10)
    assert pub.enabled and pub.joint_force_std == 0.05 and pub.configuration_std == [1e-3] * 6
    got = {}
    n.create_subscription(WrenchStamped, "wrench_stddev", lambda m: got.setdefault("std", m), 10)
    n.create_subscription(Float64MultiArray, "wrench_covariance", lambda m: got.setdefault("cov", m), 10)
    est, cov = pub.estimate(PSI, TAU, prior="min_norm")
    _, ref = estimate_with_covariance(ROBOT, PSI, TAU, 0.05, 1e-3)
    np.testing.assert_allclose(cov.covariance, ref.covariance, rtol=1e-12)
    deadline = time.monotonic() + 10.0
    while len(got) < 2 and time.monotonic() < deadline:
        assert pub.publish(cov, 42)
        rclpy.spin_once(n, timeout_sec=0.05)
    assert len(got) == 2
    assert got["std"].header.stamp.nanosec == 42 and got["std"].header.frame_id == "b1"
    np.testing.assert_allclose(np.array(got["cov"].data).reshape(6, 6), ref.covariance, rtol=1e-15)
    # a straight segment: configuration noise leaves the covariance undefined, nothing is sent
    straight = list(PSI)
    straight[2] = THETA_0
    est, cov = pub.estimate(straight, TAU)
    assert est.valid and not pub.publish(cov, 43) and pub.skipped == 1 and "straight" in pub.last_skip_reason


@pytest.mark.parametrize("params, words", [
    ({"joint_force_std": [0.1, 0.1]}, ["joint_force_std", "9 values"]),
    ({"configuration_std": -1.0}, ["configuration_std", ">= 0"]),
])
def test_bad_parameters_are_errors_naming_them(node, params, words):
    n = node(**params)
    with pytest.raises(ValueError) as info:
        CovariancePublisher.declare(n, ROBOT, "b1", 10)
    for w in words:
        assert w in str(info.value)
