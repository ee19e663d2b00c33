"""Which queued samples the estimator answers (contwrench_ros.online.staying_current, issue 19)."""
from __future__ import annotations

from contwrench_ros.online.staying_current import (OVERLOAD_AFTER_NS, OVERLOAD_BUDGET_NS, OverloadMonitor,
                                            SampleCost, select_current)

MS = 1_000_000
MAX_AGE = 20 * MS


def _queue(n: int, period: float, newest_age: float, now: int = 10_000 * MS) -> list[int]:
    """Origins of n samples ``period`` ns apart, the newest ``newest_age`` ns old at ``now``."""
    return [int(now - newest_age - (n - 1 - k) * period) for k in range(n)]


def test_no_bound_keeps_everything() -> None:
    origins = _queue(50, 1 * MS, 0)
    chosen = select_current(origins, 10_000 * MS, 0, SampleCost(12), MAX_AGE / 2)
    assert chosen.kept == tuple(range(50)) and chosen.backlog == chosen.behind == 0


def test_one_queued_sample_is_answered_unless_already_too_old() -> None:
    """A lone sample is answered however dear a sample is (nothing newer would be instead); one already
    older than the bound is backlog. Same as the rule for several: the oldest kept is never 'behind'."""
    now, dear = 10_000 * MS, SampleCost(12, 50 * MS, 50 * MS)
    for age, kept, backlog in ((0, (0,), 0), (MAX_AGE, (0,), 0), (MAX_AGE + 1, (), 1)):
        chosen = select_current([now - age], now, MAX_AGE, dear, 1.0)
        assert (chosen.kept, chosen.backlog, chosen.behind) == (kept, backlog, 0)
        two = select_current([now - age - MAX_AGE - 1, now - age], now, MAX_AGE, dear, 1.0)  # general path
        assert (two.kept, two.backlog, two.behind) == (tuple(k + 1 for k in kept), backlog + 1, 0)


def test_backlog_after_a_stall_is_answered_whole() -> None:
    """15 ms stalled at 1 kHz, 300 us a sample: everything is still publishable in time."""
    origins = _queue(15, 1 * MS, 0.2 * MS)
    chosen = select_current(origins, 10_000 * MS, MAX_AGE, SampleCost(12, 300_000, 80_000), MAX_AGE / 2)
    assert chosen.kept == tuple(range(15))
    assert chosen.backlog == chosen.behind == 0


def test_samples_older_than_the_bound_are_backlog() -> None:
    origins = _queue(30, 1 * MS, 0)  # the oldest 29 ms old
    chosen = select_current(origins, 10_000 * MS, MAX_AGE, SampleCost(12, 100_000, 50_000), MAX_AGE / 2)
    assert chosen.backlog == 9  # 29..21 ms old
    assert chosen.behind == 1  # exactly 20 ms old: it would leave 20.1 ms old
    assert chosen.kept == tuple(range(10, 30))


def test_overload_answers_the_newest_within_the_budget() -> None:
    """At 4 kHz with 500 us a sample (single path), a pass of 2 ms answers the newest 4."""
    origins = _queue(40, 0.25 * MS, 0)
    cost = SampleCost(100, 500_000, 500_000)  # never batched here
    chosen = select_current(origins, 10_000 * MS, MAX_AGE, cost, 2 * MS)
    assert chosen.kept == (36, 37, 38, 39)
    assert chosen.behind == 36 and chosen.backlog == 0


def test_oldest_dropped_until_every_kept_sample_meets_its_deadline() -> None:
    """Answered in order at 3 ms each, the newest of 15, 14, 13, 12 ms would leave 24 ms old."""
    origins = _queue(4, 1 * MS, 12 * MS)  # 15, 14, 13, 12 ms old
    chosen = select_current(origins, 10_000 * MS, MAX_AGE, SampleCost(12, 3 * MS, 3 * MS), 1e12)
    # from index 0 the newest leaves 12 + 12 = 24 ms old, from 1: 12 + 9 = 21, from 2: 13 + 3, 12 + 6
    assert chosen.behind == 2
    assert chosen.kept == (2, 3)


def test_batch_cost_is_used_for_a_batch() -> None:
    """60 queued: batched at 80 us they fit a 10 ms pass; at the single cost they would not."""
    origins = _queue(60, 0.25 * MS, 0)
    cost = SampleCost(12, 400_000, 80_000)
    chosen = select_current(origins, 10_000 * MS, MAX_AGE, cost, 10 * MS)
    assert chosen.kept == tuple(range(60))
    assert cost.per_sample(60) == 80_000 and cost.per_sample(3) == 400_000


def test_sample_cost_learns_each_path_separately() -> None:
    cost = SampleCost(12, 300_000, 100_000, smoothing=0.5)
    cost.add(2 * 200_000, 2)  # single passes at 200 us
    assert cost.single_ns == 250_000 and cost.batched_ns == 100_000
    cost.add(20 * 60_000, 20)  # a batch at 60 us
    assert cost.batched_ns == 80_000 and cost.single_ns == 250_000
    cost.add(0, 0)
    assert cost.single_ns == 250_000


def test_overload_needs_a_busy_loop_and_ends_at_the_first_empty_queue() -> None:
    monitor = OverloadMonitor()
    t = 0
    monitor.add(False, t)
    # a stall's backlog, worked off within 40 ms: not an overload
    for t in range(1 * MS, 40 * MS, MS):
        monitor.add(True, t)
    monitor.add(False, t + MS)
    assert not monitor.overloaded and monitor.budget(MAX_AGE) == MAX_AGE / 2
    start = t + 2 * MS
    for t in range(start, start + OVERLOAD_AFTER_NS + 5 * MS, MS):
        monitor.add(True, t)
    assert monitor.overloaded and monitor.overloads == 1
    assert monitor.budget(MAX_AGE) == min(MAX_AGE / 2, OVERLOAD_BUDGET_NS)
    monitor.add(False, t + MS)
    assert not monitor.overloaded and monitor.budget(MAX_AGE) == MAX_AGE / 2
