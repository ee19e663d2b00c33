"""Marker geometry (robot_markers) against the kinematics, and its MarkerArray (marker_messages)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from contwrench_ros.online.haptics import quaternion_to_matrix
from contwrench_ros.models.constant_curvature.kinematics import disk_frames, forward_kinematics, joint_values
from contwrench_ros.core.robot import load_preset, simple_robot
from contwrench_ros.online.robot_markers import (MIN_ARROW_LENGTH, MIN_POINTS_PER_SEGMENT,
                                          constant_curvature_shape, robot_markers,
                                          rotation_to_quaternion)

PRESET = load_preset()
IDEAL = simple_robot([0.05, 0.04, 0.03])  # kappa = 1, theta_c = 0: lengths follow the arcs exactly
ONE = simple_robot([0.06])


def _configurations(robot, count=12, seed=7):
    rng = np.random.default_rng(seed)
    n = robot.n_segments
    psi = np.empty((count, 2 * n))
    psi[:, 0::2] = math.pi / 2 - rng.uniform(0.0, 1.4, (count, n))
    psi[:, 1::2] = rng.uniform(-math.pi, math.pi, (count, n))
    psi[0, 0::2] = math.pi / 2  # straight
    psi[1, 0::2] = math.pi / 2 - 1e-10  # almost straight
    return psi


def _Rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _Ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _independent_tip(robot, psi):
    """Distal end-disk centre written from the model's formulas (arc end point, Rz(-d) Ry(phi) Rz(d))."""
    R, p = np.eye(3), np.zeros(3)
    for t, L in enumerate(robot.lengths):
        phi, d = math.pi / 2 - psi[2 * t], psi[2 * t + 1]
        if abs(phi) < 1e-8:
            local = np.array([0.0, 0.0, L])
        else:
            local = L * np.array([math.cos(d) * (1 - math.cos(phi)) / phi,
                                  -math.sin(d) * (1 - math.cos(phi)) / phi, math.sin(phi) / phi])
        p = p + R @ local
        R = R @ _Rz(-d) @ _Ry(phi) @ _Rz(d)
    return p, R


@pytest.mark.parametrize("robot", [PRESET, IDEAL, ONE], ids=["table2", "ideal", "one_segment"])
def test_backbone_ends_at_the_distal_end_disk_centre(robot):
    for psi in _configurations(robot):
        g = robot_markers(robot, psi, np.ones(6))
        tip, R_tip = forward_kinematics(robot, psi)
        np.testing.assert_allclose(g.backbone[-1], tip, rtol=0, atol=1e-12)
        np.testing.assert_allclose(g.backbone[0], 0.0, atol=0)
        p, R = _independent_tip(robot, psi)
        np.testing.assert_allclose(g.backbone[-1], p, rtol=0, atol=1e-9)
        np.testing.assert_allclose(g.disk_rotations[-1], R, rtol=0, atol=1e-9)


def test_at_least_ten_points_per_segment():
    psi = _configurations(PRESET)[3]
    for asked in (1, 5, 10, 25):
        g = robot_markers(PRESET, psi, None, points_per_segment=asked)
        m = max(asked, MIN_POINTS_PER_SEGMENT)
        assert g.points_per_segment == m
        assert g.backbone.shape == (PRESET.n_segments * m + 1, 3)
        assert np.isfinite(g.backbone).all()


def test_disk_frames_and_tangents_follow_the_kinematics():
    for psi in _configurations(PRESET):
        P, R = disk_frames(PRESET, psi)
        points, frames = constant_curvature_shape(PRESET, psi, 16)
        np.testing.assert_allclose(points[::16], P, atol=1e-12)
        np.testing.assert_allclose(frames[::16], R, atol=1e-12)  # the arc formula meets (4) at s = 1
        np.testing.assert_allclose(frames @ np.swapaxes(frames, 1, 2), np.broadcast_to(np.eye(3), frames.shape),
                                   atol=1e-12)
        # on a circular arc the chord is parallel to the bisector of the end tangents
        chords = np.diff(points, axis=0)
        bisectors = frames[:-1, :, 2] + frames[1:, :, 2]
        keep = np.linalg.norm(chords, axis=1) > 0
        cos = np.sum(chords[keep] * bisectors[keep], axis=1) / (
            np.linalg.norm(chords[keep], axis=1) * np.linalg.norm(bisectors[keep], axis=1))
        np.testing.assert_allclose(cos, 1.0, atol=1e-12)


def test_secondary_backbone_lengths_match_the_joint_values():
    """Polyline length of backbone i of segment t = sum of lengths up to t + q_ti (ideal model)."""
    for psi in _configurations(IDEAL)[2:]:
        q = joint_values(IDEAL, psi)
        errors = []
        for m in (20, 80):
            g = robot_markers(IDEAL, psi, None, points_per_segment=m)
            err = []
            for t, lines in enumerate(g.secondary):
                assert lines.shape == (3, (t + 1) * m + 1, 3)
                length = np.linalg.norm(np.diff(lines, axis=1), axis=2).sum(axis=1)
                err.append(length - IDEAL.lengths[:t + 1].sum() - q[3 * t:3 * t + 3])
            errors.append(np.abs(np.concatenate(err)).max())
        assert errors[0] < 2e-5  # m; polylines are shorter than arcs by O(1/m^2)
        assert errors[1] < errors[0] / 8


def test_arrows_start_at_the_reference_point_along_the_wrench():
    rng = np.random.default_rng(3)
    tool = [0.0, 0.0, 0.025]
    for psi in _configurations(PRESET)[:6]:
        w = rng.normal(size=6) * [1, 1, 1, 0.01, 0.01, 0.01]
        g = robot_markers(PRESET, psi, w, force_scale=0.02, torque_scale=0.5, tool_offset=tool)
        ref, _ = forward_kinematics(PRESET, psi, tool_offset=tool)
        for arrow, value, scale in ((g.force, w[:3], 0.02), (g.torque, w[3:], 0.5)):
            assert arrow.visible
            np.testing.assert_allclose(arrow.start, ref, atol=1e-12)
            np.testing.assert_allclose(arrow.end - arrow.start, scale * value, atol=1e-15)
            assert arrow.length == pytest.approx(scale * np.linalg.norm(value))
        assert g.frame_id == "b1"


def test_degenerate_arrows_and_bad_input():
    psi = _configurations(PRESET)[4]
    g = robot_markers(PRESET, psi, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0], frame_id="base")
    assert g.frame_id == "base"
    for arrow in (g.force, g.torque):
        assert not arrow.visible and arrow.length == 0.0
        assert np.isfinite(arrow.start).all() and np.isfinite(arrow.end).all()
    tiny = robot_markers(PRESET, psi, [MIN_ARROW_LENGTH / 10, 0, 0, 1, 0, 0], force_scale=1.0, torque_scale=0.0)
    assert not tiny.force.visible and not tiny.torque.visible
    with pytest.raises(ValueError, match="psi"):
        robot_markers(PRESET, np.full(6, np.nan), None)
    with pytest.raises(ValueError, match="psi"):
        robot_markers(PRESET, np.zeros(4), None)
    with pytest.raises(ValueError, match="wrench"):
        robot_markers(PRESET, psi, [1, 2, np.inf, 0, 0, 0])
    with pytest.raises(ValueError, match="force_scale"):
        robot_markers(PRESET, psi, np.ones(6), force_scale=-1.0)

    def broken_shape(robot, psi, m):
        points, rotations = constant_curvature_shape(robot, psi, m)
        points[3] = np.nan
        return points, rotations

    with pytest.raises(ValueError, match="shape points"):
        robot_markers(PRESET, psi, None, shape=broken_shape)


def test_quaternions_round_trip():
    rng = np.random.default_rng(11)
    mats = [np.eye(3), np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])]
    for _ in range(50):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        mats.append(q * np.sign(np.linalg.det(q)))
    for R in mats:
        quat = rotation_to_quaternion(R)
        assert quat[3] >= 0 and np.linalg.norm(quat) == pytest.approx(1.0)
        np.testing.assert_allclose(quaternion_to_matrix(quat), R, atol=1e-12)


# ------------------------------------------------------------------ messages
marker_messages = pytest.importorskip("contwrench_ros.nodes.marker_messages")


def test_marker_array_types_ids_and_frame():
    from visualization_msgs.msg import Marker

    psi = _configurations(PRESET)[5]
    w = np.array([0.3, -0.2, 0.1, 0.0, 0.0, 0.0])  # no torque: its arrow is deleted
    g = robot_markers(PRESET, psi, w, frame_id="b1")
    stamp = 1_700_000_123_456_789_012
    msg = marker_messages.markers_to_msg(g, stamp)
    n = PRESET.n_segments
    by_key = {(m.ns, m.id): m for m in msg.markers}
    assert len(by_key) == len(msg.markers) == 1 + 3 * n + (n + 1) + 2
    assert {m.ns for m in msg.markers} == set(marker_messages.NAMESPACES)
    for m in msg.markers:
        assert m.header.frame_id == "b1"
        assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == stamp
    line = by_key[("backbone", 0)]
    assert line.type == Marker.LINE_STRIP and line.action == Marker.ADD
    assert len(line.points) == n * g.points_per_segment + 1
    tip = forward_kinematics(PRESET, psi)[0]
    assert [line.points[-1].x, line.points[-1].y, line.points[-1].z] == pytest.approx(tip.tolist(), abs=1e-12)
    assert [by_key[("secondary_backbones", k)].type for k in range(3 * n)] == [Marker.LINE_STRIP] * (3 * n)
    P, R = disk_frames(PRESET, psi)
    for k in range(n + 1):
        disk = by_key[("disks", k)]
        assert disk.type == Marker.CYLINDER
        o = disk.pose.orientation
        np.testing.assert_allclose(quaternion_to_matrix([o.x, o.y, o.z, o.w]), R[k], atol=1e-12)
        assert [disk.pose.position.x, disk.pose.position.y, disk.pose.position.z] == pytest.approx(P[k].tolist())
        assert disk.scale.x > 2 * PRESET.radii.max() and disk.scale.z > 0
    force = by_key[("force", 0)]
    assert force.type == Marker.ARROW and force.action == Marker.ADD and len(force.points) == 2
    start = np.array([force.points[0].x, force.points[0].y, force.points[0].z])
    end = np.array([force.points[1].x, force.points[1].y, force.points[1].z])
    np.testing.assert_allclose(start, tip, atol=1e-12)
    direction = (end - start) / np.linalg.norm(end - start)
    np.testing.assert_allclose(direction, w[:3] / np.linalg.norm(w[:3]), atol=1e-12)
    assert force.scale.x > 0 and force.scale.y > force.scale.x
    assert by_key[("torque", 0)].action == Marker.DELETE
    truth = marker_messages.markers_to_msg(g, stamp, palette="truth")
    assert truth.markers[0].color.a < 1.0 and truth.markers[0].color != msg.markers[0].color


def test_throttle_limits_the_rate():
    with pytest.raises(ValueError, match="marker_rate"):
        marker_messages.MarkerThrottle(31.0)
    with pytest.raises(ValueError, match="marker_rate"):
        marker_messages.MarkerThrottle(0.0)
    throttle = marker_messages.MarkerThrottle(30.0)
    ticks = np.arange(0, 2_000_000_000, 1_000_000)  # 1 kHz for 2 s
    due = [t for t in ticks.tolist() if throttle.due(t)]
    assert 59 <= len(due) <= 60
    assert min(np.diff(due)) >= 1e9 / 30 - 1
    assert throttle.due(5_000)  # the clock jumped back: due at once
    slow = marker_messages.MarkerThrottle(2.0)
    assert sum(slow.due(t) for t in ticks.tolist()) == 4


def test_publisher_declares_parameters_and_publishes(ros_node):
    from visualization_msgs.msg import MarkerArray

    node = ros_node.create_node("marker_test_estimator")
    pub = marker_messages.RobotMarkerPublisher.declare(node, PRESET, "b1", topic="robot_markers")
    assert node.get_parameter("publish_markers").value is True
    assert node.get_parameter("marker_rate").value == marker_messages.DEFAULT_MARKER_RATE
    assert pub.force_scale == node.get_parameter("marker_force_scale").value
    received = ros_node.collect("robot_markers", MarkerArray)
    psi = _configurations(PRESET)[6]
    assert ros_node.spin_until(lambda: node.count_subscribers("robot_markers") > 0, timeout=10.0)
    published = sum(pub.offer(1000 + k, psi, [0.1, 0, 0, 0, 0, 0], k * 1_000_000) for k in range(250))
    assert published == 3  # 250 ms at 1 kHz, 10 Hz: at k = 0, 100 and 200 ms
    assert not pub.offer(2000, np.full(6, np.nan), None, 10**9) and pub.errors == 1
    # depth 1: a later marker array may replace an undelivered one; at least the last arrives
    assert ros_node.spin_until(lambda: len(received) >= 1 and received[-1].markers[0].header.stamp.nanosec
                               == 1000 + 200, timeout=10.0)
    assert received[0].markers[0].header.frame_id == "b1"
    assert received[-1].markers[0].points[-1].z == pytest.approx(forward_kinematics(PRESET, psi)[0][2])
