"""A long recording's estimate in chunks along time, each chunk a task of its own.

``contwrench process DIR`` (:mod:`contwrench_ros.commands.archive`) cuts the
rows of a recording into contiguous chunks (:func:`time_chunks`) and runs
:func:`estimate_chunk` on each in a child process or on a Dask worker; the
pieces are put back in order by :func:`concatenate`.

Constant curvature: every row is independent (16)/(17), so the pieces equal
one call over all rows bit for bit.  The rod (``cosserat``) is solved along
a stream, each sample warm-started from the one before it: a chunk starts
``overlap`` rows early, solves those rows as the head of its own stream and
drops them, so its first kept sample is warm as in one serial pass.  The
rod's solutions are those of its shooting solver, which converges to the
same root from a warm or a cold start: pieces and one pass agree within the
solver's tolerance (docs/cli.md, *Many recordings*, gives the bound that
``test/commands/test_archive.py`` checks), not bit for bit.
"""
from __future__ import annotations

import dataclasses
import os
from typing import Sequence

import numpy as np

from contwrench_ros.core.robot import Robot

__all__ = ["ROD_CHUNK", "ROD_CHUNK_MIN", "TASKS_PER_WORKER", "CC_CHUNK", "ROD_OVERLAP", "time_chunks",
           "rod_chunk_size", "chunk_plan", "estimate_chunk", "probe_cost", "longest_first", "concatenate"]

ROD_CHUNK = 1024  # most samples of the rod per task: seconds of one core (docs/performance.md)
ROD_CHUNK_MIN = 48  # fewest: a chunk solves ROD_OVERLAP rows more than it keeps
TASKS_PER_WORKER = 8  # rod tasks per worker a short recording is cut into (the load balance, below)
ROD_OVERLAP = 8  # rows a rod chunk solves before its own, to start warm
CC_CHUNK = 1 << 17  # samples of constant curvature per task (a tenth of a second)


def time_chunks(count: int, size: int, overlap: int = 0) -> list[tuple[int, int, int]]:
    """Contiguous chunks ``(start, stop, head)`` of ``count`` rows: rows ``start-head .. stop`` solved.

    Chunks hold ``size`` rows (the last one the rest); ``head`` is
    ``min(overlap, start)``, the rows before ``start`` a chunk solves and drops.
    """
    if size < 1 or overlap < 0:
        raise ValueError(f"time_chunks: size >= 1 and overlap >= 0, got {size} and {overlap}")
    return [(a, min(a + size, count), min(overlap, a)) for a in range(0, count, size)]


def rod_chunk_size(count: int, workers: int = 1) -> int:
    """Rod samples per task for ``count`` rows on ``workers``: TASKS_PER_WORKER tasks each, within
    [ROD_CHUNK_MIN, ROD_CHUNK].

    The rod's cost per sample is far from even along a recording: a warm sample
    costs a few milliseconds, one where the rod does not converge (it then tries
    every cold start) 20-30 times that, and such samples come in runs (a pose
    the data cannot reach).  The pool hands the chunks out in order, so the
    last chunk to start decides when a run ends; with several chunks per worker
    no single one holds much of the work (``bench/bench_archive.py``: the rod
    over ``bags/sweep``, whose first 40 and last 30 samples fail).
    """
    if count < 0 or workers < 1:
        raise ValueError(f"rod_chunk_size: count >= 0 and workers >= 1, got {count} and {workers}")
    return int(min(ROD_CHUNK, max(ROD_CHUNK_MIN, -(-count // (TASKS_PER_WORKER * workers)))))


def chunk_plan(robot: Robot, count: int, size: int | None = None, workers: int = 1) -> list[tuple[int, int, int]]:
    """The chunks of a recording for ``robot``'s model (the rod: small and overlapping).

    ``size``: samples per chunk; by default :func:`rod_chunk_size` for the rod on ``workers``, CC_CHUNK
    for constant curvature.
    """
    if robot.model == "cosserat":
        return time_chunks(count, size or rod_chunk_size(count, workers), ROD_OVERLAP)
    return time_chunks(count, size or CC_CHUNK, 0)


def probe_cost(robot: Robot, psi: np.ndarray, tau: np.ndarray, options: dict) -> float:
    """Seconds of one cold estimate of the row psi (1, 2n), tau (1, 3n): a chunk's cost, sampled.

    The rod's cost per sample varies 20-30 fold, mostly with whether it
    converges (a sample it cannot solve tries every cold start), and such
    samples come in runs; one cold solve in the middle of each chunk tells
    the expensive chunks from the others (:func:`longest_first`).
    """
    import time

    from contwrench_ros.estimation.estimator import estimate_wrench

    os.environ["CONTWRENCH_WORKERS"] = "1"
    started = time.perf_counter()
    estimate_wrench(robot, psi, tau, **{**options, "stream": False})
    return time.perf_counter() - started


def longest_first(costs: Sequence[float]) -> list[int]:
    """Chunk indices in the order to start them: the costliest first (the longest-processing-time rule:
    with the expensive chunks started first, the last ones to finish are short), ties in time order.

    Example: costs [0.1, 0.9, 0.1, 0.5] give [1, 3, 0, 2].
    """
    return sorted(range(len(costs)), key=lambda i: (-float(costs[i]), i))


def estimate_chunk(robot: Robot, psi: np.ndarray, tau: np.ndarray, head: int, noise: dict | None,
                   options: dict):
    """(estimate, covariance or None) of rows ``head:`` of ``psi``/``tau``, solved as one stream.

    ``options``: prior, tool_offset, direction as for ``estimate_wrench``;
    ``noise``: the covariance options, or None.  Runs in a child: it uses
    one process (``CONTWRENCH_WORKERS=1``, no helpers of its own).
    """
    from contwrench_ros.estimation.covariance import estimate_with_covariance
    from contwrench_ros.estimation.estimator import estimate_wrench

    os.environ["CONTWRENCH_WORKERS"] = "1"
    if noise is None:
        est, cov = estimate_wrench(robot, psi, tau, **options), None
    else:
        est, cov = estimate_with_covariance(robot, psi, tau, **noise, **options)
    return _rows_from(est, head), (None if cov is None else _rows_from(cov, head))


def _rows_from(result, head: int):
    """``result`` without its first ``head`` rows (every per-row array field)."""
    if head == 0:
        return result
    return dataclasses.replace(result, **{f.name: getattr(result, f.name)[head:]
                                          for f in dataclasses.fields(result) if _per_row(result, f.name)})


def _per_row(result, name: str) -> bool:
    value = getattr(result, name)
    return isinstance(value, np.ndarray) and value.ndim >= 1 and value.shape[0] == result.valid.shape[0]


def concatenate(pieces: Sequence):
    """The pieces (results of consecutive rows, of one type) as one result, in order."""
    first = pieces[0]
    if len(pieces) == 1:
        return first
    arrays = {f.name: np.concatenate([getattr(p, f.name) for p in pieces])
              for f in dataclasses.fields(first) if _per_row(first, f.name)}
    return dataclasses.replace(first, **arrays)
