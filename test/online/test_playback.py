"""load_cell_sim's schedule without DDS: due items, late drops, stalls, clock jumps, the end, bag streaming."""
from __future__ import annotations

from pathlib import Path

import pytest

from contwrench_ros.online.playback import MAX_BURST, BagStream, ParameterError, Playback, SyntheticScenario
from contwrench_ros.online.simulator_parameters import SCHEMA

MS = 1_000_000
BAGS = Path(__file__).resolve().parents[2] / "bags"


class Items:
    """A source of ``count`` items, one every millisecond."""

    def __init__(self, count: int):
        self.count, self.next = count, 0

    def peek(self, loop):
        return None if self.next >= self.count and not loop else self.next * MS

    def drop(self):
        self.next += 1


def _playback(count=10, loop=False, max_lag_ns=0):
    src, sent = Items(count), []

    def publish(due):
        sent.append((src.next, due))
        src.next += 1

    return Playback(src, publish, loop, max_lag_ns), src, sent


def test_publishes_what_is_due_then_finishes():
    pb, _, sent = _playback(count=5)
    assert pb.tick(100 * MS)  # starts: item 0 due now
    pb.tick(102 * MS)
    assert [k for k, _ in sent] == [0, 1, 2] and [d for _, d in sent] == [100 * MS, 101 * MS, 102 * MS]
    pb.tick(200 * MS)
    assert pb.finished and pb.published == 5


def test_late_items_are_dropped_and_counted_not_burst():
    pb, _, sent = _playback(count=100, max_lag_ns=5 * MS)
    pb.tick(100 * MS)
    pb.tick(150 * MS)  # 50 ms late: items due before 145 ms are dropped
    assert pb.late_dropped == 44 and [k for k, _ in sent][-6:] == [45, 46, 47, 48, 49, 50]


def test_a_stall_restarts_the_schedule_and_a_clock_jump_starts_it_again():
    pb, _, sent = _playback(count=10**6, loop=True)
    pb.tick(100 * MS)
    pb.tick(100 * MS + 3_000 * MS)  # 3 s stalled: restart, no flood
    assert pb.schedule_restarts == 1 and len(sent) == 2
    pb.tick(50 * MS)
    assert pb.clock_jumps == 1
    assert not _playback()[0].tick(0)  # use_sim_time before /clock: nothing


def test_a_burst_is_bounded_and_waits_for_subscribers():
    pb, _, sent = _playback(count=10**6, loop=True)
    assert not pb.tick(10 * MS, ready=lambda: False) and not sent
    pb.tick(10 * MS)
    pb.tick(10 * MS + 900 * MS)  # 900 items due: one burst of at most MAX_BURST
    assert len(sent) == min(901, MAX_BURST + 1)


def test_synthetic_scenario_offsets_and_errors():
    p = dict(SCHEMA.defaults, scenario="fixed", rate=250.0, duration=0.2)
    sim = SyntheticScenario(p)
    assert sim.count == 50 and sim.offset_ns(1) == 4 * MS and sim.peek(False) == 0
    sim.next_index = sim.count
    assert sim.peek(False) is None and sim.peek(True) == 200 * MS and sim.loops == 1
    with pytest.raises(ValueError, match="model: unknown model 'nosuch'"):
        SyntheticScenario(dict(p, model="nosuch"))
    with pytest.raises(ParameterError, match="tool_offset"):
        SyntheticScenario(dict(p, tool_offset=[0.0, 1.0]))


def test_bag_stream_plays_a_sample_bag_in_log_order():
    bag = next(path for path in sorted(BAGS.iterdir()) if (path / "metadata.yaml").exists())
    stream = BagStream(dict(SCHEMA.defaults, bag_path=str(bag)))
    offsets = []
    for _ in range(20):
        offsets.append(stream.peek(False))
        kind, plain = stream.take()
        assert kind in BagStream.TOPICS and "stamp_ns" in plain
    assert offsets[0] == 0 and offsets == sorted(offsets)
    with pytest.raises(ParameterError, match="bag_path: must name"):
        BagStream(dict(SCHEMA.defaults))
