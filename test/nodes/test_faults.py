"""Faults across processes, over real DDS, against the installed nodes (issue 6).

(a) the load-cell publisher (a ``load_cell_sim`` process) is SIGKILLed and
    restarted: the estimator's diagnostics go STALE and come back to OK, and
    wrenches resume without any help;
(b) the configuration stops while joint forces go on: no wrench once the
    configuration is older than ``configuration_timeout``; it resumes with
    the configuration;
(c) a looped bag played with ``use_sim_time``: /clock (published here, as
    ``ros2 bag play --loop --clock`` would) and the header stamps jump back at
    the loop point; the estimator counts the jump and its wrenches after the
    loop equal the core's estimate of the same samples.

Timing is never asserted against the wall clock: waits are generous, and the
"documented time" of (a) is checked on the estimator's own reports (a report
whose joint-force age exceeds ``joint_forces_timeout`` must say STALE).
"""
from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from contwrench_ros.core.robot import load_preset

NS = 1_000_000_000
ROBOT = load_preset("xu_simaan_2010")
OK, WARN, ERROR, STALE = 0, 1, 2, 3
SIM_RATE = 200.0  # Hz: enough for the faults, light on a shared machine


def _level(status) -> int:
    level = status.level
    return level[0] if isinstance(level, (bytes, bytearray)) else int(level)


def _stamp(msg) -> int:
    return msg.header.stamp.sec * NS + msg.header.stamp.nanosec


class Graph:
    """Subscriptions of the test node: wrench, estimator diagnostics, wrench_truth."""

    def __init__(self, ros_node) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from rclpy.qos import QoSProfile, qos_profile_sensor_data

        self.ros = ros_node
        self.wrenches: list[tuple[float, object]] = []   # (arrival monotonic, msg)
        self.reports: list[tuple[float, int, dict]] = []  # (arrival, level, values)
        node = ros_node.node
        node.create_subscription(
            WrenchStamped, "wrench", lambda m: self.wrenches.append((time.monotonic(), m)),
            QoSProfile(depth=1000, reliability=qos_profile_sensor_data.reliability))
        node.create_subscription(DiagnosticArray, "diagnostics", self._on_diagnostics,
                                 QoSProfile(depth=50))
        # a truth monitor, as a user runs one (load_cell_sim's wait_for_subscribers counts only the
        # estimator's inputs, joint_forces and configuration, so this reader is not waited for)
        node.create_subscription(WrenchStamped, "wrench_truth", lambda raw: None,
                                 qos_profile_sensor_data, raw=True)

    def _on_diagnostics(self, msg) -> None:
        for status in msg.status:
            if "wrench_estimator" in status.name:
                values = {kv.key: kv.value for kv in status.values}
                self.reports.append((time.monotonic(), _level(status), values))

    def reports_since(self, t: float) -> list[tuple[float, int, dict]]:
        return [r for r in self.reports if r[0] > t]

    def wrenches_since(self, t: float) -> list:
        return [m for a, m in self.wrenches if a > t]

    def wait_level(self, level: int, since: float, timeout: float) -> bool:
        return self.ros.spin_until(
            lambda: any(r[1] == level for r in self.reports_since(since)), timeout=timeout)


def _sim_parameters(**extra) -> dict:
    p = {"mode": "synthetic", "scenario": "sweep", "rate": SIM_RATE, "loop": True,
         "wait_for_subscribers": 1}
    p.update(extra)
    return p


def _kill(proc) -> None:
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)


def test_killed_load_cell_publisher_goes_stale_and_recovers(launch_node, ros_node):
    graph = Graph(ros_node)
    timeout = 0.5
    estimator = launch_node("wrench_estimator", parameters={"joint_forces_timeout": timeout})
    sim = launch_node("load_cell_sim", parameters=_sim_parameters())
    assert ros_node.spin_until(lambda: len(graph.wrenches) > 50, timeout=120.0), \
        "no wrench from the estimator"
    assert graph.wait_level(OK, graph.wrenches[0][0], timeout=60.0), \
        f"estimator never OK: {graph.reports[-3:]}"

    _kill(sim)
    t_kill = time.monotonic()
    assert sim.returncode == -signal.SIGKILL
    assert graph.wait_level(STALE, t_kill, timeout=60.0), \
        f"no STALE report after the kill: {graph.reports_since(t_kill)[-3:]}"
    stale_after = next(r[0] for r in graph.reports_since(t_kill) if r[1] == STALE) - t_kill
    # the estimator's own reports: stale by age means STALE, never OK/WARN/ERROR
    for _, level, values in graph.reports_since(t_kill):
        age = values.get("joint_forces_age_s", "none")
        if age != "none" and float(age) > timeout:
            assert level == STALE, values
    ros_node.spin_for(1.5)
    last_stamp_before = max(_stamp(m) for _, m in graph.wrenches)
    assert estimator.poll() is None, "estimator died when its publisher was killed"

    sim2 = launch_node("load_cell_sim", parameters=_sim_parameters())
    t_restart = time.monotonic()
    assert ros_node.spin_until(lambda: len(graph.wrenches_since(t_restart)) > 50, timeout=120.0), \
        "no wrench after the load-cell publisher came back"
    assert all(_stamp(m) > last_stamp_before for m in graph.wrenches_since(t_restart))
    assert graph.wait_level(OK, t_restart, timeout=60.0), \
        f"estimator did not recover to OK: {graph.reports_since(t_restart)[-3:]}"
    print(f"STALE reported {stale_after:.2f} s after SIGKILL "
          f"(joint_forces_timeout {timeout} s, diagnostics every 1 s)")
    assert sim2.poll() is None and estimator.poll() is None


def test_no_wrench_after_configuration_timeout(launch_node, ros_node):
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState

    from contwrench_ros.sim.scenarios import build_scenario

    config_timeout = 0.2
    graph = Graph(ros_node)
    estimator = launch_node("wrench_estimator", parameters={
        "configuration_timeout": config_timeout,
        # wide pairing window, so that the timeout (not the window) is what stops it
        "max_time_difference": 5.0,
        # each joint-force sample here is 1 ns newer than its configuration, so it waits for
        # the next one (10 ms): older than the default max_output_age by then (issue 19)
        "max_output_age": 0.0})
    sample = build_scenario("sweep", ROBOT, rate=100.0, duration=1.0)
    tau, psi = sample.tau[10].tolist(), sample.psi[10].tolist()
    node = ros_node.node
    jf_pub = node.create_publisher(JointState, "joint_forces", qos_profile_sensor_data)
    cfg_pub = node.create_publisher(JointState, "configuration", qos_profile_sensor_data)
    state = {"configuration": True, "last_cfg_ns": 0, "last_jf_ns": 0}

    def publish() -> None:
        now = time.time_ns()
        if state["configuration"]:
            cfg = JointState(name=list(ROBOT.configuration_names), position=psi)
            cfg.header.stamp.sec, cfg.header.stamp.nanosec = divmod(now, NS)
            cfg_pub.publish(cfg)
            state["last_cfg_ns"] = now
        jf = JointState(name=list(ROBOT.joint_names), effort=tau)
        jf.header.stamp.sec, jf.header.stamp.nanosec = divmod(now + 1, NS)
        jf_pub.publish(jf)
        state["last_jf_ns"] = now

    node.create_timer(0.01, publish)
    assert ros_node.spin_until(lambda: len(graph.wrenches) > 30, timeout=120.0), \
        "no wrench while both inputs are published"

    state["configuration"] = False
    ros_node.spin_for(0.05)
    t_stop = time.monotonic()
    stop_ns = state["last_cfg_ns"]
    ros_node.spin_until(lambda: state["last_jf_ns"] - stop_ns > 3 * NS, timeout=60.0)
    assert graph.wait_level(ERROR, t_stop, timeout=30.0), graph.reports_since(t_stop)[-2:]

    # joint forces newer than every configuration wait up to max_time_difference (5 s here) for
    # one, then count as stale: wait for the count (reading the report of the moment raced the hold)
    def stale_count() -> int:
        reports = graph.reports_since(t_stop)
        return int(reports[-1][2].get("rejected/stale_configuration", "0")) if reports else 0

    assert ros_node.spin_until(lambda: stale_count() > 0, timeout=30.0), graph.reports_since(t_stop)[-1:]
    late = [m for m in graph.wrenches_since(t_stop)
            if _stamp(m) > stop_ns + int((config_timeout + 1.0) * NS)]
    assert late == [], f"{len(late)} wrenches long after the configuration stopped"
    assert estimator.poll() is None

    state["configuration"] = True
    t_resume = time.monotonic()
    assert ros_node.spin_until(lambda: len(graph.wrenches_since(t_resume)) > 30, timeout=60.0), \
        "no wrench after the configuration came back"


@pytest.fixture
def looped_bag(tmp_path):
    """2.5 s at 100 Hz of the 'fixed' scenario (one pose, load steps), stamps from 100 s."""
    from contwrench_ros.io.bags import JointStateSeries, WrenchSeries, write_bag
    from contwrench_ros.sim.scenarios import build_scenario

    s = build_scenario("fixed", ROBOT, rate=100.0, duration=2.5)
    stamps = (100 * NS + np.arange(len(s)) * (NS // 100)).astype(np.int64)
    path = write_bag(tmp_path / "fixed_loop", {
        "/joint_forces": JointStateSeries(stamp_ns=stamps, names=tuple(ROBOT.joint_names),
                                          position=s.q, effort=s.tau),
        "/configuration": JointStateSeries(stamp_ns=stamps,
                                           names=tuple(ROBOT.configuration_names),
                                           position=s.psi),
        "/wrench_truth": WrenchSeries(stamp_ns=stamps, force=s.wrench[:, :3],
                                      torque=s.wrench[:, 3:]),
    })
    return path, stamps, s


def test_looped_bag_with_sim_time_jumping_back(launch_node, ros_node, looped_bag):
    from rclpy.qos import QoSProfile, qos_profile_sensor_data
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from contwrench_ros.estimation.estimator import estimate_wrench

    path, stamps, samples = looped_bag
    graph = Graph(ros_node)
    node = ros_node.node
    jf_stamps: list[int] = []
    node.create_subscription(JointState, "joint_forces", lambda m: jf_stamps.append(_stamp(m)),
                             QoSProfile(depth=1000,
                                        reliability=qos_profile_sensor_data.reliability))
    estimator = launch_node("wrench_estimator", parameters={"use_sim_time": True})
    sim = launch_node("load_cell_sim", parameters={
        "mode": "bag", "bag_path": str(path), "loop": True, "use_sim_time": True,
        "wait_for_subscribers": 1})
    clock_pub = node.create_publisher(Clock, "/clock", QoSProfile(depth=10))
    assert ros_node.spin_until(lambda: node.count_subscribers("/clock") >= 2
                               and node.count_publishers("joint_forces") >= 1, timeout=120.0)

    # /clock follows the bag's time and jumps back to its start at every loop,
    # as `ros2 bag play --loop --clock` does; the jump is seen in the stamps.
    clock = {"pass_start": time.monotonic(), "jumps": 0, "checked": 1}

    def tick() -> None:
        for i in range(clock["checked"], len(jf_stamps)):  # new samples since the last tick
            if jf_stamps[i] < jf_stamps[i - 1]:  # the bag started again
                clock["pass_start"] = time.monotonic()
                clock["jumps"] += 1
        clock["checked"] = max(len(jf_stamps), 1)
        t = int(stamps[0]) + int((time.monotonic() - clock["pass_start"]) * NS)
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(t, NS)
        clock_pub.publish(msg)

    node.create_timer(0.005, tick)
    t_start = time.monotonic()
    # two loop points seen in the joint-force stamps, then more than 50 wrenches after the
    # first loop point seen in the wrench stamps (a condition, not a wait: a busy machine is slower)
    assert ros_node.spin_until(lambda: clock["jumps"] >= 2, timeout=180.0), \
        f"bag did not loop twice: {len(jf_stamps)} joint-force samples"

    def after_first_loop() -> list:
        wrenches = [m for a, m in graph.wrenches if a > t_start]
        order = np.array([_stamp(m) for m in wrenches], dtype=np.int64)
        back = np.flatnonzero(np.diff(order) < -NS) if order.size > 1 else np.array([], int)
        return wrenches[int(back[0]) + 1:] if back.size else []

    assert ros_node.spin_until(lambda: len(after_first_loop()) > 50, timeout=120.0), \
        f"fewer than 51 wrenches after a loop point: {len(after_first_loop())}"
    t_report = time.monotonic()
    assert ros_node.spin_until(lambda: graph.reports_since(t_report), timeout=60.0), \
        "no diagnostics after the loop points"

    wrenches = [m for a, m in graph.wrenches if a > t_start]
    order = [_stamp(m) for m in wrenches]
    jumps_in_wrench = int(np.sum(np.diff(order) < -NS))
    assert jumps_in_wrench >= 1, "no wrench on both sides of a loop point"
    after_loop = after_first_loop()
    assert len(after_loop) > 50, len(after_loop)
    index = {int(s): k for k, s in enumerate(stamps)}
    k = np.array([index[_stamp(m)] for m in after_loop])  # every wrench is a bag sample
    got = np.array([[m.wrench.force.x, m.wrench.force.y, m.wrench.force.z,
                     m.wrench.torque.x, m.wrench.torque.y, m.wrench.torque.z]
                    for m in after_loop])
    expected = estimate_wrench(ROBOT, samples.psi[k], samples.tau[k]).wrench
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(got, samples.wrench[k], atol=1e-6)

    values = graph.reports[-1][2]
    assert int(values["time_jumps"]) >= 2, values  # counted in the diagnostics
    assert estimator.poll() is None and sim.poll() is None
