"""When the estimator hands the rod worker a sample (issue 25): on a grid of 1 / rod_rate, and early
where the continuation is not trusted.

The worker answers one sample at a time.  Offers fall on a grid of
``1 / rod_rate`` s (a late answer does not push the later offers back);
when the last sample was past :data:`OFFER_REACH` of the trusted radius
(:class:`~contwrench_ros.online.rod_continuation.StateContinuation`'s
``reach``; beyond the whole radius it is served ``extrapolated``) the newest
sample is offered at once, off the grid and without moving it, so the rod
is asked before the continuation leaves the region where its error is known
to be small: the answer comes a solve later, and the state moves on
meanwhile (docs/wrench_estimator.md, *Offers off the grid*).
No rclpy, no clock of its own: times are the caller's (ns).
"""
from __future__ import annotations

__all__ = ["OfferSchedule", "OFFER_REACH"]

#: A sample served this far into the trusted radius (|x - x0| / r) or further brings the next offer forward
#: (on the rod-made sweep it cut the 100 Hz p99 against the whole radius: docs/performance.md, issue 25).
OFFER_REACH = 0.5


class OfferSchedule:
    """The offer rule of one stream; counts ``offered`` and ``offered_early``."""

    def __init__(self, period_ns: int) -> None:
        if period_ns <= 0:
            raise ValueError(f"period_ns: must be > 0, got {period_ns}")
        self.period_ns = int(period_ns)
        self.next_ns: int | None = None
        self.offered = 0
        self.offered_early = 0
        self.last_reach = 0.0

    def on_grid(self, now: int) -> bool:
        """Whether ``now`` is at or past the next grid point (the first offer always is)."""
        return self.next_ns is None or now >= self.next_ns

    def due(self, now: int) -> bool:
        """Whether a sample at ``now`` is to be offered (the worker may still be busy and refuse it)."""
        return self.on_grid(now) or self.last_reach >= OFFER_REACH

    def taken(self, now: int) -> None:
        """The worker took the sample offered at ``now``: the grid moves on only for a grid offer."""
        if self.on_grid(now):
            due = now if self.next_ns is None else self.next_ns
            self.next_ns = max(due + self.period_ns, now)
        else:
            self.offered_early += 1
        self.offered += 1

    def served(self, reach: float) -> None:
        """How far into the trusted radius the last sample's correction was (``StateContinuation.reach``,
        |x - x0| / r: beyond 1 it was served ``extrapolated``; 0 when served in time or not at all)."""
        self.last_reach = float(reach)
