"""Wrench estimation on the rod (issue 14): W such that the rod under tau and W has psi.

Unknowns are the rod's base internal wrench b (6); the tip wrench W(b) is
read off the tip condition and the end-disk tilts w(b) (2n, see
:mod:`.outputs`) off the frames, both from one pass of 7 trajectories
(nominal + 6 finite-difference columns).  With ``S = dw/dW = (dw/db)(dW/db)^-1``
and the prior's parametrization ``W = P x`` (about the end-disk centre):

* ``min_norm``: P = I (about the reference point), minimum-norm x;
  n = 3: the square solve; n > 3: least squares;
* ``force``: a pure force at the reference point, P = [I; o^] (o = R_tip offset);
* ``direction``: a force along the unit direction u, P = [u; o x u];

each Gauss-Newton step solves ``S P x = w_target - w(b) + S W(b)`` with the
pseudo-inverse truncated at ``rcond`` and moves b by ``(dW/db)^-1 (P x - W)``.
A cold ``solve_inverse`` starts from the unloaded rod under tau (a forward
solve at W = 0); with twist, other wrenches can give the same end-disk
tilts, and the model's cold estimate also solves from the starts of
:mod:`.starts` and keeps the least-moment exact solution.  A final pass with
3n tau columns gives ``dW/dtau`` at fixed psi, whose
Frobenius norm is the chi analogue (23).  ``cond`` is the 2-norm condition of
``dw/dW`` about the reference point (1e16 when it has rank < 6, as for n < 3).

From joint values (``joint_values`` q, 3n, instead of psi; issue 27): the
measurement w is the rod's q (backbone path-length changes, cosserat.md)
instead of the tilts, everything else the same: with the joints held the load
shows in tau and q, and the least squares of the 3n q rows (n = 3: 9 rows, 6
unknowns, Levenberg-Marquardt) gives W; chi is ``|dW/dtau|_F`` at fixed q.
The q rows are not convex in W: from the unloaded start about one pose in
fifteen of exact rod data (bends near 60 degrees, loads of 0.3-0.4 N) stops
in a local minimum 0.2-35 um of q from the data (staging the target, as
HOMOTOPY does for psi, does not avoid it); the model's cold estimate
therefore also solves from the starts of :mod:`.starts` and keeps the least
residual.
"""
from __future__ import annotations

import numpy as np

from contwrench_ros.models.cosserat.ode import DEFAULT_STEPS
from contwrench_ros.models.cosserat.outputs import relative_rotations, tilt_from_psi, tilt_from_rotations
from contwrench_ros.models.cosserat.section import RodSections
from contwrench_ros.models.cosserat.sensitivity import wrench_sensitivity
from contwrench_ros.models.cosserat.shooting import (base_columns, jacobian_pass, nominal_pass, rows_of, scales,
                                                    sensitivity_pass, solve_base, straight_guess)

__all__ = ["solve_inverse", "tilt_weight", "PRIORS", "MAX_ITERATIONS", "Q_MAX_ITERATIONS", "STEP_TOL"]

PRIORS = ("min_norm", "force", "direction")
MAX_ITERATIONS = 40
# the q fit (least squares, a residual at the encoders' noise) creeps: 40 iterations left ~4 % of loaded lab
# samples 'did not settle' that converge (to the noise, 3-24 mN off) within 100-300
Q_MAX_ITERATIONS = 300
LM_START = 1e-2   # initial Levenberg-Marquardt damping (relative to the diagonal)
HOMOTOPY: tuple = ()  # optional intermediate fractions of the configuration change of a cold estimate
STEP_TOL = 1e-10  # scaled wrench step (N; moments divided by the length)
RESIDUAL_LIMIT = 0.05  # rad: a fit worse than this is no estimate
Q_RESIDUAL_LIMIT = 1e-3  # m: the same from joint values (1 mm of backbone length left unexplained)
MAX_STEP = 0.25   # largest scaled wrench step of one iteration (psi hardly sees the axial force)


def tilt_weight(encoder_std: float, tracker_std: float) -> float:
    """rho (m/rad) of a fused fit (``solve_inverse(..., tilt_weight=rho)``): the encoders' noise over the
    tracker's, so that q and ``rho`` times the tilts each count by their noise.

    Example: encoders of 5 um and a tracker of 0.3 degrees give rho = 5e-6 / 5.236e-3 = 9.55e-4 m/rad.
    """
    if not (encoder_std > 0.0 and tracker_std > 0.0):
        raise ValueError(f"tilt_weight: both noise levels must be > 0, got {encoder_std} m and {tracker_std} rad")
    return float(encoder_std) / float(tracker_std)


def _skew(a: np.ndarray) -> np.ndarray:
    z = np.zeros(a.shape[:-1])
    return np.stack([np.stack([z, -a[..., 2], a[..., 1]], -1), np.stack([a[..., 2], z, -a[..., 0]], -1),
                     np.stack([-a[..., 1], a[..., 0], z], -1)], -2)


def _reference_map(tip_rotation: np.ndarray, tool_offset) -> np.ndarray:
    """T (N, 6, 6) with W_disk = T W_ref (W_ref about the tool point)."""
    N = tip_rotation.shape[0]
    T = np.broadcast_to(np.eye(6), (N, 6, 6)).copy()
    if tool_offset is not None:
        o = tip_rotation @ np.asarray(tool_offset, float)
        T[:, 3:, :3] = _skew(o)
    return T


def _prior_map(T: np.ndarray, prior: str, direction) -> np.ndarray:
    """P (N, 6, k): W_disk = P x."""
    if prior == "min_norm":
        return T
    if prior == "force":
        return T[:, :, :3]
    return (T[:, :, :3] @ direction)[:, :, None]


def _pinv(A: np.ndarray, rcond: float):
    U, sv, Vt = np.linalg.svd(A, full_matrices=False)
    keep = sv > rcond * sv[:, :1]
    inv = np.where(keep, 1.0 / np.where(keep, sv, 1.0), 0.0)
    return np.swapaxes(Vt, 1, 2) @ (inv[:, :, None] * np.swapaxes(U, 1, 2)), keep.sum(axis=1)


def _tilts(rotations: np.ndarray) -> np.ndarray:
    return tilt_from_rotations(relative_rotations(rotations))


def _measured(q, rotations, rho):
    """The measured values of the fit: the tilts of ``rotations`` (q None), q, or q and ``rho`` times the tilts
    (``rho`` not None: joint values and tracker fused, the tilts in metres of q per radian)."""
    if q is None:
        return _tilts(rotations)
    if rho is None:
        return q
    return np.concatenate([q, rho * _tilts(rotations)], axis=-1)


def _nominal(W, rotations, target, tool_offset, prior, direction, q=None, rho=None) -> dict:
    """The nominal part of the state: W, the measured values (tilts, q, or both, :func:`_measured`), P,
    residual r, cost."""
    tilt = _measured(None if q is None else q[:, None], rotations[:, None], rho)[:, 0]
    T = _reference_map(rotations[:, -1], tool_offset)
    r = target - tilt
    return {"W": W, "R": rotations, "tilt": tilt, "T": T, "P": _prior_map(T, prior, direction), "r": r,
            "cost": np.sum(r * r, axis=1)}


def _linearize(ps, s, use_q: bool = False, rho=None) -> dict:
    """Sensitivities of a Jacobian pass: dW/db, dw/db, S = dw/dW and db/dW (w: tilts, or q with ``use_q``,
    and the tilts too with ``rho``)."""
    tilt = _measured(ps.q if use_q else None, ps.rotations, rho)
    dW_db = base_columns(ps.wrench, ps.h)
    ok = np.abs(np.linalg.det(dW_db * s[None, :, None] / s[None, None, :])) > 1e-300
    db_dW = np.linalg.inv(np.where(ok[:, None, None], dW_db, np.eye(6)))
    dw_db = base_columns(tilt, ps.h)
    return {"S": dw_db @ db_dW, "db_dW": db_dW, "dw_db": dw_db, "dW_db": dW_db}


def _full(ps, target, tool_offset, prior, direction, s, use_q: bool = False, rho=None) -> dict:
    state = _nominal(ps.wrench[:, 0], ps.rotations[:, 0], target, tool_offset, prior, direction,
                     ps.q[:, 0] if use_q else None, rho)
    state.update(_linearize(ps, s, use_q, rho))
    return state


def _put_rows(cur: dict, rows, new: dict, pick=slice(None)) -> None:
    for key, val in new.items():
        cur[key][rows] = val[pick]


LIN_KEYS = ("S", "db_dW", "dw_db", "dW_db")  # the sensitivities a warm start along a stream reuses
CHORD_CONTRACTION = 0.1  # keep S while a step cuts the tilt residual norm at least this much


def _damped_step(M: np.ndarray, g: np.ndarray) -> np.ndarray:
    """The Levenberg-Marquardt steps M dx = g for a stack of normal matrices M (K, k, k); a row whose M is
    singular in floating point (a column the prior leaves without effect, damping too small to lift it)
    gets the least-norm step of the pseudo-inverse instead of stopping the whole batch."""
    try:
        return np.linalg.solve(M, g[..., None])[..., 0]
    except np.linalg.LinAlgError:
        return np.einsum("kij,kj->ki", np.linalg.pinv(M), g)


def solve_inverse(sec: RodSections, robot, psi: np.ndarray, tau: np.ndarray, prior: str = "min_norm",
                  direction=None, tool_offset=None, rcond: float = 1e-6, base0: np.ndarray | None = None,
                  steps: int = DEFAULT_STEPS, max_iterations: int | None = None, *,
                  tilt_target: np.ndarray | None = None, final: bool = True, lin0: tuple | None = None,
                  joint_values: np.ndarray | None = None, sliding: np.ndarray | None = None,
                  tilt_weight: float | None = None, step_tol: float = STEP_TOL):
    """N samples at once; returns (W_ref, chi, rank, cond, residual, converged, reason, base) + LIN_KEYS + (G,).

    G (N, 6, 3n + 2n) is dW_ref/d[tau, psi] at the solution (:mod:`.sensitivity`; zero where not converged,
    and everywhere when fitting ``joint_values``: the sensitivity is that of the tilt residual).

    ``joint_values`` (N, 3n): fit the rod's q to them instead of the tilts of
    ``psi`` (which is then not used and may be None); ``residual`` is then in m.
    ``max_iterations`` None: MAX_ITERATIONS from psi, Q_MAX_ITERATIONS from q.
    ``tilt_weight`` rho (m/rad) with both ``joint_values`` and ``psi``: the tracker and the encoders
    fused, the least squares of [q; rho w] (rho = encoder std / tracker std weighs each by its noise);
    ``residual`` in m.  ``step_tol``: a sample has converged when its scaled wrench step is below
    ``step_tol (1 + |W|)`` (N; STEP_TOL offline, the rod worker's looser ONLINE_STEP_TOL online).

    ``lin0``: the LIN_KEYS sensitivities of a previous solution near ``base0``
    (a stream); the first pass then integrates no Jacobian columns.  The
    sensitivities returned are those at the solution (for the next sample).
    ``sliding`` (N, 3n) or None: the backbones' sliding directions (capstan friction); every pass,
    finite-difference columns included, carries each sample's row.
    """
    if not step_tol > 0.0:
        raise ValueError(f"step_tol: must be > 0, got {step_tol}")
    N = tau.shape[0]
    s = scales(sec)
    use_q = joint_values is not None
    rho = None
    if tilt_weight is not None:
        if not use_q or psi is None or not float(tilt_weight) > 0.0:
            raise ValueError("tilt_weight: fusing needs joint_values, psi and a weight > 0")
        rho = float(tilt_weight)
    if max_iterations is None:
        max_iterations = Q_MAX_ITERATIONS if use_q else MAX_ITERATIONS
    if use_q:
        target = np.asarray(joint_values, float)
        if rho is not None:
            target = np.concatenate([target, rho * tilt_from_psi(psi)], axis=1)
    else:
        target = tilt_from_psi(psi) if tilt_target is None else tilt_target
    warm = base0
    if base0 is None:  # cold: from the unloaded rod (optionally in stages of the configuration change)
        zero = solve_base(sec, tau, np.zeros((N, 6)), None, steps, sliding=sliding)
        b = np.where(zero.converged[:, None], zero.base, straight_guess(sec, tau, np.zeros((N, 6))))
        if HOMOTOPY and not use_q:
            w0 = tilt_from_rotations(relative_rotations(zero.shot.disk_rotations))
            w0 = np.where(zero.converged[:, None], w0, target)
        for frac in () if use_q else HOMOTOPY:
            part = solve_inverse(sec, robot, psi, tau, prior, direction, tool_offset, rcond, b, steps,
                                 max_iterations, tilt_target=w0 + frac * (target - w0), final=False,
                                 sliding=sliding, step_tol=step_tol)
            b = np.where(part[5][:, None], part[7], b)
    else:
        b = np.array(base0, float)
    converged = np.zeros(N, bool)
    failed = np.zeros(N, bool)
    reason = np.full(N, "", dtype=object)
    k = {"min_norm": 6, "force": 3, "direction": 1}[prior]
    damped = k <= target.shape[1]   # LM where the prior leaves no free direction; else min-norm Gauss-Newton
    lam = np.full(N, (LM_START if warm is None else 1e-7) if damped else 0.0)  # warm: plain Gauss-Newton
    shrink = np.ones(N)
    if lin0 is not None and base0 is not None:  # a stream: S of the previous solution, chord steps from it
        sh = nominal_pass(sec, tau, b, steps, sliding)
        ok0 = sh.ok
        cur = _nominal(sh.wrench, sh.disk_rotations, target, tool_offset, prior, direction, sh.q if use_q else None,
                       rho)
        cur.update({key: np.array(val, float) for key, val in zip(LIN_KEYS, lin0)})
        fresh = np.zeros(N, bool)
    else:
        ps = jacobian_pass(sec, tau, b, steps, sliding=sliding)
        ok0 = ps.ok
        cur = _full(ps, target, tool_offset, prior, direction, s, use_q, rho)
        fresh = np.ones(N, bool)  # S computed at the current b (else: kept from a point before, chord steps)
    if not ok0.all():
        failed[~ok0] = True
        reason[~ok0] = "load beyond range: the rod leaves the model's range at the starting point"
    for it in range(max_iterations):
        act = np.flatnonzero(~converged & ~failed)
        if act.size == 0:
            break
        S, P, W, r, db_dW = (cur[key][act] for key in ("S", "P", "W", "r", "db_dW"))
        A = S @ P
        rhs = r + np.einsum("kij,kj->ki", S, W)
        if damped:
            x_cur = np.einsum("kij,kj->ki", np.linalg.pinv(P), W)
            AtA = np.swapaxes(A, 1, 2) @ A
            g = np.einsum("kji,kj->ki", A, rhs - np.einsum("kij,kj->ki", A, x_cur))
            D = np.einsum("kii->ki", AtA) + 1e-30
            dx = _damped_step(AtA + lam[act, None, None] * (D[:, :, None] * np.eye(k)), g)
            x = x_cur + dx
        else:
            X, _ = _pinv(A, rcond)
            x = np.einsum("kij,kj->ki", X, rhs)
        dW = np.einsum("kij,kj->ki", P, x) - W
        step = np.linalg.norm(dW * s, axis=1)
        dW *= np.minimum(1.0, MAX_STEP / np.maximum(step, 1e-300))[:, None]  # trust region in W
        if not damped:
            dW *= shrink[act, None]
        small = step < step_tol * (1.0 + np.linalg.norm(W * s, axis=1))
        converged[act[small]] = True
        act, dW = act[~small], dW[~small]
        if act.size == 0:
            break
        trial = b[act] + np.einsum("kij,kj->ki", db_dW[~small], dW)
        tp = nominal_pass(sec, tau[act], trial, steps, rows_of(sliding, act))  # a trial needs no Jacobian columns
        new = _nominal(tp.wrench, tp.disk_rotations, target[act], tool_offset, prior, direction,
                       tp.q if use_q else None, rho)
        old_cost = cur["cost"][act]
        better = tp.ok & (new["cost"] <= old_cost * (1.0 + 1e-12) + 1e-30) if damped else tp.ok
        idx = act[better]
        was_fresh = fresh[idx]
        moved = np.abs(new["cost"][better] - old_cost[better])
        stalled = idx[was_fresh & (moved <= 1e-10 * old_cost[better])] if damped else idx[:0]
        contracted = new["cost"][better] < CHORD_CONTRACTION ** 2 * old_cost[better]
        b[idx] = trial[better]
        _put_rows(cur, idx, new, better)
        fresh[idx] = False
        lam[idx] /= 3.0
        converged[stalled] = True       # least squares: the cost no longer moves
        worse = act[~better]
        retry = worse[~fresh[worse]]    # a chord step failed: renew S at b before damping more
        worse = worse[fresh[worse]]
        lam[worse] = np.maximum(lam[worse] * 4.0, 1e-6)
        shrink[idx] = np.minimum(1.0, 2.0 * shrink[idx])
        shrink[worse] *= 0.5            # a step out of range (Gauss-Newton branch) is halved
        if not damped:
            lost = worse[shrink[worse] < 1e-3]
            failed[lost] = True
            reason[lost] = "load beyond range: the rod leaves the model's range (strain or bending too large)"
        else:
            stuck = worse[lam[worse] > 1e8]
            converged[stuck] = True     # no step reduces the residual: a (local) least-squares minimum
        renew = np.concatenate([idx[~contracted & ~converged[idx]], retry])
        if renew.size:
            jp = jacobian_pass(sec, tau[renew], b[renew], steps, sliding=rows_of(sliding, renew))
            fine = jp.ok
            _put_rows(cur, renew[fine], _linearize(jp, s, use_q, rho), fine)
            fresh[renew[fine]] = True
            failed[renew[~fine]] = True
            reason[renew[~fine]] = "load beyond range: the rod leaves the model's range (strain or bending too large)"
    failed |= ~converged
    limit_value, unit = (Q_RESIDUAL_LIMIT, "m of joint values") if use_q else (RESIDUAL_LIMIT, "rad")
    limit = np.sqrt(np.maximum(cur["cost"], 0.0)) > limit_value
    bad_fit = converged & limit
    converged &= ~limit
    failed |= bad_fit
    reason[bad_fit] = f"no convergence: the configuration residual stays above {limit_value} {unit}"
    reason[failed & (reason == "")] = "no convergence: the configuration residual did not settle"
    if not final:
        return (None, None, None, None, None, converged, reason, b) + tuple(cur[key] for key in LIN_KEYS)
    # final pass at the solution: W, the residual and the tau sensitivities (chi)
    W_ref = np.zeros((N, 6))
    chi = np.zeros(N)
    rank = np.zeros(N, np.int64)
    cond = np.full(N, 1e16)
    residual = np.zeros(N)
    G = np.zeros((N, 6, tau.shape[1] + 2 * robot.n_segments))
    good = np.flatnonzero(converged)
    if good.size:
        # at b: W and the tilts of the nominal pass, then in one pass the 6 base columns (S at the solution,
        # for cond and chi) and the 3n tau columns (chi), differenced against that nominal pass
        if use_q:  # the q columns: a full pass with the 3n tau columns
            jp = jacobian_pass(sec, tau[good], b[good], steps, extra_tau=True, sliding=rows_of(sliding, good))
            bp = jp._replace(wrench=jp.wrench[:, :7], positions=jp.positions[:, :7],
                             rotations=jp.rotations[:, :7], q=jp.q[:, :7])
            Wt, tilt_t, tok, htau = jp.wrench[:, 7:], _measured(jp.q[:, 7:], jp.rotations[:, 7:], rho), jp.ok, jp.htau
            _put_rows(cur, good, _nominal(jp.wrench[:, 0], jp.rotations[:, 0], target[good], tool_offset, prior,
                                          direction, jp.q[:, 0], rho))
        else:
            bp, Wt, Rt, tok, htau = sensitivity_pass(sec, tau[good], b[good], steps, cur["W"][good],
                                                     cur["R"][good], rows_of(sliding, good))
            tilt_t = _tilts(Rt.reshape((-1,) + Rt.shape[2:])).reshape(Rt.shape[:2] + (-1,))
        _put_rows(cur, good, _linearize(bp, s, use_q, rho))
        W, tilt = cur["W"][good], cur["tilt"][good]
        dw_db, dW_db, db_dW, S = (cur[key][good] for key in ("dw_db", "dW_db", "db_dW", "S"))
        with np.errstate(invalid="ignore", over="ignore"):
            dW_dt = np.moveaxis((Wt - W[:, None]) / htau[:, None, None], 1, -1)
            dw_dt = np.moveaxis((tilt_t - tilt[:, None]) / htau[:, None, None], 1, -1)
        T = cur["T"][good]
        P = cur["P"][good]
        X, rk = _pinv(S @ P, rcond)
        dw_dtau_W = dw_dt - S @ dW_dt                 # dw/dtau at fixed W
        if use_q:  # fitting q: the tau part (chi) only; G's configuration part is the tilt residual's
            G_good = np.zeros((good.size,) + G.shape[1:])
            G_good[:, :, :tau.shape[1]] = -np.linalg.solve(T, P @ (X @ dw_dtau_W))
        else:
            G_good = wrench_sensitivity(T, P, X, dw_dtau_W, psi[good])  # dW_ref/d[tau, psi] (issue 25)
        chi[good] = np.sqrt(np.sum(G_good[:, :, :tau.shape[1]] ** 2, axis=(1, 2)))
        G[good] = G_good
        rank[good] = rk
        sv = np.linalg.svd(S @ T, compute_uv=False)
        full = (sv.shape[1] == 6) & (sv[:, -1] > rcond * sv[:, 0]) if sv.shape[1] == 6 else np.zeros(len(good), bool)
        cond[good] = np.where(full, sv[:, 0] / np.where(full, sv[:, -1], 1.0), 1e16)
        residual[good] = np.linalg.norm(target[good] - tilt, axis=1)
        W_ref[good] = np.linalg.solve(T, W[..., None])[..., 0]
        fin = np.isfinite(W_ref[good]).all(axis=1) & np.isfinite(chi[good]) & tok & converged[good]
        if not fin.all():
            bad = good[~fin]
            converged[bad] = False
            reason[bad] = "no convergence: non-finite result"
            W_ref[bad] = 0.0
            chi[bad] = 0.0
            G[bad] = 0.0
    G[~np.isfinite(G).all(axis=(1, 2))] = 0.0
    return (W_ref, chi, rank, np.minimum(cond, 1e16), residual, converged, reason, b) + \
        tuple(cur[key] for key in LIN_KEYS) + (G,)
