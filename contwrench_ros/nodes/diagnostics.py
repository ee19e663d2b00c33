"""Small diagnostics helpers on rclpy messages (diagnostic_updater is not used).

* :class:`RateMeter` counts events and reports the rate since the last read.
* :func:`make_status` builds a diagnostic_msgs/DiagnosticStatus from a dict.
* :func:`make_array` wraps statuses in a stamped DiagnosticArray.
* :class:`WarnThrottle` rate-limits warnings before they reach rclpy.
* :func:`estimator_level` decides OK / WARN / ERROR / STALE for the wrench
  estimator from plain numbers (pure, tested without ROS).
"""
from __future__ import annotations

import time
from typing import Mapping, Sequence

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from contwrench_ros.nodes.messages import ns_to_stamp

__all__ = ["RateMeter", "DurationStats", "WarnThrottle", "make_status", "make_array", "estimator_level", "LEVEL_NAMES"]

NS_PER_S = 1_000_000_000
LEVEL_NAMES = {DiagnosticStatus.OK: "OK", DiagnosticStatus.WARN: "WARN",
               DiagnosticStatus.ERROR: "ERROR", DiagnosticStatus.STALE: "STALE"}


class WarnThrottle:
    """At most one warning per logger every ``period`` seconds, decided before rclpy is called.

    rclpy's own ``throttle_duration_sec`` looks up the caller's frame and
    source file on every call, throttled or not (about 0.5 ms measured here,
    more than answering a sample): a node that warns on its hot path under
    overload would slow itself down further.
    """

    def __init__(self, period: float) -> None:
        self.period = period
        self._last: dict = {}

    def warn(self, logger, message: str, key: str | None = None) -> None:
        """Log ``message`` at WARN on ``logger`` unless this logger (or ``key``) warned less than a period ago."""
        now = time.monotonic()
        key = id(logger) if key is None else key
        last = self._last.get(key)
        if last is None or now - last >= self.period:
            self._last[key] = now
            logger.warn(message)


class RateMeter:
    """Event counter; :meth:`rate` is events per second since the previous call."""

    def __init__(self, now_ns: int) -> None:
        self.total = 0
        self.last_event_ns: int | None = None
        self._mark_ns = now_ns
        self._mark_total = 0

    def tick(self, now_ns: int) -> None:
        self.total += 1
        self.last_event_ns = now_ns

    def rate(self, now_ns: int) -> float:
        elapsed = (now_ns - self._mark_ns) / NS_PER_S
        count = self.total - self._mark_total
        self._mark_ns, self._mark_total = now_ns, self.total
        return count / elapsed if elapsed > 0 else 0.0

    def age(self, now_ns: int) -> float | None:
        """Seconds since the last event (None: never)."""
        return None if self.last_event_ns is None else (now_ns - self.last_event_ns) / NS_PER_S


class DurationStats:
    """Mean and maximum of durations (ns) since the previous :meth:`read`, in microseconds."""

    def __init__(self) -> None:
        self._sum = 0
        self._count = 0
        self._max = 0

    def add(self, duration_ns: int) -> None:
        self._sum += duration_ns
        self._count += 1
        if duration_ns > self._max:
            self._max = duration_ns

    def read(self) -> tuple[float | None, float | None]:
        """(mean, max) in us, None when nothing was added; then starts over."""
        if not self._count:
            return None, None
        result = (self._sum / self._count / 1e3, self._max / 1e3)
        self._sum = self._count = self._max = 0
        return result


def make_status(name: str, level: int, message: str, values: Mapping[str, object],
                hardware_id: str = "") -> DiagnosticStatus:
    """DiagnosticStatus with ``values`` as KeyValue strings (floats with 6 significant digits)."""
    pairs = []
    for key, value in values.items():
        if value is None:
            text = "none"
        elif isinstance(value, bool):
            text = str(value).lower()
        elif isinstance(value, float):
            text = f"{value:.6g}"
        else:
            text = str(value)
        pairs.append(KeyValue(key=str(key), value=text))
    return DiagnosticStatus(level=level, name=name, message=message,
                            hardware_id=hardware_id, values=pairs)


def make_array(statuses: Sequence[DiagnosticStatus], stamp_ns: int) -> DiagnosticArray:
    array = DiagnosticArray(status=list(statuses))
    array.header.stamp = ns_to_stamp(stamp_ns)
    return array


def estimator_level(*, joint_forces_age: float | None, joint_forces_timeout: float,
                    needs_configuration: bool, configuration_age: float | None,
                    configuration_timeout: float, last_chi: float | None,
                    chi_warning_threshold: float, last_rank: int | None, full_rank: int,
                    new_rejections: int) -> tuple[int, str]:
    """(level, message) of the estimator's status; the first matching rule wins.

    STALE: no joint forces within ``joint_forces_timeout``. ERROR: the
    configuration is missing or stale while joint forces arrive. WARN: chi
    above the threshold, a rank-deficient J_nx^T, or inputs rejected since
    the previous report. OK otherwise.
    """
    if joint_forces_age is None:
        return DiagnosticStatus.STALE, "no joint forces received yet"
    if joint_forces_age > joint_forces_timeout:
        return DiagnosticStatus.STALE, f"no joint forces for {joint_forces_age:.3g} s"
    if needs_configuration:
        if configuration_age is None:
            return DiagnosticStatus.ERROR, "no configuration received: no wrench published"
        if configuration_age > configuration_timeout:
            return (DiagnosticStatus.ERROR,
                    f"configuration stale ({configuration_age:.3g} s old): no wrench published")
    if last_chi is not None and last_chi > chi_warning_threshold:
        return (DiagnosticStatus.WARN,
                f"performance index chi {last_chi:.3g} above {chi_warning_threshold:g}")
    if last_rank is not None and last_rank < full_rank:
        return (DiagnosticStatus.WARN,
                f"J_nx^T rank {last_rank} < {full_rank} (singular configuration): "
                "wrench from the prior in the null space")
    if new_rejections:
        return DiagnosticStatus.WARN, f"{new_rejections} inputs rejected since last report"
    return DiagnosticStatus.OK, "estimating"
