"""The Newton step of the discrete rod as a sparse linear system (no dense K x K coupling).

The Jacobian of :func:`.equilibrium.assemble` couples every pair of
elements through the loads, but with rank 3 (:class:`.equilibrium.JacobianParts`):
``(J x)_k = D_k x_k - Y_k alpha_k - Z_k beta_k (+ tau columns)`` with the
running sums ``alpha_k = sum_{j <= k} A_j x_j`` (the spatial rotation of
node k+1 per step) and ``beta_k = sum_{j > k} C_j x_j``.  Carrying alpha_k
and beta_k as unknowns with their recursions ``alpha_k - alpha_{k-1} - A_k
x_k = 0`` and ``beta_k - beta_{k+1} - C_{k+1} x_{k+1} = 0`` makes the
system sparse and banded, 12 unknowns per element (plus the 3n multipliers
of the held problem), which SuperLU factors in O(K) after row and column
equilibration.  Equal to the dense solve (``JacobianParts.dense``) to
rounding (test/sim/test_discrete_rod.py).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from contwrench_ros.sim.discrete_rod.equilibrium import JacobianParts

__all__ = ["newton_step", "augmented_matrix"]


def _block(rows0: np.ndarray, cols0: np.ndarray, values: np.ndarray):
    """COO triplets of blocks ``values`` (B, r, c) placed at row/column offsets (B,)."""
    B, r, c = values.shape
    rows = rows0[:, None, None] + np.arange(r)[None, :, None]
    cols = cols0[:, None, None] + np.arange(c)[None, None, :]
    return [np.broadcast_to(rows, values.shape).ravel(), np.broadcast_to(cols, values.shape).ravel(), values.ravel()]


def augmented_matrix(parts: JacobianParts) -> sp.csc_matrix:
    """The sparse system of the module docstring (12 K (+ m) square)."""
    K = parts.D.shape[0]
    held = parts.tau_columns is not None
    m = parts.tau_columns.shape[0] if held else 0
    base = 12 * np.arange(K)
    eye3 = np.broadcast_to(np.eye(3), (K, 3, 3))
    triplets = [
        _block(base, base, parts.D),                     # F_k: D_k x_k
        _block(base, base + 6, -parts.Y),                # - Y_k alpha_k
        _block(base, base + 9, -parts.Z),                # - Z_k beta_k
        _block(base + 6, base + 6, eye3),                # alpha_k
        _block(base[1:] + 6, base[:-1] + 6, -eye3[1:]),  # - alpha_{k-1}
        _block(base + 6, base, -parts.A),                # - A_k x_k
        _block(base + 9, base + 9, eye3),                # beta_k
        _block(base[:-1] + 9, base[1:] + 9, -eye3[1:]),  # - beta_{k+1}
        _block(base[:-1] + 9, base[1:], -parts.C[1:]),   # - C_{k+1} x_{k+1}
    ]
    if held:
        j = np.arange(m)
        tcol = 12 * K + j
        # dF_k/dtau_j: (m, K, 6) -> blocks (K, 6, m) at (F_k, tau)
        triplets.append(_block(base, np.full(K, 12 * K), parts.tau_columns.transpose(1, 2, 0)))
        triplets.append(_block(np.full(K, 12 * K), base, parts.q_rows.transpose(1, 0, 2)))
        triplets.append([tcol, tcol, parts.compliance])
    rows, cols, vals = (np.concatenate(x) for x in zip(*triplets))
    n = 12 * K + m
    return sp.csc_matrix((vals, (rows, cols)), shape=(n, n))


def newton_step(parts: JacobianParts, residual: np.ndarray) -> np.ndarray:
    """dx with ``J dx = -residual`` (dx over [xi (6K), tau (m) for the held problem])."""
    K = parts.D.shape[0]
    m = residual.size - 6 * K
    A = augmented_matrix(parts)
    rhs = np.zeros(A.shape[0])
    rhs[(12 * np.arange(K))[:, None] + np.arange(6)[None, :]] = -residual[:6 * K].reshape(K, 6)
    if m:
        rhs[12 * K:] = -residual[6 * K:]
    absA = abs(A)
    row = 1.0 / np.maximum(absA.max(axis=1).toarray().ravel(), 1e-300)
    col = 1.0 / np.maximum((sp.diags(row) @ absA).max(axis=0).toarray().ravel(), 1e-300)
    scaled = (sp.diags(row) @ A @ sp.diags(col)).tocsc()
    y = spla.splu(scaled).solve(rhs * row) * col
    dx = y[:12 * K].reshape(K, 12)[:, :6].ravel()
    return np.concatenate([dx, y[12 * K:]]) if m else dx
