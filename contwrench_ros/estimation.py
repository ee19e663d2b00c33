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

Square, well-conditioned systems (n = 3, Frobenius condition below
``1 / rcond``) skip the SVD: a batch inverts its (N, 6, 6) stack by LU
(numpy), one sample solves ``A [W | X] = [b | I]`` with one LAPACK
``dgesv`` call on floats, without the batch bookkeeping.  Both are LU with
partial pivoting, so the two paths agree to rounding times the condition
number (the tests check ``1e-15 cond``), not bit for bit.

The index chi (23) is ``|| (J_nx^T)^+ J_nq^T ||_F`` with the same truncated
pseudo-inverse, in SI units; ``||dW|| <= chi ||d tau||`` is the last term of
the bound (22).  Nothing here returns NaN: non-finite or out-of-range inputs
are reported per sample in ``reason`` and their wrench is zero with
``valid = False``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import chain
from typing import Sequence

import numpy as np
from scipy.linalg.lapack import dgesv

from . import parallel
from .kinematics import THETA_0, _as_batch, as_samples, joint_forces_projection, pose_components
from .linalg import truncated_pinv
from .robot import Robot
from .single_sample import system_one
from .statics import pose_energy_gradient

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
    point; ``rank`` the numerical rank of J_nx^T; ``cond`` its Frobenius
    condition number ``||J_nx^T||_F ||(J_nx^T)^+||_F`` (an upper bound of the
    2-norm condition), 1e16 where J_nx^T is rank deficient; ``chi`` the index (23); ``residual`` the norm of the part of (15)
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
    with np.errstate(invalid="ignore"):
        if tau is not None:
            bad_tau = ~(np.abs(tau) <= 1e12).all(axis=1)
            reasons[bad_tau] = "joint forces tau must be finite numbers (got NaN, inf or a value beyond 1e12 N)"
        bad_psi = ~(np.abs(psi) <= 1e6).all(axis=1)
        reasons[bad_psi] = "configuration psi must be finite numbers (got NaN, inf or a value beyond 1e6 rad)"
        phi = np.pi / 2 - psi[:, 0::2]
        beyond = ~bad_psi & (np.abs(phi) > MAX_BENDING_ANGLE).any(axis=1)
    for i in np.flatnonzero(beyond):
        t = int(np.argmax(np.abs(phi[i]) > MAX_BENDING_ANGLE))
        reasons[i] = (f"configuration out of model range: bending angle of segment {t + 1} "
                      f"phi = {phi[i, t]:.4g} rad exceeds pi")
    return reasons


def _check_one(psi: list[float], tau: list[float]) -> str:
    """Scalar twin of :func:`check_samples` for one sample (no array overhead)."""
    for v in tau:  # NaN fails both comparisons
        if not -1e12 <= v <= 1e12:
            return "joint forces tau must be finite numbers (got NaN, inf or a value beyond 1e12 N)"
    for v in psi:
        if not -1e6 <= v <= 1e6:
            return "configuration psi must be finite numbers (got NaN, inf or a value beyond 1e6 rad)"
    for t, theta in enumerate(psi[0::2]):
        phi = math.pi / 2 - theta
        if abs(phi) > MAX_BENDING_ANGLE:
            return (f"configuration out of model range: bending angle of segment {t + 1} "
                    f"phi = {phi:.4g} rad exceeds pi")
    return ""


def _system_components(robot: Robot, cols: list, taus: list, tool_offset, vector: bool):
    """Components of J_nx^T (row by row), of ``grad E - J_nq^T tau`` and of the C_k rows."""
    pose = pose_components(robot, cols, tool_offset, vector=vector)
    grad = pose_energy_gradient(pose)
    proj = joint_forces_projection(pose, taus)
    rhs = [g - p for g, p in zip(grad, proj)]
    entries = list(chain.from_iterable(pose.jx))
    rows = []
    for seg, const in zip(pose.segments, robot.segment_constants):
        kappa, a = const.kappas, seg.a
        c1, c2, c3 = seg.cos_i
        s1, s2, s3 = seg.sin_i
        rows += [kappa * c1, kappa * c2, kappa * c3, a * s1, a * s2, a * s3]
    return entries, rhs, rows


def _pack(components: list, N: int) -> np.ndarray:
    """Components (floats, or vectors of length N) as an (N, k) array (a transposed view)."""
    if N == 1:
        return np.array(components, dtype=float)[None]
    out = np.empty((len(components), N))
    for j, comp in enumerate(components):
        out[j] = comp
    return out.T


def _system(robot: Robot, psi: np.ndarray, tau: np.ndarray, tool_offset):
    """The linear system (15) of every sample, from the component formulas.

    Returns ``A = J_nx^T`` (N, 2n, 6), ``b = grad E - J_nq^T tau`` (N, 2n),
    ``S = J_nq^T J_nq`` (N, 2n, 2n) and ``||A||_F^2`` (N,).  One sample runs
    the formulas on floats, a batch on vectors.  S comes from the block
    structure of (10): ``S[(k,c),(k',c')] = rho_max(k,k') sum_i C_k[c,i] C_k'[c',i]``
    with ``C_k = [kappa_k cos(delta_ki); a_k sin(delta_ki)]`` and
    ``rho_m = sum_{t >= m} r_t^2``.
    """
    N = psi.shape[0]
    n = robot.n_segments
    if N > 1:
        cols = [np.ascontiguousarray(psi[:, j]) for j in range(2 * n)]
        taus = [np.ascontiguousarray(tau[:, j]) for j in range(3 * n)]
    else:
        cols, taus = psi[0].tolist(), tau[0].tolist()
    entries, rhs, rows = _system_components(robot, cols, taus, tool_offset, vector=N > 1)
    A = _pack(entries, N).reshape(N, 2 * n, 6)
    b = _pack(rhs, N)
    S = _pack(_coupling_entries(robot, rows), N).reshape(N, 2 * n, 2 * n)
    return A, b, S, _frobenius_inner(A, A)


def _coupling_entries(robot: Robot, rows: list) -> list:
    """``S = J_nq^T J_nq`` (2n x 2n, row-major) from the C_k rows, entry by entry (floats or vectors).

    ``S[j, l] = rho_max(k, k') (C_k[c] . C_k'[c'])`` for ``j = 2k + c``, ``l = 2k' + c'``
    (block structure of (10)); on vectors this is cheaper than a stacked
    (N, 2n, 3) @ (N, 3, 2n) product.
    """
    m = robot.n_config
    weights = robot.coupling_weights.tolist()
    R = [rows[3 * j:3 * j + 3] for j in range(m)]  # row j of C_k
    S = [None] * (m * m)
    for j in range(m):
        for l in range(j, m):
            (x0, x1, x2), (y0, y1, y2) = R[j], R[l]
            S[m * j + l] = S[m * l + j] = weights[j][l] * (x0 * y0 + x1 * y1 + x2 * y2)
    return S


def _frobenius_inner(M: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Frobenius inner product of matching matrices of two stacks (N, i, j) -> (N,)."""
    N = M.shape[0]
    if N == 1:
        return np.array([np.vdot(M, P)])
    return np.einsum("ni,ni->n", M.reshape(N, -1), P.reshape(N, -1))


def _pseudo_inverse(A: np.ndarray, rcond: float, straight: np.ndarray, normA2: np.ndarray):
    """(J_nx^T)^+ (N, 6, 2n) and the numerical rank of J_nx^T, truncated at ``rcond``.

    Square systems (n = 3) are inverted by LU (``np.linalg.inv``); a sample is
    kept on that path only when its Frobenius condition number
    ``||A||_F ||A^-1||_F`` (an upper bound of the 2-norm condition) is below
    ``1 / rcond``, so the truncation rule cannot apply to it and the result is
    the SVD's.  Samples with a straight segment (an exactly zero row of A),
    others above the bound, and every non-square system go through the
    truncated SVD.
    """
    N, m, _ = A.shape
    if m != 6:
        return truncated_pinv(A, rcond)
    rank = np.full(N, 6, dtype=np.int64)
    fast = ~straight
    X = None
    if fast.any():
        Af = A if fast.all() else A[fast]  # inv gathers each matrix itself: no contiguous copy first
        try:
            Xf = np.linalg.inv(Af)
        except np.linalg.LinAlgError:  # an exactly singular sample among them: all through the SVD
            Xf = None
            fast[:] = False
        if Xf is not None:
            nA2 = normA2 if Af is A else normA2[fast]
            good = np.sqrt(nA2 * _frobenius_inner(Xf, Xf)) * rcond < 1.0
            if fast.all() and good.all():
                return Xf, rank
            X = np.empty((N, 6, 6))
            idx = np.flatnonzero(fast)
            X[idx[good]] = Xf[good]
            fast[idx[~good]] = False
    if X is None:
        X = np.empty((N, 6, 6))
    slow = np.flatnonzero(~fast)
    X[slow], rank[slow] = truncated_pinv(A[slow], rcond)
    return X, rank


_IDENTITY6 = [float(i == j) for i in range(6) for j in range(6)]
_vdot, _sqrt = np.vdot, math.sqrt


def _estimate_single(psi: list, tau: list, robot: Robot, tool_offset, rcond: float):
    """The fast path of :func:`_estimate_flat` for one valid sample of a square system.

    The system (15) on floats (:func:`~contwrench_ros.single_sample.system_one`),
    then one LAPACK ``dgesv`` (LU with partial pivoting) for
    ``A [W | X] = [b | I]``: the wrench and the inverse X = (J_nx^T)^-1 at once;
    chi (23) as ``||X J_nq^T||_F`` with J_nq^T spread from the C_k rows by
    ``Robot.coupling_radii``.  Every array comes from one buffer, because at
    one sample each numpy call costs more than its arithmetic.  The LU
    result is accepted under the rule of the batch path (Frobenius condition
    below ``1 / rcond``); None when the sample needs the general path (not
    square, a straight segment, ill-conditioned).
    """
    if robot.n_config != 6 or THETA_0 in psi[0::2]:
        return None
    system = system_one(robot, psi, tau, tool_offset)
    entries, rhs, rows = (system if system is not None
                          else _system_components(robot, psi, tau, tool_offset, vector=False))
    buf = np.array(entries + rhs + _IDENTITY6 + rows)
    a = buf[:36]
    A = a.reshape(6, 6)
    B = buf[36:78].reshape(7, 6).T  # [b | I], column-major as LAPACK wants it
    _, _, x, info = dgesv(A, B)
    if info != 0:
        return None
    X = x[:, 1:]
    cond = _sqrt(_vdot(a, a) * _vdot(X, X))
    if not cond * rcond < 1.0:
        return None
    W = x[:, 0]
    Y = X @ (buf[78:].reshape(6, 1, 3) * robot.coupling_radii).reshape(6, 9)  # X J_nq^T
    r = A @ W
    r -= B[:, 0]
    return W, _sqrt(_vdot(Y, Y)), cond, _sqrt(_vdot(r, r))


def _one_sample(p: list, t: list, robot: Robot, tool_offset, rcond: float, subtract_offsets: bool):
    """Reason ('' when usable) and the fast-path solution of one sample (None: the general path)."""
    reason = _check_one(p, t)
    if reason:
        return reason, None
    if subtract_offsets and robot.has_load_cell_offsets:
        t = [v - o for v, o in zip(t, robot.load_cell_offsets.tolist())]
    return "", _estimate_single(p, t, robot, tool_offset, rcond)


def _fast_single(robot: Robot, psi, tau, tool_offset, rcond: float, subtract_offsets: bool):
    """:func:`estimate_wrench` of one plain min-norm sample, or None for the general path.

    Skips the batch bookkeeping (shapes, reason arrays, chunking) that costs
    more than the estimate itself at one sample; any input it does not
    recognise goes to the general path, which validates and reports it.
    """
    try:
        if len(psi) != robot.n_config or len(tau) != robot.n_joints:  # a batch, or the wrong size
            return None
        p = psi.tolist() if isinstance(psi, np.ndarray) else [float(v) for v in psi]
        t = tau.tolist() if isinstance(tau, np.ndarray) else [float(v) for v in tau]
    except (TypeError, ValueError):
        return None
    if not (isinstance(p[0], float) and isinstance(t[0], float) and rcond > 0.0):
        return None
    one = _one_sample(p, t, robot, tool_offset, rcond, subtract_offsets)[1]
    if one is None:
        return None
    W, chi, cond, residual = one
    # numpy scalars: 0-d like the batch fields of a single sample, cheaper than 0-d arrays;
    # positional, in field order (keywords cost more than the estimate's last steps)
    return WrenchEstimate(W, np.float64(chi), _RANK6, np.float64(min(cond, 1e16)), np.float64(residual),
                          np.True_, _NO_REASON, "min_norm")


_RANK6, _NO_REASON = np.int64(6), np.str_("")  # immutable numpy scalars, shared by every fast result


def _apply(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Matrix-vector product over a stack: (N, i, j) @ (N, j) -> (N, i) (einsum: cheaper than matmul here)."""
    return np.einsum("nij,nj->ni", M, v)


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
    ``direction`` prior.  Rows with unusable input get ``valid = False``, a
    reason and a zero wrench.  A batch runs in blocks of CHUNK_SIZE samples;
    one of ``parallel.MIN_PARALLEL_ROWS`` or more is split between helper
    processes (:mod:`~contwrench_ros.parallel`), with the same results.
    """
    if prior == "min_norm":
        one = _fast_single(robot, psi, tau, tool_offset, rcond, subtract_offsets)
        if one is not None:
            return one
    if prior not in PRIORS:
        raise ValueError(f"prior: unknown prior {prior!r}; choose one of {', '.join(PRIORS)}")
    if not rcond > 0.0:
        raise ValueError(f"rcond: must be > 0, got {rcond}")
    u = None
    if prior == "direction":
        if direction is None:
            raise ValueError("direction: the 'direction' prior needs a force direction")
        u = np.asarray(direction, float).reshape(3)
        norm = float(np.linalg.norm(u))
        if not math.isfinite(norm) or norm == 0.0:
            raise ValueError(f"direction: must be a finite nonzero vector, got {list(u)}")
        u = u / norm
    flat, shape = _as_batch(robot, psi, robot.n_config, "psi")
    tau_flat = as_samples(tau, robot.n_joints, shape, "tau")
    N = flat.shape[0]
    job = (robot, prior, tool_offset, u, rcond, subtract_offsets)
    if N > CHUNK_SIZE:  # blocks that stay in the caches, shared with the helper processes
        out, why = parallel.map_rows(_estimate_rows, (flat, tau_flat), _ROW_OUTPUTS, job)
        reasons = np.full(N, "", dtype=object)
        reasons[list(why)] = list(why.values())
        fields = (out[:, :6], out[:, 6], out[:, 7].astype(np.int64), out[:, 8], out[:, 9], out[:, 10] != 0.0,
                  reasons)
    else:
        fields = _estimate_flat(flat, tau_flat, *job)
    W, chi, rank, cond, residual, valid, reasons = (f.reshape(shape + f.shape[1:]) for f in fields)
    return WrenchEstimate(wrench=W, chi=chi, rank=rank, cond=cond, residual=residual,
                          valid=valid, reason=reasons, prior=prior)


CHUNK_SIZE = 8192  # samples per block of a large batch (fastest here)
_ROW_OUTPUTS = 11  # wrench (6), chi, rank, cond, residual, valid


def _estimate_rows(flat: np.ndarray, tau_flat: np.ndarray, robot: Robot, prior, tool_offset, u, rcond,
                   subtract_offsets):
    """One share of a large batch, for :func:`~contwrench_ros.parallel.map_rows`.

    Returns the float outputs ``[wrench, chi, rank, cond, residual, valid]``
    (n, 11) and the reasons of the rejected rows {row: reason}, computed
    block by block of CHUNK_SIZE samples.
    """
    out = np.empty((flat.shape[0], _ROW_OUTPUTS))
    why = {}
    for i in range(0, flat.shape[0], CHUNK_SIZE):
        W, chi, rank, cond, residual, valid, reasons = _estimate_flat(
            flat[i:i + CHUNK_SIZE], tau_flat[i:i + CHUNK_SIZE], robot, prior, tool_offset, u, rcond,
            subtract_offsets)
        o = out[i:i + CHUNK_SIZE]
        o[:, :6] = W
        o[:, 6], o[:, 7], o[:, 8], o[:, 9], o[:, 10] = chi, rank, cond, residual, valid
        why.update((i + int(j), reasons[j]) for j in np.flatnonzero(~valid))
    return out, why


def _estimate_flat(flat, tau_flat, robot, prior, tool_offset, u, rcond, subtract_offsets):
    """Estimation of flat arrays psi (N, 2n), tau (N, 3n); see :func:`estimate_wrench`."""
    N = flat.shape[0]
    if N == 1:
        psi1, tau1 = flat[0].tolist(), tau_flat[0].tolist()
        if prior == "min_norm":
            reason, one = _one_sample(psi1, tau1, robot, tool_offset, rcond, subtract_offsets)
        else:
            reason, one = _check_one(psi1, tau1), None
        if one is not None:
            W, chi, cond, residual = one
            return (W[None], np.array([chi]), np.array([6]), np.array([min(cond, 1e16)]),
                    np.array([residual]), np.array([True]), np.array([""], dtype=object))
        reasons = np.array([reason], dtype=object)
    else:
        reasons = check_samples(robot, flat, tau_flat)
    valid = reasons == ""
    if not valid.all():  # evaluate rejected rows at a harmless pose, zero them afterwards
        flat = np.where(valid[:, None], flat, np.tile([np.pi / 4, 0.0], robot.n_segments))
        tau_flat = np.where(valid[:, None], tau_flat, 0.0)
    if subtract_offsets and robot.has_load_cell_offsets:
        tau_flat = tau_flat - robot.load_cell_offsets
    W, chi, rank, cond, residual = _solve_general(flat, tau_flat, robot, prior, tool_offset, u, rcond)
    if not valid.all():
        W = np.where(valid[:, None], W, 0.0)
        residual = np.where(valid, residual, 0.0)
    return W, chi, rank, cond, residual, valid, reasons


def _solve_general(flat, tau_flat, robot, prior, tool_offset, u, rcond):
    """Any n and prior: the stacked system (15), the truncated pseudo-inverse, the prior (16)."""
    A, b, S, normA2 = _system(robot, flat, tau_flat, tool_offset)
    X, rank = _pseudo_inverse(A, rcond, (flat[:, 0::2] == THETA_0).any(axis=1), normA2)
    normX2 = _frobenius_inner(X, X)
    # chi (23): ||X J_nq^T||_F^2 = trace(X S X^T), S = J_nq^T J_nq
    chi = np.sqrt(np.maximum(_frobenius_inner(X @ S, X), 0.0))
    cond = np.minimum(np.sqrt(normA2 * normX2), 1e16)
    cond[rank < min(A.shape[1], 6)] = 1e16  # rank deficient: infinitely ill-conditioned

    if prior == "min_norm":
        W = _apply(X, b)
    else:
        Af = A[:, :, :3]  # a pure force at the reference point: W = [f; 0]
        if prior == "force":
            f = _apply(truncated_pinv(Af, rcond)[0], b)
        else:
            col = Af @ u  # (N, 2n)
            denom = np.sum(col * col, axis=1)
            mag = np.sum(col * b, axis=1) / np.where(denom > 0.0, denom, 1.0)
            f = np.where(denom > 0.0, mag, 0.0)[:, None] * u
        W = np.concatenate([f, np.zeros_like(f)], axis=1)
    residual = np.sqrt(np.sum((_apply(A, W) - b) ** 2, axis=1))
    return W, chi, rank, cond, residual


def performance_index(robot: Robot, psi, tool_offset: Sequence[float] | None = None,
                      rcond: float = DEFAULT_RCOND) -> np.ndarray:
    """chi (23) = ||(J_nx^T)^+ J_nq^T||_F for psi (..., 2n), SI units; smaller senses better."""
    flat, shape = _as_batch(robot, psi, robot.n_config, "psi")
    return estimate_wrench(robot, flat, np.zeros((flat.shape[0], robot.n_joints)), tool_offset=tool_offset,
                           rcond=rcond, subtract_offsets=False).chi.reshape(shape)


def error_bound(chi, joint_force_error) -> np.ndarray:
    """Bound on ||dW|| from joint-force error, last term of (22): ``chi * ||d tau||``.

    ``joint_force_error`` is either the norm ||d tau|| or a vector (..., 3n).
    """
    err = np.asarray(joint_force_error, float)
    norm = err if err.ndim == 0 or np.ndim(chi) == err.ndim else np.linalg.norm(err, axis=-1)
    return np.asarray(chi, float) * norm
