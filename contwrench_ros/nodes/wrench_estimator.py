"""ROS 2 node ``wrench_estimator``: intrinsic wrench estimation online (docs/wrench_estimator.md).

A class and ``main()``: parameters from :mod:`contwrench_ros.online.estimator_parameters`,
decisions (which samples to answer, pairing, W_s of (15)-(17) and chi of (23) of Xu &
Simaan 2010, plausibility, tare, filter) in :class:`~contwrench_ros.online.estimator_core.
EstimatorCore`, diagnostics from :mod:`contwrench_ros.online.estimator_report`; here the ROS wiring.

Subscribes ``joint_forces`` (sensor_msgs/JointState: effort = tau [N], position = q [m])
and, with ``configuration_source: topic``, ``configuration`` (position = psi [rad]).
Publishes ``wrench``, ``wrench_filtered`` (geometry_msgs/WrenchStamped, the joint-force
stamp), ``performance_index`` (std_msgs/Float64), ``diagnostics``, ``~/tare_offset``
(transient local), ``robot_markers`` (at most ``marker_rate`` Hz), with ``rod_rate`` > 0
``wrench_rod``, ``wrench_rod_correction``, ``wrench_corrected`` (nodes/rod_messages.py),
with a noise parameter > 0 ``wrench_stddev``, ``wrench_covariance`` (nodes/covariance_messages.py).
Services ``~/tare`` and ``~/clear_tare`` (std_srvs/Trigger).
"""
from __future__ import annotations

import math
import os
import sys
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from contwrench_ros.core.robot import load_robot, preset_path
from contwrench_ros.models import get_model
from contwrench_ros.nodes.covariance_messages import CovariancePublisher
from contwrench_ros.nodes.diagnostics import WarnThrottle, make_array, make_status
from contwrench_ros.nodes.marker_messages import PARAMETERS as MARKER_PARAMETERS, RobotMarkerPublisher
from contwrench_ros.nodes.messages import fill_wrench, wrench_to_msg
from contwrench_ros.nodes.polling import InputReader, LoopThread, sensor_data_qos
from contwrench_ros.nodes.lazy_publisher import lazy_publisher
from contwrench_ros.nodes.rod_messages import RodPublisher
from contwrench_ros.nodes.runner import declare_schema, exit_with, run_node
from contwrench_ros.online.cdr import WrenchStampedWriter
from contwrench_ros.online.estimator_core import BATCH_MIN_SAMPLES, INPUT_QUEUE_DEPTH, EstimatorCore
from contwrench_ros.online.estimator_parameters import SCHEMA
from contwrench_ros.online.estimator_report import estimator_report
from contwrench_ros.online.estimator_settings import estimator_settings

NODE_NAME = 'wrench_estimator'
WARN_THROTTLE = 1.0           # s
OUTPUT_QUEUE_DEPTH = 100      # history of the best-effort output writers (100 ms at 1 kHz)
INPUT_WAIT_TIMEOUT = 0.05     # s the input loop blocks at most before it checks for shutdown
GIL_SWITCH_INTERVAL = 0.0005  # s, see main
# Declared by the node itself; the marker, covariance and rod publishers declare theirs
OWN_PARAMETERS = tuple(n for n in SCHEMA.names if n not in ('robot_file', 'model', *MARKER_PARAMETERS,
                                                             *CovariancePublisher.PARAMETERS,
                                                             *RodPublisher.PARAMETERS))

# Gives the CPU to another runnable thread, if any (a no-op without os.sched_yield), right after ``wrench``:
# a subscriber on this machine (the haptic master) takes it before the secondary outputs (docs/performance.md).
_yield_cpu = getattr(os, "sched_yield", lambda: None)


class WrenchEstimatorNode(Node):
    """Pairs joint forces with configurations and publishes the estimated wrench."""

    schema = SCHEMA  # every parameter (contwrench_ros.online.estimator_parameters)

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        p = declare_schema(self, SCHEMA, ('robot_file', 'model'))
        self.robot = load_robot(p['robot_file'] or preset_path())
        if p['model']:
            get_model(p['model'])  # an unknown name: ValueError listing the models (exit 2)
            self.robot = self.robot.replace(model=p['model'])
        self.model = get_model(self.robot.model)
        # An empty list (``[]`` in a parameter file) means the robot's own names, so one
        # file serves every robot description; the parameter then holds those names.
        p.update(declare_schema(self, SCHEMA, OWN_PARAMETERS, defaults={
            'joint_names': list(self.robot.joint_names),
            'configuration_names': list(self.robot.configuration_names)}))
        s = self.settings = estimator_settings(p, self.robot)
        self.frame_id, self._clock_handle = s.frame_id, self.get_clock().handle
        self.markers = RobotMarkerPublisher.declare(self, self.robot, s.frame_id, topic='robot_markers',
                                                    tool_offset=s.tool_offset)
        output_qos = sensor_data_qos(OUTPUT_QUEUE_DEPTH)
        # wrench_stddev / wrench_covariance (issue 15): only with joint_force_std or configuration_std > 0
        self.covariance = CovariancePublisher.declare(self, self.robot, s.frame_id, output_qos)
        # wrench_rod / wrench_rod_correction / wrench_corrected (issue 14): only with rod_rate > 0
        self.rod = RodPublisher.declare(self, self.robot, s.frame_id, output_qos, s.estimate_options,
                                        s.max_force, s.max_torque)
        self.core = EstimatorCore(self.robot, self.model, s, self, lambda raw: deserialize_message(raw, JointState),
                                  self._now_ns())
        self._warnings = WarnThrottle(WARN_THROTTLE)
        self._skip_logger = self.get_logger().get_child('skipped')
        self._reason_loggers: dict = {}
        self._wrench_cdr = WrenchStampedWriter(s.frame_id)  # wrench as CDR bytes (online/cdr.py)
        self._filtered_msg = wrench_to_msg(np.zeros(6), 0, s.frame_id)
        self._chi_msg = Float64()
        self.wrench_pub = self.create_publisher(WrenchStamped, 'wrench', output_qos)
        self.filtered_pub = lazy_publisher(self, WrenchStamped, 'wrench_filtered', output_qos)  # only while
        self.chi_pub = lazy_publisher(self, Float64, 'performance_index', output_qos)  # someone subscribes
        # Relative (unlike the usual /diagnostics) so that a namespace moves it (docs/conventions.md).
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, 'diagnostics', QoSProfile(depth=10))
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.tare_pub = self.create_publisher(WrenchStamped, '~/tare_offset', latched)
        # High-rate inputs: polled by a loop thread (nodes/polling.py), deserialized only when used.
        self._lock = threading.RLock()
        self._input = InputReader(self)
        input_qos = sensor_data_qos(INPUT_QUEUE_DEPTH)
        self._joint_forces_sub = self._input.subscribe(JointState, 'joint_forces', input_qos, raw=True)
        self._configuration_sub = (None if s.from_joint_positions else
                                   self._input.subscribe(JointState, 'configuration', input_qos, raw=True))
        self._loop = LoopThread(self._poll_inputs, 'wrench_estimator_input',
                                on_error=self._on_loop_error, context=self.context)
        # robot_markers are built in their own thread from the newest due job, so that the
        # input loop does not stall for them (see main: GIL switch interval)
        self._marker_slot: tuple | None = None
        self._marker_ready = threading.Event()
        self._marker_thread = LoopThread(self._marker_step, 'wrench_estimator_markers',
                                         on_error=self._on_loop_error, context=self.context)
        self.create_service(Trigger, '~/tare', self._on_tare)
        self.create_service(Trigger, '~/clear_tare', self._on_clear_tare)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.create_timer(s.diagnostics_period, self._publish_diagnostics)
        self._publish_tare_offset()
        self._warm_up()
        self._loop.start()
        self.rod.start()
        if self.markers.enabled:
            self._marker_thread.start()
        self.get_logger().info(
            f"estimating the wrench of '{self.robot.name}' ({self.robot.n_segments} segments, prior {s.prior}, "
            f"configuration from {s.configuration_source}) in frame '{s.frame_id}'")

    def _warm_up(self) -> None:
        """Run the single, batched and marker paths once at start (results unused): their first calls import
        and compile or load kernels, which then falls at start, not on the first samples (docs/performance.md)."""
        psi = np.tile([math.pi / 4, 0.0], self.robot.n_segments)
        tau = np.zeros(self.robot.n_joints)
        options = self.settings.estimate_options
        try:
            self.covariance.estimate(psi, tau, **options)
            self.covariance.estimate(np.tile(psi, (BATCH_MIN_SAMPLES, 1)), np.tile(tau, (BATCH_MIN_SAMPLES, 1)),
                                     **options)
            if self.markers.enabled:
                self.markers.build(0, psi, np.zeros(6))
            if self.settings.from_joint_positions and not self.settings.rod_from_q:
                self.model.configuration_from_joint_values(self.robot, np.zeros(self.robot.n_joints))
        except (ValueError, ArithmeticError) as exc:  # never fatal: the real samples say what is wrong
            self.get_logger().debug(f'warm-up: {exc}')

    def _now_ns(self) -> int:  # Clock.now() without building its Time (every pass of the input loop)
        return self._clock_handle.get_now().nanoseconds

    # ------------------------------------------------- EstimatorOutputs (called by the core)
    def estimate(self, psi, tau, **options):
        return self.covariance.estimate(psi, tau, **options)

    def publish_wrench(self, stamp: int, wrench: np.ndarray, covariance, received: int, psi, tau, raw) -> None:
        self.wrench_pub.publish(self._wrench_cdr.pack(stamp, wrench.tolist()))
        self.core.meters.output_age.add(time.time_ns() - received)
        _yield_cpu()  # a subscriber on this machine (the haptic master) takes it before our other outputs
        if covariance is not None:  # right after its wrench, same stamp (issue 15)
            self.covariance.publish(covariance, stamp)
        self.rod.publish_corrected(wrench, stamp, psi, tau, raw)  # the rod's answer continued (issues 14, 25)

    def publish_secondary(self, stamp: int, filtered: np.ndarray, chi: float) -> None:
        self.filtered_pub.publish(fill_wrench(self._filtered_msg, filtered.tolist(), stamp))
        self._chi_msg.data = chi
        self.chi_pub.publish(self._chi_msg)

    def markers_due(self, now: int) -> bool:
        return self.markers.due(now)

    def offer_rod(self, stamp, psi, tau, raw, now: int, sliding=None) -> None:
        self.rod.offer(stamp, psi, tau, raw, now, sliding)

    def tare_done(self, offset: np.ndarray) -> None:
        self._publish_tare_offset()
        self.get_logger().info(f'tare done: offset {np.round(offset, 6).tolist()}')

    def rejected(self, reason: str, count: int, detail: str) -> None:
        # One child logger per reason: each kind of bad input gets its own throttled warning.
        logger = self._reason_loggers.get(reason)
        if logger is None:
            logger = self._reason_loggers[reason] = self.get_logger().get_child(reason)
        self._warnings.warn(logger, f'rejected input ({reason}, {count} so far): {detail}')

    def skipped(self, reason: str, n: int, total: int, detail: str) -> None:
        self._warnings.warn(self._skip_logger, f'skipped {n} joint-force samples ({reason}, {total} so far): '
                            f'{detail}')

    def time_jumped(self, topic: str) -> None:
        self._warnings.warn(self.get_logger(), f'{topic}: time jumped backwards (looped bag?): '
                            'configuration buffer and filter reset')

    # ---------------------------------------------------------------- loops
    def _poll_inputs(self) -> float:
        """One pass of the input loop: the core answers everything queued (serialized, received ns)."""
        core = self.core
        configurations = ([] if self._configuration_sub is None
                          else InputReader.take_all_received(self._configuration_sub))
        joint_forces = InputReader.take_all_received(self._joint_forces_sub)
        core.load.add(bool(joint_forces), time.time_ns())  # no empty queue for long: overloaded
        if not configurations and not joint_forces and not core.pending:
            with self._lock:  # a held sample waits configuration_timeout at most
                wait = core.release_expired_hold(self._now_ns(), INPUT_WAIT_TIMEOUT)
            self._input.wait(wait)  # until a message is queued
            return 0.0
        with self._lock:
            # one arrival time per pass: a backlog taken in one pass is not "stale"
            core.answer(configurations, joint_forces, self._now_ns(), time.time_ns())
            if core.marker_job is not None:  # built by the marker thread, not on this path
                self._marker_slot, core.marker_job = core.marker_job, None
                self._marker_ready.set()
        if core.pending and not configurations and not joint_forces:
            self._input.wait(self.settings.hold_ns / 1e9)  # a held sample's configuration may come
        return 0.0

    def _marker_step(self) -> float:
        """The marker thread: publish the newest marker job handed over by the input loop."""
        if self._marker_ready.wait(INPUT_WAIT_TIMEOUT):
            self._marker_ready.clear()
            job, self._marker_slot = self._marker_slot, None
            if job is not None:
                self.markers.publish(*job)
        return 0.0

    def _on_loop_error(self, exc: BaseException) -> None:
        self.core.rejections.count('internal_error')
        self.get_logger().error(f'input loop: {type(exc).__name__}: {exc}', throttle_duration_sec=WARN_THROTTLE)

    def destroy_node(self) -> None:
        self._loop.stop()
        self._marker_thread.stop()
        self.rod.stop()
        self._input.destroy()
        super().destroy_node()

    def _on_tare(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._lock:
            self.core.tare.start(self.settings.tare_samples)
        response.success = True
        response.message = (f'averaging the next {self.settings.tare_samples} estimates; the offset '
                            'is published on ~/tare_offset when done')
        self.get_logger().info(f'tare: {response.message}')
        return response

    def _on_clear_tare(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._lock:
            self.core.tare.clear()
            self._publish_tare_offset()
        response.success = True
        response.message = 'tare offset cleared'
        self.get_logger().info(response.message)
        return response

    def _publish_tare_offset(self) -> None:
        self.tare_pub.publish(wrench_to_msg(self.core.tare.offset, self._now_ns(), self.frame_id))

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        for parameter in parameters:
            if parameter.name in SCHEMA.live and parameter.name != 'tare_samples':  # an int: range checked
                value = parameter.value
                if not isinstance(value, float) or not math.isfinite(value) or value < 0.0:
                    return SetParametersResult(successful=False, reason=f'{parameter.name}: must be >= 0')
        with self._lock:
            for parameter in parameters:
                self.core.set_live(parameter.name, parameter.value)
            self.rod.set_limits(self.settings.max_force, self.settings.max_torque)  # the rod worker's too
        return SetParametersResult(successful=True)

    def _publish_diagnostics(self) -> None:
        with self._lock:
            now = self._now_ns()
            if self.core.held is not None:  # inputs stopped: do not keep a sample forever
                self.core.release_held(now)
            level, message, values = estimator_report(self.core, now, {
                'markers_published': self.markers.published, 'marker_errors': self.markers.errors,
                'covariance_skipped': self.covariance.skipped, **self.rod.diagnostics()})
        status = make_status(f'{self.get_fully_qualified_name()}: wrench estimation', level, message, values,
                             hardware_id=self.robot.name)
        self.diagnostics_pub.publish(make_array([status], now))


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run contwrench_ros wrench_estimator``."""
    # The marker thread holds the GIL for milliseconds per marker message: a shorter switch
    # interval (CPython's default 5 ms) lets the input loop take it back sooner.
    sys.setswitchinterval(GIL_SWITCH_INTERVAL)
    # A bad configuration must not start an estimator: say what is wrong and stop (exit code 2).
    exit_with(run_node(WrenchEstimatorNode, NODE_NAME, args))


if __name__ == '__main__':
    main()
