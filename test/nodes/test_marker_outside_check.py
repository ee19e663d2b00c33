"""Outside check of issue 17: the estimator's robot_markers on the simulator's fixed scenario.

The load_cell_sim runs the ``fixed`` scenario; the estimator publishes
``robot_markers``.  For every marker array received, the configuration the
simulator published with the same stamp is put through a forward kinematics
written here from the model's formulas (not the package's kinematics), and
the backbone line's last point must be that end-disk centre; the force arrow
must start there and point along the ``wrench`` of the same stamp.

The environment variable ``CONTWRENCH_MARKER_ESTIMATOR`` (a path to an
estimator script) runs the check against another estimator.
"""
from __future__ import annotations

import math
import os

import numpy as np
import pytest
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState
from visualization_msgs.msg import Marker, MarkerArray

from contwrench_ros.core.robot import load_preset

NS = 1_000_000_000
ROBOT = load_preset()
OVERRIDE = os.environ.get("CONTWRENCH_MARKER_ESTIMATOR")


def _stamp(msg) -> int:
    return msg.header.stamp.sec * NS + msg.header.stamp.nanosec


def _tip(psi) -> np.ndarray:
    """End-disk centre from the model's arc formulas: p = L [cd (1-cos phi)/phi, -sd (1-cos phi)/phi,
    sin phi/phi], each segment turned by Rz(-d) Ry(phi) Rz(d) of the previous ones."""
    R, p = np.eye(3), np.zeros(3)
    for t, L in enumerate(ROBOT.lengths):
        phi, d = math.pi / 2 - psi[2 * t], psi[2 * t + 1]
        cd, sd = math.cos(d), math.sin(d)
        arc = (1 - math.cos(phi)) / phi if abs(phi) > 1e-9 else 0.5 * phi
        axial = math.sin(phi) / phi if abs(phi) > 1e-9 else 1.0
        p = p + R @ (L * np.array([cd * arc, -sd * arc, axial]))
        c, s = math.cos(phi), math.sin(phi)
        Rz_m = np.array([[cd, sd, 0.0], [-sd, cd, 0.0], [0.0, 0.0, 1.0]])
        Ry = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
        R = R @ Rz_m @ Ry @ Rz_m.T
    return p


def test_backbone_end_against_an_independent_forward_kinematics(launch_node, ros_node):
    markers = ros_node.collect("robot_markers", MarkerArray, 10)
    configurations = ros_node.collect("configuration", JointState, qos_profile_sensor_data)
    wrenches = ros_node.collect("wrench", WrenchStamped, qos_profile_sensor_data)
    # joint_forces is collected only so that the simulator can wait for this node as well
    # (wait_for_subscribers: 2, the estimator and this node): a configuration reader matched
    # late would otherwise miss the 1.5 s the check lasts
    ros_node.collect("joint_forces", JointState, qos_profile_sensor_data)
    est = launch_node(OVERRIDE or "wrench_estimator", parameters={"marker_rate": 20.0})
    assert ros_node.spin_until(lambda: ros_node.node.count_publishers("robot_markers") > 0,
                               timeout=20.0), launch_node.read_log(est)
    launch_node("load_cell_sim", parameters={"mode": "synthetic", "rate": 200.0, "scenario": "fixed",
                                             "noise_std": 0.0, "seed": 1, "wait_for_subscribers": 2})
    assert ros_node.spin_until(lambda: len(markers) >= 30, timeout=40.0), (len(markers), launch_node.read_log(est))
    psi_by_stamp = {_stamp(m): np.array(m.position) for m in configurations}
    wrench_by_stamp = {_stamp(m): np.array([m.wrench.force.x, m.wrench.force.y, m.wrench.force.z])
                       for m in wrenches}
    checked = 0
    for array in markers:
        by_ns = {(m.ns, m.id): m for m in array.markers}
        line = by_ns[("backbone", 0)]
        stamp = _stamp(line)
        assert line.type == Marker.LINE_STRIP and line.header.frame_id == "b1"
        assert len(line.points) >= 10 * ROBOT.n_segments + 1
        if stamp not in psi_by_stamp or stamp not in wrench_by_stamp:
            continue  # a configuration or wrench lost on the way (best effort)
        last = np.array([line.points[-1].x, line.points[-1].y, line.points[-1].z])
        tip = _tip(psi_by_stamp[stamp])
        np.testing.assert_allclose(last, tip, rtol=0, atol=1e-9)
        force = by_ns[("force", 0)]
        f = wrench_by_stamp[stamp]
        if force.action == Marker.ADD:
            start = np.array([force.points[0].x, force.points[0].y, force.points[0].z])
            end = np.array([force.points[1].x, force.points[1].y, force.points[1].z])
            np.testing.assert_allclose(start, tip, rtol=0, atol=1e-9)
            np.testing.assert_allclose((end - start) / np.linalg.norm(end - start), f / np.linalg.norm(f),
                                       atol=1e-6)
        checked += 1
    assert checked >= 10, (checked, len(configurations), len(wrenches))
    stamps = [_stamp(a.markers[0]) for a in markers]
    assert np.median(np.diff(stamps)) >= NS / 20 * 0.9  # marker_rate 20 Hz (node clock; stamps are sample times)


def test_simulator_truth_markers_against_the_same_forward_kinematics(launch_node, ros_node):
    """load_cell_sim with publish_markers: robot_markers_truth ends at the simulated tip, green."""
    markers = ros_node.collect("robot_markers_truth", MarkerArray, 10)
    configurations = ros_node.collect("configuration", JointState, qos_profile_sensor_data)
    truths = ros_node.collect("wrench_truth", WrenchStamped, qos_profile_sensor_data)
    ros_node.collect("joint_forces", JointState, qos_profile_sensor_data)  # for wait_for_subscribers
    sim = launch_node("load_cell_sim", parameters={"mode": "synthetic", "rate": 200.0, "scenario": "fixed",
                                                   "publish_markers": True, "marker_rate": 10.0,
                                                   "wait_for_subscribers": 1})
    # DDS matches each topic with this node on its own (the simulator waits only for its estimator
    # topics): wait until enough arrays have their configuration and truth, not for arrays alone
    def checkable() -> int:
        have = {_stamp(m) for m in configurations} & {_stamp(m) for m in truths}
        return sum(_stamp(a.markers[0]) in have for a in markers)

    assert ros_node.spin_until(lambda: len(markers) >= 8 and checkable() >= 4, timeout=40.0), (
        len(markers), checkable(), launch_node.read_log(sim))
    psi_by_stamp = {_stamp(m): np.array(m.position) for m in configurations}
    truth_by_stamp = {_stamp(m): np.array([m.wrench.force.x, m.wrench.force.y, m.wrench.force.z])
                      for m in truths}
    checked = 0
    for array in markers:
        by_ns = {(m.ns, m.id): m for m in array.markers}
        line = by_ns[("backbone", 0)]
        assert line.color.g > line.color.r and line.color.a < 1.0  # the 'truth' palette
        stamp = _stamp(line)
        if stamp not in psi_by_stamp or stamp not in truth_by_stamp:
            continue
        tip = _tip(psi_by_stamp[stamp])
        np.testing.assert_allclose([line.points[-1].x, line.points[-1].y, line.points[-1].z], tip,
                                   rtol=0, atol=1e-9)
        force = by_ns[("force", 0)]
        if force.action == Marker.ADD:
            d = np.array([force.points[1].x - force.points[0].x, force.points[1].y - force.points[0].y,
                          force.points[1].z - force.points[0].z])
            f = truth_by_stamp[stamp]
            np.testing.assert_allclose(d / np.linalg.norm(d), f / np.linalg.norm(f), atol=1e-6)
        checked += 1
    assert checked >= 4, checked
