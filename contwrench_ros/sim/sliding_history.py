"""Sliding directions of the backbones from the history of their path lengths (issue 28; simulation floor).

Capstan friction (cosserat.md, "What real robots add") acts against each
backbone's sliding: s = +1 while its path shortens (q decreasing, sliding
toward the base), -1 while it lengthens, and s keeps its last value while
the backbone is still (the hysteresis band).  Here a change counts once it
exceeds a threshold from the value at the last counted change.
"""
from __future__ import annotations

import numpy as np

__all__ = ["sliding_from_history", "PLANT_SLIDING_THRESHOLD"]

PLANT_SLIDING_THRESHOLD = 1e-5   # m: a simulated plant's directions turn on a path change beyond this


def sliding_from_history(q_path, threshold: float, initial=None) -> np.ndarray:
    """Sliding directions (N, 3n) in {-1, 0, +1} along a time series of path lengths q_path (N, 3n) [m]:
    -sign of the last change larger than ``threshold`` [m] (from the value at the change before), else
    the previous direction (``initial`` before the first change: zeros, unknown, no friction)."""
    q_path = np.asarray(q_path, float)
    if q_path.ndim != 2 or q_path.shape[0] == 0:
        raise ValueError(f"q_path: expected (N, 3n) with N >= 1, got {q_path.shape}")
    last = np.zeros(q_path.shape[1]) if initial is None else np.asarray(initial, float).copy()
    S = np.empty(q_path.shape)
    S[0], reference = last, q_path[0]
    for j in range(1, q_path.shape[0]):
        d = q_path[j] - reference
        moved = np.abs(d) > threshold
        last = np.where(moved, -np.sign(d), last)
        reference = np.where(moved, q_path[j], reference)
        S[j] = last
    return S
