"""Integration tests of the wrench_estimator node over real DDS (installed executable).

A test node publishes joint forces made by forward statics (13)
(``joint_forces_for_wrench``) for a known pose and wrench, and checks the
estimate, chi, stamps, tare, staleness, bad input of every kind, and the
comparison with the load_cell_sim simulator.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from contwrench_ros.estimation.estimator import performance_index
from contwrench_ros.models.constant_curvature.kinematics import joint_values
from contwrench_ros.core.robot import load_preset
from contwrench_ros.models.constant_curvature.statics import joint_forces_for_wrench

ROBOT = load_preset("xu_simaan_2010")
PSI = np.array([np.pi / 2 - 0.5, 0.3, np.pi / 2 - 0.4, 1.0, np.pi / 2 - 0.6, 2.0])
WRENCH = np.array([0.3, -0.2, 0.5, 0.002, 0.001, -0.003])
TAU = joint_forces_for_wrench(ROBOT, PSI, WRENCH)
NS = 1_000_000_000
TOL_FORCE = 1e-6     # N: the estimate inverts (13) exactly up to rounding
TOL_TORQUE = 1e-8    # N m
START_TIMEOUT = 20.0


def wrench_of(msg: WrenchStamped) -> np.ndarray:
    f, t = msg.wrench.force, msg.wrench.torque
    return np.array([f.x, f.y, f.z, t.x, t.y, t.z])


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * NS + msg.header.stamp.nanosec


def status_of(array_msg: DiagnosticArray) -> tuple[int, str, dict[str, str]]:
    status = array_msg.status[0]
    return status.level, status.message, {kv.key: kv.value for kv in status.values}


def assert_wrench_close(measured: np.ndarray, expected: np.ndarray, factor: float = 1.0):
    np.testing.assert_allclose(measured[:3], expected[:3], atol=TOL_FORCE * factor, rtol=0)
    np.testing.assert_allclose(measured[3:], expected[3:], atol=TOL_TORQUE * factor, rtol=0)


class Driver:
    """Publishes joint_forces and configuration from the test node."""

    def __init__(self, ros) -> None:
        self.ros = ros
        node = ros.node
        self.jf_pub = node.create_publisher(JointState, "joint_forces", qos_profile_sensor_data)
        self.cfg_pub = node.create_publisher(JointState, "configuration", qos_profile_sensor_data)
        self.clock = node.get_clock()
        self.sent_stamps: list[int] = []

    def now_ns(self) -> int:
        return self.clock.now().nanoseconds

    @staticmethod
    def message(stamp: int, names=(), effort=(), position=()) -> JointState:
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp), NS)
        msg.name = list(names)
        msg.effort = [float(v) for v in effort]
        msg.position = [float(v) for v in position]
        return msg

    def configuration(self, stamp: int, psi=PSI, names=None) -> None:
        names = ROBOT.configuration_names if names is None else names
        order = [ROBOT.configuration_names.index(n) for n in names] if names else range(6)
        self.cfg_pub.publish(self.message(stamp, names, position=[psi[i] for i in order]))

    def joint_forces(self, stamp: int, tau=TAU, names=None, q=None) -> None:
        names = ROBOT.joint_names if names is None else names
        order = [ROBOT.joint_names.index(n) for n in names] if names else range(9)
        position = [] if q is None else [q[i] for i in order]
        self.jf_pub.publish(self.message(stamp, names, effort=[tau[i] for i in order],
                                         position=position))
        self.sent_stamps.append(int(stamp))

    def pair(self, stamp: int | None = None, **jf) -> int:
        stamp = self.now_ns() if stamp is None else stamp
        self.configuration(stamp)
        self.joint_forces(stamp, **jf)
        return stamp

    def run(self, seconds: float, rate: float = 200.0, configuration: bool = True, **jf):
        """Publish at ``rate`` for ``seconds`` (spinning in between)."""
        period = 1.0 / rate
        n = int(seconds * rate)
        for _ in range(n):
            stamp = self.now_ns()
            if configuration:
                self.configuration(stamp)
            self.joint_forces(stamp, **jf)
            self.ros.spin_for(period)


def start_estimator(launch_node, ros, **parameters):
    """Launch the node and wait until its publishers are matched.

    These tests check what is estimated and counted, not how late: unless a
    test sets it, ``max_output_age`` is 0 (no bound), since on a loaded test
    machine the node can be descheduled longer than the default 20 ms and skip
    samples the test counts on (test_wrench_estimator_overload_node.py tests
    the bound).
    """
    parameters.setdefault("max_output_age", 0.0)
    proc = launch_node("wrench_estimator", parameters=parameters)
    node = ros.node
    ok = ros.spin_until(lambda: node.count_publishers("wrench") > 0
                        and node.count_subscribers("joint_forces") > 0, timeout=START_TIMEOUT)
    assert ok, "wrench_estimator did not come up:\n" + launch_node.read_log(proc)
    ros.spin_for(0.5)   # let discovery settle in both directions
    return proc


def diagnostics_collector(ros):
    return ros.collect("diagnostics", DiagnosticArray, 10)


def test_known_wrench_with_reordered_names_chi_and_stamps(launch_node, ros_node):
    start_estimator(launch_node, ros_node, frame_id="robot_base", filter_cutoff=50.0)
    wrenches = ros_node.collect("wrench", WrenchStamped, qos_profile_sensor_data)
    filtered = ros_node.collect("wrench_filtered", WrenchStamped, qos_profile_sensor_data)
    chis = ros_node.collect("performance_index", Float64, qos_profile_sensor_data)
    driver = Driver(ros_node)
    jf_names = list(reversed(ROBOT.joint_names))
    cfg_names = ["delta_3", "theta_1", "delta_1", "theta_3", "theta_2", "delta_2"]
    for _ in range(100):
        stamp = driver.now_ns()
        driver.configuration(stamp, names=cfg_names)
        driver.joint_forces(stamp, names=jf_names)
        ros_node.spin_for(0.005)
    assert ros_node.spin_until(lambda: len(wrenches) >= 90, timeout=10.0), len(wrenches)
    sent = set(driver.sent_stamps)
    for msg in wrenches:
        assert stamp_ns(msg) in sent
        assert msg.header.frame_id == "robot_base"
        assert_wrench_close(wrench_of(msg), WRENCH)
    expected_chi = float(performance_index(ROBOT, PSI))
    assert chis and all(math.isclose(m.data, expected_chi, rel_tol=1e-9) for m in chis)
    # constant input: the low-pass output has converged after ~100 samples at 50 Hz cutoff
    assert_wrench_close(wrench_of(filtered[-1]), WRENCH, factor=100.0)
    assert stamp_ns(filtered[-1]) in sent


def test_configuration_from_joint_positions(launch_node, ros_node):
    start_estimator(launch_node, ros_node, configuration_source="joint_positions")
    wrenches = ros_node.collect("wrench", WrenchStamped, qos_profile_sensor_data)
    driver = Driver(ros_node)
    q = joint_values(ROBOT, PSI)
    driver.run(0.5, configuration=False, names=[], q=q)   # no names: canonical order
    assert ros_node.spin_until(lambda: len(wrenches) >= 50, timeout=10.0), len(wrenches)
    for msg in wrenches:
        assert_wrench_close(wrench_of(msg), WRENCH, factor=10.0)


def test_tare_and_clear_tare(launch_node, ros_node):
    start_estimator(launch_node, ros_node, tare_samples=20)
    wrenches = ros_node.collect("wrench", WrenchStamped, qos_profile_sensor_data)
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    offsets = ros_node.collect("wrench_estimator/tare_offset", WrenchStamped, latched)
    driver = Driver(ros_node)
    assert ros_node.spin_until(lambda: len(offsets) >= 1, timeout=5.0)
    assert_wrench_close(wrench_of(offsets[-1]), np.zeros(6))   # latched zero at start
    driver.run(0.3)
    assert wrenches and np.linalg.norm(wrench_of(wrenches[-1])[:3]) > 0.1

    def call(name: str) -> Trigger.Response:
        client = ros_node.node.create_client(Trigger, name)
        assert client.wait_for_service(timeout_sec=5.0)
        future = client.call_async(Trigger.Request())
        assert ros_node.spin_until(future.done, timeout=5.0)
        return future.result()

    response = call("wrench_estimator/tare")
    assert response.success and "20" in response.message
    driver.run(0.5)
    assert ros_node.spin_until(lambda: len(offsets) >= 2, timeout=5.0)
    assert_wrench_close(wrench_of(offsets[-1]), WRENCH)
    n = len(wrenches)
    driver.run(0.2)
    assert len(wrenches) > n
    for msg in wrenches[n:]:
        assert_wrench_close(wrench_of(msg), np.zeros(6))

    assert call("wrench_estimator/clear_tare").success
    assert ros_node.spin_until(lambda: len(offsets) >= 3, timeout=5.0)
    assert_wrench_close(wrench_of(offsets[-1]), np.zeros(6))
    n = len(wrenches)
    driver.run(0.2)
    assert len(wrenches) > n
    assert_wrench_close(wrench_of(wrenches[-1]), WRENCH)


def test_stale_configuration_stops_the_wrench(launch_node, ros_node):
    timeout = 0.2
    start_estimator(launch_node, ros_node, configuration_timeout=timeout,
                    diagnostics_period=0.2)
    wrenches = ros_node.collect("wrench", WrenchStamped, qos_profile_sensor_data)
    diagnostics = diagnostics_collector(ros_node)
    driver = Driver(ros_node)
    driver.run(0.5)
    assert ros_node.spin_until(lambda: len(wrenches) >= 50, timeout=5.0)
    last_configuration_ns = driver.now_ns()
    # joint forces go on, the configuration stops
    driver.run(1.0, configuration=False)
    ros_node.spin_for(0.3)
    late = [m for m in wrenches if stamp_ns(m) > last_configuration_ns + int((timeout + 0.1) * NS)]
    assert not late, f"{len(late)} wrenches published from a stale configuration"
    # reported while the joint forces still arrived (diagnostics every 0.2 s)
    errors = [status_of(m) for m in diagnostics if stamp_ns(m) > last_configuration_ns
              and status_of(m)[0] == DiagnosticStatus.ERROR]
    assert errors, [status_of(m)[:2] for m in diagnostics]
    level, message, values = errors[-1]
    assert "stale" in message, message
    assert int(values["rejected/stale_configuration"]) > 50
    assert float(values["configuration_age_s"]) > timeout
    # no joint forces either: STALE
    ros_node.spin_for(0.8)
    assert ros_node.spin_until(
        lambda: status_of(diagnostics[-1])[0] == DiagnosticStatus.STALE, timeout=5.0)


def test_bad_messages_are_counted_by_reason_and_nothing_invalid_leaves(launch_node, ros_node):
    proc = start_estimator(launch_node, ros_node, max_wrench_force=20.0,
                           max_wrench_torque=1.0, diagnostics_period=0.25)
    wrenches = ros_node.collect("wrench", WrenchStamped, qos_profile_sensor_data)
    filtered = ros_node.collect("wrench_filtered", WrenchStamped, qos_profile_sensor_data)
    chis = ros_node.collect("performance_index", Float64, qos_profile_sensor_data)
    diagnostics = diagnostics_collector(ros_node)
    driver = Driver(ros_node)
    names = ROBOT.joint_names
    pace = 0.004

    def settle() -> None:
        ros_node.spin_for(pace)

    driver.run(0.2)
    good_before = len(wrenches)
    assert good_before > 10
    expected: dict[str, int] = {}

    def send_bad(reason: str, make) -> None:
        for _ in range(3):
            stamp = driver.now_ns()
            driver.configuration(stamp)
            settle()
            driver.jf_pub.publish(make(stamp))
            settle()
        expected[reason] = 3

    m = Driver.message
    send_bad("wrong_length", lambda s: m(s, names, effort=TAU[:8]))
    send_bad("missing_name", lambda s: m(s, names[:8], effort=TAU[:8]))
    send_bad("empty", lambda s: m(s, names, effort=[]))
    send_bad("non_finite", lambda s: m(s, names, effort=[math.nan] + list(TAU[1:])))
    send_bad("out_of_range", lambda s: m(s, names, effort=[1e300] + list(TAU[1:])))
    send_bad("unknown_name", lambda s: m(s, ["bogus"] + names[1:], effort=TAU))
    send_bad("duplicate_name", lambda s: m(s, [names[0]] + names[:-1], effort=TAU))
    send_bad("implausible", lambda s: m(s, names, effort=TAU * 1000.0))
    send_bad("zero_stamp", lambda s: m(0, names, effort=TAU))
    # infinite joint-force message field -> non_finite too
    for _ in range(3):
        stamp = driver.now_ns()
        driver.configuration(stamp)
        settle()
        driver.jf_pub.publish(m(stamp, names, effort=[math.inf] * 9))
        settle()
    expected["non_finite"] += 3
    # duplicate and backwards stamps
    stamp = driver.pair()
    settle()
    for _ in range(3):
        driver.joint_forces(stamp)
        settle()
    expected["duplicate_stamp"] = 3
    for k in range(3):
        driver.joint_forces(stamp - (k + 1) * 1_000_000)
        settle()
    expected["backwards_stamp"] = 3
    # a bad configuration
    for _ in range(3):
        driver.cfg_pub.publish(m(driver.now_ns(), ROBOT.configuration_names,
                                 position=[math.nan] * 6))
        settle()
    expected["non_finite"] += 3
    # time jump backwards (looped bag): 100 s back
    ros_node.spin_for(0.05)
    jump = driver.now_ns() - 100 * NS
    driver.joint_forces(jump)
    settle()
    driver.configuration(jump + 1_000_000)
    driver.joint_forces(jump + 1_000_000)
    settle()
    # burst far above the nominal rate, without spinning in between
    burst_start = driver.now_ns()
    for k in range(2000):
        driver.configuration(burst_start + k * 1000)
        driver.joint_forces(burst_start + k * 1000)
    ros_node.spin_for(0.5)
    driver.run(0.3)

    assert proc.poll() is None, "the estimator died:\n" + launch_node.read_log(proc)
    n = len(diagnostics)
    assert ros_node.spin_until(lambda: len(diagnostics) >= n + 2, timeout=5.0)
    _, _, values = status_of(diagnostics[-1])
    for reason, count in expected.items():
        key = f"rejected/{reason}"
        assert key in values, f"{key} missing in {sorted(values)}"
        # sensor-data QoS is best effort: a sample may be lost, never counted twice
        assert 1 <= int(values[key]) <= count + 1, (key, values[key])
    assert int(values["time_jumps"]) >= 1
    for msg in wrenches + filtered:
        w = wrench_of(msg)
        assert np.isfinite(w).all()
        assert np.linalg.norm(w[:3]) <= 20.0 and np.linalg.norm(w[3:]) <= 1.0
    for msg in wrenches:
        assert stamp_ns(msg) != 0
        assert_wrench_close(wrench_of(msg), WRENCH)
    assert all(math.isfinite(c.data) for c in chis)
    assert len(wrenches) > good_before + 50   # it kept estimating through all this
    log = launch_node.read_log(proc)
    for reason in expected:   # a throttled warning per reason says what was wrong
        assert f"rejected input ({reason}," in log, reason


def test_straight_pose_is_bounded_with_rank_in_diagnostics(launch_node, ros_node):
    start_estimator(launch_node, ros_node, diagnostics_period=0.25)
    wrenches = ros_node.collect("wrench", WrenchStamped, qos_profile_sensor_data)
    diagnostics = diagnostics_collector(ros_node)
    straight = np.tile([np.pi / 2, 0.0], 3)
    tau = joint_forces_for_wrench(ROBOT, straight, np.array([0.2, 0.0, 0.3, 0, 0, 0]))
    driver = Driver(ros_node)
    for _ in range(100):
        stamp = driver.now_ns()
        driver.configuration(stamp, psi=straight)
        driver.joint_forces(stamp, tau=tau)
        ros_node.spin_for(0.01)
    assert len(wrenches) >= 50
    for msg in wrenches:
        w = wrench_of(msg)
        assert np.isfinite(w).all() and np.linalg.norm(w) < 10.0
    # reported while the input arrived (diagnostics every 0.25 s)
    reports = [status_of(m) for m in diagnostics if m.status[0].level == DiagnosticStatus.WARN]
    assert reports, [status_of(m)[:2] for m in diagnostics]
    level, message, values = reports[-1]
    assert int(values["rank"]) < 6 and "rank" in message, message


def test_against_load_cell_sim_truth(launch_node, ros_node):
    rate = 200.0
    start_estimator(launch_node, ros_node)
    wrenches = ros_node.collect("wrench", WrenchStamped, qos_profile_sensor_data)
    truths = ros_node.collect("wrench_truth", WrenchStamped, qos_profile_sensor_data)
    launch_node("load_cell_sim", parameters={"mode": "synthetic", "rate": rate,
                                             "scenario": "table3", "noise_std": 0.0,
                                             "seed": 1})
    assert ros_node.spin_until(lambda: len(wrenches) >= 400 and len(truths) >= 400,
                               timeout=30.0), (len(wrenches), len(truths))
    truth_by_stamp = {stamp_ns(m): wrench_of(m) for m in truths}
    paired = [(wrench_of(m), truth_by_stamp[stamp_ns(m)]) for m in wrenches
              if stamp_ns(m) in truth_by_stamp]
    assert len(paired) >= 300
    errors = np.array([np.linalg.norm(w[:3] - t[:3]) for w, t in paired])
    # noise-free simulation of the same model: the estimate is the truth
    assert np.median(errors) < 1e-6, np.median(errors)
    assert np.mean(errors < 1e-6) > 0.95, np.sort(errors)[-10:]


def test_shipped_parameter_file_runs(launch_node, ros_node, install_prefix):
    params = install_prefix / "share" / "contwrench_ros" / "config" / "wrench_estimator.yaml"
    assert params.is_file()
    proc = launch_node("wrench_estimator", params_file=params)
    node = ros_node.node
    assert ros_node.spin_until(lambda: node.count_subscribers("joint_forces") > 0,
                               timeout=START_TIMEOUT), launch_node.read_log(proc)
    ros_node.spin_for(0.5)
    wrenches = ros_node.collect("wrench", WrenchStamped, qos_profile_sensor_data)
    Driver(ros_node).run(0.3)
    assert ros_node.spin_until(lambda: len(wrenches) >= 20, timeout=5.0)
    assert wrenches[-1].header.frame_id == "b1"
    assert_wrench_close(wrench_of(wrenches[-1]), WRENCH)


@pytest.mark.parametrize("parameters, words", [
    ({"prior": "bogus"}, "prior"),
    ({"configuration_source": "wishful"}, "configuration_source"),
    ({"joint_names": ["a", "b"]}, "joint_names"),
    ({"robot_file": "/nonexistent/robot.yaml"}, "robot.yaml"),
])
def test_bad_configuration_exits_with_a_clear_error(launch_node, parameters, words):
    proc = launch_node("wrench_estimator", parameters=parameters)
    assert proc.wait(timeout=START_TIMEOUT) != 0
    log = launch_node.read_log(proc)
    assert "invalid configuration" in log and words in log, log
