"""First-order covariance of the estimated wrench from joint-force and configuration noise.

The estimate (16)/(17) is ``W = Y(psi) b(psi, tau)`` with
``b = grad E - J_nq^T (tau - tau_0)`` (15), tau_0 the load-cell offsets and
Y the solution operator the estimator used
(:func:`~contwrench_ros.estimation.estimator.solution_operator`: the truncated
pseudo-inverse ``X = (J_nx^T)^+`` for ``min_norm``, the prior's own
operator otherwise).  To first order, with independent zero-mean noise on
tau (covariance ``S_tau``, 3n x 3n) and on psi (``S_psi``, 2n x 2n)::

    G = dW/dtau = -Y J_nq^T            (exact: W is linear in tau)
    D = dW/dpsi                        (central differences, below)
    P = G S_tau G^T + D S_psi D^T      (6 x 6, of [force, torque])

G is the map whose Frobenius norm is chi (23), so ``trace(P) = s^2 chi^2``
for one std s on every load cell and no configuration noise.  The
load-cell offsets are constants subtracted before the solve: they move W,
not P.  A tool offset changes J_nx^T (the torque is taken about the tool
point) and so Y, G and D; the covariance is always of the wrench as
reported.  In a rank-deficient pose (n < 3, or a prior) P is that of the
prior's solution and is singular: its rank is at most the number of
equations (2n) or of the prior's unknowns.

Configuration part: for a square, full-rank minimum-norm solve (n = 3)
D follows from differentiating (15), ``dW = X (db - dA W)``, with dA, db
central differences of the model's system (one vectorized batch of 4n
systems); otherwise (least squares, a prior) D is the central difference
of the whole estimate, ``(W(psi + h e_k) - W(psi - h e_k)) / 2h`` (4n
estimates).  A, b and W(psi) are smooth (analytic) wherever the rank of the
solve does not change, with derivatives of order |W| per radian, so the
truncation error is ``h^2 |W'''| / 6`` and the rounding error
``cond eps |W| / h``; ``h = cbrt(eps) ~ 6.1e-6 rad`` (absolute: angles
have unit scale whatever their value) balances them, a relative error near
``eps^(2/3) ~ 4e-11`` times cond, far below the first-order error of P
itself.  Where the rank of the solve differs within the step (a segment
within about h of straight, where J_nx^T loses rank and W jumps) or a
perturbed pose leaves the model range, W is not differentiable there: the
sample gets no covariance and a reason.  This part costs 4n extra
systems or estimates (``bench/bench_core.py`` reports both figures).

Outputs never hold NaN: a sample without covariance has a zero matrix,
``valid = False`` and a reason.  Models that are not linear in W (their
own ``estimate``) get G by central differences in tau as well.
"""
from __future__ import annotations

import dataclasses
import functools
import math
from typing import Sequence

import numpy as np

from contwrench_ros.estimation.estimator import (DEFAULT_MAX_CHI, DEFAULT_RCOND, as_sliding, estimate_wrench,
                                                 model_of, solution_operator)
from contwrench_ros.core.linalg import as_batch, as_samples
from contwrench_ros.models.base import Model, WrenchEstimate
from contwrench_ros.models.constant_curvature import kinematics as cc_kinematics
from contwrench_ros.models.constant_curvature.model import ConstantCurvature
from contwrench_ros.estimation.priors import get_prior
from contwrench_ros.core.robot import Robot

__all__ = ["WrenchCovariance", "estimate_with_covariance", "noise_covariance", "nees", "CONFIGURATION_STEP",
           "JOINT_FORCE_STEP"]

CONFIGURATION_STEP = float(np.cbrt(np.finfo(float).eps))  # h of dW/dpsi [rad], see the module docstring
JOINT_FORCE_STEP = 1e-3  # relative step of dW/dtau for a model that is not linear (times max(1 N, |tau|))


@dataclasses.dataclass(eq=False)
class WrenchCovariance:
    """Covariance of a batch of estimates; arrays have the caller's batch shape.

    ``covariance`` (..., 6, 6) of ``[fx, fy, fz, mx, my, mz]`` [N^2, N^2 m,
    N^2 m^2], zero where ``valid`` is False (``reason`` then says why: the
    estimate's own reason, or why the configuration part is undefined).
    ``joint_force_map`` (..., 6, 3n) is dW/dtau; ``configuration_map``
    (..., 6, 2n) dW/dpsi, or None when no configuration noise was given.
    """

    covariance: np.ndarray
    valid: np.ndarray
    reason: np.ndarray
    joint_force_map: np.ndarray
    configuration_map: np.ndarray | None = None

    @property
    def stddev(self) -> np.ndarray:
        """1-sigma of each component (..., 6): the square roots of the diagonal (zero where not valid)."""
        return np.sqrt(np.maximum(np.diagonal(self.covariance, axis1=-2, axis2=-1), 0.0))

    def __getitem__(self, index) -> "WrenchCovariance":
        """The covariance of the samples ``index`` selects (for example one sample of a batch)."""
        cm = self.configuration_map
        return WrenchCovariance(self.covariance[index], self.valid[index], self.reason[index],
                                self.joint_force_map[index], None if cm is None else cm[index])


def noise_covariance(value, size: int, what: str) -> np.ndarray:
    """A noise covariance (size, size) from a std (one value or ``size`` values) or a (size, size) matrix.

    ``what`` names the option in errors.  Stds must be finite and >= 0; a
    matrix must be finite, symmetric and positive semi-definite.
    """
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 2:
        if arr.shape != (size, size):
            raise ValueError(f"{what}: a covariance matrix must be {size} x {size}, got {arr.shape[0]} x "
                             f"{arr.shape[1]}")
        if not np.isfinite(arr).all():
            raise ValueError(f"{what}: the covariance matrix must be finite")
        if not np.allclose(arr, arr.T, rtol=1e-12, atol=0.0):
            raise ValueError(f"{what}: the covariance matrix must be symmetric")
        if np.linalg.eigvalsh(arr)[0] < -1e-12 * max(1.0, float(np.abs(arr).max())):
            raise ValueError(f"{what}: the covariance matrix must be positive semi-definite")
        return 0.5 * (arr + arr.T)
    flat = arr.reshape(-1)
    if flat.size not in (1, size):
        raise ValueError(f"{what}: expected one value or {size} values (one per entry), got {flat.size}")
    if not (np.isfinite(flat).all() and (flat >= 0.0).all()):
        raise ValueError(f"{what}: standard deviations must be finite and >= 0, got {flat.tolist()}")
    return np.diag(np.broadcast_to(flat * flat, (size,)).copy())


def _noise(std, cov, size: int, std_name: str, cov_name: str):
    """The noise as a variance (a float: the same for every entry), variances (size,) or a matrix; None if zero."""
    if std is not None and cov is not None:
        raise ValueError(f"{std_name} and {cov_name}: give one of them, not both")
    if cov is not None:
        if np.ndim(cov) != 2:
            raise ValueError(f"{cov_name}: expected a {size} x {size} matrix, got shape {np.shape(cov)}")
        S = noise_covariance(cov, size, cov_name)
        return S if S.any() else None
    if std is None:
        return None
    if type(std) is float and 0.0 <= std < math.inf:  # the common case, without array overhead
        return std * std if std else None
    arr = np.asarray(std, dtype=float)
    return _variances(arr.tobytes(), arr.shape, size, std_name)


@functools.lru_cache(maxsize=64)
def _variances(data: bytes, shape: tuple, size: int, what: str):
    """Validated variances from stds (cached: a node passes the same ones every sample); see :func:`_noise`."""
    S = noise_covariance(np.frombuffer(data).reshape(shape), size, what)
    var = np.diagonal(S).copy()
    var.setflags(write=False)
    if not var.any():
        return None
    return float(var[0]) if (var == var[0]).all() else var


def _propagate(G: np.ndarray, S) -> np.ndarray:
    """``G S G^T`` over a stack G (N, 6, k) for S a float (times I), variances (k,) or a (k, k) matrix."""
    if G.ndim == 2 and isinstance(S, float):  # one sample (the node's case): the cheapest product
        return S * _dot(G, G.T)
    Gt = np.swapaxes(G, -1, -2)
    if isinstance(S, float):
        return S * (G @ Gt)
    if S.ndim == 1:
        return (G * S) @ Gt
    return G @ S @ Gt


# ------------------------------------------------------------------ one sample, with the estimate
_RANK6, _NO_REASON, _dot = np.int64(6), np.str_(""), np.dot


def _one_sample(mech: Model, robot: Robot, psi, tau, tool_offset, rcond: float, subtract_offsets: bool):
    """(estimate, G (6, 9), X (6, 6), G G^T) of one plain min-norm constant-curvature sample, or None."""
    if not isinstance(mech, ConstantCurvature) or not rcond > 0.0:
        return None
    try:
        if len(psi) != robot.n_config or len(tau) != robot.n_joints:
            return None
        p = psi.tolist() if isinstance(psi, np.ndarray) else [float(v) for v in psi]
        t = tau.tolist() if isinstance(tau, np.ndarray) else [float(v) for v in tau]
    except (TypeError, ValueError):
        return None
    if not (isinstance(p[0], float) and isinstance(t[0], float)):
        return None
    # the model's own one-sample path (checks, offsets, one dgesv) also gives X and Y = X J_nq^T
    one = mech.solve_one(robot, p, t, tool_offset, rcond, subtract_offsets)
    if one is None or one[1] is None:
        return None
    W, chi, cond, residual, Y, X, YYt = one[1]
    est = WrenchEstimate(W, np.float64(chi), _RANK6, np.float64(min(cond, 1e16)), np.float64(residual),
                         np.True_, _NO_REASON, "min_norm", mech.name)
    return est, -Y, X, YYt


# ------------------------------------------------------------------ batches
def _joint_force_transpose(mech: Model, robot: Robot, psi: np.ndarray, tool_offset) -> np.ndarray:
    """J_nq^T (N, 2n, 3n): the constant-curvature kinematics' (10)/(26), else from b's dependence on tau."""
    if isinstance(mech, ConstantCurvature):
        return np.swapaxes(cc_kinematics.jacobian_q(robot, psi), 1, 2)
    # any model linear in W: b = grad E - J_nq^T tau is affine in tau, so columns are differences
    N, m = psi.shape[0], robot.n_joints
    scale = 1e3  # N: exact linearity, a large step only shrinks the rounding of grad E
    taus = np.concatenate([np.zeros((1, m)), scale * np.eye(m)])
    rows = mech.linear_system(robot, np.repeat(psi, m + 1, axis=0), np.tile(taus, (N, 1)), tool_offset).b
    rows = rows.reshape(N, m + 1, -1)
    return np.swapaxes((rows[:, :1] - rows[:, 1:]) / scale, 1, 2)


def _joint_force_map(mech: Model, robot: Robot, flat, tau_flat, valid, prior, options, tool_offset, rcond,
                     estimate_kw) -> np.ndarray:
    """G = dW/dtau (N, 6, 3n) (rows not valid are zero) and the solution operator Y (None: not linear)."""
    safe = np.where(valid[:, None], flat, np.tile([np.pi / 4, 0.0], robot.n_segments))
    if mech.estimate is not None:  # not linear in W: central differences in tau
        return _central_differences(robot, safe, tau_flat, 1, estimate_kw)[0], None
    system = mech.linear_system(robot, safe, np.zeros_like(tau_flat), tool_offset)
    Y = solution_operator(system, prior, options, rcond)[0]
    G = -(Y @ _joint_force_transpose(mech, robot, safe, tool_offset))
    G[~valid] = 0.0
    return G, Y


def _configuration_map_square(mech: Model, robot: Robot, psi, tau, W, X, tool_offset):
    """dW/dpsi (N, 6, 2n) of square, full-rank min-norm samples, and ok (N,).

    Differentiating ``A W = b`` (15): ``dW = X (db - dA W)`` with X = A^-1;
    dA and db by central differences of the model's system (step
    :data:`CONFIGURATION_STEP`, smooth in psi), cheaper than 4n estimates.
    ``tau`` are the joint forces the estimate used (offsets subtracted); ok
    is False where a perturbed pose leaves the model range.
    """
    N, m = psi.shape
    h = CONFIGURATION_STEP
    offsets = np.zeros((m, 2, m))
    offsets[np.arange(m), 0, np.arange(m)] = h
    offsets[np.arange(m), 1, np.arange(m)] = -h
    moved = (psi[:, None, None, :] + offsets).reshape(-1, m)
    taus = np.repeat(tau, 2 * m, axis=0)
    ok = (mech.check(robot, moved, taus) == "").reshape(N, -1).all(axis=1)
    system = mech.linear_system(robot, moved, taus, tool_offset)
    A = system.A.reshape(N, m, 2, m, 6)
    b = system.b.reshape(N, m, 2, m)
    dA = (A[:, :, 0] - A[:, :, 1]) / (2.0 * h)
    db = (b[:, :, 0] - b[:, :, 1]) / (2.0 * h)
    r = db - np.einsum("nkij,nj->nki", dA, W)
    return np.einsum("nij,nkj->nik", X, r), ok


def _corrected(robot: Robot, tau: np.ndarray, subtract_offsets: bool) -> np.ndarray:
    return robot.corrected_joint_forces(tau) if subtract_offsets else tau


def _not_differentiable(ok: bool) -> str:
    return ("configuration noise: the estimate is not differentiable in psi here (" +
            ("a pose within the finite-difference step leaves the model range" if not ok else
             "J_nx^T is rank deficient or changes rank within the finite-difference step: "
             "a segment is (nearly) straight") + f"; step {CONFIGURATION_STEP:.2g} rad)")


def _central_differences(robot: Robot, psi, tau, which: int, estimate_kw: dict):
    """dW/d(psi) (which 0) or dW/d(tau) (which 1) by central differences: (N, 6, k), ok (N,), rank (N, 2k).

    ``ok`` is False where a perturbed estimate was rejected; ``rank`` holds
    the rank of each perturbed solve (+h then -h per entry).
    """
    base = (psi, tau)[which]
    N, k = base.shape
    if which == 0:
        h = np.full(k, CONFIGURATION_STEP)
        steps = np.broadcast_to(h, (N, k))
    else:
        steps = JOINT_FORCE_STEP * np.maximum(1.0, np.abs(base))
    offsets = np.zeros((N, k, 2, k))
    idx = np.arange(k)
    offsets[:, idx, 0, idx] = steps
    offsets[:, idx, 1, idx] = -steps
    moved = (base[:, None, None, :] + offsets).reshape(-1, k)
    other = np.repeat((tau, psi)[which], 2 * k, axis=0)
    args = (moved, other) if which == 0 else (other, moved)
    sliding = estimate_kw.get("sliding")  # the rows' sliding directions hold for their perturbed copies
    kw = estimate_kw if sliding is None else {**estimate_kw, "sliding": np.repeat(sliding, 2 * k, axis=0)}
    est = estimate_wrench(robot, *args, **kw, max_chi=math.inf)
    W = est.wrench.reshape(N, k, 2, 6)
    D = np.swapaxes((W[:, :, 0] - W[:, :, 1]) / (2.0 * steps[:, :, None]), 1, 2)
    return D, est.valid.reshape(N, -1).all(axis=1), est.rank.reshape(N, -1)


def estimate_with_covariance(
    robot: Robot,
    psi,
    tau,
    joint_force_std=None,
    configuration_std=None,
    prior: str = "min_norm",
    tool_offset: Sequence[float] | None = None,
    direction: Sequence[float] | None = None,
    rcond: float = DEFAULT_RCOND,
    subtract_offsets: bool = True,
    *,
    joint_force_covariance=None,
    configuration_covariance=None,
    model: str | Model | None = None,
    prior_options=None,
    max_chi: float = DEFAULT_MAX_CHI,
    sliding=None,
) -> tuple[WrenchEstimate, WrenchCovariance]:
    """The estimate of :func:`~contwrench_ros.estimation.estimator.estimate_wrench` and its covariance.

    Noise (independent between tau and psi): ``joint_force_std`` [N] one
    value or 3n (one per load cell), or ``joint_force_covariance`` (3n x 3n)
    [N^2]; ``configuration_std`` [rad] one value or 2n, or
    ``configuration_covariance`` (2n x 2n).  Other arguments (``max_chi`` too) as for
    ``estimate_wrench``; the estimate is the same.  A bad noise argument is
    a ValueError naming it.  ``sliding`` (.., 3n): the backbones' sliding directions, as for
    ``estimate_wrench`` (used by a model that models friction).  See the module docstring for what is
    computed.
    """
    S_tau = _noise(joint_force_std, joint_force_covariance, robot.n_joints, "joint_force_std",
                   "joint_force_covariance")
    S_psi = _noise(configuration_std, configuration_covariance, robot.n_config, "configuration_std",
                   "configuration_covariance")
    mech = model_of(robot, model)
    if prior == "min_norm":
        one = _one_sample(mech, robot, psi, tau, tool_offset, rcond, subtract_offsets)
        if one is not None and one[0].chi <= max_chi:
            est, G, X, GGt = one
            if S_tau is None:
                P = np.zeros((6, 6))
            elif isinstance(S_tau, float):
                P = S_tau * GGt  # G G^T came with the estimate (the model's Y Y^T)
            else:
                P = _propagate(G, S_tau)
            if S_psi is None:
                return est, WrenchCovariance(P, np.True_, _NO_REASON, G)
            t = _corrected(robot, np.asarray(tau, float)[None], subtract_offsets)
            D, ok = _configuration_map_square(mech, robot, np.asarray(psi, float)[None], t, est.wrench[None],
                                              X[None], tool_offset)
            if ok[0]:
                P = P + _propagate(D[0], S_psi)
                return est, WrenchCovariance(0.5 * (P + P.T), np.True_, _NO_REASON, G, D[0])
    estimate_kw = dict(prior=prior, tool_offset=tool_offset, direction=direction, rcond=rcond,
                       subtract_offsets=subtract_offsets, model=mech, prior_options=prior_options)
    if sliding is not None:
        estimate_kw["sliding"] = as_sliding(robot, sliding, np.shape(psi)[:-1])  # (N, 3n), checked
    est = estimate_wrench(robot, psi, tau, **estimate_kw, max_chi=max_chi)  # differences: no limit (inf)
    flat, shape = as_batch(robot, psi, robot.n_config, "psi")
    tau_flat = as_samples(tau, robot.n_joints, shape, "tau")
    valid = np.asarray(est.valid).reshape(-1).copy()
    reason = np.array(np.asarray(est.reason, dtype=object).reshape(-1), dtype=object)
    entry = get_prior(prior)
    options = prior_options if prior_options is not None else entry.options.build(direction=direction)
    G, Y = _joint_force_map(mech, robot, flat, tau_flat, valid, prior, options, tool_offset, rcond, estimate_kw)
    N = flat.shape[0]
    P = np.zeros((N, 6, 6)) if S_tau is None else _propagate(G, S_tau)
    D = None
    if S_psi is not None:
        D = np.zeros((N, 6, robot.n_config))
        rank = np.asarray(est.rank).reshape(-1)
        W = np.asarray(est.wrench).reshape(N, 6)
        # a rank below the shape's (a straight segment) is a jump of W in psi, however small the step
        usable = valid & (rank == min(robot.n_config, 6))
        square = usable & (Y is not None and prior == "min_norm" and robot.n_config == 6)
        good = np.zeros(N, dtype=bool)
        bad_range = np.zeros(N, dtype=bool)
        if square.any():
            rows = np.flatnonzero(square)
            D[rows], ok = _configuration_map_square(mech, robot, flat[rows],
                                                    _corrected(robot, tau_flat[rows], subtract_offsets), W[rows],
                                                    Y[rows], tool_offset)
            good[rows], bad_range[rows] = ok, ~ok
        other = usable & ~square
        if other.any():  # least squares or a prior: differences of the whole estimate
            rows = np.flatnonzero(other)
            D[rows], ok, ranks = _central_differences(robot, flat[rows], tau_flat[rows], 0, estimate_kw)
            good[rows] = ok & (ranks == rank[rows, None]).all(axis=1)
            bad_range[rows] = ~ok
        for i in np.flatnonzero(valid & ~good):
            reason[i] = _not_differentiable(not bad_range[i])
        valid &= good
        D[~valid] = 0.0
        P = P + _propagate(D, S_psi)
    P[~valid] = 0.0
    G[~valid] = 0.0
    P = 0.5 * (P + np.swapaxes(P, 1, 2))
    out = WrenchCovariance(P.reshape(shape + (6, 6)), valid.reshape(shape), reason.reshape(shape),
                           G.reshape(shape + G.shape[1:]), None if D is None else D.reshape(shape + D.shape[1:]))
    return est, out


def nees(error, covariance, rcond: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """Normalised estimation error squared ``e^T P^+ e`` (...,) and its degrees of freedom, rank(P) (...,).

    ``error`` (..., 6), ``covariance`` (..., 6, 6); P^+ is the pseudo-inverse
    with eigenvalues below ``rcond`` times the largest dropped, so a singular
    P (a prior's solution) is judged on its range.  For a consistent P and
    Gaussian noise NEES follows chi-square with rank(P) degrees of freedom.
    """
    e = np.asarray(error, float)
    P = np.asarray(covariance, float)
    w, V = np.linalg.eigh(P)
    keep = w > rcond * w[..., -1:]
    inv = np.where(keep, 1.0 / np.where(keep, w, 1.0), 0.0)
    z = np.einsum("...ji,...j->...i", V, e)
    return np.einsum("...i,...i->...", z * inv, z), keep.sum(axis=-1)
