"""Counters of the online loops: event rates, duration statistics, throttled warnings (no rclpy)."""
from __future__ import annotations

import time

from contwrench_ros.core.units import NS_PER_S

__all__ = ["RateMeter", "DurationStats", "WarnThrottle"]


class WarnThrottle:
    """At most one warning per logger every ``period`` seconds, decided before rclpy is called.

    rclpy's own ``throttle_duration_sec`` looks up the caller's frame and
    source file on every call, throttled or not (more than answering a
    sample, docs/performance.md): a node that warns on its hot path under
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
