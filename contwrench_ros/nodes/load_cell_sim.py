"""ROS 2 node ``load_cell_sim``: simulated backbone load cells, or a bag played back.

Publishes (relative names):

- ``joint_forces`` (sensor_msgs/JointState): ``effort`` = tau [N] (push > 0),
  ``position`` = q [m], ``name`` = ``seg1_b1, seg1_b2, ...``;
- ``configuration`` (sensor_msgs/JointState): ``position`` = psi [rad],
  ``name`` = ``theta_1, delta_1, ...``;
- ``wrench_truth`` (geometry_msgs/WrenchStamped): the applied wrench in {b1};
- ``robot_markers_truth`` (visualization_msgs/MarkerArray), with ``publish_markers:
  true`` in synthetic mode: the simulated shape and applied wrench (green), at most
  ``marker_rate`` Hz;
- ``diagnostics`` (diagnostic_msgs/DiagnosticArray) about once a second.

``mode: synthetic`` precomputes a scenario of ``contwrench_ros.sim.scenarios``
(forward statics (13) of Xu & Simaan 2010 plus a load-cell model; the same
numbers as ``contwrench synth`` for the same settings and seed) and publishes
sample k at node-clock time ``start + k / rate``, stamped with that time.
``mode: bag`` plays ``/joint_forces``, ``/configuration`` and, when present,
``/wrench_truth`` of ``bag_path`` at the recorded timing divided by
``rate_factor``.  QoS: sensor data (best effort) by default, RELIABLE keep
last 1000 with ``reliable: true``.  Publishing is by schedule: each timer tick publishes every
sample whose time has passed, so the average rate is exact even though an
rclpy timer jitters.  Under overload (a tick later than ``max_publish_lag``,
default 5 ms) the samples already too late are dropped and counted
(``late_samples_dropped`` in diagnostics) instead of sent in a burst to catch
up; the schedule, the stamps and the scenario's timing stay as they were.
With ``reliable: true`` nothing is dropped.  Files named by parameters are only read.
"""
from __future__ import annotations

import array
import math
import sys
import threading
from typing import Any, Iterator

import numpy as np
from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState

from contwrench_ros.nodes.marker_messages import PARAMETERS as MARKER_PARAMETERS, RobotMarkerPublisher
from contwrench_ros.nodes.polling import LoopThread, sensor_data_qos
from contwrench_ros.nodes.runner import declare_schema, run_node
from contwrench_ros.online.simulator_parameters import MODES, SCHEMA

NS_PER_S = 1_000_000_000
_MAX_BURST = 2000  # samples per tick at most, so the executor stays responsive
_MAX_LAG_S = 1.0   # further behind schedule than this: restart the schedule (counted)

class ParameterError(ValueError):
    """A parameter value the node cannot start with; the message names it."""


def _preset():
    from contwrench_ros.core.robot import load_preset

    return load_preset()


def _time_msg(nanoseconds: int) -> TimeMsg:
    return TimeMsg(sec=int(nanoseconds // NS_PER_S), nanosec=int(nanoseconds % NS_PER_S))


def _doubles(row: np.ndarray) -> array.array:
    out = array.array("d")
    out.frombytes(np.ascontiguousarray(row, dtype=np.float64).tobytes())
    return out


class _SyntheticSource:
    """Precomputed scenario arrays; ``item(k)`` fills the preallocated messages."""

    def __init__(self, node: "LoadCellSimNode", p: dict[str, Any]) -> None:
        from contwrench_ros.core.robot import RobotDescriptionError, load_preset, load_robot
        from contwrench_ros.sim.scenarios import LoadCellModel, ScenarioError, build_scenario

        try:
            robot = load_preset() if p["robot_file"] == "" else load_robot(p["robot_file"])
        except RobotDescriptionError as exc:
            raise ParameterError(f"robot_file: {exc}") from None
        if p["model"]:
            from contwrench_ros.models import MODELS

            if p["model"] not in MODELS:
                raise ParameterError(f"model: unknown model {p['model']!r}; the models are: "
                                     f"{', '.join(sorted(MODELS))}")
            robot = robot.replace(model=p["model"])
        tool = list(p["tool_offset"])
        if len(tool) != 3 or not all(math.isfinite(v) for v in tool):
            raise ParameterError(f"tool_offset: expected 3 finite numbers [m], got {tool}")
        try:
            samples = build_scenario(
                p["scenario"], robot, rate=p["rate"], duration=p["duration"] or None,
                load_cell=LoadCellModel(noise_std=p["noise_std"], resolution=p["resolution"],
                                        friction=p["friction"]),
                seed=p["seed"], preload=p["preload"], tool_offset=tool, solve_rate=p["solve_rate"],
                progress=lambda done, total: node.get_logger().info(
                    f"precomputing the {robot.model} scenario: {done}/{total} solves",
                    throttle_duration_sec=2.0))
        except ScenarioError as exc:
            raise ParameterError(str(exc)) from None
        self.robot = robot
        self.samples = samples
        self.count = len(samples)
        self.rate = float(p["rate"])
        self.tau = np.ascontiguousarray(samples.tau)
        self.q = np.ascontiguousarray(samples.q)
        self.psi = np.ascontiguousarray(samples.psi)
        self.wrench = samples.wrench.tolist()
        self.joint_forces = JointState(name=list(robot.joint_names))
        self.configuration = JointState(name=list(robot.configuration_names))
        self.truth = WrenchStamped()
        self.truth.header.frame_id = p["frame_id"]
        self.description = (f"scenario {p['scenario']}: {self.count} samples at {self.rate:g} Hz "
                            f"({self.count / self.rate:g} s), robot {robot.name} ({robot.model} model makes the data), "
                            f"noise_std {p['noise_std']:g} N, seed {p['seed']}")

    def offset_ns(self, k: int) -> int:
        """Schedule time of sample k from the start [ns] (k counts over loops)."""
        return (k * NS_PER_S) // int(self.rate) if self.rate.is_integer() else int(k * NS_PER_S / self.rate)

    def publish(self, node: "LoadCellSimNode", k: int, stamp_ns: int) -> None:
        i = k % self.count
        stamp = _time_msg(stamp_ns)
        jf, cfg, truth = self.joint_forces, self.configuration, self.truth
        jf.header.stamp = stamp
        jf.effort = _doubles(self.tau[i])
        jf.position = _doubles(self.q[i])
        cfg.header.stamp = stamp
        cfg.position = _doubles(self.psi[i])
        truth.header.stamp = stamp
        f, t = truth.wrench.force, truth.wrench.torque
        f.x, f.y, f.z, t.x, t.y, t.z = self.wrench[i]
        # the configuration of an instant first: a consumer pairing the joint forces
        # with it then finds it already there
        node.pub_configuration.publish(cfg)
        node.pub_joint_forces.publish(jf)
        node.pub_truth.publish(truth)
        markers = node.truth_markers
        if markers is not None and markers.due(node.tick_now_ns):
            markers.publish(stamp_ns, self.psi[i], self.wrench[i])


class _BagSource:
    """Streams a bag with ``bags.iter_messages``; one pending message at a time."""

    TOPICS = ("joint_forces", "configuration", "wrench_truth")

    def __init__(self, node: "LoadCellSimNode", p: dict[str, Any]) -> None:
        from contwrench_ros.io.bags import BagError, read_bag

        self.path = p["bag_path"]
        if not self.path:
            raise ParameterError("bag_path: must name a rosbag2 directory in bag mode")
        try:  # check the bag once and learn its topics and time span
            info = read_bag(self.path, topics=[])
        except BagError as exc:
            raise ParameterError(f"bag_path: {exc}") from None
        self.topics = {}
        for topic in info.topics:
            last = topic.rsplit("/", 1)[-1]
            if last in self.TOPICS and last not in self.topics.values():
                self.topics[topic] = last
        if "joint_forces" not in self.topics.values() or "configuration" not in self.topics.values():
            raise ParameterError(f"bag_path: {self.path}: needs /joint_forces and /configuration "
                                 f"(topics in the bag: {sorted(info.topics)})")
        self.rate_factor = float(p["rate_factor"])
        self.restamp = bool(p["restamp"])
        self.messages: Iterator | None = None
        self.pending: tuple[str, int, Any] | None = None
        self.first_log_ns: int | None = None
        self.last_log_ns = 0
        self.loop_base_ns = 0  # schedule offset of the current pass [ns]
        self.loops = 0
        self.count = sum(info.message_counts.get(t, 0) for t in self.topics)
        self.samples_per_pass = max(info.message_counts.get(t, 0) for t, kind in self.topics.items()
                                    if kind == "joint_forces")
        self.description = (f"bag {self.path}: {self.count} messages on "
                            f"{', '.join(sorted(self.topics))}, rate_factor {self.rate_factor:g}, "
                            f"restamp {str(self.restamp).lower()}")

    def _open(self) -> None:
        from contwrench_ros.io.bags import iter_messages

        self.messages = iter_messages(self.path, list(self.topics))

    def next_due(self, loop: bool) -> int | None:
        """Schedule offset [ns] of the pending message, reading one if needed; None at the end."""
        while self.pending is None:
            if self.messages is None:
                self._open()
            try:
                item = next(self.messages)
            except StopIteration:
                self.messages = None
                if not loop or self.first_log_ns is None:
                    return None
                span = self.last_log_ns - self.first_log_ns
                samples = self.samples_per_pass
                period = span // (samples - 1) if samples > 1 else NS_PER_S
                self.loop_base_ns += int((span + max(period, 1)) / self.rate_factor)
                self.loops += 1
                self.first_log_ns = None
                continue
            topic, log_ns, msg = item
            if self.first_log_ns is None:
                self.first_log_ns = log_ns
            self.last_log_ns = log_ns
            self.pending = item
        _, log_ns, _ = self.pending
        return self.loop_base_ns + int((log_ns - self.first_log_ns) / self.rate_factor)

    def publish(self, node: "LoadCellSimNode", stamp_ns: int) -> None:
        from contwrench_ros.io.bags import to_plain

        topic, _log_ns, raw = self.pending
        self.pending = None
        kind = self.topics[topic]
        plain = to_plain(raw)
        stamp = _time_msg(stamp_ns) if self.restamp else _time_msg(plain["stamp_ns"])
        if kind == "wrench_truth":
            msg = WrenchStamped()
            msg.header.stamp = stamp
            msg.header.frame_id = plain["frame_id"]
            f, t = msg.wrench.force, msg.wrench.torque
            f.x, f.y, f.z = (float(v) for v in plain["force"])
            t.x, t.y, t.z = (float(v) for v in plain["torque"])
            node.pub_truth.publish(msg)
            return
        msg = JointState(name=list(plain["names"]))
        msg.header.stamp = stamp
        msg.header.frame_id = plain["frame_id"]
        msg.position = _doubles(plain["position"])
        msg.velocity = _doubles(plain["velocity"])
        msg.effort = _doubles(plain["effort"])
        (node.pub_joint_forces if kind == "joint_forces" else node.pub_configuration).publish(msg)


class LoadCellSimNode(Node):
    """Publishes a scenario or a bag on the node clock, by schedule."""

    schema = SCHEMA  # every parameter (contwrench_ros.online.simulator_parameters)

    def __init__(self) -> None:
        super().__init__("load_cell_sim")
        p = declare_schema(self, SCHEMA, [n for n in SCHEMA.names if n not in MARKER_PARAMETERS])
        self.params = p
        if p["mode"] not in MODES:
            raise ParameterError(f"mode: must be one of {', '.join(MODES)}, got {p['mode']!r}")

        qos = QoSProfile(depth=1000) if p["reliable"] else sensor_data_qos(100)
        self.pub_joint_forces = self.create_publisher(JointState, "joint_forces", qos)
        self.pub_configuration = self.create_publisher(JointState, "configuration", qos)
        self.pub_truth = self.create_publisher(WrenchStamped, "wrench_truth", qos)
        self.pub_diagnostics = self.create_publisher(DiagnosticArray, "diagnostics", QoSProfile(depth=10))

        self.loop = bool(p["loop"])
        if p["mode"] == "synthetic":
            self.synthetic: _SyntheticSource | None = _SyntheticSource(self, p)
            self.bag: _BagSource | None = None
            description = self.synthetic.description
        else:
            self.synthetic = None
            self.bag = _BagSource(self, p)
            description = self.bag.description
        # robot_markers_truth (issue 17): the applied wrench on the simulated shape, green;
        # off by default, synthetic mode only (a bag's configuration and truth come apart)
        self.truth_markers: RobotMarkerPublisher | None = None
        markers = RobotMarkerPublisher.declare(
            self, self.synthetic.robot if self.synthetic else _preset(), p["frame_id"],
            topic="robot_markers_truth", palette="truth", schema=SCHEMA,
            tool_offset=list(p["tool_offset"]) if any(p["tool_offset"]) else None)
        if markers.enabled and self.synthetic is not None:
            self.truth_markers = markers
        elif markers.enabled:
            self.get_logger().warning("publish_markers: robot_markers_truth is published in "
                                      "synthetic mode only; none in bag mode")
        self.tick_now_ns = 0

        self.start_ns: int | None = None  # schedule origin on the node clock
        self.next_index = 0               # synthetic: next sample (counts over loops)
        self.published = 0
        self.finished = False
        self.bag_error = ""
        self.schedule_restarts = 0
        self.late_dropped = 0  # samples due more than max_publish_lag ago: not sent (issue 19)
        self._max_lag_ns = (0 if p["reliable"] else int(round(p["max_publish_lag"] * NS_PER_S)))
        self.clock_jumps = 0
        self.max_lag_ns = 0
        self._last_now_ns = 0
        self._diag_mark = (0, 0)
        # Publishing runs in a loop thread at tick_rate rather than on an executor timer,
        # whose per-tick overhead would cost a large part of a core at 1 kHz (nodes/polling.py).
        self._lock = threading.RLock()
        self._tick_period = 1.0 / p["tick_rate"]
        self.create_timer(1.0, self._publish_diagnostics)
        self._loop = LoopThread(self._loop_step, "load_cell_sim_publisher",
                                on_error=self._on_loop_error, context=self.context)
        self._loop.start()
        self.get_logger().info(f"load_cell_sim ({p['mode']}): {description}, "
                               f"loop {str(self.loop).lower()}")

    # ----------------------------------------------------------------- ticks
    def _loop_step(self) -> float:
        with self._lock:
            self._on_tick()
        return self._tick_period

    def _on_loop_error(self, exc: BaseException) -> None:
        self.get_logger().error(f"publisher loop: {type(exc).__name__}: {exc}", throttle_duration_sec=1.0)

    def destroy_node(self) -> None:
        self._loop.stop()
        super().destroy_node()

    def _on_tick(self) -> None:
        now_ns = self.get_clock().now().nanoseconds
        self.tick_now_ns = now_ns
        if now_ns <= 0:  # use_sim_time before the first /clock message
            return
        if now_ns < self._last_now_ns:  # clock jumped back (a looped /clock): restart
            self.clock_jumps += 1
            self.start_ns = None
        self._last_now_ns = now_ns
        if self.finished:
            return
        if self.start_ns is None:
            wanted = self.params["wait_for_subscribers"]
            # the topics an estimator reads; wrench_truth is for monitors and is optional
            if wanted and min(pub.get_subscription_count() for pub in
                              (self.pub_joint_forces, self.pub_configuration)) < wanted:
                return
            self.start_ns = now_ns - self._offset_of_next()
        if self.synthetic is not None:
            self._tick_synthetic(now_ns)
            return
        from contwrench_ros.io.bags import BagError

        try:
            self._tick_bag(now_ns)
        except BagError as exc:  # damaged storage met while streaming: stop playing, keep running
            self.finished = True
            self.bag_error = str(exc)
            self.get_logger().error(f"bag playback stopped after {self.published} messages: {exc}")

    def _offset_of_next(self) -> int:
        if self.synthetic is not None:
            return self.synthetic.offset_ns(self.next_index)
        due = self.bag.next_due(self.loop)
        return 0 if due is None else due

    def _behind(self, now_ns: int, due_ns: int) -> bool:
        lag = now_ns - due_ns
        self.max_lag_ns = max(self.max_lag_ns, lag)
        if lag > _MAX_LAG_S * NS_PER_S:  # stalled (e.g. suspended): do not flood; restart
            self.schedule_restarts += 1
            self.start_ns = now_ns - (due_ns - self.start_ns)
            return True
        return False

    def _tick_synthetic(self, now_ns: int) -> None:
        src = self.synthetic
        burst = 0
        while burst < _MAX_BURST:
            k = self.next_index
            if not self.loop and k >= src.count:
                self._finish()
                return
            due_ns = self.start_ns + src.offset_ns(k)
            if due_ns > now_ns:
                return
            if burst == 0 and self._behind(now_ns, due_ns):
                due_ns = self.start_ns + src.offset_ns(k)
            if self._max_lag_ns and now_ns - due_ns > self._max_lag_ns:  # late: drop, no burst
                self.next_index = k + 1
                self.late_dropped += 1
                continue
            src.publish(self, k, due_ns)
            self.next_index = k + 1
            self.published += 1
            burst += 1

    def _tick_bag(self, now_ns: int) -> None:
        src = self.bag
        burst = 0
        while burst < _MAX_BURST:
            offset = src.next_due(self.loop)
            if offset is None:
                self._finish()
                return
            due_ns = self.start_ns + offset
            if due_ns > now_ns:
                return
            if burst == 0 and self._behind(now_ns, due_ns):
                due_ns = self.start_ns + offset
            if self._max_lag_ns and now_ns - due_ns > self._max_lag_ns:  # late: drop, no burst
                src.pending = None
                self.late_dropped += 1
                continue
            src.publish(self, due_ns)
            self.published += 1
            burst += 1

    def _finish(self) -> None:
        self.finished = True
        self.get_logger().info(f"end of {'scenario' if self.synthetic else 'bag'} after "
                               f"{self.published} samples (loop false); idle")

    # ----------------------------------------------------------- diagnostics
    def _publish_diagnostics(self) -> None:
        with self._lock:
            self._publish_diagnostics_locked()

    def _publish_diagnostics_locked(self) -> None:
        now_ns = self.get_clock().now().nanoseconds
        mark_ns, mark_count = self._diag_mark
        elapsed = (now_ns - mark_ns) / NS_PER_S if mark_ns else 0.0
        rate = (self.published - mark_count) / elapsed if elapsed > 0 else 0.0
        self._diag_mark = (now_ns, self.published)
        values = {
            "mode": self.params["mode"],
            "published": str(self.published),
            "publish_rate_hz": f"{rate:.1f}",
            "finished": str(self.finished).lower(),
            "max_lag_ms": f"{self.max_lag_ns / 1e6:.3f}",
            "schedule_restarts": str(self.schedule_restarts),
            "late_samples_dropped": str(self.late_dropped),
            "max_publish_lag_s": f"{self._max_lag_ns / NS_PER_S:g}",
            "clock_jumps": str(self.clock_jumps),
        }
        if self.synthetic is not None:
            values["scenario"] = self.params["scenario"]
            values["loops"] = str(self.next_index // self.synthetic.count)
        else:
            values["bag_path"] = self.params["bag_path"]
            values["loops"] = str(self.bag.loops)
            if self.bag_error:
                values["bag_error"] = self.bag_error
        self.max_lag_ns = 0
        status = DiagnosticStatus(
            level=DiagnosticStatus.ERROR if self.bag_error else DiagnosticStatus.OK, name=f"{self.get_name()}: load cells",
            message="finished" if self.finished else "publishing", hardware_id="load_cell_sim",
            values=[KeyValue(key=k, value=v) for k, v in values.items()])
        array_msg = DiagnosticArray(status=[status])
        array_msg.header.stamp = _time_msg(now_ns)
        self.pub_diagnostics.publish(array_msg)


def main(args=None) -> int:
    """Entry point of ``load_cell_sim``; exit code 2 for unusable parameters."""
    return run_node(LoadCellSimNode, "load_cell_sim", args,
                    (ParameterError, InvalidParameterTypeException, InvalidParameterValueException))


if __name__ == "__main__":
    sys.exit(main())
