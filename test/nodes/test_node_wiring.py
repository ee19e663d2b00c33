"""The nodes' model, covariance and uncertainty-gate parameters over real DDS (installed executables).

* ``wrench_estimator`` with ``joint_force_std`` publishes ``wrench_stddev``
  and ``wrench_covariance`` with the stamp of their ``wrench``, equal to the
  core's :func:`contwrench_ros.estimation.covariance.estimate_with_covariance` (issue 15);
* ``model`` on the estimator and the simulator: an unknown name stops the
  node (exit 2) listing the models; the rod estimates from joint positions
  (issue 27);
* ``haptic_bridge`` with ``force_std_threshold`` sends nothing while the
  force std is above it, and the force once it is below (issue 15).
"""
from __future__ import annotations

import numpy as np
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import qos_profile_sensor_data
from std_msgs.msg import Float64, Float64MultiArray

from contwrench_ros.estimation.covariance import estimate_with_covariance
from test_wrench_estimator_node import PSI, ROBOT, TAU, Driver, start_estimator, stamp_ns, wrench_of

STD = 0.02  # N, every load cell


def test_estimator_publishes_stddev_and_covariance_with_the_wrench_stamp(launch_node, ros_node):
    start_estimator(launch_node, ros_node, joint_force_std=STD)
    wrenches = ros_node.collect("wrench", WrenchStamped, qos_profile_sensor_data)
    stds = ros_node.collect("wrench_stddev", WrenchStamped, qos_profile_sensor_data)
    covs = ros_node.collect("wrench_covariance", Float64MultiArray, qos_profile_sensor_data)
    assert ros_node.spin_until(lambda: ros_node.node.count_publishers("wrench_covariance") > 0, 10.0)
    driver = Driver(ros_node)
    for _ in range(40):
        driver.pair()
        ros_node.spin_for(0.02)
    assert ros_node.spin_until(lambda: len(covs) >= 10 and len(stds) >= 10, timeout=10.0), \
        f"{len(wrenches)} wrenches, {len(stds)} stddev, {len(covs)} covariance messages"
    _, expected = estimate_with_covariance(ROBOT, PSI, TAU, joint_force_std=STD)
    P = np.asarray(covs[-1].data).reshape(6, 6)
    np.testing.assert_allclose(P, expected.covariance, rtol=1e-9, atol=1e-18)
    layout = covs[-1].layout.dim
    assert [(d.label, d.size, d.stride) for d in layout] == [("row", 6, 36), ("col", 6, 6)]
    np.testing.assert_allclose(wrench_of(stds[-1]), np.sqrt(np.diag(expected.covariance)), rtol=1e-9)
    assert {stamp_ns(m) for m in stds} <= {stamp_ns(m) for m in wrenches}
    assert stds[-1].header.frame_id == wrenches[-1].header.frame_id == "b1"


def test_estimator_without_std_publishes_no_covariance(launch_node, ros_node):
    start_estimator(launch_node, ros_node)
    ros_node.spin_for(1.0)
    assert ros_node.node.count_publishers("wrench_stddev") == 0
    assert ros_node.node.count_publishers("wrench_covariance") == 0


def _exit_log(launch_node, executable, **parameters) -> tuple[int, str]:
    proc = launch_node(executable, parameters=parameters)
    code = proc.wait(timeout=60)
    return code, launch_node.read_log(proc)


def test_unknown_model_stops_the_estimator_and_the_simulator_naming_the_models(launch_node):
    for executable in ("wrench_estimator", "load_cell_sim"):
        code, log = _exit_log(launch_node, executable, model="nosuch")
        assert code == 2, log
        assert "nosuch" in log and "constant_curvature" in log and "cosserat" in log, log
        assert "Traceback" not in log, log


def test_rod_estimates_from_joint_positions(launch_node, ros_node):
    """The rod fits its own q(tau, W) to the joint positions (issue 27); data: the rod's forward solution
    under a known wrench (a consistency check: the same model estimates)."""
    from contwrench_ros.models.cosserat import MODEL

    rod = ROBOT.replace(model="cosserat")
    applied = np.array([0.1, -0.05, 0.08, 0.0, 0.0, 0.0])
    tau = TAU   # the joint forces of the CC pose (any tau gives a rod pose)
    sol = MODEL.forward(rod, tau, applied)
    assert sol.converged
    start_estimator(launch_node, ros_node, model="cosserat", configuration_source="joint_positions")
    wrenches = ros_node.collect("wrench", WrenchStamped, qos_profile_sensor_data)
    driver = Driver(ros_node)
    driver.run(1.0, rate=50.0, configuration=False, names=[], tau=tau, q=sol.q)
    assert ros_node.spin_until(lambda: len(wrenches) >= 3, timeout=60.0), len(wrenches)
    np.testing.assert_allclose(wrench_of(wrenches[-1])[:3], applied[:3], atol=1e-4)


def test_bridge_gates_on_the_force_std(launch_node, ros_node):
    proc = launch_node("haptic_bridge", parameters={
        "start_enabled": True, "force_std_threshold": 0.05, "use_performance_index": False,
        "rate_limit_force": 1000.0, "filter_cutoff": 0.0})
    node = ros_node.node
    wrench_pub = node.create_publisher(WrenchStamped, "wrench", qos_profile_sensor_data)
    std_pub = node.create_publisher(WrenchStamped, "wrench_stddev", qos_profile_sensor_data)
    node.create_publisher(Float64, "performance_index", qos_profile_sensor_data)
    feedback = ros_node.collect("haptic/feedback", WrenchStamped, 10)
    assert ros_node.spin_until(lambda: node.count_subscribers("wrench_stddev") > 0, 20.0), \
        launch_node.read_log(proc)

    def drive(std: float, seconds: float) -> np.ndarray:
        end = len(feedback)
        for _ in range(int(seconds * 200)):
            stamp = node.get_clock().now().to_msg()
            w = WrenchStamped()
            w.header.stamp = stamp
            w.wrench.force.z = 0.5
            s = WrenchStamped()
            s.header.stamp = stamp
            s.wrench.force.x = s.wrench.force.y = s.wrench.force.z = std
            std_pub.publish(s)
            wrench_pub.publish(w)
            ros_node.spin_for(0.005)
        return np.array([wrench_of(m)[:3] for m in feedback[end:]])

    uncertain = drive(0.1, 1.5)   # |std| = 0.17 N > 0.05 N: gated
    certain = drive(0.001, 1.5)   # |std| = 0.0017 N: the force reaches the master
    assert uncertain.size and certain.size
    assert np.abs(uncertain[-50:]).max() < 1e-9
    assert np.linalg.norm(certain[-1]) > 0.4


def test_markers_pause_while_the_input_is_faster_than_marker_max_input_rate(launch_node, ros_node):
    """Issue 19: a marker message costs about 2 ms of GIL-holding work; above the rate they pause.

    The input rate is the rate of the joint forces' stamps (online/input_rate.py), so the test writes
    stamps 50 ms apart (20 Hz, below the limit), then 5 ms apart (200 Hz, above it), then 50 ms apart
    again, however fast the machine lets it publish; it waits on messages, never on the clock.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from visualization_msgs.msg import MarkerArray

    from test_wrench_estimator_node import NS, status_of

    window = 250_000_000  # ns of stamps per rate estimate (INPUT_RATE_WINDOW of the node)
    start_estimator(launch_node, ros_node, marker_max_input_rate=50.0, marker_rate=20.0)
    markers = ros_node.collect("robot_markers", MarkerArray)
    diagnostics = ros_node.collect("diagnostics", DiagnosticArray)
    wrenches = ros_node.collect("wrench", WrenchStamped, qos_profile_sensor_data)
    driver = Driver(ros_node)
    stamp = [driver.now_ns()]

    def marker_stamp(m) -> int:
        return m.markers[0].header.stamp.sec * NS + m.markers[0].header.stamp.nanosec

    def drive(spacing_ns: int, until, timeout: float = 60.0) -> bool:
        """Publish pairs stamped ``spacing_ns`` apart until ``until()``: the stamps set the rate."""
        def step() -> bool:
            stamp[0] += spacing_ns
            driver.pair(stamp[0])
            ros_node.spin_for(0.002)
            return until()
        return ros_node.spin_until(step, timeout=timeout)

    slow, fast = 50_000_000, 5_000_000
    first_slow = stamp[0]
    assert drive(slow, lambda: any(marker_stamp(m) > first_slow for m in markers)), "no markers at 20 Hz"
    fast_start = stamp[0]
    assert drive(fast, lambda: stamp[0] - fast_start >= 8 * window)  # 2 s of 200 Hz stamps
    fast_end = stamp[0]
    assert drive(slow, lambda: any(marker_stamp(m) > fast_end for m in markers)), "markers did not come back"
    # the rate reads 200 Hz once a window of fast stamps has closed (at most two windows in): from then on to
    # the end of the fast stamps no marker was built (markers of one publisher arrive in order: all are in)
    paused_from = fast_start + 2 * window + slow
    during = [m for m in markers if paused_from <= marker_stamp(m) <= fast_end]
    assert not during, f"{len(during)} markers published while the input was above marker_max_input_rate"
    answered = [w for w in wrenches if paused_from <= stamp_ns(w) <= fast_end]
    assert len(answered) > 100  # the wrench went on meanwhile
    assert ros_node.spin_until(lambda: diagnostics and int(status_of(diagnostics[-1])[2]["markers_paused"]) > 0,
                               timeout=10.0)
