"""Forward statics of the constant-curvature model: joint forces (and a tip wrench) to psi.

Solves the statics (13)/(15) ``J_nq^T(psi) tau + J_nx^T(psi) W = grad E(psi)``
for the configuration psi, given tau (N, 3n) and W (N, 6), by Newton's
method with a backtracking line search on the residual norm.

The unknowns are the bending vectors ``w_t = phi_t [cos delta_t, -sin delta_t]``
of the segments, not psi: delta is undefined at the straight pose, where
the residual's delta component vanishes, so Newton in psi would stall
there; in w the straight pose is an ordinary point.  The residual in w is
the generalized force ``(d psi / d w)^T (b - A W)`` (``A W = b`` the system
(15) of :meth:`ConstantCurvature.linear_system`), its Jacobian is taken by
central differences (2n extra evaluations per step, vectorized over the
batch).  The start is a warm start (a previous solution or psi) or a cold
start (:func:`_cold_start`) bent the way the joint forces pull each
segment; if that fails, a pose bent by 1 mrad.

The corrected joint values (26) ``q ~ r cos(delta_i) (kappa phi - theta_c)``
do not depend on delta at ``phi = theta_c / kappa``, so the statics has
spurious equilibria on that circle (the joint forces do no work there
against a change of delta); a start near the straight pose can end on
it, which is why the cold start begins beyond it.
"""
from __future__ import annotations

import numpy as np

from contwrench_ros.core.robot import Robot
from contwrench_ros.models.base import ForwardSolution
from contwrench_ros.models.constant_curvature import kinematics

__all__ = ["forward_statics", "MAX_ITERATIONS"]

MAX_ITERATIONS = 60
_START_BEND = 1e-3    # rad: the cold start, slightly bent (delta is undefined when straight)
_FD_STEP = 1e-7       # rad: central-difference step of the Jacobian in w
_MAX_STEP = 0.3       # rad: largest change of any w component per Newton step
_TOLERANCE = 1e-11    # residual [N m] below which a sample has converged ...
_REL_TOLERANCE = 1e-12  # ... or below this fraction of the scale of its generalized forces


def _psi_from_w(w: np.ndarray) -> np.ndarray:
    phi = np.hypot(w[:, 0::2], w[:, 1::2])
    psi = np.empty_like(w)
    psi[:, 0::2] = np.pi / 2 - phi
    psi[:, 1::2] = np.arctan2(-w[:, 1::2], w[:, 0::2])
    return psi


def _w_from_psi(psi: np.ndarray) -> np.ndarray:
    phi = np.pi / 2 - psi[:, 0::2]
    w = np.empty_like(psi)
    w[:, 0::2] = phi * np.cos(psi[:, 1::2])
    w[:, 1::2] = -phi * np.sin(psi[:, 1::2])
    return w


def _residual(model, robot: Robot, w: np.ndarray, tau: np.ndarray, W: np.ndarray):
    """Generalized force in w (N, 2n) and its scale (N,), from the system (15) at psi(w)."""
    psi = _psi_from_w(w)
    system = model.linear_system(robot, psi, tau)
    AW = np.einsum("nij,nj->ni", system.A, W)
    r_psi = system.b - AW  # grad E - J_nq^T tau - J_nx^T W
    phi = np.maximum(np.pi / 2 - psi[:, 0::2], 1e-12)
    c, s = np.cos(psi[:, 1::2]), np.sin(psi[:, 1::2])
    r_t, r_d = r_psi[:, 0::2], r_psi[:, 1::2]
    r = np.empty_like(r_psi)
    # d theta / d w = -[cos d, -sin d]; d delta / d w = -[sin d, cos d] / phi
    r[:, 0::2] = -c * r_t - s / phi * r_d
    r[:, 1::2] = s * r_t - c / phi * r_d
    scale = np.abs(system.b).sum(axis=1) + np.abs(AW).sum(axis=1)
    return r, scale


def _jacobian(model, robot, w, tau, W) -> np.ndarray:
    N, m = w.shape
    h = _FD_STEP
    shifts = np.concatenate([np.eye(m) * h, -np.eye(m) * h])  # (2m, m)
    wp = (w[:, None, :] + shifts[None]).reshape(-1, m)
    rp, _ = _residual(model, robot, wp, np.repeat(tau, 2 * m, axis=0), np.repeat(W, 2 * m, axis=0))
    rp = rp.reshape(N, 2 * m, m)
    return np.swapaxes((rp[:, :m] - rp[:, m:]) / (2 * h), 1, 2)  # (N, m, m): d r_i / d w_j


def _cold_start(robot: Robot, tau: np.ndarray) -> np.ndarray:
    """w (N, 2n): each segment bent alone toward where tau pulls it, by a linear-spring guess.

    Per segment t (the others straight), the work ``tau . q`` at a bend of
    0.5 rad is ``A cos(delta) + B sin(delta) + C``, sampled at delta = 0,
    pi/2, pi; the pull is toward ``delta* = atan2(B, A)`` with a
    generalized force ``hypot(A, B) kappa / (0.5 kappa - theta_c)``,
    balanced by the bending stiffness ``dE/dphi / phi`` at that bend.
    """
    from contwrench_ros.models.constant_curvature.statics import energy_gradient

    N, n = tau.shape[0], robot.n_segments
    base = np.tile([np.pi / 2, 0.0], n)
    phi1 = 0.5
    poses = np.repeat(base[None], 3 * n, axis=0).reshape(n, 3, 2 * n)
    for t in range(n):
        poses[t, :, 2 * t] = np.pi / 2 - phi1
        poses[t, :, 2 * t + 1] = (0.0, np.pi / 2, np.pi)
    poses = poses.reshape(-1, 2 * n)
    q = kinematics.joint_values(robot, poses).reshape(n, 3, -1)
    work = np.einsum("nj,tkj->ntk", tau, q)  # (N, n, 3)
    C = 0.5 * (work[..., 0] + work[..., 2])
    A, B = 0.5 * (work[..., 0] - work[..., 2]), work[..., 1] - C
    stiff = np.abs(energy_gradient(robot, poses.reshape(n, 3, -1)[:, 0])[np.arange(n), 2 * np.arange(n)]) / phi1
    kappa = np.array([s.kappa for s in robot.segments])
    theta_c = np.array([s.theta_c for s in robot.segments])
    pull = np.hypot(A, B) * kappa / np.maximum(phi1 * kappa - theta_c, 1e-3)
    phi0 = np.clip(pull / np.maximum(stiff, 1e-12), theta_c / kappa + 0.05, 2.5)
    delta0 = np.arctan2(B, A)
    w = np.empty((N, 2 * n))
    w[:, 0::2] = phi0 * np.cos(delta0)
    w[:, 1::2] = -phi0 * np.sin(delta0)
    return w


def forward_statics(model, robot: Robot, tau: np.ndarray, wrench: np.ndarray,
                    psi0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """psi (N, 2n), residual (N,), converged (N,), reason (N,) for flat tau (N, 3n), wrench (N, 6).

    ``psi0`` (N, 2n) is the start (a warm start); None: :func:`_cold_start`; "straight": 1 mrad.
    """
    N, n = tau.shape[0], robot.n_segments
    if psi0 is None:
        w = _cold_start(robot, tau)
    elif isinstance(psi0, str):
        w = np.tile([_START_BEND, 0.0], n)[None].repeat(N, axis=0)
    else:
        w = _w_from_psi(psi0)
        tiny = np.hypot(w[:, 0::2], w[:, 1::2]) < _START_BEND
        w[:, 0::2] = np.where(tiny, _START_BEND, w[:, 0::2])
        w[:, 1::2] = np.where(tiny, 0.0, w[:, 1::2])
    r, scale = _residual(model, robot, w, tau, wrench)
    norm = np.linalg.norm(r, axis=1)
    done = norm <= np.maximum(_TOLERANCE, _REL_TOLERANCE * scale)
    stuck = np.zeros(N, bool)
    for _ in range(MAX_ITERATIONS):
        act = np.flatnonzero(~done & ~stuck)
        if act.size == 0:
            break
        J = _jacobian(model, robot, w[act], tau[act], wrench[act])
        try:
            step = -np.linalg.solve(J, r[act][..., None])[..., 0]
        except np.linalg.LinAlgError:
            step = -np.stack([np.linalg.lstsq(j, v, rcond=None)[0] for j, v in zip(J, r[act])])
        big = np.abs(step).max(axis=1, keepdims=True)
        step *= np.minimum(1.0, _MAX_STEP / np.maximum(big, 1e-300))
        alpha = np.ones(act.size)
        pending = np.ones(act.size, bool)
        for _ in range(30):  # backtracking: accept the first alpha that lowers ||r|| enough
            rows = np.flatnonzero(pending)
            trial = w[act[rows]] + alpha[rows, None] * step[rows]
            rt, st = _residual(model, robot, trial, tau[act[rows]], wrench[act[rows]])
            nt = np.linalg.norm(rt, axis=1)
            ok = np.isfinite(nt) & (nt <= (1.0 - 1e-4 * alpha[rows]) * norm[act[rows]])
            acc = act[rows[ok]]
            w[acc], r[acc], norm[acc], scale[acc] = trial[ok], rt[ok], nt[ok], st[ok]
            pending[rows[ok]] = False
            alpha[rows[~ok]] *= 0.5
            if not pending.any():
                break
        stuck[act[pending]] = True  # no descent along the Newton direction
        done = norm <= np.maximum(_TOLERANCE, _REL_TOLERANCE * scale)
    psi = _psi_from_w(w)
    reason = np.full(N, "", dtype=object)
    bent = (np.pi / 2 - psi[:, 0::2] > np.pi).any(axis=1)
    reason[~done] = (f"no convergence: Newton with line search did not reach the equilibrium in "
                     f"{MAX_ITERATIONS} steps (a load beyond the model's range?)")
    reason[stuck & ~done] = "no convergence: the line search found no descent (a load beyond the model's range?)"
    reason[done & bent] = "load beyond range: a segment bends beyond pi"
    converged = done & ~bent
    return psi, norm, converged, reason


def _on_dead_circle(robot: Robot, psi: np.ndarray) -> np.ndarray:
    """(N,) True where a segment bends by theta_c / kappa (to 1e-6 rad): a spurious equilibrium."""
    kappa = np.array([s.kappa for s in robot.segments])
    theta_c = np.array([s.theta_c for s in robot.segments])
    phi = np.pi / 2 - psi[:, 0::2]
    return ((np.abs(kappa * phi - theta_c) < 1e-6) & (theta_c != 0)).any(axis=1)


def forward_solution(model, robot: Robot, tau, wrench=None, warm_start=None) -> ForwardSolution:
    """:meth:`ConstantCurvature.forward`: batch shapes, checks, kinematics of the solution."""
    tau = np.asarray(tau, float)
    if tau.ndim == 0 or tau.shape[-1] != robot.n_joints:
        raise ValueError(f"tau: expected {robot.n_joints} values per sample, got shape {tau.shape}")
    shape = tau.shape[:-1]
    tau_f = tau.reshape(-1, robot.n_joints)
    N = tau_f.shape[0]
    if wrench is None:
        W_f = np.zeros((N, 6))
    else:
        W = np.asarray(wrench, float)
        if W.ndim == 0 or W.shape[-1] != 6:
            raise ValueError(f"wrench: expected 6 values per sample, got shape {W.shape}")
        W_f = np.broadcast_to(W, shape + (6,)).reshape(-1, 6)
    psi0 = None
    if warm_start is not None:
        psi0 = np.asarray(getattr(warm_start, "psi", warm_start), float).reshape(-1, robot.n_config)
        psi0 = np.repeat(psi0, N, axis=0) if psi0.shape[0] == 1 else psi0
        if psi0.shape[0] != N:
            raise ValueError(f"warm_start: expected {N} configurations, got {psi0.shape[0]}")
        if not np.isfinite(psi0).all():
            psi0 = None
    finite = np.isfinite(tau_f).all(axis=1) & np.isfinite(W_f).all(axis=1) & (np.abs(tau_f) < 1e12).all(axis=1)
    psi = np.tile([np.pi / 2, 0.0], robot.n_segments)[None].repeat(N, axis=0)
    residual, converged = np.zeros(N), np.zeros(N, bool)
    reason = np.full(N, "input: tau or wrench is not finite", dtype=object)
    rows = np.flatnonzero(finite)
    if rows.size:
        p0 = None if psi0 is None else psi0[rows]
        p, res, conv, why = forward_statics(model, robot, tau_f[rows], W_f[rows], p0)
        for start in ((None, "straight") if p0 is not None else ("straight",)):
            retry = ~conv | _on_dead_circle(robot, p)
            if not retry.any():
                break
            redo = np.flatnonzero(retry)  # a start that failed (or ended on the circle): the next start
            p2, res2, conv2, why2 = forward_statics(model, robot, tau_f[rows[redo]], W_f[rows[redo]], start)
            better = conv2 & (~conv[redo] | ~_on_dead_circle(robot, p2))
            take = redo[better]
            p[take], res[take], conv[take], why[take] = p2[better], res2[better], conv2[better], why2[better]
        psi[rows], residual[rows], converged[rows], reason[rows] = p, res, conv, why
    psi[~converged] = np.tile([np.pi / 2, 0.0], robot.n_segments)
    residual[~np.isfinite(residual)] = 0.0
    q = kinematics.joint_values(robot, psi)
    pos, rot = kinematics.forward_kinematics(robot, psi)
    out = ForwardSolution(psi.reshape(shape + (robot.n_config,)), np.zeros(shape + (robot.n_segments,)),
                          q.reshape(shape + (robot.n_joints,)), pos.reshape(shape + (3,)),
                          rot.reshape(shape + (3, 3)), residual.reshape(shape), converged.reshape(shape),
                          reason=reason.reshape(shape))
    return out
