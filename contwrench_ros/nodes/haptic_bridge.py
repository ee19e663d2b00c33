"""ROS 2 node ``haptic_bridge``: estimated wrench -> safe force feedback for a master.

Thin adapter around :class:`contwrench_ros.online.haptics.HapticBridge` (which holds
every limit and safe state). Interfaces (relative names, remap as needed):

- subscribes ``wrench`` (geometry_msgs/WrenchStamped, robot base frame) and,
  when ``use_performance_index`` is true, ``performance_index``
  (std_msgs/Float64, chi of eq. (23) of Xu & Simaan 2010);
- publishes ``haptic/feedback`` (geometry_msgs/WrenchStamped, ``frame_id``) at
  ``output_rate`` whatever the input rate (the CRTK ``servo_cf`` message of
  dVRK masters and Force Dimension drivers: remap it onto ``.../servo_cf``),
  optionally ``haptic/feedback_array`` (std_msgs/Float64MultiArray
  ``[fx, fy, fz, tx, ty, tz]``), and ``diagnostics`` at about 1 Hz;
- service ``~/enable`` (std_srvs/SetBool): the clutch.
"""

from __future__ import annotations

import math
import threading

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.qos import QoSProfile
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension
from std_srvs.srv import SetBool

from contwrench_ros.core.units import NS_PER_S
from contwrench_ros.online.bridge_parameters import SCHEMA
from contwrench_ros.online.haptics import BridgeConfig, BridgeState, HapticBridge
from contwrench_ros.nodes.diagnostics import RateMeter, WarnThrottle, make_array, make_status
from contwrench_ros.nodes.polling import InputReader, LoopThread, sensor_data_qos
from contwrench_ros.nodes.runner import declare_schema, exit_with, run_node
from contwrench_ros.nodes.messages import stamp_to_ns, wrench_from_msg, wrench_to_msg

INPUT_QUEUE_DEPTH = 100  # wrench / performance_index samples kept between two output ticks


class HapticBridgeNode(Node):
    """Runs a HapticBridge on the node's clock and talks to the ROS graph."""

    schema = SCHEMA  # every parameter (contwrench_ros.online.bridge_parameters)

    def __init__(self) -> None:
        super().__init__('haptic_bridge')
        self._warnings = WarnThrottle(1.0)  # rejected inputs: one warning per kind a second
        p = declare_schema(self, SCHEMA)
        config = BridgeConfig(
            force_scale=p['force_scale'], torque_scale=p['torque_scale'],
            max_force=p['max_force'], max_torque=p['max_torque'],
            rate_limit_force=p['rate_limit_force'], rate_limit_torque=p['rate_limit_torque'],
            deadband_force=p['deadband_force'], deadband_torque=p['deadband_torque'],
            filter_cutoff=p['filter_cutoff'], input_timeout=p['input_timeout'],
            chi_threshold=p['chi_threshold'],
            force_std_threshold=p['force_std_threshold'], force_std_fade=p['force_std_fade'],
            use_performance_index=p['use_performance_index'],
            rotation=tuple(p['rotation']), start_enabled=p['start_enabled'])
        self.bridge = HapticBridge(config)
        self.frame_id: str = p['frame_id']
        self.publish_array: bool = p['publish_array']
        # Times handed to the bridge are seconds since this origin, so that
        # float64 keeps sub-nanosecond resolution (epoch seconds would not).
        self._origin_ns = self.get_clock().now().nanoseconds
        self._last_output_ns = self._origin_ns
        self._outputs = RateMeter(self._origin_ns)
        self._max_tick_gap_ns = 0
        self._last_verdict = 'none'

        self.feedback_pub = self.create_publisher(
            WrenchStamped, 'haptic/feedback', QoSProfile(depth=10))
        self.array_pub = (self.create_publisher(
            Float64MultiArray, 'haptic/feedback_array', QoSProfile(depth=10))
            if self.publish_array else None)
        self.diagnostics_pub = self.create_publisher(
            DiagnosticArray, 'diagnostics', QoSProfile(depth=10))
        # Inputs polled and output published by a loop thread at output_rate, not by
        # executor callbacks and a timer (see nodes/polling.py).
        self._lock = threading.RLock()
        self._input = InputReader(self)
        # serialized: of a backlog only the newest message is deserialized
        self._wrench_sub = self._input.subscribe(WrenchStamped, 'wrench', sensor_data_qos(INPUT_QUEUE_DEPTH),
                                                 raw=True)
        self._chi_sub = (self._input.subscribe(Float64, 'performance_index', sensor_data_qos(INPUT_QUEUE_DEPTH),
                                               raw=True)
                         if config.use_performance_index else None)
        # the uncertainty gate (issue 15) reads the estimator's wrench_stddev only when it is on
        self._std_sub = (self._input.subscribe(WrenchStamped, 'wrench_stddev', sensor_data_qos(INPUT_QUEUE_DEPTH),
                                               raw=True)
                         if config.force_std_threshold > 0.0 else None)
        self.superseded_wrenches = 0  # taken in the same output period as a newer one: not used
        self.superseded_chis = 0
        self._period_ns = int(round(NS_PER_S / p['output_rate']))
        self._next_tick_ns = self._now_ns()
        self.create_service(SetBool, '~/enable', self._on_enable)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.create_timer(p['diagnostics_period'], self._publish_diagnostics)
        self._loop = LoopThread(self._loop_step, 'haptic_bridge_output',
                                on_error=self._on_loop_error, context=self.context)
        self._loop.start()
        self.get_logger().info(
            f"haptic bridge at {p['output_rate']:g} Hz, clutch "
            f"{'enabled' if self.bridge.enabled else 'disabled (call ~/enable)'}, "
            f"max_force {config.max_force:g} N, max_torque {config.max_torque:g} N m")

    # ------------------------------------------------------------- callbacks
    def _seconds(self, nanoseconds: int) -> float:
        return (nanoseconds - self._origin_ns) / NS_PER_S

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _loop_step(self) -> float:
        """Take the queued inputs, publish one output when it is due; the pause until the next."""
        now_ns = self._now_ns()
        if now_ns < self._next_tick_ns:
            return (self._next_tick_ns - now_ns) / NS_PER_S
        # Everything queued is taken, only the newest of each input is used: the bridge acts
        # on its newest input (issue 19); the older ones are counted as superseded.
        chis = [] if self._chi_sub is None else InputReader.take_all(self._chi_sub)
        wrenches = InputReader.take_all(self._wrench_sub)
        stds = [] if self._std_sub is None else InputReader.take_all(self._std_sub)
        with self._lock:
            if stds:  # the newest only, before its wrench
                self._on_stddev(deserialize_message(stds[-1], WrenchStamped))
            if chis:
                self.superseded_chis += len(chis) - 1
                self._on_chi(deserialize_message(chis[-1], Float64))
            if wrenches:
                self.superseded_wrenches += len(wrenches) - 1
                self._on_wrench(deserialize_message(wrenches[-1], WrenchStamped))
            self._on_tick()
        self._next_tick_ns += self._period_ns
        if self._next_tick_ns < now_ns:  # late (a stall): keep the rate, do not catch up
            self._next_tick_ns = now_ns + self._period_ns
        return max(0.0, (self._next_tick_ns - self._now_ns()) / NS_PER_S)

    def _on_loop_error(self, exc: BaseException) -> None:
        self.get_logger().error(f'output loop: {type(exc).__name__}: {exc}',
                                throttle_duration_sec=1.0)

    def destroy_node(self) -> None:
        self._loop.stop()
        self._input.destroy()
        super().destroy_node()

    def _on_wrench(self, msg: WrenchStamped) -> None:
        now_ns = self._now_ns()
        stamp_ns = stamp_to_ns(msg.header.stamp)
        if stamp_ns == 0:  # unstamped publisher: use the arrival time
            stamp_ns = now_ns
        wrench = wrench_from_msg(msg)
        verdict = self.bridge.update_input(
            self._seconds(stamp_ns), wrench[:3], wrench[3:], now=self._seconds(now_ns))
        self._last_verdict = verdict.reason
        if not verdict.accepted:
            self._warnings.warn(self.get_logger(), f'rejected wrench sample: {verdict.reason}',
                                'wrench')

    def _on_stddev(self, msg: WrenchStamped) -> None:
        stamp_ns = stamp_to_ns(msg.header.stamp) or self._now_ns()
        verdict = self.bridge.update_stddev(self._seconds(stamp_ns), wrench_from_msg(msg)[:3])
        if not verdict.accepted:
            self._warnings.warn(self.get_logger(), f'rejected wrench_stddev: {verdict.reason}',
                                'wrench_stddev')

    def _on_chi(self, msg: Float64) -> None:
        verdict = self.bridge.update_chi(self._seconds(self._now_ns()), msg.data)
        if not verdict.accepted:
            self._warnings.warn(self.get_logger(), f'rejected performance_index {msg.data!r}',
                                'performance_index')

    def _on_enable(self, request: SetBool.Request, response: SetBool.Response
                   ) -> SetBool.Response:
        with self._lock:
            self.bridge.set_enabled(request.data)
        response.success = True
        response.message = ('enabled: output ramps in' if request.data
                            else 'disabled: output ramps to zero')
        self.get_logger().info(f'clutch {response.message}')
        return response

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        scales = {}
        for parameter in parameters:
            if parameter.name in SCHEMA.live:
                value = parameter.value
                if not isinstance(value, float) or not math.isfinite(value) or value < 0.0:
                    return SetParametersResult(
                        successful=False,
                        reason=f'{parameter.name} must be a finite number >= 0')
                scales[parameter.name] = value
        if scales:
            with self._lock:
                self.bridge.set_scales(**scales)
        return SetParametersResult(successful=True)

    def _on_tick(self) -> None:
        now_ns = self._now_ns()
        force, torque, _state = self.bridge.step(self._seconds(now_ns))
        values = [float(v) for v in (*force, *torque)]
        if not all(math.isfinite(v) for v in values):  # cannot happen; never publish NaN
            values = [0.0] * 6
        self.feedback_pub.publish(wrench_to_msg(values, now_ns, self.frame_id))
        if self.array_pub is not None:
            array = Float64MultiArray(data=values)
            array.layout.dim = [MultiArrayDimension(label='fx_fy_fz_tx_ty_tz', size=6,
                                                    stride=6)]
            self.array_pub.publish(array)
        self._outputs.tick(now_ns)
        self._max_tick_gap_ns = max(self._max_tick_gap_ns, now_ns - self._last_output_ns)
        self._last_output_ns = now_ns

    def _publish_diagnostics(self) -> None:
        with self._lock:
            self._publish_diagnostics_locked()

    def _publish_diagnostics_locked(self) -> None:
        now_ns = self._now_ns()
        status = bridge_status(self.get_fully_qualified_name(), self.bridge,
                               self._seconds(now_ns), {
                                   'outputs_published': self._outputs.total,
                                   'output_rate_hz': self._outputs.rate(now_ns),
                                   'max_output_gap_ms': self._max_tick_gap_ns / 1e6,
                                   'superseded_wrenches': self.superseded_wrenches,
                                   'superseded_chis': self.superseded_chis})
        self._max_tick_gap_ns = 0
        self.diagnostics_pub.publish(make_array([status], now_ns))


def bridge_status(node_name: str, bridge: HapticBridge, now: float,
                  extra: dict[str, object]) -> DiagnosticStatus:
    """Status of the bridge: state, input age, chi, rejections by reason, output norms."""
    state = bridge.state
    if state in (BridgeState.ACTIVE, BridgeState.DISABLED):
        level, message = DiagnosticStatus.OK, state.value
    elif state is BridgeState.INVALID_INPUT:
        level, message = DiagnosticStatus.ERROR, f'safe state: {state.value}'
    else:
        level, message = DiagnosticStatus.WARN, f'safe state: {state.value}'
    force, torque = bridge.output
    values: dict[str, object] = {
        'state': state.value,
        'enabled': bridge.enabled,
        'input_age_s': bridge.input_age(now),
        'chi': bridge.chi,
        'accepted_inputs': bridge.accepted_count,
        'clock_jumps': bridge.clock_jumps,
        'force_norm_N': math.sqrt(sum(v * v for v in force)),
        'torque_norm_Nm': math.sqrt(sum(v * v for v in torque)),
        **{f'rejected_{reason}': n for reason, n in bridge.rejection_counts.items()},
        **extra,
    }
    return make_status(f'{node_name}: haptic bridge', level, message, values,
                       hardware_id='haptic_master')


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run contwrench_ros haptic_bridge``."""
    # A bad configuration must not start a bridge: say what is wrong and stop (exit code 2).
    exit_with(run_node(HapticBridgeNode, 'haptic_bridge', args))


if __name__ == '__main__':
    main()
