"""Intrinsic wrench estimation (15)-(17) and the performance index (22)-(23).

``J_nx^T W_s = grad E - J_nq^T tau`` (15) is solved per sample through the
SVD of J_nx^T, truncated at ``rcond`` times its largest singular value:

* full rank with n = 3: the inverse (17);
* n > 3: least squares, ``(J_nx J_nx^T)^-1 J_nx`` (17);
* rank deficient (n < 3, or a straight segment): the minimum-norm part of
  (16), plus a null-space part ``N eta`` chosen by a prior:

  - ``min_norm``: eta = 0;
  - ``force``: a pure force at the reference point (end disk, or the tool
    point when a tool offset is given): 3 unknowns fitted to the 2n
    equations (least squares for n >= 2, minimum norm for n = 1);
  - ``direction``: a force along a known unit direction (1 unknown).

The index chi (23) is ``|| (J_nx^T)^+ J_nq^T ||_F`` with the same truncated
pseudo-inverse, in SI units; ``||dW|| <= chi ||d tau||`` is the last term of
the bound (22).  Nothing here returns NaN: non-finite or out-of-range inputs
are reported per sample in ``reason`` and their wrench is zero with
``valid = False``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .kinematics import ConfigurationState, evaluate
from .robot import Robot
from .statics import state_energy_gradient

__all__ = [
    "PRIORS",
    "DEFAULT_RCOND",
    "MAX_BENDING_ANGLE",
    "WrenchEstimate",
    "estimate_wrench",
    "performance_index",
    "error_bound",
    "check_samples",
    "InputError",
]

PRIORS = ("min_norm", "force", "direction")
DEFAULT_RCOND = 1e-6
MAX_BENDING_ANGLE = np.pi  # |phi_t| beyond this the constant-curvature model folds onto itself


class InputError(ValueError):
    """An input sample cannot be used; the message says why."""


@dataclass(eq=False)
class WrenchEstimate:
    """Result of :func:`estimate_wrench`; arrays have the caller's batch shape.

    ``wrench`` is ``[fx, fy, fz, mx, my, mz]`` in {b1} about the reference
    point; ``rank`` the numerical rank of J_nx^T; ``cond`` its condition
    number (largest over smallest of its min(2n, 6) singular values, capped at
    1e16); ``chi`` the index (23); ``residual`` the norm of the part of (15)
    the estimate does not explain; ``valid`` False where the input was
    rejected (``reason`` says why; the wrench is then zero).
    """

    wrench: np.ndarray
    chi: np.ndarray
    rank: np.ndarray
    cond: np.ndarray
    residual: np.ndarray
    valid: np.ndarray
    reason: np.ndarray
    prior: str

    @property
    def force(self) -> np.ndarray:
        return self.wrench[..., :3]

    @property
    def torque(self) -> np.ndarray:
        return self.wrench[..., 3:]


def check_samples(robot: Robot, psi: np.ndarray, tau: np.ndarray | None = None) -> np.ndarray:
    """Per-sample reasons ('' when usable) for flat arrays psi (N, 2n), tau (N, 3n)."""
    N = psi.shape[0]
    reasons = np.full(N, "", dtype=object)
    if tau is not None:
        bad_tau = ~np.isfinite(tau).all(axis=1) | (np.abs(tau) > 1e12).any(axis=1)
        reasons[bad_tau] = "joint forces tau must be finite numbers (got NaN, inf or a value beyond 1e12 N)"
    bad_psi = ~np.isfinite(psi).all(axis=1) | (np.abs(psi) > 1e6).any(axis=1)
    reasons[bad_psi] = "configuration psi must be finite numbers (got NaN, inf or a value beyond 1e6 rad)"
    ok = ~bad_psi
    phi = np.pi / 2 - psi[:, 0::2]
    beyond = ok & (np.abs(phi) > MAX_BENDING_ANGLE).any(axis=1)
    if beyond.any():
        for i in np.flatnonzero(beyond):
            t = int(np.argmax(np.abs(phi[i]) > MAX_BENDING_ANGLE))
            reasons[i] = (f"configuration out of model range: bending angle of segment {t + 1} "
                          f"phi = {phi[i, t]:.4g} rad exceeds pi")
    return reasons


def _truncated_pinv_factors(A: np.ndarray, rcond: float):
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    smax = s[:, :1]
    keep = s > rcond * smax
    s_inv = np.where(keep, 1.0 / np.where(keep, s, 1.0), 0.0)
    return U, s, Vt, s_inv, keep


def _solve(A: np.ndarray, b: np.ndarray, rcond: float) -> np.ndarray:
    U, _, Vt, s_inv, _ = _truncated_pinv_factors(A, rcond)
    return np.einsum("nji,nj->ni", Vt, s_inv * np.einsum("nij,ni->nj", U, b))


def _flat(values, size: int, state: ConfigurationState, what: str) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != size:
        raise ValueError(f"{what}: expected {size} values per sample, got shape {arr.shape}")
    try:
        arr = np.broadcast_to(arr, state.batch_shape + (size,))
    except ValueError:
        raise ValueError(f"{what}: batch shape {arr.shape[:-1]} does not match psi's "
                         f"{state.batch_shape}") from None
    return arr.reshape(-1, size)


def estimate_wrench(
    robot: Robot,
    psi,
    tau,
    prior: str = "min_norm",
    tool_offset: Sequence[float] | None = None,
    direction: Sequence[float] | None = None,
    rcond: float = DEFAULT_RCOND,
    subtract_offsets: bool = True,
) -> WrenchEstimate:
    """Sensed wrench W_s (16)/(17) from configuration psi (..., 2n) and joint forces tau (..., 3n).

    ``robot.load_cell_offsets`` are subtracted from tau first unless
    ``subtract_offsets`` is False.  ``direction`` (in {b1}) is needed by the
    ``direction`` prior.  Rows with unusable input get ``valid = False``.
    """
    if prior not in PRIORS:
        raise ValueError(f"prior: unknown prior {prior!r}; choose one of {', '.join(PRIORS)}")
    if not rcond > 0.0:
        raise ValueError(f"rcond: must be > 0, got {rcond}")
    psi_arr = np.asarray(psi, dtype=float)
    state = evaluate(robot, psi_arr, tool_offset)
    tau_flat = _flat(tau, robot.n_joints, state, "tau")
    reasons = check_samples(robot, state.psi, tau_flat)
    valid = reasons == ""
    if not valid.all():  # evaluate the rejected rows at a harmless pose, zero them afterwards
        safe_psi = np.where(valid[:, None], state.psi, np.tile([np.pi / 4, 0.0], robot.n_segments))
        state = evaluate(robot, safe_psi.reshape(state.batch_shape + (robot.n_config,)), tool_offset)
        tau_flat = np.where(valid[:, None], tau_flat, 0.0)
    if subtract_offsets:
        tau_flat = tau_flat - robot.load_cell_offsets

    Jx = state.jacobian_x
    JqT = state.jacobian_q.transpose(0, 2, 1)  # (N, 2n, 3n)
    b = state_energy_gradient(state) - np.einsum("nij,nj->ni", JqT, tau_flat)
    A = Jx.transpose(0, 2, 1)  # J_nx^T, (N, 2n, 6)
    U, s, Vt, s_inv, keep = _truncated_pinv_factors(A, rcond)
    # chi (23): || V S^-1 U^T J_nq^T ||_F = || S^-1 U^T J_nq^T ||_F
    UtB = np.einsum("nij,nik->njk", U, JqT)
    chi = np.sqrt(np.sum((s_inv[..., None] * UtB) ** 2, axis=(1, 2)))
    rank = keep.sum(axis=1)
    smin = s[:, -1] if A.shape[1] >= 6 else s[:, -1]
    cond = np.minimum(s[:, 0] / np.maximum(smin, s[:, 0] * 1e-16), 1e16)

    if prior == "min_norm":
        W = np.einsum("nji,nj->ni", Vt, s_inv * np.einsum("nij,ni->nj", U, b))
    elif prior == "force":
        f = _solve(A[:, :, :3], b, rcond)
        W = np.concatenate([f, np.zeros_like(f)], axis=1)
    else:
        if direction is None:
            raise ValueError("direction: the 'direction' prior needs a force direction")
        u = np.asarray(direction, float).reshape(3)
        norm = np.linalg.norm(u)
        if not np.isfinite(norm) or norm == 0.0:
            raise ValueError(f"direction: must be a finite nonzero vector, got {list(u)}")
        u = u / norm
        col = A[:, :, :3] @ u  # (N, 2n)
        denom = np.einsum("ni,ni->n", col, col)
        mag = np.where(denom > 0, np.einsum("ni,ni->n", col, b) / np.where(denom > 0, denom, 1.0), 0.0)
        W = np.concatenate([mag[:, None] * u, np.zeros((mag.size, 3))], axis=1)
    residual = np.linalg.norm(np.einsum("nij,nj->ni", A, W) - b, axis=1)
    W = np.where(valid[:, None], W, 0.0)
    residual = np.where(valid, residual, 0.0)
    restore = state.restore
    return WrenchEstimate(
        wrench=restore(W), chi=restore(chi), rank=restore(rank), cond=restore(cond),
        residual=restore(residual), valid=restore(valid), reason=restore(reasons), prior=prior,
    )


def performance_index(robot: Robot, psi, tool_offset: Sequence[float] | None = None,
                      rcond: float = DEFAULT_RCOND) -> np.ndarray:
    """chi (23) = ||(J_nx^T)^+ J_nq^T||_F for psi (..., 2n), SI units; smaller senses better."""
    state = evaluate(robot, psi, tool_offset)
    A = state.jacobian_x.transpose(0, 2, 1)
    JqT = state.jacobian_q.transpose(0, 2, 1)
    U, _, _, s_inv, _ = _truncated_pinv_factors(A, rcond)
    UtB = np.einsum("nij,nik->njk", U, JqT)
    return state.restore(np.sqrt(np.sum((s_inv[..., None] * UtB) ** 2, axis=(1, 2))))


def error_bound(chi, joint_force_error) -> np.ndarray:
    """Bound on ||dW|| from joint-force error, last term of (22): ``chi * ||d tau||``.

    ``joint_force_error`` is either the norm ||d tau|| or a vector (..., 3n).
    """
    err = np.asarray(joint_force_error, float)
    norm = err if err.ndim == 0 or np.ndim(chi) == err.ndim else np.linalg.norm(err, axis=-1)
    return np.asarray(chi, float) * norm
