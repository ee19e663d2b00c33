"""Rows of a rod batch: input checks, the schedule of a stream and the merging of warm and cold solves.

Used by :class:`~contwrench_ros.models.cosserat.CosseratModel` (its forward
and estimate solve a batch in blocks, or as a stream cut into chunks).
"""
from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["BLOCK_SIZE", "MIN_CHUNK", "stream_steps", "batch", "sliding_rows", "warm_or_cold"]

BLOCK_SIZE = 32  # samples solved together (vectorized) in a batch
MIN_CHUNK = 16   # a stream is cut into at most BLOCK_SIZE chunks of at least this many samples


def stream_steps(rows: np.ndarray):
    """Schedule of a stream: (rows solved together, the row each starts from or -1 for cold).

    The rows are cut into C contiguous chunks (C <= BLOCK_SIZE, each at least
    MIN_CHUNK long where possible); step j solves the j-th sample of every
    chunk at once, each warm-started from the sample before it in its chunk.
    Only the first sample of a chunk starts cold.
    """
    count = rows.size
    chunks = max(1, min(BLOCK_SIZE, count // MIN_CHUNK))
    bounds = np.linspace(0, count, chunks + 1).round().astype(int)
    starts, lengths = bounds[:-1], np.diff(bounds)
    for j in range(int(lengths.max()) if count else 0):
        live = lengths > j
        pos = starts[live] + j
        yield rows[pos], (rows[pos - 1] if j > 0 else np.full(pos.size, -1))


def batch(values: Any, size: int, name: str, batch_shape: tuple | None = None):
    """Flat rows (N, size) of ``values`` (.., size) and the batch shape; broadcast to ``batch_shape`` if given."""
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != size:
        raise ValueError(f"{name}: expected {size} values per sample, got shape {arr.shape}")
    shape = arr.shape[:-1]
    if batch_shape is not None and shape != batch_shape:
        try:
            arr = np.broadcast_to(arr, batch_shape + (size,))
        except ValueError:
            raise ValueError(f"{name}: batch shape {shape} does not match {batch_shape}") from None
        shape = batch_shape
    return np.ascontiguousarray(arr.reshape(-1, size)), shape


def sliding_rows(sliding: Any, n_joints: int, shape: tuple, friction: float) -> np.ndarray | None:
    """Flat sliding directions (N, 3n) of a batch of ``shape``, or None where they change nothing.

    ``sliding``: None or values broadcastable to ``shape + (3n,)``, each -1, 0
    or +1 (+1: the backbone slides toward the base, its q decreasing; -1: away
    from it; 0: unknown or still, no friction).  None is returned for None, for
    all zeros and for ``friction`` (mu) = 0: the pass without friction.
    """
    if sliding is None:
        return None
    arr = np.asarray(sliding, dtype=float)
    try:
        arr = np.broadcast_to(arr, shape + (n_joints,))
    except ValueError:
        raise ValueError(f"sliding: expected values broadcastable to {shape + (n_joints,)} (one per backbone, "
                         f"canonical order), got shape {arr.shape}") from None
    bad = ~np.isin(arr, (-1.0, 0.0, 1.0))
    if bad.any():
        raise ValueError(f"sliding: each value must be -1, 0 or +1 (the backbone's sliding direction), got "
                         f"{arr[bad].flat[0]!r}")
    if friction == 0.0 or not arr.any():
        return None
    return np.ascontiguousarray(arr.reshape(-1, n_joints))


def warm_or_cold(solve, idx: np.ndarray, warm: np.ndarray, b0, flag: int):
    """Solve rows ``idx``: warm ones from ``b0``, the others (and failed warm ones) cold.

    ``solve(rows, b0 or None)`` returns a tuple (or NamedTuple) of per-row
    arrays whose field ``flag`` is the converged mask.
    """
    if warm.all():
        res = solve(idx, b0)
        if not res[flag].all():
            redo = np.flatnonzero(~res[flag])
            res = _merge_rows(res, solve(idx[redo], None), redo)
        return res
    if not warm.any():
        return solve(idx, None)
    w = np.flatnonzero(warm)
    c = np.flatnonzero(~warm)
    first = warm_or_cold(solve, idx[w], np.ones(w.size, bool), b0[w], flag)
    second = solve(idx[c], None)
    res = _merge_rows(_expand(first, idx.size, w), second, c)
    return res


def _expand(res, size: int, rows: np.ndarray):
    """Per-row arrays of ``res`` placed at ``rows`` of arrays of ``size`` rows."""
    def grow(a):
        if isinstance(a, tuple):
            return type(a)(*(grow(x) for x in a)) if hasattr(a, "_fields") else tuple(grow(x) for x in a)
        if a is None:
            return None
        full = np.zeros((size,) + a.shape[1:], a.dtype)
        full[rows] = a
        return full
    return grow(res)


def _merge_rows(res, other, rows: np.ndarray):
    """``res`` with its rows ``rows`` replaced by ``other`` (same nested structure)."""
    if isinstance(res, tuple):
        merged = [_merge_rows(a, b, rows) for a, b in zip(res, other)]
        return type(res)(*merged) if hasattr(res, "_fields") else tuple(merged)
    if res is None:
        return None
    return _put(res, other, rows)


def _put(a: np.ndarray, c: np.ndarray, rows: np.ndarray) -> np.ndarray:
    a = a.copy()
    a[rows] = c
    return a
