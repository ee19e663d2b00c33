"""Integration tests of the haptic_bridge node over real DDS (installed executable).

A test node publishes estimated wrenches (normal samples, 1000 N spikes, NaN)
and checks every received ``haptic/feedback`` message: finite, inside the
limits, changing no faster than the rate limit allows between the stamps of
successive messages, zero after the input stops or turns NaN, and the clutch
service.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import QoSProfile
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import SetBool

MAX_FORCE = 2.0
MAX_TORQUE = 0.05
RATE_FORCE = 20.0
RATE_TORQUE = 0.5
TIMEOUT = 0.1
RAMP = max(MAX_FORCE / RATE_FORCE, MAX_TORQUE / RATE_TORQUE)   # 0.1 s
EPS = 1e-9

BASE_PARAMETERS = {
    'max_force': MAX_FORCE, 'max_torque': MAX_TORQUE,
    'rate_limit_force': RATE_FORCE, 'rate_limit_torque': RATE_TORQUE,
    'input_timeout': TIMEOUT, 'output_rate': 1000.0, 'filter_cutoff': 50.0,
    'deadband_force': 0.0, 'deadband_torque': 0.0, 'frame_id': 'mtm_base',
}


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def stamp_s(msg) -> float:
    """Epoch seconds (about 0.2 us resolution: use stamp_ns for differences)."""
    return stamp_ns(msg) * 1e-9


def vectors(msg) -> tuple[np.ndarray, np.ndarray]:
    f, t = msg.wrench.force, msg.wrench.torque
    return np.array([f.x, f.y, f.z]), np.array([t.x, t.y, t.z])


class WrenchDriver:
    """Publishes ``wrench`` at 200 Hz from whatever ``self.sample`` says."""

    def __init__(self, node, rate: float = 200.0) -> None:
        self.node = node
        self.pub = node.create_publisher(WrenchStamped, 'wrench', 10)
        self.chi_pub = node.create_publisher(Float64, 'performance_index', 10)
        self.sample = None      # None: publish nothing; else (force, torque)
        self.chi = None
        self.last_publish = None
        self.count = 0
        node.create_timer(1.0 / rate, self._tick)

    def now(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def _tick(self) -> None:
        if self.chi is not None:
            self.chi_pub.publish(Float64(data=float(self.chi)))
        if self.sample is None:
            return
        force, torque = self.sample
        msg = WrenchStamped()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.header.frame_id = 'base'
        (msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z) = map(float, force)
        (msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z) = map(float, torque)
        self.pub.publish(msg)
        self.last_publish = stamp_s(msg)
        self.count += 1


def check_stream(received) -> None:
    """Limits, finiteness and the rate limit between successive messages."""
    assert len(received) > 10
    previous = None
    for msg in received:
        force, torque = vectors(msg)
        assert np.all(np.isfinite(force)) and np.all(np.isfinite(torque))
        assert np.linalg.norm(force) <= MAX_FORCE + EPS
        assert np.linalg.norm(torque) <= MAX_TORQUE + EPS
        assert msg.header.frame_id == 'mtm_base'
        if previous is not None:
            dt = (stamp_ns(msg) - stamp_ns(previous)) * 1e-9
            assert dt > 0.0, 'output stamps must increase'
            f0, t0 = vectors(previous)
            assert np.linalg.norm(force - f0) <= RATE_FORCE * dt + EPS
            assert np.linalg.norm(torque - t0) <= RATE_TORQUE * dt + EPS
        previous = msg


def in_window(received, start: float, end: float = math.inf):
    return [m for m in received if start <= stamp_s(m) <= end]


def all_zero(messages) -> bool:
    return bool(messages) and all(
        not np.any(vectors(m)[0]) and not np.any(vectors(m)[1]) for m in messages)


DDS_SETTLE = 4.0  # s after a node starts: Fast DDS here holds delivery for 100-350 ms once about 3 s
                  # after a participant joins (docs/wrench_estimator.md); timed phases come after it


def wait_for_output(ros_node, received, proc, launch_node) -> None:
    started = time.monotonic()
    ok = ros_node.spin_until(lambda: len(received) > 20 or proc.poll() is not None, 20.0)
    assert proc.poll() is None, launch_node.read_log(proc)
    assert ok, 'no haptic/feedback received'
    ros_node.spin_for(max(0.0, DDS_SETTLE - (time.monotonic() - started)))


def run_phase(ros_node, driver, sample, seconds: float, received=None) -> tuple[float, float]:
    """Drive ``sample`` for ``seconds``; with ``received``, also wait until the outputs
    published up to the end of the phase have arrived (a loaded test process lags)."""
    driver.sample = sample
    start = driver.now()
    ros_node.spin_for(seconds)
    end = driver.now()
    if received is not None:
        assert ros_node.spin_until(lambda: bool(received) and stamp_s(received[-1]) >= end, 10.0), \
            'haptic/feedback stopped arriving'
    return start, end


def latest(received):
    return received[-1] if received else None


def drive_until(ros_node, driver, sample, predicate, timeout: float = 30.0) -> bool:
    """Drive ``sample`` until ``predicate()`` holds (a generous deadline: the machine may be busy)."""
    driver.sample = sample
    return ros_node.spin_until(predicate, timeout)


def force_is(received, force, atol=1e-3) -> bool:
    m = latest(received)
    return m is not None and np.allclose(vectors(m)[0], force, atol=atol)


def test_limits_rate_limit_spikes_nan_and_stop(launch_node, ros_node):
    """Each phase waits for the behaviour it checks (no phase lengths: a busy machine only slows it)."""
    proc = launch_node('haptic_bridge', parameters={
        **BASE_PARAMETERS, 'start_enabled': True, 'use_performance_index': False,
        'publish_array': True})
    received = ros_node.collect('haptic/feedback', WrenchStamped, QoSProfile(depth=100))
    arrays = ros_node.collect('haptic/feedback_array', Float64MultiArray, QoSProfile(depth=100))
    diagnostics = ros_node.collect('diagnostics', DiagnosticArray)
    driver = WrenchDriver(ros_node.node)
    wait_for_output(ros_node, received, proc, launch_node)

    normal = [1.0, -0.5, 0.2]                                                   # tracks it
    assert drive_until(ros_node, driver, (normal, [0.0, 0.01, 0.0]), lambda: force_is(received, normal))

    def saturated() -> bool:                                                  # a spike saturates
        m = latest(received)
        if m is None:
            return False
        f, t = vectors(m)
        return (abs(np.linalg.norm(f) - MAX_FORCE) <= 1e-6 * MAX_FORCE and np.allclose(f / MAX_FORCE, [1, 0, 0],
                atol=1e-6) and abs(np.linalg.norm(t) - MAX_TORQUE) <= 1e-6 * MAX_TORQUE)
    assert drive_until(ros_node, driver, ([1000.0, 0.0, 0.0], [0.0, 0.0, 5.0]), saturated), \
        f'never saturated at {MAX_FORCE} N: last {vectors(latest(received))}'

    def non_finite_counted() -> int:
        return int(dict((kv.key, kv.value) for kv in diagnostics[-1].status[0].values)
                   .get('rejected_non_finite', 0)) if diagnostics else 0

    # NaN: to zero, and stays there while the node counts the NaN samples it rejects
    assert drive_until(ros_node, driver, ([math.nan, 0.0, 0.0], [0.0] * 3), lambda: all_zero(received[-1:]))
    first_zero = stamp_s(received[-1])
    assert ros_node.spin_until(lambda: non_finite_counted() >= 50, 30.0), non_finite_counted()
    nan_end = driver.now()
    assert ros_node.spin_until(lambda: stamp_s(received[-1]) >= nan_end, 10.0)
    assert all_zero(in_window(received, first_zero, nan_end))

    ok = [0.0, 1.5, 0.0]                                                      # back to normal
    assert drive_until(ros_node, driver, (ok, [0.0] * 3), lambda: force_is(received, ok))
    driver.sample = None                                                      # input stops
    stop = driver.last_publish

    def settled(d) -> bool:  # diagnostics come at 1 Hz: a report made after the ramp-down ended
        values = dict((kv.key, kv.value) for s in d.status for kv in s.values)
        return values.get('state') == 'stale_input' and float(values.get('force_norm_N', 1)) == 0.0

    assert ros_node.spin_until(lambda: any(settled(d) for d in diagnostics), 30.0)
    # the outputs may trail the diagnostics in a busy test process: wait for the first zero after the stop
    assert ros_node.spin_until(lambda: any(all_zero([m]) for m in in_window(received, stop)), 30.0)
    after = in_window(received, stop)
    zero_at = next(k for k, m in enumerate(after) if all_zero([m]))
    assert ros_node.spin_until(lambda: len(in_window(received, stamp_s(after[zero_at]))) > 100, 30.0)
    after = in_window(received, stop)
    assert all_zero(after[zero_at:])                                          # zero from then on
    # held for input_timeout after the last input, then ramped down: not one step to zero (the rate limit
    # between successive stamps is checked by check_stream)
    assert stamp_s(after[zero_at]) >= stop + TIMEOUT
    assert any(0.0 < np.linalg.norm(vectors(m)[0]) < 1.5 - 1e-3 for m in after[:zero_at])
    check_stream(received)
    # the Float64MultiArray mirror carries the same six numbers
    assert len(arrays) > 100 and all(len(a.data) == 6 for a in arrays)
    by_value = {tuple(np.round(np.concatenate(vectors(m)), 12)) for m in received}
    assert sum(tuple(np.round(a.data, 12)) in by_value for a in arrays) >= 0.9 * len(arrays)
    # diagnostics count the NaN samples and report the safe state
    last = dict((kv.key, kv.value) for kv in diagnostics[-1].status[0].values)
    assert int(last['rejected_non_finite']) >= 50
    assert last['state'] == 'stale_input'
    assert float(last['output_rate_hz']) > 0.0 and float(last['force_norm_N']) == 0.0
    assert diagnostics[-1].status[0].level == diagnostics[-1].status[0].WARN
    assert proc.poll() is None


def assert_goes_to_zero_and_stays(ros_node, driver, received, samples: int = 40) -> None:
    """The output reaches zero while the input goes on, and stays zero for ``samples`` more inputs."""
    assert ros_node.spin_until(lambda: all_zero(received[-1:]), 30.0), 'the output did not go to zero'
    first_zero, sent = stamp_s(received[-1]), driver.count
    assert ros_node.spin_until(lambda: driver.count - sent >= samples, 30.0)
    end = driver.now()
    assert ros_node.spin_until(lambda: stamp_s(received[-1]) >= end, 10.0)
    assert all_zero(in_window(received, first_zero, end))


def test_enable_service_is_the_clutch_and_chi_gates(launch_node, ros_node):
    proc = launch_node('haptic_bridge', parameters={
        **BASE_PARAMETERS, 'start_enabled': False, 'use_performance_index': True,
        'chi_threshold': 1.0})
    received = ros_node.collect('haptic/feedback', WrenchStamped, QoSProfile(depth=100))
    driver = WrenchDriver(ros_node.node)
    driver.chi = 0.5
    wait_for_output(ros_node, received, proc, launch_node)
    client = ros_node.node.create_client(SetBool, '/haptic_bridge/enable')
    assert ros_node.spin_until(client.service_is_ready, 10.0), 'no ~/enable service'

    def call(value: bool):
        future = client.call_async(SetBool.Request(data=value))
        assert ros_node.spin_until(future.done, 5.0)
        return future.result()

    start, end = run_phase(ros_node, driver, ([0.0, 0.0, 1.0], [0.0] * 3), 0.4, received)
    assert all_zero(in_window(received, start, end))            # starts disabled
    response = call(True)
    assert response.success and 'enabled' in response.message
    up = [0.0, 0.0, 1.0]
    assert drive_until(ros_node, driver, (up, [0.0] * 3), lambda: force_is(received, up))  # ramped in
    driver.chi = 3.0                                                          # chi too large: gated to zero
    assert_goes_to_zero_and_stays(ros_node, driver, received)
    driver.chi = 0.5
    assert drive_until(ros_node, driver, (up, [0.0] * 3), lambda: force_is(received, up))  # back
    response = call(False)
    assert response.success
    assert_goes_to_zero_and_stays(ros_node, driver, received)                 # clutch off
    check_stream(received)
    assert proc.poll() is None


def test_bad_rotation_is_refused_at_start(launch_node):
    proc = launch_node('haptic_bridge', parameters={'rotation': [0.0, 0.0, 1.0, 1.0]})
    assert proc.wait(timeout=30) == 2
    assert 'rotation quaternion must have unit norm' in launch_node.read_log(proc)
