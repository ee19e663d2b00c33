"""Small linear algebra shared by the kinematics, the statics and the estimator (numpy only).

Two kinds of helpers:

* component algebra: 3-vectors as 3-tuples and 3x3 matrices as row-major
  9-tuples whose entries are Python floats (one sample) or numpy vectors
  over the samples of a batch, so one formula serves both;
* stacked matrices: the truncated-SVD pseudo-inverse of a stack (N, m, k);
* :func:`unit_direction`: a force direction checked and normalised (the
  ``direction`` prior of every model).
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

__all__ = ["truncated_pinv", "frobenius_inner", "as_batch", "as_samples", "unit_direction"]


def unit_direction(direction: Sequence[float] | None) -> np.ndarray:
    """``direction`` (3 values, any nonzero length) as a unit vector; ValueError naming what is wrong."""
    if direction is None:
        raise ValueError("direction: the 'direction' prior needs a force direction")
    u = np.asarray(direction, float).reshape(3)
    norm = float(np.linalg.norm(u))
    if not math.isfinite(norm) or norm == 0.0:
        raise ValueError(f"direction: must be a finite nonzero vector, got {list(u)}")
    return u / norm


def _mv(R, v):
    """3x3 (row-major 9-tuple) times 3-vector; R None means identity."""
    if R is None:
        return v
    return (R[0] * v[0] + R[1] * v[1] + R[2] * v[2],
            R[3] * v[0] + R[4] * v[1] + R[5] * v[2],
            R[6] * v[0] + R[7] * v[1] + R[8] * v[2])


def _mtv(R, v):
    """Transpose of R times v."""
    if R is None:
        return v
    return (R[0] * v[0] + R[3] * v[1] + R[6] * v[2],
            R[1] * v[0] + R[4] * v[1] + R[7] * v[2],
            R[2] * v[0] + R[5] * v[1] + R[8] * v[2])


def _mm(A, B):
    """Product of two row-major 3x3 9-tuples; A None means identity."""
    if A is None:
        return B
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = A
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = B
    return (a0 * b0 + a1 * b3 + a2 * b6, a0 * b1 + a1 * b4 + a2 * b7, a0 * b2 + a1 * b5 + a2 * b8,
            a3 * b0 + a4 * b3 + a5 * b6, a3 * b1 + a4 * b4 + a5 * b7, a3 * b2 + a4 * b5 + a5 * b8,
            a6 * b0 + a7 * b3 + a8 * b6, a6 * b1 + a7 * b4 + a8 * b7, a6 * b2 + a7 * b5 + a8 * b8)


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def truncated_pinv(A: np.ndarray, rcond: float) -> tuple[np.ndarray, np.ndarray]:
    """Pseudo-inverse (N, k, m) of a stack A (N, m, k) through the SVD, and the numerical rank.

    Singular values at or below ``rcond`` times the largest are treated as zero,
    so the result stays bounded where A loses rank.
    """
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    keep = s > rcond * s[:, :1]
    s_inv = np.where(keep, 1.0 / np.where(keep, s, 1.0), 0.0)
    X = np.swapaxes(Vt, 1, 2) @ (s_inv[:, :, None] * np.swapaxes(U, 1, 2))
    return X, keep.sum(axis=1)


def frobenius_inner(M: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Frobenius inner product of matching matrices of two stacks (N, i, j) -> (N,)."""
    N = M.shape[0]
    if N == 1:
        return np.array([np.vdot(M, P)])
    return np.einsum("ni,ni->n", M.reshape(N, -1), P.reshape(N, -1))


# --------------------------------------------------------------- sample batches
def as_batch(robot, values, size: int, what: str) -> tuple[np.ndarray, tuple[int, ...]]:
    """``values (..., size)`` as (N, size) and the batch shape; errors name ``what`` and the robot's size."""
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != size:
        raise ValueError(f"{what}: expected {size} values per sample for a {robot.n_segments}-segment robot, "
                         f"got shape {arr.shape}")
    return arr.reshape(-1, size), arr.shape[:-1]


def as_samples(values, size: int, batch_shape: tuple, what: str) -> np.ndarray:
    """``values (..., size)`` broadcast to ``batch_shape`` and flattened to (N, size); errors name ``what``."""
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != size:
        raise ValueError(f"{what}: expected {size} values per sample, got shape {arr.shape}")
    if arr.shape[:-1] == batch_shape:
        return arr.reshape(-1, size)
    try:
        arr = np.broadcast_to(arr, batch_shape + (size,))
    except ValueError:
        raise ValueError(f"{what}: batch shape {arr.shape[:-1]} does not match psi's {batch_shape}") from None
    return arr.reshape(-1, size)
