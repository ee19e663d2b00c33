"""ROS 2 node ``wrench_estimator``: intrinsic wrench estimation online.

Thin adapter: messages are parsed by :mod:`contwrench_ros.nodes.messages`,
time pairing, tare and filtering live in :mod:`contwrench_ros.online.pairing`, the
wrench is the core's :func:`contwrench_ros.estimation.estimator.estimate_wrench`
(W_s from (15)-(17) of Xu & Simaan 2010, chi from (23)).

Interfaces (relative names):

- subscribes ``joint_forces`` (sensor_msgs/JointState: effort = tau [N],
  position = q [m]) and, with ``configuration_source: topic``,
  ``configuration`` (sensor_msgs/JointState: position = psi [rad]);
- publishes ``wrench`` and ``wrench_filtered`` (geometry_msgs/WrenchStamped,
  stamp of the joint-force sample), ``performance_index`` (std_msgs/Float64),
  ``diagnostics`` (diagnostic_msgs/DiagnosticArray), ``~/tare_offset``
  (WrenchStamped, transient local) and ``robot_markers``
  (visualization_msgs/MarkerArray, at most ``marker_rate`` Hz); with
  ``rod_rate`` > 0 also ``wrench_rod``, ``wrench_rod_correction`` and
  ``wrench_corrected`` (the Cosserat rod in a worker process beside the
  constant-curvature stream, :mod:`contwrench_ros.nodes.rod_messages`);
- services ``~/tare`` and ``~/clear_tare`` (std_srvs/Trigger).

Under overload (issue 19) each pass of the input loop answers the newest
samples that can still be published within ``max_output_age`` (one batched
estimate for 12 or more) and skips the older ones, counted by reason in
diagnostics (``skipped/backlog``, ``skipped/behind``, ``skipped/expired``);
see docs/wrench_estimator.md.
"""
from __future__ import annotations

import math
import os
import struct
import sys
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import ParameterType, SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from contwrench_ros.estimation.estimator import PRIORS
from contwrench_ros.models import MODELS, get_model
from contwrench_ros.nodes.covariance_messages import CovariancePublisher
from contwrench_ros.nodes.marker_messages import RobotMarkerPublisher
from contwrench_ros.nodes.rod_messages import RodPublisher
from contwrench_ros.nodes.diagnostics import (LEVEL_NAMES, DurationStats, RateMeter, WarnThrottle,
                                              estimator_level, make_array, make_status)
from contwrench_ros.nodes.polling import InputReader, LoopThread, sensor_data_qos
from contwrench_ros.nodes.runner import descriptor, exit_with, run_node
from contwrench_ros.nodes.messages import (MessageError, NameOrder, fill_wrench, stamp_to_ns,
                                           wrench_to_msg)
from contwrench_ros.online.pairing import (ACCEPTED, TIME_JUMP, LowPassFilter, Pairing, ReasonCounter,
                                    TareAverager, wrench_is_plausible)
from contwrench_ros.core.robot import load_robot, preset_path
from contwrench_ros.online.staying_current import OverloadMonitor, SampleCost, select_current

NODE_NAME = 'wrench_estimator'
CONFIGURATION_SOURCES = ('topic', 'joint_positions')
# Magnitudes beyond these in an input message are rejected as 'out_of_range'.
MAX_JOINT_FORCE = 1.0e4       # N
MAX_JOINT_VALUE = 1.0         # m
MAX_CONFIGURATION = 100.0     # rad
WARN_THROTTLE = 1.0           # s
INPUT_QUEUE_DEPTH = 1000      # samples each input reader keeps (1 s at 1 kHz) until the loop takes them
OUTPUT_QUEUE_DEPTH = 100      # history of the best-effort output writers (100 ms at 1 kHz)
INPUT_WAIT_TIMEOUT = 0.05     # s the input loop blocks at most before it checks for shutdown
# From this many samples in one pass on, one batched estimate_wrench call is cheaper than
# single-sample calls (measured, three segments: single ~60 us, a batch ~600 us + ~3 us/sample).
BATCH_MIN_SAMPLES = 12
SKIP_REASONS = ('backlog', 'behind', 'expired')  # see _current_joint_forces and _publish_estimate
GIL_SWITCH_INTERVAL = 0.0005  # s, see main
INPUT_RATE_WINDOW = 250_000_000  # ns over which the joint-force rate is measured (marker_max_input_rate)

# name: (default, description, (min, max), read_only)
_DOUBLES = {
    'filter_cutoff': (20.0, 'cutoff of the first-order low-pass of wrench_filtered [Hz]; '
                      '0 = no filtering', (0.0, 10000.0), False),
    'max_time_difference': (0.01, 'largest |stamp difference| between a joint-force sample '
                            'and the configuration paired with it [s]', (0.0, 10.0), True),
    'configuration_timeout': (0.1, 'a configuration received longer ago than this is stale '
                              'and yields no wrench [s]', (0.001, 60.0), True),
    'joint_forces_timeout': (0.5, 'no joint forces for this long makes the diagnostics '
                             'STALE [s]', (0.001, 60.0), True),
    'time_jump_threshold': (1.0, 'a stamp older than the previous one of its topic by more '
                            'than this is a time jump (looped bag): buffer and filter reset [s]',
                            (0.001, 1.0e6), True),
    'chi_warning_threshold': (5.0, 'performance index chi (23) above which diagnostics WARN',
                              (0.0, 1.0e9), False),
    'max_wrench_force': (50.0, 'an estimate with a force norm above this is not published '
                         "(counted as 'implausible') [N]", (0.0, 1.0e6), False),
    'max_wrench_torque': (5.0, 'an estimate with a torque norm above this is not published '
                          "(counted as 'implausible') [N m]", (0.0, 1.0e6), False),
    'rcond': (1e-6, 'relative cut-off of the singular values of J_nx^T (truncated SVD)',
              (1e-15, 1.0), True),
    'diagnostics_period': (1.0, 'period of the diagnostics message [s]', (0.05, 60.0), True),
    'marker_max_input_rate': (1500.0, 'robot_markers pause while joint forces arrive faster than '
                              'this (a marker message costs about 2 ms of GIL-holding CPU, the '
                              "wrench's tail latency above 1 kHz); counted 'markers_paused' [Hz]; "
                              '0 = never pause', (0.0, 1.0e6), True),
    'max_output_age': (0.02, 'a joint-force sample received longer ago than this is not '
                       "answered: skipped and counted in diagnostics ('skipped/backlog' when "
                       "taken, 'skipped/expired' when estimated too late); 0 = no bound, every "
                       'sample is answered however late [s]', (0.0, 60.0), True),
}
OUTPUT_AGE_REFERENCES = ('stamp', 'reception')
# A stamp-based age outside [0, this) means the stamps are not on this node's clock
# (a bag played without restamping, an unsynchronized machine): then reception only.
MAX_PLAUSIBLE_STAMP_AGE_NS = 1_000_000_000
_LIVE = ('filter_cutoff', 'chi_warning_threshold', 'max_wrench_force', 'max_wrench_torque')


def _vector_parameter(value, size: int, name: str) -> np.ndarray:
    arr = np.asarray(list(value), dtype=float)
    if arr.shape != (size,) or not np.isfinite(arr).all():
        raise ValueError(f'{name}: expected {size} finite numbers, got {list(value)}')
    return arr


# Gives the CPU to another runnable thread, if any; a no-op where os.sched_yield is absent.
# Called right after ``wrench``: measured on the 2-core machine it lowered the median
# latency seen by a local subscriber from 1.28-1.52 to 1.13-1.36 times a bare relay's,
# because the subscriber no longer waits for this thread's secondary outputs (filter,
# ``wrench_filtered``, ``performance_index``). With a core free it returns at once.
_yield_cpu = getattr(os, "sched_yield", lambda: None)


class WrenchEstimatorNode(Node):
    """Pairs joint forces with configurations and publishes the estimated wrench."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        S, SA, DA = (ParameterType.PARAMETER_STRING, ParameterType.PARAMETER_STRING_ARRAY,
                     ParameterType.PARAMETER_DOUBLE_ARRAY)
        robot_file = self.declare_parameter('robot_file', '', descriptor(
            "robot description YAML; '' = the installed Table II preset", S)).value
        self.robot = load_robot(robot_file or preset_path())
        model = self.declare_parameter('model', '', descriptor(
            "mechanics model that estimates: '' = the robot description's model: "
            f"(constant_curvature unless it says otherwise); one of {', '.join(sorted(MODELS))}",
            S)).value
        if model:
            get_model(model)  # an unknown name: ValueError listing the models (exit 2)
            self.robot = self.robot.replace(model=model)
        self.model = get_model(self.robot.model)
        p = {}
        p['frame_id'] = self.declare_parameter('frame_id', 'b1', descriptor(
            'frame_id of wrench, wrench_filtered and tare_offset: {b1}, the base disk '
            'frame of segment 1', S)).value
        # An empty list (``[]`` in a parameter file, read by rcl as "not set") means
        # the robot's own names, so one file serves every robot description; the
        # parameter then holds those names (``ros2 param get`` shows them).
        for key, names, what in (
                ('joint_names', self.robot.joint_names,
                 'backbone names in joint_forces, canonical order seg1_b1..'),
                ('configuration_names', self.robot.configuration_names,
                 'names in configuration, canonical order theta_1, delta_1, ..')):
            given = self._parameter_overrides.get(key)
            p[key] = list(self.declare_parameter(
                key, list(names), descriptor(f"{what}; [] = the robot's names", SA),
                ignore_override=given is not None and not given.value).value)
        p['prior'] = self.declare_parameter('prior', 'min_norm', descriptor(
            'null-space prior where J_nx^T is rank deficient: ' + ', '.join(PRIORS), S)).value
        p['tool_offset'] = self.declare_parameter('tool_offset', [0.0, 0.0, 0.0], descriptor(
            'wrench reference point in the distal end-disk frame [m]; zeros = end disk',
            DA)).value
        p['force_direction'] = self.declare_parameter(
            'force_direction', [0.0, 0.0, 1.0], descriptor(
                "unit force direction in {b1} for prior 'direction'", DA)).value
        p['configuration_source'] = self.declare_parameter(
            'configuration_source', 'topic', descriptor(
                "'topic': psi from configuration; 'joint_positions': psi from the q in "
                'joint_forces.position', S)).value
        p['output_age_reference'] = self.declare_parameter(
            'output_age_reference', 'stamp', descriptor(
                "what max_output_age measures from: 'stamp' = the older of the joint-force "
                "sample's header stamp (when it is on this node's clock: 0 to 1 s old) and its "
                "reception; 'reception' = its reception by this process only", S)).value
        p['tare_samples'] = self.declare_parameter('tare_samples', 100, descriptor(
            'number of estimates ~/tare averages', ParameterType.PARAMETER_INTEGER,
            read_only=False, bounds=(1, 100000), integer=True)).value
        for name, (default, description, bounds, read_only) in _DOUBLES.items():
            p[name] = self.declare_parameter(name, default, descriptor(
                description, ParameterType.PARAMETER_DOUBLE, read_only, bounds)).value

        if p['prior'] not in PRIORS:
            raise ValueError(f"prior: unknown prior {p['prior']!r}; choose one of "
                             f"{', '.join(PRIORS)}")
        if p['output_age_reference'] not in OUTPUT_AGE_REFERENCES:
            raise ValueError(f"output_age_reference: {p['output_age_reference']!r}; choose one "
                             f"of {', '.join(OUTPUT_AGE_REFERENCES)}")
        if p['configuration_source'] not in CONFIGURATION_SOURCES:
            raise ValueError(f"configuration_source: {p['configuration_source']!r}; choose "
                             f"one of {', '.join(CONFIGURATION_SOURCES)}")
        tool = _vector_parameter(p['tool_offset'], 3, 'tool_offset')
        self.tool_offset = None if not tool.any() else tool
        direction = _vector_parameter(p['force_direction'], 3, 'force_direction')
        if p['prior'] == 'direction' and not np.linalg.norm(direction) > 0:
            raise ValueError('force_direction: must be nonzero for prior direction')
        if len(p['joint_names']) != self.robot.n_joints:
            raise ValueError(f"joint_names: {len(p['joint_names'])} names, the robot has "
                             f'{self.robot.n_joints} backbones')
        if len(p['configuration_names']) != self.robot.n_config:
            raise ValueError(f"configuration_names: {len(p['configuration_names'])} names, "
                             f'the robot has {self.robot.n_config} configuration variables')

        self.frame_id: str = p['frame_id']
        self.prior: str = p['prior']
        self.direction = direction
        self.rcond: float = p['rcond']
        self.from_joint_positions = p['configuration_source'] == 'joint_positions'
        # the rod fits its own q(tau, W) to the joint positions (issue 27); the others map q to psi
        self.rod_from_q = self.from_joint_positions and self.model.name == 'cosserat'
        if self.from_joint_positions and not self.rod_from_q:
            try:
                self.model.configuration_from_joint_values(self.robot, np.zeros(self.robot.n_joints))
            except NotImplementedError as exc:  # the rod: q alone does not fix psi
                raise ValueError(f'configuration_source: joint_positions with model '
                                 f'{self.robot.model!r}: {exc}') from None
        self.tare_samples: int = p['tare_samples']
        self.max_force: float = p['max_wrench_force']
        self.max_torque: float = p['max_wrench_torque']
        self.chi_warning_threshold: float = p['chi_warning_threshold']
        self.joint_forces_timeout: float = p['joint_forces_timeout']
        self.configuration_timeout: float = p['configuration_timeout']
        self._max_age_ns = int(round(p['max_output_age'] * 1e9))
        self._age_from_stamp = p['output_age_reference'] == 'stamp'
        self.full_rank = min(6, self.robot.n_config)
        # robot_markers (issue 17): throttled to marker_rate, one comparison per sample otherwise
        self._marker_max_rate = p['marker_max_input_rate']
        self.markers_paused = 0
        self._rate_window = (0, 0)  # (start node ns, samples since) of the input-rate estimate
        self.input_rate_hz = 0.0  # joint forces per second over the last window of INPUT_RATE_WINDOW
        self.markers = RobotMarkerPublisher.declare(self, self.robot, self.frame_id,
                                                    topic='robot_markers',
                                                    tool_offset=self.tool_offset)

        self.tau_order = NameOrder(p['joint_names'], 'joint_forces', MAX_JOINT_FORCE)
        self.q_order = NameOrder(p['joint_names'], 'joint_forces', MAX_JOINT_VALUE)
        self.psi_order = NameOrder(p['configuration_names'], 'configuration', MAX_CONFIGURATION)
        self.pairing = Pairing(p['max_time_difference'], p['configuration_timeout'],
                               p['time_jump_threshold'])
        self._pending: list = []  # (joint-force message, arrival ns) waiting for its configuration
        self._hold_ns = int(p['max_time_difference'] * 1e9)
        self.filter = LowPassFilter(p['filter_cutoff'])
        self.tare = TareAverager()
        self.rejected = ReasonCounter()
        self.skipped = ReasonCounter()  # joint-force samples not answered: too old (max_output_age)
        self._skip_logger = self.get_logger().get_child('skipped')
        self._warnings = WarnThrottle(WARN_THROTTLE)
        self.configurations_skipped = 0
        self.batched_estimates = 0
        self._sample_cost = SampleCost(BATCH_MIN_SAMPLES)  # answering one sample [ns], measured as the node runs
        self._load = OverloadMonitor()  # whether the input loop is overloaded (shorter passes)
        self.largest_batch = 0
        self._marker_job: tuple | None = None
        # robot_markers are built (about 2.5 ms) in their own thread from the newest due job,
        # so that the input loop does not stall for them (see main: GIL switch interval)
        self._marker_slot: tuple | None = None
        self._marker_ready = threading.Event()
        self._marker_thread = LoopThread(self._marker_step, 'wrench_estimator_markers',
                                         on_error=self._on_loop_error, context=self.context)
        self._reason_loggers: dict = {}
        self._rejected_at_last_report = 0
        self.published = 0
        # A joint-force sample waiting for a configuration at least as new:
        # (stamp ns, tau); see Pairing.should_wait.
        self._held: tuple[int, np.ndarray] | None = None
        self.last_chi: float | None = None
        self.last_rank: int | None = None
        self.last_cond: float | None = None
        self.last_residual: float | None = None

        now = self._now_ns()
        self.joint_force_meter = RateMeter(now)
        self.configuration_meter = RateMeter(now)
        self.wrench_meter = RateMeter(now)
        self.callback_time = DurationStats()
        self.output_age = DurationStats()  # reception to publication of each wrench
        # Reused output messages (publish serializes at once): no allocation per sample.
        self._wrench_msg = wrench_to_msg(np.zeros(6), 0, self.frame_id)
        self._filtered_msg = wrench_to_msg(np.zeros(6), 0, self.frame_id)
        self._chi_msg = Float64()

        output_qos = sensor_data_qos(OUTPUT_QUEUE_DEPTH)
        self.wrench_pub = self.create_publisher(WrenchStamped, 'wrench', output_qos)
        self.filtered_pub = self.create_publisher(WrenchStamped, 'wrench_filtered', output_qos)
        self.chi_pub = self.create_publisher(Float64, 'performance_index', output_qos)
        # wrench_stddev / wrench_covariance (issue 15): only with joint_force_std or configuration_std > 0
        self.covariance = CovariancePublisher.declare(self, self.robot, self.frame_id, output_qos)
        # wrench_rod / wrench_rod_correction / wrench_corrected (issue 14): only with rod_rate > 0
        self.rod = RodPublisher.declare(
            self, self.robot, self.frame_id, output_qos,
            dict(prior=self.prior, direction=self.direction, tool_offset=self.tool_offset,
                 rcond=self.rcond), self.max_force, self.max_torque)
        self.diagnostics_pub = self.create_publisher(
            # Relative (unlike the usual /diagnostics) so that a namespace moves it
            # with the other topics, as docs/conventions.md asks.
            DiagnosticArray, 'diagnostics', QoSProfile(depth=10))
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.tare_pub = self.create_publisher(WrenchStamped, '~/tare_offset', latched)
        # High-rate inputs: polled by a loop thread, not called back by the executor
        # (see nodes/polling.py); best effort like qos_profile_sensor_data, deeper queue.
        self._lock = threading.RLock()
        self._input = InputReader(self)
        input_qos = sensor_data_qos(INPUT_QUEUE_DEPTH)
        # serialized: a sample skipped for its age costs no deserialization
        self._joint_forces_sub = self._input.subscribe(JointState, 'joint_forces', input_qos, raw=True)
        self._configuration_sub = (None if self.from_joint_positions else
                                   self._input.subscribe(JointState, 'configuration', input_qos,
                                                         raw=True))
        self._loop = LoopThread(self._poll_inputs, 'wrench_estimator_input',
                                on_error=self._on_loop_error, context=self.context)
        self.create_service(Trigger, '~/tare', self._on_tare)
        self.create_service(Trigger, '~/clear_tare', self._on_clear_tare)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.create_timer(p['diagnostics_period'], self._publish_diagnostics)
        self._publish_tare_offset()
        self._warm_up()
        self._loop.start()
        self.rod.start()
        if self.markers.enabled:
            self._marker_thread.start()
        self.get_logger().info(
            f"estimating the wrench of '{self.robot.name}' ({self.robot.n_segments} segments, "
            f"prior {self.prior}, configuration from {p['configuration_source']}) in frame "
            f"'{self.frame_id}'")

    # ------------------------------------------------------------------ helpers
    def _warm_up(self) -> None:
        """Run the single, batched and marker paths once at start (results unused).

        Their first calls import and cache (tens of ms); done before the first
        sample, so that the first samples are not skipped as too old.
        """
        psi = np.tile([math.pi / 4, 0.0], self.robot.n_segments)
        tau = np.zeros(self.robot.n_joints)
        options = dict(prior=self.prior, tool_offset=self.tool_offset, direction=self.direction,
                       rcond=self.rcond)
        try:
            self.covariance.estimate(psi, tau, **options)
            self.covariance.estimate(np.tile(psi, (BATCH_MIN_SAMPLES, 1)),
                                     np.tile(tau, (BATCH_MIN_SAMPLES, 1)), **options)
            if self.markers.enabled:
                self.markers.build(0, psi, np.zeros(6))
            if self.from_joint_positions and not self.rod_from_q:
                self.model.configuration_from_joint_values(self.robot, np.zeros(self.robot.n_joints))
        except (ValueError, ArithmeticError) as exc:  # never fatal: the real samples say what is wrong
            self.get_logger().debug(f'warm-up: {exc}')

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _reject(self, reason: str, detail: str) -> None:
        count = self.rejected.count(reason)
        # One child logger per reason: rclpy throttles per logger and call site,
        # so each kind of bad input gets its own throttled warning.
        logger = self._reason_loggers.get(reason)
        if logger is None:
            logger = self._reason_loggers[reason] = self.get_logger().get_child(reason)
        self._warnings.warn(logger, f'rejected input ({reason}, {count} so far): {detail}')

    def _time_jump(self, topic: str) -> None:
        self.filter.reset()
        self._warnings.warn(self.get_logger(), f'{topic}: time jumped backwards (looped bag?): '
                            'configuration buffer and filter reset')

    # ---------------------------------------------------------------- input loop
    def _poll_inputs(self) -> float:
        """One pass of the input loop: configurations first, then joint forces; the pause after it.

        Everything queued is taken (serialized, with its reception time); what is
        older than ``max_output_age`` is skipped and counted before it costs a
        deserialization, the rest is estimated in one batch (see
        :meth:`_estimate_jobs`).
        """
        configurations = ([] if self._configuration_sub is None
                          else InputReader.take_all_received(self._configuration_sub))
        joint_forces = InputReader.take_all_received(self._joint_forces_sub)
        self._load.add(bool(joint_forces), time.time_ns())  # no empty queue for long: overloaded
        if not configurations and not joint_forces and not self._pending:
            self._input.wait(INPUT_WAIT_TIMEOUT)  # until a message is queued
            return 0.0
        with self._lock:
            # one arrival time per pass: a backlog taken in one pass is not "stale"
            now = self._now_ns()
            wall = time.time_ns()  # the clock of the reception times
            for msg in self._current_configurations(configurations, now, wall):
                self._on_configuration(msg, now)
            fresh = self._current_joint_forces(joint_forces, now, wall)
            ready = self._ready_joint_forces(fresh, now)
            if ready:
                started, cpu_started = time.perf_counter_ns(), time.thread_time_ns()
                self._on_joint_forces(ready, now)
                self.callback_time.add((time.perf_counter_ns() - started) // len(ready))
                # the work of answering one sample, for 'behind' (thread CPU time)
                self._sample_cost.add(time.thread_time_ns() - cpu_started, len(ready))
            if self._marker_job is not None:  # built by the marker thread, not on this path
                self._marker_slot, self._marker_job = self._marker_job, None
                self._marker_ready.set()
        if self._pending and not configurations and not joint_forces:
            self._input.wait(self._hold_ns / 1e9)  # a held sample's configuration may come
        return 0.0

    def _current_configurations(self, items: list, now: int, wall: int) -> list:
        """The configurations of ``items`` (serialized, received ns) worth deserializing.

        With a bound on the output age, configurations received more than
        ``max_output_age + max_time_difference`` ago cannot be paired with a
        joint-force sample that will still be published: they are skipped
        (counted), except the newest, so that pairing always has one.
        """
        for _ in items:
            self.configuration_meter.tick(now)
        if self._max_age_ns and len(items) > 1:
            cutoff = wall - self._max_age_ns - self._hold_ns
            kept = [item for item in items[:-1] if item[1] >= cutoff]
            self.configurations_skipped += len(items) - 1 - len(kept)
            kept.append(items[-1])
            items = kept
        return [deserialize_message(raw, JointState) for raw, _ in items]

    def _current_joint_forces(self, items: list, now: int, wall: int) -> list:
        """(message, received ns) of the joint forces of ``items`` not yet too old to answer."""
        for _ in items:
            self.joint_force_meter.tick(now)
        if not items:
            return []
        start, count = self._rate_window
        count += len(items)
        if now - start >= INPUT_RATE_WINDOW:
            self.input_rate_hz = count * 1e9 / (now - start) if start else 0.0
            start, count = now, 0
        self._rate_window = (start, count)
        if self._age_from_stamp:  # the origin of the age in wall-clock ns: the older of the two
            offset = wall - now  # node clock -> wall clock
            items = [(raw, self._origin(raw, received, now, offset)) for raw, received in items]
        if self._max_age_ns:  # which to answer: contwrench_ros.online.staying_current
            chosen = select_current([origin for _, origin in items], wall, self._max_age_ns,
                                    self._sample_cost, self._load.budget(self._max_age_ns))
            if chosen.backlog:
                self._skip('backlog', chosen.backlog,
                           f'older than max_output_age = {self._max_age_ns / 1e9:g} s when the '
                           'input loop could take them')
            if chosen.behind:
                self._skip('behind', chosen.behind, 'newer samples were answered instead: they '
                           'would have been published older than max_output_age, or after this '
                           'pass\'s time budget')
            items = [items[i] for i in chosen.kept]
        return [(deserialize_message(raw, JointState), origin) for raw, origin in items]

    @staticmethod
    def _origin(raw: bytes, received: int, now: int, offset: int) -> int:
        """Wall-clock ns the age of a serialized joint-force sample counts from.

        The header stamp is read from the CDR bytes (encapsulation, then
        ``header.stamp`` sec and nanosec) without deserializing; it counts when
        it is on this node's clock (0 to 1 s before ``now``) and older than the
        reception.
        """
        if len(raw) < 12:
            return received
        sec, nanosec = struct.unpack_from('<iI' if raw[1] & 1 else '>iI', raw, 4)
        stamp_age = now - (sec * 1_000_000_000 + nanosec)
        if 0 <= stamp_age < MAX_PLAUSIBLE_STAMP_AGE_NS:
            return min(received, now - stamp_age + offset)  # the stamp on the wall clock
        return received

    def _ready_joint_forces(self, joint_forces: list, now: int) -> list:
        """The (joint-force sample, received ns) whose configuration has been taken, oldest first.

        Joint forces taken after the configurations of the same pass can be newer
        than every configuration taken (a thread delayed between the two takes):
        such samples wait for the next pass, for at most ``max_time_difference``
        (node clock), instead of being paired with an older configuration.
        """
        if self._configuration_sub is None:
            return joint_forces
        self._pending.extend((msg, received, now) for msg, received in joint_forces)
        newest = self.pairing.buffer.newest_stamp_ns
        ready = 0
        for msg, _, arrived in self._pending:  # stamps increase, so the ready ones are a prefix
            if not ((newest is not None and stamp_to_ns(msg.header.stamp) <= newest)
                    or now - arrived > self._hold_ns or len(self._pending) - ready > INPUT_QUEUE_DEPTH):
                break
            ready += 1
        out = [(msg, received) for msg, received, _ in self._pending[:ready]]
        del self._pending[:ready]
        return out

    def _marker_step(self) -> float:
        """The marker thread: publish the newest marker job handed over by the input loop."""
        if self._marker_ready.wait(INPUT_WAIT_TIMEOUT):
            self._marker_ready.clear()
            job, self._marker_slot = self._marker_slot, None
            if job is not None:
                self.markers.publish(*job)
        return 0.0

    def _skip(self, reason: str, n: int, detail: str) -> None:
        """Count ``n`` joint-force samples not answered for ``reason``; a throttled warning."""
        total = self.skipped.count(reason, n)
        self._warnings.warn(self._skip_logger,
                            f'skipped {n} joint-force samples ({reason}, {total} so far): {detail}')

    def _on_loop_error(self, exc: BaseException) -> None:
        self.rejected.count('internal_error')
        self.get_logger().error(f'input loop: {type(exc).__name__}: {exc}',
                                throttle_duration_sec=WARN_THROTTLE)

    def destroy_node(self) -> None:
        self._loop.stop()
        self._marker_thread.stop()
        self.rod.stop()
        self._input.destroy()
        super().destroy_node()

    # ---------------------------------------------------------------- callbacks
    def _on_configuration(self, msg: JointState, now: int) -> None:
        try:
            psi = self.psi_order.values(msg.name, msg.position, 'position')
        except MessageError as exc:
            self._reject(exc.reason, exc.detail)
            return
        stamp = stamp_to_ns(msg.header.stamp)
        verdict = self.pairing.add_configuration(stamp, psi, now)
        if verdict == TIME_JUMP:
            self._time_jump('configuration')
        elif verdict != ACCEPTED:
            self._reject(verdict, f'configuration stamp {stamp} ns')
        if self._held is not None and not self.pairing.should_wait(self._held[0]):
            self._release_held(now)

    def _release_held(self, now: int) -> None:
        job = self._take_held(now)
        if job is not None:
            self._estimate_jobs([job], now)

    def _take_held(self, now: int) -> tuple | None:
        stamp, tau, received = self._held
        self._held = None
        return self._paired_job(stamp, tau, received, now)

    def _on_joint_forces(self, items: list, now: int) -> None:
        """Check and pair the (message, received ns) of one pass, then estimate them together."""
        jobs: list = []
        for msg, received in items:
            self._prepare(msg, received, now, jobs)
        self._estimate_jobs(jobs, now)

    def _prepare(self, msg: JointState, received: int, now: int, jobs: list) -> None:
        """Append the (stamp, psi, tau, received) of one joint-force sample to ``jobs``, if usable."""
        if self._held is not None:  # no nearer configuration came: use what there is
            job = self._take_held(now)
            if job is not None:
                jobs.append(job)
        try:
            tau = self.tau_order.values(msg.name, msg.effort, 'effort')
            if self.from_joint_positions:
                q = self.q_order.values(msg.name, msg.position, 'position')
        except MessageError as exc:
            self._reject(exc.reason, exc.detail)
            return
        stamp = stamp_to_ns(msg.header.stamp)
        verdict = self.pairing.check_joint_forces(stamp)
        if verdict == TIME_JUMP:
            self._time_jump('joint_forces')
        elif verdict != ACCEPTED:
            self._reject(verdict, f'joint_forces stamp {stamp} ns')
            return
        if self.from_joint_positions:  # psi from q for the whole pass in _estimate_jobs
            jobs.append((stamp, q, tau, received))
        elif self.pairing.should_wait(stamp):
            self._held = (stamp, tau, received)
        else:
            job = self._paired_job(stamp, tau, received, now)
            if job is not None:
                jobs.append(job)

    def _paired_job(self, stamp: int, tau: np.ndarray, received: int, now: int) -> tuple | None:
        paired = self.pairing.pair(stamp, now)
        if not paired.ok:
            self._reject(paired.reason, f'no usable configuration for joint_forces '
                         f'stamped {stamp} ns')
            return None
        return (stamp, paired.psi, tau, received)

    def _estimate_jobs(self, jobs: list, now: int) -> None:
        """Estimate W_s (16)/(17) and chi (23) of ``jobs`` and publish them in order.

        From :data:`BATCH_MIN_SAMPLES` samples on, one vectorized
        ``estimate_wrench`` call over the (N, 2n) and (N, 3n) stacks costs less
        than N single-sample calls; below that each sample is estimated and
        published before the next, so the first wrench leaves earliest.
        """
        options = dict(prior=self.prior, tool_offset=self.tool_offset, direction=self.direction,
                       rcond=self.rcond)
        if self.rod_from_q and jobs:
            self._estimate_rod_from_q(jobs, now, options)
            return
        if self.from_joint_positions and jobs:  # jobs carry q: psi of all at once (closed form)
            psis = self.model.configuration_from_joint_values(self.robot, np.array([job[1] for job in jobs]))
            jobs = [(stamp, psi, tau, received)
                    for (stamp, _, tau, received), psi in zip(jobs, psis)]
        newest = None  # the newest published job and its raw wrench, for the rod (issue 14)
        if len(jobs) >= BATCH_MIN_SAMPLES:
            est, cov = self.covariance.estimate(np.array([job[1] for job in jobs]),
                                                np.array([job[2] for job in jobs]), **options)
            self.batched_estimates += 1
            self.largest_batch = max(self.largest_batch, len(jobs))
            for k, (stamp, psi, tau, received) in enumerate(jobs):
                if self._publish_estimate(stamp, psi, received, est.wrench[k], est.chi[k], est.rank[k],
                                          est.cond[k], est.residual[k], est.valid[k], est.reason[k], now,
                                          None if cov is None else cov[k]):
                    newest = (stamp, psi, tau, est.wrench[k])
        else:
            for stamp, psi, tau, received in jobs:
                est, cov = self.covariance.estimate(psi, tau, **options)
                if self._publish_estimate(stamp, psi, received, est.wrench, est.chi, est.rank, est.cond,
                                          est.residual, est.valid, est.reason, now, cov):
                    newest = (stamp, psi, tau, est.wrench)
        if newest is not None:
            self.rod.offer(*newest, now)

    def _estimate_rod_from_q(self, jobs: list, now: int, options: dict) -> None:
        """The rod from (q, tau) (issue 27): one stream (warm starts), no covariance; the psi published
        beside it (markers) is the constant-curvature psi(q), a drawing aid."""
        from contwrench_ros.estimation.estimator import estimate_from_joint_values
        from contwrench_ros.models.constant_curvature.kinematics import configuration_from_joint_values

        Q = np.array([job[1] for job in jobs])
        est = estimate_from_joint_values(self.robot, Q, np.array([job[2] for job in jobs]), stream=True,
                                         **options)
        with np.errstate(all='ignore'):
            psis = configuration_from_joint_values(self.robot, Q)
        for k, (stamp, _, _, received) in enumerate(jobs):
            self._publish_estimate(stamp, psis[k], received, est.wrench[k], est.chi[k], est.rank[k],
                                   est.cond[k], est.residual[k], est.valid[k], est.reason[k], now, None)

    def _publish_estimate(self, stamp: int, psi: np.ndarray, received: int, raw: np.ndarray, chi,
                          rank, cond, residual, valid, reason, now: int, cov=None) -> bool:
        """Publish one estimate and its companions; False if it was rejected or skipped."""
        self.last_rank = int(rank)
        self.last_cond = float(cond)
        if not valid:
            self._reject('invalid_input', str(reason))
            return False
        if self._max_age_ns and time.time_ns() - received > self._max_age_ns:
            self._skip('expired', 1, 'estimated, but older than max_output_age = '
                       f'{self._max_age_ns / 1e9:g} s by the time it could be published')
            return False
        chi = float(chi)
        if not (wrench_is_plausible(raw, self.max_force, self.max_torque)
                and math.isfinite(chi)):
            self._reject('implausible', f'estimate |f| = {np.linalg.norm(raw[:3]):.3g} N, '
                         f'|m| = {np.linalg.norm(raw[3:]):.3g} N m, chi = {chi:.3g} beyond '
                         'max_wrench_force / max_wrench_torque')
            return False
        wrench = self.tare.apply(raw)
        if not wrench_is_plausible(wrench, self.max_force, self.max_torque):
            self._reject('implausible', 'tared estimate beyond max_wrench_force / '
                         'max_wrench_torque')
            return False
        # the wrench first: it is the latency-critical output; the rest follows
        self.wrench_pub.publish(fill_wrench(self._wrench_msg, wrench.tolist(), stamp))
        self.output_age.add(time.time_ns() - received)
        _yield_cpu()  # a subscriber on this machine (the haptic master) takes it before our other outputs
        if cov is not None:  # right after its wrench, same stamp (issue 15)
            self.covariance.publish(cov, stamp)
        self.rod.publish_corrected(wrench, stamp)  # wrench + the rod's newest dW (issue 14)
        self.last_chi = chi
        self.last_residual = float(residual)
        filtered = self.filter.update(stamp, wrench)
        self.filtered_pub.publish(fill_wrench(self._filtered_msg, filtered.tolist(), stamp))
        self._chi_msg.data = chi
        self.chi_pub.publish(self._chi_msg)
        self.published += 1
        self.wrench_meter.tick(now)
        if self.markers.due(now):  # built and published at the end of the pass
            if self._marker_max_rate and self.input_rate_hz > self._marker_max_rate:
                self.markers_paused += 1  # the wrench first: no marker build beside a fast input
            else:
                self._marker_job = (stamp, psi, wrench)
        if self.tare.add(raw):
            self._publish_tare_offset()
            self.get_logger().info(f'tare done: offset {np.round(self.tare.offset, 6).tolist()}')
        return True

    def _on_tare(self, request: Trigger.Request, response: Trigger.Response
                 ) -> Trigger.Response:
        with self._lock:
            self.tare.start(self.tare_samples)
        response.success = True
        response.message = (f'averaging the next {self.tare_samples} estimates; the offset '
                            'is published on ~/tare_offset when done')
        self.get_logger().info(f'tare: {response.message}')
        return response

    def _on_clear_tare(self, request: Trigger.Request, response: Trigger.Response
                       ) -> Trigger.Response:
        with self._lock:
            self.tare.clear()
            self._publish_tare_offset()
        response.success = True
        response.message = 'tare offset cleared'
        self.get_logger().info(response.message)
        return response

    def _publish_tare_offset(self) -> None:
        self.tare_pub.publish(wrench_to_msg(self.tare.offset, self._now_ns(), self.frame_id))

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        for parameter in parameters:
            if parameter.name == 'tare_samples':
                continue  # range checked by the descriptor; read at the next ~/tare
            if parameter.name in _LIVE:
                value = parameter.value
                if not isinstance(value, float) or not math.isfinite(value) or value < 0.0:
                    return SetParametersResult(successful=False,
                                               reason=f'{parameter.name}: must be >= 0')
        with self._lock:
            self._apply_parameters(parameters)
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters) -> None:
        for parameter in parameters:
            name, value = parameter.name, parameter.value
            if name == 'filter_cutoff':
                self.filter.cutoff = value
            elif name == 'chi_warning_threshold':
                self.chi_warning_threshold = value
            elif name == 'max_wrench_force':
                self.max_force = value
            elif name == 'max_wrench_torque':
                self.max_torque = value
            elif name == 'tare_samples':
                self.tare_samples = int(value)

    def _publish_diagnostics(self) -> None:
        with self._lock:
            self._publish_diagnostics_locked()

    def _publish_diagnostics_locked(self) -> None:
        now = self._now_ns()
        if self._held is not None:  # inputs stopped: do not keep a sample forever
            self._release_held(now)
        jf_age = self.joint_force_meter.age(now)
        config_age = (None if self.from_joint_positions
                      else self.pairing.configuration_age(now))
        new_rejections = self.rejected.total - self._rejected_at_last_report
        self._rejected_at_last_report = self.rejected.total
        level, message = estimator_level(
            joint_forces_age=jf_age, joint_forces_timeout=self.joint_forces_timeout,
            needs_configuration=not self.from_joint_positions, configuration_age=config_age,
            configuration_timeout=self.configuration_timeout, last_chi=self.last_chi,
            chi_warning_threshold=self.chi_warning_threshold, last_rank=self.last_rank,
            full_rank=self.full_rank, new_rejections=new_rejections)
        count, needed = self.tare.progress
        values = {
            'level': LEVEL_NAMES[level],
            'joint_forces_received': self.joint_force_meter.total,
            'configurations_received': self.configuration_meter.total,
            'joint_forces_rate_hz': self.joint_force_meter.rate(now),
            'configuration_rate_hz': self.configuration_meter.rate(now),
            'wrench_rate_hz': self.wrench_meter.rate(now),
            'joint_forces_age_s': jf_age,
            'configuration_age_s': config_age,
            'configuration_source': 'joint_positions' if self.from_joint_positions else 'topic',
            'rank': self.last_rank,
            'full_rank': self.full_rank,
            'chi': self.last_chi,
            'cond': self.last_cond,
            'residual': self.last_residual,
            'published': self.published,
            'time_jumps': self.pairing.time_jumps,
            'tare': f'collecting {count}/{needed}' if needed else 'idle',
            'tare_offset': ' '.join(f'{v:.6g}' for v in self.tare.offset),
            'rejected_total': self.rejected.total,
            'markers_published': self.markers.published,
            'marker_errors': self.markers.errors,
            'markers_paused': self.markers_paused,
            'joint_forces_input_rate_hz': self.input_rate_hz,
            'covariance_skipped': self.covariance.skipped,
        }
        mean_us, max_us = self.callback_time.read()
        values['joint_forces_callback_mean_us'] = mean_us
        values['joint_forces_callback_max_us'] = max_us
        for reason, n in self.rejected.items():
            values[f'rejected/{reason}'] = n
        values['max_output_age_s'] = self._max_age_ns / 1e9
        values['skipped_total'] = self.skipped.total
        for reason in SKIP_REASONS:
            values[f'skipped/{reason}'] = self.skipped[reason]
        values['configurations_skipped'] = self.configurations_skipped
        values.update(self.rod.diagnostics())
        values['batched_estimates'] = self.batched_estimates
        values['sample_cost_us'] = self._sample_cost.single_ns / 1e3
        values['batched_sample_cost_us'] = self._sample_cost.batched_ns / 1e3
        values['overloaded'] = self._load.overloaded
        values['overloads'] = self._load.overloads
        values['largest_batch'] = self.largest_batch
        age_mean_us, age_max_us = self.output_age.read()
        values['output_age_mean_us'] = age_mean_us
        values['output_age_max_us'] = age_max_us
        status = make_status(f'{self.get_fully_qualified_name()}: wrench estimation', level,
                             message, values, hardware_id=self.robot.name)
        self.diagnostics_pub.publish(make_array([status], now))


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run contwrench_ros wrench_estimator``."""
    # The marker thread holds the GIL for up to ~2.5 ms per marker message: a shorter switch
    # interval (CPython's default is 5 ms) lets the input loop take it back sooner.
    sys.setswitchinterval(GIL_SWITCH_INTERVAL)
    # A bad configuration must not start an estimator: say what is wrong and stop (exit code 2).
    exit_with(run_node(WrenchEstimatorNode, NODE_NAME, args))


if __name__ == '__main__':
    main()
