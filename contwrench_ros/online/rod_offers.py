"""When the estimator hands the rod worker a sample (issue 25): on a grid of 1 / rod_rate, and early
where the continuation is not trusted.

The worker answers one sample at a time.  Offers fall on a grid of
``1 / rod_rate`` s (a late answer does not push the later offers back);
when the last sample was served beyond the trusted radius
(:class:`~contwrench_ros.online.rod_continuation.StateContinuation`,
``extrapolated``) the newest sample is offered at once, off the grid and
without moving it, so the rod is asked where the continuation's error is not
known to be small (docs/wrench_estimator.md, *Offers off the grid*).
No rclpy, no clock of its own: times are the caller's (ns).
"""
from __future__ import annotations

__all__ = ["OfferSchedule"]


class OfferSchedule:
    """The offer rule of one stream; counts ``offered`` and ``offered_early``."""

    def __init__(self, period_ns: int) -> None:
        if period_ns <= 0:
            raise ValueError(f"period_ns: must be > 0, got {period_ns}")
        self.period_ns = int(period_ns)
        self.next_ns: int | None = None
        self.offered = 0
        self.offered_early = 0
        self.last_served = ""

    def on_grid(self, now: int) -> bool:
        """Whether ``now`` is at or past the next grid point (the first offer always is)."""
        return self.next_ns is None or now >= self.next_ns

    def due(self, now: int) -> bool:
        """Whether a sample at ``now`` is to be offered (the worker may still be busy and refuse it)."""
        return self.on_grid(now) or self.last_served == "extrapolated"

    def taken(self, now: int) -> None:
        """The worker took the sample offered at ``now``: the grid moves on only for a grid offer."""
        if self.on_grid(now):
            due = now if self.next_ns is None else self.next_ns
            self.next_ns = max(due + self.period_ns, now)
        else:
            self.offered_early += 1
        self.offered += 1

    def served(self, how: str) -> None:
        """How the last sample's correction was served (``state``, ``extrapolated``, ``time``, ...)."""
        self.last_served = how
