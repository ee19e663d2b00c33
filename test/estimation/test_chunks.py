"""The chunks of a long recording (estimation/chunks.py): cover every row once, balance short recordings."""
from __future__ import annotations

import pytest

from contwrench_ros.core.robot import load_preset
from contwrench_ros.estimation.chunks import (CC_CHUNK, ROD_CHUNK, ROD_CHUNK_MIN, ROD_OVERLAP, TASKS_PER_WORKER,
                                              chunk_plan, rod_chunk_size, time_chunks)


@pytest.mark.parametrize("count,size,overlap", [(0, 5, 2), (1, 5, 2), (10, 3, 0), (1000, 63, 8), (64, 64, 8)])
def test_time_chunks_keep_every_row_once_and_start_overlap_rows_early(count, size, overlap):
    plan = time_chunks(count, size, overlap)
    kept = [r for a, b, _ in plan for r in range(a, b)]
    assert kept == list(range(count))
    for a, b, head in plan:
        assert 0 < b - a <= size and head == min(overlap, a)


@pytest.mark.parametrize("count", [0, 1, 47, 1000, 10_000, 1_800_000])
@pytest.mark.parametrize("workers", [1, 2, 7])
def test_rod_chunk_size_gives_each_worker_several_tasks_within_its_bounds(count, workers):
    size = rod_chunk_size(count, workers)
    assert ROD_CHUNK_MIN <= size <= ROD_CHUNK
    tasks = -(-count // size)
    if ROD_CHUNK_MIN < size < ROD_CHUNK:  # neither bound binds: the recording is cut into that many tasks
        assert tasks == TASKS_PER_WORKER * workers or tasks == TASKS_PER_WORKER * workers - 1
    if size == ROD_CHUNK:  # a long recording: chunks as large as allowed, more than enough of them
        assert tasks >= TASKS_PER_WORKER * workers - 1


def test_chunk_plan_per_model_and_an_explicit_size_wins():
    robot = load_preset()
    assert chunk_plan(robot, 300_000) == time_chunks(300_000, CC_CHUNK, 0)
    rod = robot.replace(model="cosserat")
    assert chunk_plan(rod, 1000, workers=2) == time_chunks(1000, rod_chunk_size(1000, 2), ROD_OVERLAP)
    assert chunk_plan(rod, 1000, 250, workers=2) == time_chunks(1000, 250, ROD_OVERLAP)


def test_bad_counts_are_refused_with_their_names():
    with pytest.raises(ValueError, match="workers"):
        rod_chunk_size(10, 0)
    with pytest.raises(ValueError, match="size"):
        time_chunks(10, 0)


def test_longest_first_starts_the_costliest_chunks_first_ties_in_time_order():
    from contwrench_ros.estimation.chunks import longest_first

    assert longest_first([0.1, 0.9, 0.1, 0.5]) == [1, 3, 0, 2]
    assert longest_first([]) == []
    assert sorted(longest_first([3.0, 1.0, 2.0, 2.0])) == [0, 1, 2, 3]


def test_probe_cost_is_the_time_of_one_cold_estimate(monkeypatch):
    import numpy as np

    # probe_cost runs in a child and sets CONTWRENCH_WORKERS=1 there; here the test's environment is restored
    monkeypatch.setenv("CONTWRENCH_WORKERS", "1")

    from contwrench_ros.estimation.chunks import probe_cost
    from contwrench_ros.models.constant_curvature.statics import joint_forces_for_wrench

    robot = load_preset()
    psi = np.array([[1.2, 0.3, 1.3, -0.2, 1.1, 0.5]])
    tau = joint_forces_for_wrench(robot, psi, np.zeros(6))
    cost = probe_cost(robot, psi, tau, {"prior": "min_norm"})
    assert 0.0 < cost < float("inf")
