"""The rod's wrench beside the 1 kHz stream (issue 14): the worker process and the node's topics.

* :class:`contwrench_ros.online.rod_worker.RodWorker` on data made by the rod
  itself (forward solve with a known tip wrench, 128 steps a segment; the
  worker estimates with 64) gives the wrench back; a bad sample is answered
  with a reason and the worker goes on;
* ``wrench_estimator`` with ``rod_rate`` publishes ``wrench_rod``,
  ``wrench_rod_correction`` (stamps of samples it answered on ``wrench``)
  and ``wrench_corrected`` = ``wrench`` + dW, the rod's estimate equal to the
  core's; with the rod as the estimator's own model ``rod_rate`` is refused.
"""
from __future__ import annotations

import numpy as np
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import qos_profile_sensor_data

from contwrench_ros.estimation.estimator import estimate_wrench
from contwrench_ros.models import get_model
from contwrench_ros.online.rod_worker import ONLINE_STEP_TOL, ONLINE_STEPS, RodWorker, correction
from test_wrench_estimator_node import (PSI, ROBOT, TAU, Driver, diagnostics_collector, start_estimator, stamp_ns,
                                        status_of, wrench_of)

ROD = get_model("cosserat")
APPLIED = np.array([0.25, -0.15, 0.1, 0.001, 0.0005, -0.001])


def _answer(worker: RodWorker, timeout: float = 60.0):
    result = None
    waited = 0.0
    while result is None and waited < timeout:
        result = worker.poll(0.5)
        waited += 0.5
    assert result is not None, "the rod worker did not answer"
    return result


def test_worker_recovers_the_wrench_of_rod_data_and_survives_bad_input():
    rod_robot = ROBOT.replace(model="cosserat")
    sol = ROD.forward(rod_robot, TAU + 0.2, APPLIED, steps=128)
    psi = np.asarray(sol.psi, float).reshape(-1)
    cc = estimate_wrench(ROBOT, psi, TAU + 0.2).wrench
    worker = RodWorker(ROBOT, max_force=50.0, max_torque=5.0)
    worker.start()
    try:
        for _ in range(240):
            if worker.ready:
                break
            worker.poll(0.5)
        assert worker.ready and worker.start_s > 0.0
        assert not worker.busy and worker.offer(7, psi, TAU + 0.2, cc) and worker.busy
        assert not worker.offer(8, psi, TAU + 0.2, cc), "a second sample in flight"
        result = _answer(worker)
        assert result.ok and result.stamp == 7 and result.reason == ""
        np.testing.assert_allclose(result.wrench[:3], APPLIED[:3], atol=1e-3)  # N
        np.testing.assert_allclose(result.wrench[3:], APPLIED[3:], atol=2e-5)  # N m
        np.testing.assert_allclose(correction(result), result.wrench - cc)
        assert worker.offer(9, np.full_like(psi, np.nan), TAU, cc)
        bad = _answer(worker)
        assert not bad.ok and "finite" in bad.reason and np.all(bad.wrench == 0.0)
        assert worker.offer(10, psi, TAU + 0.2, cc)  # cold again, still right
        again = _answer(worker)
        assert again.ok
        # two stops of the same solve, each within the worker's tolerance of the root
        bound = 20 * ONLINE_STEP_TOL * (1 + np.abs(result.wrench).sum())
        np.testing.assert_allclose(again.wrench, result.wrench, atol=bound)
    finally:
        worker.stop()
    assert worker.proc is None


def test_estimator_publishes_the_rod_wrench_its_correction_and_the_corrected_stream(launch_node, ros_node):
    start_estimator(launch_node, ros_node, rod_rate=50.0)
    wrenches = ros_node.collect("wrench", WrenchStamped, qos_profile_sensor_data)
    rods = ros_node.collect("wrench_rod", WrenchStamped, qos_profile_sensor_data)
    corrections = ros_node.collect("wrench_rod_correction", WrenchStamped, qos_profile_sensor_data)
    corrected = ros_node.collect("wrench_corrected", WrenchStamped, qos_profile_sensor_data)
    driver = Driver(ros_node)
    for _ in range(1500):  # up to 30 s at 50 Hz: the worker compiles or loads numba's cache first
        driver.pair()
        ros_node.spin_for(0.02)
        if len(rods) >= 5 and len(corrected) >= 20:
            break
    assert len(rods) >= 5 and len(corrected) >= 20, \
        f"{len(wrenches)} wrench, {len(rods)} wrench_rod, {len(corrected)} wrench_corrected"
    ros_node.spin_for(0.2)
    rod = ROBOT.replace(model="cosserat")
    # the worker's own solve (its steps and tolerance), to the tolerance: a step below 1e-6 (1 + |W|) N
    online = ROD.estimate(rod, PSI, TAU, steps=ONLINE_STEPS, step_tol=ONLINE_STEP_TOL).wrench
    np.testing.assert_allclose(wrench_of(rods[-1]), online, atol=10 * ONLINE_STEP_TOL * (1 + np.abs(online).sum()))
    # and the offline default (64 steps): within RK4's error at 16 steps here (0.01 mN; 1e-5 mN at 64)
    np.testing.assert_allclose(wrench_of(rods[-1]), ROD.estimate(rod, PSI, TAU).wrench, atol=1e-4)
    by_stamp = {stamp_ns(m): wrench_of(m) for m in wrenches}
    assert {stamp_ns(m) for m in rods} <= set(by_stamp)
    assert [stamp_ns(m) for m in corrections] == [stamp_ns(m) for m in rods]
    last = corrections[-1]
    np.testing.assert_allclose(wrench_of(last), wrench_of(rods[-1]) - by_stamp[stamp_ns(last)], atol=1e-9)
    # the same inputs throughout: every correction is the same dW (to the worker's tolerance), corrected = wrench + dW
    for msg in corrected[-10:]:
        np.testing.assert_allclose(wrench_of(msg), by_stamp[stamp_ns(msg)] + wrench_of(last),
                                   atol=20 * ONLINE_STEP_TOL * (1 + np.abs(online).sum()))
    assert corrected[-1].header.frame_id == rods[-1].header.frame_id == "b1"


def test_rod_rate_with_the_rod_as_the_estimators_model_is_refused(launch_node):
    proc = launch_node("wrench_estimator", parameters={"model": "cosserat", "rod_rate": 100.0})
    assert proc.wait(timeout=60) == 2
    assert "rod_rate" in launch_node.read_log(proc)


def test_the_corrected_stream_says_which_continuation_served_and_the_worker_takes_live_limits(launch_node,
                                                                                              ros_node):
    """Issue 25 diagnostics (corrected_state, the trusted radius, rod_behind); issue 23's live limits."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    start_estimator(launch_node, ros_node, rod_rate=50.0, diagnostics_period=0.25)
    diagnostics = diagnostics_collector(ros_node)
    driver = Driver(ros_node)

    def values():
        return status_of(diagnostics[-1])[2] if diagnostics else {}

    def drive_until(predicate, seconds: float) -> bool:
        for _ in range(int(seconds / 0.02)):
            driver.pair()
            ros_node.spin_for(0.02)
            if predicate():
                return True
        return False

    assert drive_until(lambda: int(values().get("corrected_state", 0)) >= 20, 60.0), values()
    got = values()
    for key in ("corrected_extrapolated", "corrected_time", "rod_trusted_radius_n", "rod_behind",
                "rod_continuation_error_max_mn"):
        assert key in got, key
    # the same inputs throughout: x = x0, the first-order step is zero, the state continuation serves
    assert int(got["corrected_time"]) == 0
    # rod_behind says what rod_rate_hz of the same report says (below 80 % of rod_rate); it once read the
    # meter a second time, an empty window, and was always true
    assert (got["rod_behind"] == "true") == (float(got["rod_rate_hz"]) < 0.8 * 50.0), got
    client = ros_node.node.create_client(SetParameters, "wrench_estimator/set_parameters")
    assert client.wait_for_service(timeout_sec=10.0)
    # a torque limit between CC's |m| (which stays published) and the rod's (now implausible)
    rod_torque = np.linalg.norm(ROD.estimate(ROBOT.replace(model="cosserat"), PSI, TAU).wrench[3:])
    cc_torque = np.linalg.norm(estimate_wrench(ROBOT, PSI, TAU).wrench[3:])
    limit = 0.5 * (rod_torque + cc_torque)
    assert cc_torque < limit < rod_torque
    value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(limit))
    future = client.call_async(SetParameters.Request(parameters=[Parameter(name="max_wrench_torque", value=value)]))
    assert ros_node.spin_until(future.done, timeout=10.0) and future.result().results[0].successful
    assert drive_until(lambda: int(values().get("rod_failed/implausible", 0)) >= 2, 30.0), values()
