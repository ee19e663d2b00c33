"""load_cell_sim over DDS: synthetic and bag modes, against the installed executable."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from contwrench_ros.io.bags import read_bag
from contwrench_ros.core.robot import load_preset
from contwrench_ros.sim.scenarios import LoadCellModel, build_scenario

BAGS = Path(__file__).resolve().parents[2] / "bags"
ROBOT = load_preset("xu_simaan_2010")
NS = 1_000_000_000


def _stamp(msg) -> int:
    return msg.header.stamp.sec * NS + msg.header.stamp.nanosec


def _subscribe(ros_node):
    """Collect the three topics; joint_forces last (the node waits for its subscriber)."""
    from geometry_msgs.msg import WrenchStamped
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState

    qos = QoSProfile(depth=5000)  # reliable, like the node with reliable:=true: nothing is lost
    truth = ros_node.collect("wrench_truth", WrenchStamped, qos)
    cfg = ros_node.collect("configuration", JointState, qos)
    arrivals: list[float] = []
    jf: list = []

    def on_joint_forces(msg) -> None:
        arrivals.append(time.monotonic())
        jf.append(msg)

    ros_node.node.create_subscription(JointState, "joint_forces", on_joint_forces, qos)
    return jf, cfg, truth, arrivals


def test_synthetic_mode_publishes_the_scenario_at_the_rate(launch_node, ros_node):
    rate, duration, seed = 200.0, 2.0, 4
    samples = build_scenario("sweep", ROBOT, rate=rate, duration=duration, seed=seed,
                             load_cell=LoadCellModel(noise_std=0.01))
    jf, cfg, truth, arrivals = _subscribe(ros_node)
    proc = launch_node("load_cell_sim", parameters={
        "rate": rate, "scenario": "sweep", "duration": duration, "noise_std": 0.01, "seed": seed,
        "loop": False, "wait_for_subscribers": 1, "reliable": True})
    n = len(samples)
    assert ros_node.spin_until(lambda: len(jf) >= n and len(cfg) >= n and len(truth) >= n,
                               timeout=60.0), (len(jf), len(cfg), len(truth), launch_node.read_log(proc))
    ros_node.spin_for(0.3)
    assert len(jf) == len(cfg) == len(truth) == n  # loop false: exactly one pass
    first = _stamp(jf[0])
    period = int(NS / rate)
    for msg in jf:
        k = (_stamp(msg) - first) // period
        assert (_stamp(msg) - first) % period == 0
        assert list(msg.name) == ROBOT.joint_names
        assert np.array_equal(np.asarray(msg.effort), samples.tau[k])
        assert np.array_equal(np.asarray(msg.position), samples.q[k])
    assert [(_stamp(m) - first) // period for m in jf] == list(range(n))
    for msg in cfg:
        k = (_stamp(msg) - first) // period
        assert list(msg.name) == ROBOT.configuration_names
        assert np.array_equal(np.asarray(msg.position), samples.psi[k])
    for msg in truth:
        k = (_stamp(msg) - first) // period
        f, t = msg.wrench.force, msg.wrench.torque
        assert np.array_equal([f.x, f.y, f.z, t.x, t.y, t.z], samples.wrench[k])
        assert msg.header.frame_id == "b1"
    # stamps come from the node clock (system time here), and messages arrive at about `rate`
    assert abs(first / NS - time.time()) < 60.0
    arrival_rate = (len(arrivals) - 1) / (arrivals[-1] - arrivals[0])
    assert arrival_rate == pytest.approx(rate, rel=0.2)


def test_the_realism_block_publishes_what_synth_writes(launch_node, ros_node):
    from contwrench_ros.sim.realism import Realism, realistic_scenario

    realism = Realism(actuation_compliance=4e-5, load_cell_bias_std=0.03, load_cell_gain_std=0.01,
                      encoder_noise=5e-6, tracker_noise=0.005, seed=3)
    samples = realistic_scenario("sweep", ROBOT, realism, rate=100.0, duration=0.5, seed=1)
    jf, cfg, truth, _ = _subscribe(ros_node)
    proc = launch_node("load_cell_sim", parameters={
        "rate": 100.0, "scenario": "sweep", "duration": 0.5, "seed": 1, "loop": False, "wait_for_subscribers": 1,
        "reliable": True, "realism.actuation_compliance": 4e-5, "realism.load_cell_bias_std": 0.03,
        "realism.load_cell_gain_std": 0.01, "realism.encoder_noise": 5e-6, "realism.tracker_noise": 0.005,
        "realism.seed": 3})
    n = len(samples)
    assert ros_node.spin_until(lambda: len(jf) >= n and len(cfg) >= n, timeout=60.0), launch_node.read_log(proc)
    first = _stamp(jf[0])
    for msg in jf:
        k = (_stamp(msg) - first) // int(NS / 100.0)
        assert np.array_equal(np.asarray(msg.effort), samples.tau[k])
        assert np.array_equal(np.asarray(msg.position), samples.q[k])
    plain = build_scenario("sweep", ROBOT, rate=100.0, duration=0.5, seed=1)
    assert np.abs(samples.tau - plain.tau).max() > 1e-3       # the block is on


def test_bag_mode_plays_every_message_in_order(launch_node, ros_node):
    bag = read_bag(BAGS / "table3")
    jf, cfg, truth, _ = _subscribe(ros_node)
    proc = launch_node("load_cell_sim", parameters={
        "mode": "bag", "bag_path": str(BAGS / "table3"), "rate_factor": 4.0, "loop": False,
        "wait_for_subscribers": 1, "reliable": True})
    n = len(bag.joint_forces)
    assert ros_node.spin_until(lambda: len(jf) >= n and len(truth) >= n and len(cfg) >= n,
                               timeout=60.0), (len(jf), launch_node.read_log(proc))
    ros_node.spin_for(0.3)
    assert len(jf) == len(cfg) == len(truth) == n
    assert np.array_equal([_stamp(m) for m in jf], bag.joint_forces.stamp_ns)
    assert np.array_equal(np.array([m.effort for m in jf]), bag.joint_forces.effort)
    stamps = np.array([_stamp(m) for m in truth])
    index = np.searchsorted(bag.wrench_truth.stamp_ns, stamps)
    assert np.array_equal(bag.wrench_truth.stamp_ns[index], stamps)
    assert np.array_equal(np.array([[m.wrench.force.x, m.wrench.force.y, m.wrench.force.z]
                                    for m in truth]), bag.wrench_truth.force[index])
    assert all(list(m.name) == ROBOT.configuration_names for m in cfg)


def test_bag_mode_restamp_and_loop_keep_stamps_increasing_at_the_scaled_spacing(launch_node, ros_node):
    bag = read_bag(BAGS / "sweep")
    n = len(bag.joint_forces)
    jf, _cfg, _truth, _ = _subscribe(ros_node)
    proc = launch_node("load_cell_sim", parameters={
        "mode": "bag", "bag_path": str(BAGS / "sweep"), "rate_factor": 5.0, "loop": True,
        "restamp": True, "wait_for_subscribers": 1, "reliable": True})
    assert ros_node.spin_until(lambda: len(jf) >= n + 100, timeout=60.0), (
        len(jf), launch_node.read_log(proc))
    stamps = np.array([_stamp(m) for m in jf[: n + 100]])
    spacing = np.diff(stamps)
    assert np.all(spacing == 2_000_000)  # 10 ms recorded / rate_factor 5, also across the loop
    assert abs(stamps[0] / NS - time.time()) < 60.0  # restamped with the node clock
    effort = np.array([m.effort for m in jf[: n + 100]])
    assert np.array_equal(effort[:n], bag.joint_forces.effort)
    assert np.array_equal(effort[n:], bag.joint_forces.effort[:100])  # second pass


@pytest.mark.parametrize("parameters, words", [
    ({"mode": "bogus"}, "mode"),
    ({"mode": "bag", "bag_path": "/nonexistent/bag"}, "/nonexistent/bag"),
    ({"scenario": "nope"}, "nope"),
    ({"tool_offset": [0.0, 0.1]}, "tool_offset"),
    ({"realism.friction_coefficient": 0.08}, "cosserat"),
    ({"realism.modulus_factors": [1.0, 1.1]}, "modulus_factors"),
])
def test_bad_parameters_stop_the_node_with_a_clear_error(launch_node, parameters, words):
    proc = launch_node("load_cell_sim", parameters=parameters)
    code = proc.wait(timeout=60.0)  # guard against a hang only
    log = launch_node.read_log(proc)
    assert code == 2, log
    assert "load_cell_sim: error:" in log and words in log
