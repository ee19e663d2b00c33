"""Small linear algebra shared by the statics and the estimator (numpy only)."""
from __future__ import annotations

import numpy as np

__all__ = ["truncated_pinv"]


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
