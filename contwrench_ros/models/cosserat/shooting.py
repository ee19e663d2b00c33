"""Forward statics by shooting on the base internal wrench (issue 13).

The six unknowns are the rod's internal wrench at s = 0, ``b = [n(0); m(0)]``
in {b1}.  One pass integrates, for every sample, the nominal base value and
six finite-difference columns at once (7 trajectories, vectorized), which
gives the tip wrench W(b) and its Jacobian dW/db.  Levenberg-Marquardt on the
scaled residual ``W(b) - W_target`` (moments divided by the robot length),
started from the given warm start or from the straight-rod estimate
``n(0) = f - sum T e3``, ``m(0) = m + p_L x f - sum T r_i x e3``.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from contwrench_ros.models.cosserat.ode import DEFAULT_STEPS, Shot, shoot
from contwrench_ros.models.cosserat.section import RodSections

__all__ = ["BaseSolve", "solve_base", "straight_guess", "DEFAULT_TOL", "MAX_ITERATIONS", "FD_STEP", "rows_of"]

DEFAULT_TOL = 1e-10   # scaled residual (N; moments divided by the length)
MAX_ITERATIONS = 40
FD_STEP = 1e-7        # scaled finite-difference step of the base unknowns


def rows_of(sliding: np.ndarray | None, rows) -> np.ndarray | None:
    """The sliding directions of some rows (None stays None: no friction)."""
    return None if sliding is None else sliding[rows]


def _columns(sliding: np.ndarray | None, J: int) -> np.ndarray | None:
    """Each sample's sliding directions repeated for its J trajectories (N * J, 3n)."""
    return None if sliding is None else np.repeat(sliding, J, axis=0)


def scales(sec: RodSections) -> np.ndarray:
    """Scale of [force; moment] rows: moments divided by the robot's length."""
    ell = float(sec.lengths.sum())
    return np.array([1.0, 1.0, 1.0, 1.0 / ell, 1.0 / ell, 1.0 / ell])


def straight_guess(sec: RodSections, tau: np.ndarray, wrench: np.ndarray) -> np.ndarray:
    """Base internal wrench (N, 6) of the straight rod under ``wrench`` (cold start)."""
    T = -tau
    r = np.concatenate(list(sec.ending), axis=0)  # offset of every tendon, (3n, 3)
    f, m = wrench[:, :3], wrench[:, 3:]
    tip = np.array([0.0, 0.0, float(sec.lengths.sum())])
    n0 = f - T.sum(axis=1)[:, None] * np.array([0.0, 0.0, 1.0])
    r_x_e3 = np.stack([r[:, 1], -r[:, 0], np.zeros(len(r))], axis=1)
    m0 = m + np.cross(tip, f) - T @ r_x_e3
    return np.concatenate([n0, m0], axis=1)


class BaseSolve(NamedTuple):
    base: np.ndarray        # (N, 6)
    shot: object            # the nominal Shot at ``base`` (N trajectories)
    jacobian: np.ndarray    # (N, 6, 6) dW/db last computed (at base, or a few chord steps before it)
    residual: np.ndarray    # (N,) scaled
    converged: np.ndarray   # (N,)
    reason: np.ndarray      # (N,) object


class Pass(NamedTuple):
    """Trajectories of a Jacobian pass, (N, J, ...): J = 7 (+ 3n tau columns)."""

    wrench: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    q: np.ndarray
    ok: np.ndarray       # (N,) every trajectory of the sample stayed in range
    h: np.ndarray        # (6,) base steps
    htau: np.ndarray     # (N,) tau step


def jacobian_pass(sec: RodSections, tau: np.ndarray, base: np.ndarray, steps: int,
                  extra_tau: bool = False, sliding: np.ndarray | None = None) -> Pass:
    """Nominal base (column 0), six base finite-difference columns, optionally 3n tau columns.

    Every column is a whole shooting pass (friction and kink loads included): the columns are finite
    differences of the full pass, so the friction term's tangents are finite differences too (the
    sliding directions are held, the capstan factors move with the wrapped angle and sgn(N)).
    """
    N = base.shape[0]
    h = FD_STEP / scales(sec)
    nt = 3 * sec.n if extra_tau else 0
    J = 7 + nt
    B = np.repeat(base[:, None, :], J, axis=1)
    B[:, 1:7] += np.diag(h)[None]
    TAU = np.repeat(tau[:, None, :], J, axis=1)
    htau = 1e-6 * (1.0 + np.abs(tau).max(axis=1))
    for j in range(nt):
        TAU[:, 7 + j, j] += htau
    shot = shoot(sec, TAU.reshape(N * J, -1), B.reshape(N * J, 6), steps, sliding=_columns(sliding, J))
    return Pass(shot.wrench.reshape(N, J, 6), shot.disk_positions.reshape(N, J, sec.n, 3),
                shot.disk_rotations.reshape(N, J, sec.n, 3, 3), shot.q.reshape(N, J, -1),
                shot.ok.reshape(N, J).all(axis=1), h, htau)


def sensitivity_pass(sec: RodSections, tau: np.ndarray, base: np.ndarray, steps: int,
                     wrench0: np.ndarray, rotations0: np.ndarray, sliding: np.ndarray | None = None):
    """The 6 base and 3n tau finite-difference trajectories at ``base`` in one call, no nominal.

    ``wrench0`` (N, 6) and ``rotations0`` (N, n, 3, 3) are the nominal pass at
    ``base`` made before (the kernel is deterministic per trajectory).
    Returns (a :class:`Pass` of nominal + 6 base columns, tau wrench (N, 3n, 6),
    tau rotations (N, 3n, n, 3, 3), ok (N,), htau (N,)).
    """
    N, nt = tau.shape
    h = FD_STEP / scales(sec)
    htau = 1e-6 * (1.0 + np.abs(tau).max(axis=1))
    J = 6 + nt
    B = np.repeat(base[:, None, :], J, axis=1)
    B[:, :6] += np.diag(h)[None]
    TAU = np.repeat(tau[:, None, :], J, axis=1)
    TAU[:, 6 + np.arange(nt), np.arange(nt)] += htau[:, None]
    shot = shoot(sec, TAU.reshape(N * J, nt), B.reshape(N * J, 6), steps, sliding=_columns(sliding, J))
    Wc = shot.wrench.reshape(N, J, 6)
    Rc = shot.disk_rotations.reshape(N, J, sec.n, 3, 3)
    ok = shot.ok.reshape(N, J).all(axis=1)
    base_pass = Pass(np.concatenate([wrench0[:, None], Wc[:, :6]], axis=1), None,
                     np.concatenate([rotations0[:, None], Rc[:, :6]], axis=1), None, ok, h, htau)
    return base_pass, Wc[:, 6:], Rc[:, 6:], ok, htau


def base_columns(values: np.ndarray, h: np.ndarray) -> np.ndarray:
    """d values / d b (N, ..., 6) from a pass's (N, J, ...) values."""
    with np.errstate(invalid="ignore", over="ignore"):  # rows out of range are dropped by the callers
        d = (values[:, 1:7] - values[:, :1]) / h.reshape((1, 6) + (1,) * (values.ndim - 2))
    return np.moveaxis(d, 1, -1)


CONTINUATION = (0.25, 0.5, 0.75, 1.0)  # load fractions of the fallback for a failed cold solve


def solve_base(sec: RodSections, tau: np.ndarray, wrench: np.ndarray, base0: np.ndarray | None = None,
               steps: int = DEFAULT_STEPS, tol: float = DEFAULT_TOL,
               max_iterations: int = MAX_ITERATIONS, jacobian0: np.ndarray | None = None,
               sliding: np.ndarray | None = None) -> BaseSolve:
    """Levenberg-Marquardt on b for N samples at once until ``|W(b) - wrench|_scaled < tol``.

    ``jacobian0`` (N, 6, 6): dW/db from a previous solve near ``base0`` (a
    stream); the first pass then integrates no Jacobian columns (chord steps
    from it, renewed where the residual does not contract).
    Samples that fail from the given start are solved again by continuation in
    the load (CONTINUATION fractions of the wrench, each warm-started from the
    last, from the straight rod at zero load).
    ``sliding`` (N, 3n) or None: the backbones' sliding directions (capstan friction, :func:`.ode.shoot`).
    """
    with np.errstate(over="ignore", invalid="ignore"):  # rows that blow up are flagged, not warned about
        return _solve_with_fallback(sec, tau, wrench, base0, steps, tol, max_iterations, jacobian0, sliding)


def _solve_with_fallback(sec, tau, wrench, base0, steps, tol, max_iterations, jacobian0=None,
                         sliding=None) -> BaseSolve:
    sol = _solve_base(sec, tau, wrench, base0, steps, tol, max_iterations,
                      None if base0 is None else jacobian0, sliding)
    redo = np.flatnonzero(~sol.converged)
    if redo.size == 0:
        return sol
    b = straight_guess(sec, tau[redo], np.zeros((redo.size, 6)))
    part = None
    for frac in CONTINUATION:
        part = _solve_base(sec, tau[redo], frac * wrench[redo], b, steps, tol, max_iterations,
                           sliding=rows_of(sliding, redo))
        b = part.base
    fixed = part.converged
    if fixed.any():
        rows = redo[fixed]
        put = lambda a, c: _assign(a, rows, c[fixed])  # noqa: E731
        shot = Shot(*(put(x, y) for x, y in zip(sol.shot[:4], part.shot[:4])), put(sol.shot.ok, part.shot.ok),
                    None)
        sol = BaseSolve(put(sol.base, part.base), shot, put(sol.jacobian, part.jacobian),
                        put(sol.residual, part.residual), put(sol.converged, part.converged),
                        put(sol.reason, part.reason))
    return sol


def _assign(a: np.ndarray, rows: np.ndarray, values: np.ndarray) -> np.ndarray:
    a = a.copy()
    a[rows] = values
    return a


def nominal_pass(sec: RodSections, tau: np.ndarray, base: np.ndarray, steps: int,
                 sliding: np.ndarray | None = None) -> Shot:
    """The N nominal trajectories only (a chord step's trial: no Jacobian columns)."""
    return shoot(sec, tau, base, steps, sliding=sliding)


CHORD_CONTRACTION = 0.1  # keep the Jacobian while a step cuts the residual norm at least this much


def _solve_base(sec, tau, wrench, base0, steps, tol, max_iterations, jacobian0=None, sliding=None) -> BaseSolve:
    """Levenberg-Marquardt with chord steps.

    A trial is integrated without Jacobian columns (1 trajectory instead of
    7).  After an accepted step that cut the residual by CHORD_CONTRACTION or
    more the Jacobian is kept (a chord step of the simplified Newton method);
    otherwise it is recomputed at the new point, and a rejected step with a
    kept Jacobian first refreshes it before the damping grows.  A warm start
    along a stream thus costs one 7-trajectory pass and one or two
    1-trajectory passes.
    """
    N = tau.shape[0]
    s = scales(sec)
    b = straight_guess(sec, tau, wrench) if base0 is None else np.array(base0, float)
    if jacobian0 is None:
        ps = jacobian_pass(sec, tau, b, steps, sliding=sliding)
        dW = base_columns(ps.wrench, ps.h)
        fresh = np.ones(N, bool)
    else:  # a nominal pass; trajectories stored as a pass with one column
        sh = nominal_pass(sec, tau, b, steps, sliding)
        ps = Pass(sh.wrench[:, None], sh.disk_positions[:, None], sh.disk_rotations[:, None], sh.q[:, None],
                  sh.ok, None, None)
        dW = np.array(jacobian0, float)
        fresh = np.zeros(N, bool)
    r = (ps.wrench[:, 0] - wrench) * s
    norm = np.where(ps.ok, np.linalg.norm(r, axis=1), np.inf)
    lam = np.full(N, 1e-3 if base0 is None else 1e-7)  # a warm start is close: plain Newton
    done = norm < tol
    dead = ~ps.ok
    store = [ps.wrench[:, 0].copy(), ps.positions[:, 0].copy(), ps.rotations[:, 0].copy(), ps.q[:, 0].copy()]
    for _ in range(max_iterations):
        act = np.flatnonzero(~done & ~dead & (lam < 1e8))
        if act.size == 0:
            break
        Js = dW[act] * s[None, :, None] / s[None, None, :]  # scaled Jacobian
        JtJ = np.swapaxes(Js, 1, 2) @ Js
        g = np.einsum("kji,kj->ki", Js, r[act])
        diag = np.einsum("kii->ki", JtJ)
        step = -np.linalg.solve(JtJ + lam[act, None, None] * np.eye(6) * (diag[:, :, None] + 1e-30),
                                g[..., None])[..., 0]
        trial = b[act] + step / s
        tp = nominal_pass(sec, tau[act], trial, steps, rows_of(sliding, act))
        t_r = (tp.wrench - wrench[act]) * s
        t_norm = np.where(tp.ok, np.linalg.norm(t_r, axis=1), np.inf)
        better = t_norm < norm[act]
        idx = act[better]
        contracted = t_norm[better] < CHORD_CONTRACTION * norm[idx]
        b[idx], r[idx], norm[idx] = trial[better], t_r[better], t_norm[better]
        for dst, src in zip(store, (tp.wrench, tp.disk_positions, tp.disk_rotations, tp.q)):
            dst[idx] = src[better]
        lam[idx] = np.maximum(lam[idx] / 10.0, 1e-12)
        worse = act[~better]
        lam[worse[fresh[worse]]] *= 30.0
        done = norm < tol
        # Jacobian at the new point where the step did not contract enough, and where a chord step failed
        fresh[idx] = False
        renew = np.concatenate([idx[~contracted & ~done[idx]], worse[~fresh[worse]]])
        if renew.size:
            jp = jacobian_pass(sec, tau[renew], b[renew], steps, sliding=rows_of(sliding, renew))
            dW[renew] = base_columns(jp.wrench, jp.h)
            fresh[renew] = True
    reason = np.full(N, "", dtype=object)
    reason[~done] = "no convergence: the shooting residual stayed at or above the tolerance"
    reason[dead & ~done] = "load beyond range: the rod leaves the model's range (strain or bending too large)"
    shot = Shot(*store, done, None)
    return BaseSolve(b, shot, dW, np.where(np.isfinite(norm), norm, 0.0), done, reason)
