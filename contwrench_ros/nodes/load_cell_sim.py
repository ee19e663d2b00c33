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
import sys
import threading

import numpy as np
from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState

from contwrench_ros.core.units import NS_PER_S
from contwrench_ros.nodes.marker_messages import PARAMETERS as MARKER_PARAMETERS, RobotMarkerPublisher
from contwrench_ros.nodes.polling import LoopThread, sensor_data_qos
from contwrench_ros.nodes.runner import declare_schema, run_node
from contwrench_ros.online.playback import BagStream, ParameterError, Playback, SyntheticScenario
from contwrench_ros.online.simulator_parameters import MODES, SCHEMA


def _time_msg(nanoseconds: int) -> TimeMsg:
    return TimeMsg(sec=int(nanoseconds // NS_PER_S), nanosec=int(nanoseconds % NS_PER_S))


def _doubles(row: np.ndarray) -> array.array:
    out = array.array("d")
    out.frombytes(np.ascontiguousarray(row, dtype=np.float64).tobytes())
    return out


class LoadCellSimNode(Node):
    """Publishes a scenario or a bag on the node clock, by schedule (contwrench_ros.online.playback)."""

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
        self.synthetic: SyntheticScenario | None = None
        self.bag: BagStream | None = None
        self._stream_errors: tuple[type[Exception], ...] = ()  # bag mode: the bag's BagError
        if p["mode"] == "synthetic":
            self.synthetic = src = SyntheticScenario(p, progress=lambda done, total: self.get_logger().info(
                f"precomputing the scenario: {done}/{total} solves", throttle_duration_sec=2.0))
            robot, publish = src.robot, self._publish_synthetic
            self._joint_forces = JointState(name=list(robot.joint_names))
            self._configuration = JointState(name=list(robot.configuration_names))
            self._truth = WrenchStamped()
            self._truth.header.frame_id = p["frame_id"]
        else:
            from contwrench_ros.core.robot import load_preset
            from contwrench_ros.io.bags import BagError  # imported in bag mode only (rosbags)

            self.bag = src = BagStream(p)
            self._stream_errors = (BagError,)
            robot, publish = load_preset(), self._publish_bag
        # robot_markers_truth (issue 17): the applied wrench on the simulated shape, green;
        # off by default, synthetic mode only (a bag's configuration and truth come apart)
        self.truth_markers: RobotMarkerPublisher | None = None
        markers = RobotMarkerPublisher.declare(
            self, robot, p["frame_id"], topic="robot_markers_truth", palette="truth", schema=SCHEMA,
            tool_offset=list(p["tool_offset"]) if any(p["tool_offset"]) else None)
        if markers.enabled and self.synthetic is not None:
            self.truth_markers = markers
        elif markers.enabled:
            self.get_logger().warning("publish_markers: robot_markers_truth is published in "
                                      "synthetic mode only; none in bag mode")
        self.tick_now_ns = 0
        self.bag_error = ""
        self._diag_mark = (0, 0)
        self.playback = Playback(src, publish, bool(p["loop"]),
                                 0 if p["reliable"] else int(round(p["max_publish_lag"] * NS_PER_S)))
        # Publishing runs in a loop thread at tick_rate rather than on an executor timer,
        # whose per-tick overhead would cost a large part of a core at 1 kHz (nodes/polling.py).
        self._lock = threading.RLock()
        self._tick_period = 1.0 / p["tick_rate"]
        self.create_timer(1.0, self._publish_diagnostics)
        self._loop = LoopThread(self._loop_step, "load_cell_sim_publisher",
                                on_error=self._on_loop_error, context=self.context)
        self._loop.start()
        self.get_logger().info(f"load_cell_sim ({p['mode']}): {src.description}, "
                               f"loop {str(self.playback.loop).lower()}")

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

    def _subscribed(self) -> bool:
        wanted = self.params["wait_for_subscribers"]
        # the topics an estimator reads; wrench_truth is for monitors and is optional
        return not wanted or min(pub.get_subscription_count() for pub in
                                 (self.pub_joint_forces, self.pub_configuration)) >= wanted

    def _on_tick(self) -> None:
        now_ns = self.tick_now_ns = self.get_clock().now().nanoseconds
        playback = self.playback
        was_finished = playback.finished
        try:
            playback.tick(now_ns, self._subscribed)
        except self._stream_errors as exc:  # damaged storage met while streaming: stop playing, keep running
            playback.finished = True
            self.bag_error = str(exc)
            self.get_logger().error(f"bag playback stopped after {playback.published} messages: {exc}")
            return
        if playback.finished and not was_finished:
            self.get_logger().info(f"end of {'scenario' if self.synthetic else 'bag'} after "
                                   f"{playback.published} samples (loop false); idle")

    def _publish_synthetic(self, due_ns: int) -> None:
        src = self.synthetic
        k = src.next_index
        src.next_index = k + 1
        i = k % src.count
        stamp = _time_msg(due_ns)
        jf, cfg, truth = self._joint_forces, self._configuration, self._truth
        jf.header.stamp = stamp
        jf.effort = _doubles(src.tau[i])
        jf.position = _doubles(src.q[i])
        cfg.header.stamp = stamp
        cfg.position = _doubles(src.psi[i])
        truth.header.stamp = stamp
        f, t = truth.wrench.force, truth.wrench.torque
        f.x, f.y, f.z, t.x, t.y, t.z = src.wrench[i]
        # the configuration of an instant first: a consumer pairing the joint forces
        # with it then finds it already there
        self.pub_configuration.publish(cfg)
        self.pub_joint_forces.publish(jf)
        self.pub_truth.publish(truth)
        markers = self.truth_markers
        if markers is not None and markers.due(self.tick_now_ns):
            markers.publish(due_ns, src.psi[i], src.wrench[i])

    def _publish_bag(self, due_ns: int) -> None:
        kind, plain = self.bag.take()
        stamp = _time_msg(due_ns) if self.bag.restamp else _time_msg(plain["stamp_ns"])
        if kind == "wrench_truth":
            msg = WrenchStamped()
            msg.header.stamp = stamp
            msg.header.frame_id = plain["frame_id"]
            f, t = msg.wrench.force, msg.wrench.torque
            f.x, f.y, f.z = (float(v) for v in plain["force"])
            t.x, t.y, t.z = (float(v) for v in plain["torque"])
            self.pub_truth.publish(msg)
            return
        msg = JointState(name=list(plain["names"]))
        msg.header.stamp = stamp
        msg.header.frame_id = plain["frame_id"]
        msg.position = _doubles(plain["position"])
        msg.velocity = _doubles(plain["velocity"])
        msg.effort = _doubles(plain["effort"])
        (self.pub_joint_forces if kind == "joint_forces" else self.pub_configuration).publish(msg)

    # ----------------------------------------------------------- diagnostics
    def _publish_diagnostics(self) -> None:
        with self._lock:
            now_ns = self.get_clock().now().nanoseconds
            playback = self.playback
            mark_ns, mark_count = self._diag_mark
            elapsed = (now_ns - mark_ns) / NS_PER_S if mark_ns else 0.0
            rate = (playback.published - mark_count) / elapsed if elapsed > 0 else 0.0
            self._diag_mark = (now_ns, playback.published)
            values = {"mode": self.params["mode"], **playback.report(rate)}
            if self.synthetic is not None:
                values["scenario"] = self.params["scenario"]
                values["loops"] = str(self.synthetic.loops)
            else:
                values["bag_path"] = self.params["bag_path"]
                values["loops"] = str(self.bag.loops)
                if self.bag_error:
                    values["bag_error"] = self.bag_error
        status = DiagnosticStatus(
            level=DiagnosticStatus.ERROR if self.bag_error else DiagnosticStatus.OK,
            name=f"{self.get_name()}: load cells", message="finished" if playback.finished else "publishing",
            hardware_id="load_cell_sim", values=[KeyValue(key=k, value=v) for k, v in values.items()])
        array_msg = DiagnosticArray(status=[status])
        array_msg.header.stamp = _time_msg(now_ns)
        self.pub_diagnostics.publish(array_msg)


def main(args=None) -> int:
    """Entry point of ``load_cell_sim``; exit code 2 for unusable parameters."""
    return run_node(LoadCellSimNode, "load_cell_sim", args,
                    (ValueError, InvalidParameterTypeException, InvalidParameterValueException))


if __name__ == "__main__":
    sys.exit(main())
