"""Which queued samples an online estimator answers under overload (issue 19).

A pass of a node's input loop takes everything queued. Each sample has an
*origin* (wall-clock ns: its reception, or its header stamp when that is
older and on the node's clock) and must be published before it is
``max_age`` old. This module decides, before any work is spent, which of
the queued samples are still worth answering:

1. ``backlog``: already older than ``max_age`` when taken;
2. ``behind``: the oldest of the rest, as long as answering them in order
   (one sample every ``cost`` ns) would publish some sample after its
   deadline, or as long as the pass would take longer than its time budget
   (what arrives meanwhile must still be current at the next pass).

The budget (:class:`OverloadMonitor`) is half of ``max_age`` while the
input loop keeps up, so that the backlog after a stall (a descheduled
process, a garbage collection, a slow disk) is answered in one batch and
nothing is lost at rates the node sustains. When the loop has not once
found its input empty for 100 ms, the input arrives faster than it is
answered (a sustained overload, not a stall): passes are then cut to a few
milliseconds, so that they answer the newest samples and what is published
is a few milliseconds old rather than anywhere up to ``max_age``. The first
empty queue ends the overload.

No ROS here: the node (:mod:`contwrench_ros.nodes.wrench_estimator`) counts
and reports what this returns.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

COST_SMOOTHING = 0.2  # weight of the newest pass in the running cost per answered sample
SPARE_BUDGET = 0.5  # share of max_age one pass may spend while the thread has time to spare
OVERLOAD_BUDGET_NS = 3_000_000  # what one pass may spend under a sustained overload [ns]
OVERLOAD_AFTER_NS = 100_000_000  # busy this long without an empty queue: overloaded [ns]


@dataclass(frozen=True)
class Selection:
    """Indices into the queued samples: ``kept`` are answered, the rest skipped by reason."""

    kept: tuple[int, ...]
    backlog: int
    behind: int


def select_current(origins: Sequence[int], now: int, max_age: int, cost: "SampleCost",
                   budget: float) -> Selection:
    """The queued samples (``origins``, wall ns, oldest first) still worth answering at ``now``.

    ``max_age`` <= 0 means no bound: everything is kept. ``cost`` predicts
    the time to answer n samples in one pass, ``budget`` is the time one pass
    may spend answering [ns] (see :class:`SampleCost`, :class:`OverloadMonitor`).
    """
    if len(origins) == 1 and max_age > 0:  # the usual pass at rates the loop keeps up with
        return _ONE_KEPT if now - origins[0] <= max_age else _ONE_BACKLOG
    everything = tuple(range(len(origins)))
    if max_age <= 0 or not origins:
        return Selection(everything, 0, 0)
    fresh = [i for i in everything if now - origins[i] <= max_age]
    backlog = len(origins) - len(fresh)
    if not fresh:
        return Selection((), backlog, 0)
    per_sample = cost.per_sample(len(fresh))
    most = max(1, int(budget // per_sample))
    if most < len(fresh):  # fewer samples: perhaps no longer a batch, dearer each
        per_sample = cost.per_sample(most)
        most = max(1, int(budget // per_sample))
    first = max(0, len(fresh) - most)
    # predicted age at publication of fresh[k] when fresh[first:] are answered in order:
    # now - origin_k + (k - first + 1) per_sample; the latest of them, for each first, from
    # one suffix maximum of (now - origin_k + k per_sample)
    latest = [0.0] * len(fresh)
    running = float("-inf")
    for k in range(len(fresh) - 1, -1, -1):
        running = max(running, now - origins[fresh[k]] + k * per_sample)
        latest[k] = running
    while first < len(fresh) - 1 and latest[first] + (1 - first) * per_sample > max_age:
        first += 1
    return Selection(tuple(fresh[first:]), backlog, first)


_ONE_KEPT, _ONE_BACKLOG = Selection((0,), 0, 0), Selection((), 1, 0)  # one sample queued: nothing to weigh


class SampleCost:
    """Running estimates of the work of answering one sample [ns], singly and in a batch.

    A pass of ``batch_min`` samples or more is estimated in one vectorized
    call, which costs far less per sample (docs/performance.md has the
    figures); each path has its own estimate, from the passes' CPU time. The
    input thread's CPU time (not wall time) is used, so that a pass
    descheduled once does not raise the cost (the age checks see that
    lateness already).
    """

    def __init__(self, batch_min: int, single_ns: float = 300_000.0,
                 batched_ns: float = 100_000.0, smoothing: float = COST_SMOOTHING) -> None:
        self.batch_min = batch_min
        self.single_ns = float(single_ns)
        self.batched_ns = float(batched_ns)
        self.smoothing = smoothing

    def per_sample(self, n: int) -> float:
        """Predicted time [ns] per sample of a pass answering ``n`` samples (at least 1 ns)."""
        return max(1.0, self.batched_ns if n >= self.batch_min else self.single_ns)

    def add(self, cpu_ns: int, samples: int) -> None:
        """Fold in one pass that answered ``samples`` samples in ``cpu_ns`` of thread CPU time."""
        if samples <= 0:
            return
        step = (cpu_ns / samples - self.per_sample(samples)) * self.smoothing
        if samples >= self.batch_min:
            self.batched_ns += step
        else:
            self.single_ns += step


class OverloadMonitor:
    """Whether the input loop is overloaded: it has not found its input empty for a while.

    After a stall the loop works its backlog off and soon finds nothing
    queued; under a sustained overload it never does. :meth:`add` is called
    after every pass; :meth:`budget` is the time the next pass may spend
    answering.
    """

    def __init__(self, after_ns: int = OVERLOAD_AFTER_NS) -> None:
        self.after_ns = after_ns
        self.overloaded = False
        self.overloads = 0  # times an overload began
        self._last_idle: int | None = None

    def add(self, had_samples: bool, now: int) -> None:
        """Fold in one pass at ``now`` [ns] that found samples queued or (``had_samples`` false) none."""
        if not had_samples or self._last_idle is None:
            self._last_idle = now
            self.overloaded = False
        elif not self.overloaded and now - self._last_idle > self.after_ns:
            self.overloaded = True
            self.overloads += 1

    def budget(self, max_age: int) -> float:
        """The time [ns] one pass may spend answering, under a bound ``max_age`` [ns]."""
        spare = max_age * SPARE_BUDGET
        return min(spare, OVERLOAD_BUDGET_NS) if self.overloaded else spare
