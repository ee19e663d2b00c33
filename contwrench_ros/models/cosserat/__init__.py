"""Cosserat-rod model of a multi-backbone continuum robot (issues 13 and 14).

The robot is a tendon-lumped rod (see ``docs/cosserat.md``): everything that
crosses segment t is one elastic rod (:mod:`.section`), the secondary
backbones are push-pull tendons at their pitch radius (:mod:`.ode`, Rucker &
Webster 2011), solved by shooting on the base internal wrench
(:mod:`.shooting`); :mod:`.outputs` reads psi and the twist off the frames and
:mod:`.inverse` estimates the tip wrench from psi and tau.

``MODEL`` (a :class:`CosseratModel`) is the entry point::

    sol = MODEL.forward(robot, tau, wrench)        # ForwardSolution
    shp = MODEL.shape(robot, sol, 20)              # RodShape (positions, frames)
    est = MODEL.estimate(robot, psi, tau)          # WrenchEstimate

Nothing here imports rclpy or the constant-curvature estimator.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from contwrench_ros.core.arcs import arc_frames
from contwrench_ros.core import parallel
from contwrench_ros.core.linalg import unit_direction
from contwrench_ros.core.robot import Robot
from contwrench_ros.models.base import Model
from contwrench_ros.models.cosserat.inverse import PRIORS, STEP_TOL, solve_inverse
from contwrench_ros.models.cosserat import ode, starts
from contwrench_ros.models.cosserat.ode import DEFAULT_STEPS, shoot
from contwrench_ros.models.cosserat.outputs import (psi_from_rotations, relative_rotations, tilt_from_psi,
                                                   twist_from_rotations)
from contwrench_ros.models.cosserat.results import ForwardSolution, RodShape, WrenchEstimate
from contwrench_ros.models.cosserat.rows import BLOCK_SIZE, MIN_CHUNK, batch as _batch, sliding_rows  # noqa: F401
from contwrench_ros.models.cosserat.rows import _merge_rows, stream_steps as _stream_steps, warm_or_cold
from contwrench_ros.models.cosserat.section import rod_sections, section_table
from contwrench_ros.models.cosserat.shooting import solve_base

__all__ = ["MODEL", "CosseratModel", "ForwardSolution", "WrenchEstimate", "RodShape", "section_table",
           "PRIORS", "DEFAULT_STEPS", "BLOCK_SIZE"]

# From this many samples on a batch estimate is split between helper processes (contwrench_ros.core.parallel):
# about 6 s of work in one process here, against 1-2 s for a helper to start (numba's cache)
PARALLEL_ROWS = 1024
HELPER_WAIT = 5.0  # s a large batch waits for helpers that are still starting
_ROW_OUTPUTS = 17  # wrench (6), chi, rank, cond, residual, valid, base wrench (6)


def _warm_base(warm_start, N: int) -> np.ndarray | None:
    if warm_start is None:
        return None
    base = getattr(warm_start, "base_wrench", warm_start)
    if base is None:
        return None
    base = np.asarray(base, float).reshape(-1, 6)
    if base.shape[0] == 1 and N > 1:
        base = np.repeat(base, N, axis=0)
    if base.shape[0] != N:
        raise ValueError(f"warm_start: expected {N} base wrenches, got {base.shape[0]}")
    return None if not np.isfinite(base).all() else base


def _warm_jacobian(warm_start, N: int) -> np.ndarray | None:
    """The shooting Jacobian carried by a previous :class:`ForwardSolution` (None if absent or unusable)."""
    jac = getattr(warm_start, "shooting_jacobian", None)
    if jac is None:
        return None
    jac = np.asarray(jac, float).reshape(-1, 6, 6)
    if jac.shape[0] == 1 and N > 1:
        jac = np.repeat(jac, N, axis=0)
    if jac.shape[0] != N or not np.isfinite(jac).all():
        return None
    return jac


def _warm_sensitivity(warm_start, N: int, n2: int):
    """The rod sensitivities carried by a previous :class:`WrenchEstimate` (None if absent or unusable)."""
    lin = getattr(warm_start, "rod_sensitivity", None)
    if lin is None:
        return None
    shapes = ((n2, 6), (6, 6), (n2, 6), (6, 6))
    out = []
    for a, shp in zip(lin, shapes):
        a = np.asarray(a, float).reshape((-1,) + shp)
        if a.shape[0] == 1 and N > 1:
            a = np.repeat(a, N, axis=0)
        if a.shape[0] != N or not np.isfinite(a).all() or not a.any():
            return None
        out.append(a)
    return tuple(out)


def _steps(steps: int) -> int:
    if not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ValueError(f"steps: expected a positive integer, got {steps!r}")
    return int(steps)


class CosseratModel(Model):
    """The tendon-lumped Cosserat rod: forward statics, shape and wrench estimation.

    A :class:`~contwrench_ros.models.base.Model` that is not linear in W: it
    has its own :meth:`estimate` and no ``linear_system``.  What depends on
    more than psi for a rod (the joint values, the tip pose, the joint forces
    that hold a pose) is read off a :meth:`forward` solution instead; the
    psi-only methods say so.
    """

    name = "cosserat"
    capabilities = frozenset({"forward", "estimate"})  # shape and q <-> psi need a solution, not psi
    priors = PRIORS

    # ------------------------------------------------------------------ the seam's psi-only questions
    def check(self, robot: Robot, psi: np.ndarray, tau: np.ndarray | None = None) -> np.ndarray:
        """Per-sample reasons ('' when usable) for flat psi (N, 2n) and tau (N, 3n), as :meth:`estimate` checks."""
        psi = np.asarray(psi, float).reshape(-1, robot.n_config)
        reasons = np.full(psi.shape[0], "", dtype=object)
        finite = np.isfinite(psi).all(axis=1)
        if tau is not None:
            finite &= np.isfinite(np.asarray(tau, float).reshape(-1, robot.n_joints)).all(axis=1)
        reasons[~finite] = "input: psi or tau is not finite"
        with np.errstate(invalid="ignore"):
            wild = finite & (np.abs(np.pi / 2 - psi[:, 0::2]) > np.pi).any(axis=1)
        reasons[wild] = "input: a bending angle beyond pi"
        return reasons

    def _not_from_psi(self, what: str):
        return NotImplementedError(
            f"model 'cosserat': {what} of a rod is not a function of the configuration psi alone (it "
            f"depends on the twist and the non-uniform bending): solve MODEL.forward(robot, tau, wrench) "
            f"and read it off the solution")

    def joint_values(self, robot, psi) -> np.ndarray:
        raise self._not_from_psi("the joint values q")

    def configuration_from_joint_values(self, robot, q) -> np.ndarray:
        raise self._not_from_psi("psi(q) (use the configuration topic)")

    def tip_pose(self, robot, psi, tool_offset=None):
        raise self._not_from_psi("the tip pose")

    def joint_forces_for_wrench(self, robot, psi, wrench, preload=0.0, tool_offset=None):
        raise self._not_from_psi("the joint forces that hold a pose")

    # ------------------------------------------------------------------ forward (issue 13)
    def forward(self, robot: Robot, tau, wrench=None, warm_start=None, *, steps: int = DEFAULT_STEPS,
                points_per_segment: int | None = None, stream: bool = False, sliding=None) -> ForwardSolution:
        """Solve the rod under joint forces tau (.., 3n) and tip wrench (.., 6) [default zero].

        ``warm_start``: a previous :class:`ForwardSolution` or base wrenches (.., 6).
        ``stream``: the rows are a stream (a time series); each is warm-started
        from the one before it (see :func:`_stream_steps`), a failed warm start
        restarts cold.  Without it (default) blocks of BLOCK_SIZE rows start cold.
        ``sliding`` (.., 3n) in {-1, 0, +1}, broadcastable to tau: each
        backbone's sliding direction for the capstan friction of the disks
        (``robot.friction_coefficient``; +1 toward the base, 0 unknown or
        still: no friction on it; None: all 0; see :func:`.rows.sliding_rows`).
        Rows that do not converge (or whose input is not finite) get
        ``converged = False``, a ``reason`` and zero outputs, never NaN.
        """
        steps = _steps(steps)
        tau_f, shape = _batch(tau, robot.n_joints, "tau")
        W_f = np.zeros((tau_f.shape[0], 6)) if wrench is None else _batch(wrench, 6, "wrench", shape)[0]
        N, n = tau_f.shape[0], robot.n_segments
        sec = rod_sections(robot)
        sl_f = sliding_rows(sliding, robot.n_joints, shape, sec.friction)
        finite = np.isfinite(tau_f).all(axis=1) & np.isfinite(W_f).all(axis=1)
        base0 = _warm_base(warm_start, N)
        out = {
            "psi": np.zeros((N, 2 * n)), "twist": np.zeros((N, n)), "q": np.zeros((N, 3 * n)),
            "tip_position": np.zeros((N, 3)), "tip_rotation": np.broadcast_to(np.eye(3), (N, 3, 3)).copy(),
            "residual": np.zeros(N), "converged": np.zeros(N, bool), "reason": np.full(N, "", dtype=object),
            "base_wrench": np.zeros((N, 6)), "disk_rotations": np.broadcast_to(np.eye(3), (N, n, 3, 3)).copy(),
        }
        out["reason"][~finite] = "input: tau or wrench is not finite"
        rows = np.flatnonzero(finite)
        if stream and base0 is None:
            schedule = _stream_steps(rows)
        else:
            schedule = ((rows[i:i + BLOCK_SIZE], None) for i in range(0, rows.size, BLOCK_SIZE))

        J0 = _warm_jacobian(warm_start, N)
        jac = np.zeros((N, 6, 6))

        def solve(rows_, b0):
            j0 = None
            if b0 is not None:
                j0 = J0[rows_] if J0 is not None else (jac[prev_rows[0]] if prev_rows[0] is not None else None)
            return solve_base(sec, tau_f[rows_], W_f[rows_], b0, steps, jacobian0=j0,
                              sliding=None if sl_f is None else sl_f[rows_])

        prev_rows = [None]

        for idx, prev in schedule:
            if base0 is not None:
                warm, b0 = np.ones(idx.size, bool), base0[idx]
            elif prev is not None:
                warm = (prev >= 0) & out["converged"][np.maximum(prev, 0)]
                b0 = out["base_wrench"][np.maximum(prev, 0)]
            else:
                warm, b0 = np.zeros(idx.size, bool), None
            prev_rows[0] = prev if prev is not None and base0 is None and warm.all() else None
            sol = warm_or_cold(solve, idx, warm, b0, 4)
            jac[idx] = sol.jacobian
            ok = sol.converged
            rel = relative_rotations(sol.shot.disk_rotations)
            good = idx[ok]
            out["psi"][good] = psi_from_rotations(rel)[ok]
            out["twist"][good] = twist_from_rotations(rel)[ok]
            out["q"][good] = sol.shot.q[ok]
            out["tip_position"][good] = sol.shot.disk_positions[ok, -1]
            out["tip_rotation"][good] = sol.shot.disk_rotations[ok, -1]
            out["disk_rotations"][good] = rel[ok]
            out["base_wrench"][good] = sol.base[ok]
            out["residual"][idx] = sol.residual
            out["converged"][idx] = ok
            out["reason"][idx] = sol.reason
        result = ForwardSolution(**{k: v.reshape(shape + v.shape[1:]) for k, v in out.items()})
        result.tau = tau_f.reshape(shape + (robot.n_joints,))
        result.sliding = None if sl_f is None else sl_f.reshape(shape + (robot.n_joints,))
        # dW/db of the shooting (last computed), reused by a warm start from this solution
        result.shooting_jacobian = jac.reshape(shape + (6, 6))
        if points_per_segment is not None:
            result.shape = self.shape(robot, result, points_per_segment, steps=steps)
        return result

    # ------------------------------------------------------------------ shape
    def shape(self, robot: Robot, solution, points_per_segment: int = 20, *, tau=None,
              steps: int = DEFAULT_STEPS, sliding=None) -> RodShape:
        """Positions (.., n m + 1, 3) and frames (.., n m + 1, 3, 3) along the arc, base first.

        ``solution``: a :class:`ForwardSolution` (the rod re-integrated from its
        base wrench under its tau, or ``tau`` given), or a configuration psi
        (.., 2n), drawn as untwisted circular arcs (the rod's own shape needs
        tau and the wrench: pass a solution for it).  ``sliding``: as in
        :meth:`forward` (default: the solution's own).
        """
        m = int(points_per_segment)
        if m < 1:
            raise ValueError(f"points_per_segment: expected a positive integer, got {points_per_segment!r}")
        L = np.asarray(robot.lengths, float)
        s_all = np.concatenate([[0.0]] + [L[:t].sum() + L[t] * np.arange(1, m + 1) / m for t in range(len(L))])
        if isinstance(solution, ForwardSolution):
            tau = getattr(solution, "tau", None) if tau is None else tau
            if tau is None:
                raise ValueError("tau: the solution carries no tau; pass tau=")
            tau_f, shape = _batch(tau, robot.n_joints, "tau")
            base = np.asarray(solution.base_wrench, float).reshape(-1, 6)
            sliding = getattr(solution, "sliding", None) if sliding is None else sliding
            sl_f = sliding_rows(sliding, robot.n_joints, shape, rod_sections(robot).friction)
            fine = max(_steps(steps), m)
            fine = m * math.ceil(fine / m)
            shot = shoot(rod_sections(robot), tau_f, base, fine, record=True, sliding=sl_f)
            pick = np.concatenate([[0]] + [t * fine + (fine // m) * np.arange(1, m + 1) for t in range(len(L))])
            path = shot.path[:, pick]
            P, R = path[..., :3], path[..., 3:12].reshape(path.shape[:2] + (3, 3))
            return RodShape(s_all, P.reshape(shape + P.shape[1:]), R.reshape(shape + R.shape[1:]))
        psi_f, shape = _batch(solution, robot.n_config, "psi")
        return _arc_shape(psi_f, L, m, s_all, shape)

    # ------------------------------------------------------------------ inverse (issue 14)
    def estimate(self, robot: Robot, psi, tau, prior: str = "min_norm", direction: Sequence[float] | None = None,
                 tool_offset: Sequence[float] | None = None, rcond: float = 1e-6, warm_start=None, *,
                 subtract_offsets: bool = True, steps: int = DEFAULT_STEPS, stream: bool = True,
                 prior_options=None, parallel: bool = True, joint_values=None, sliding=None,
                 tracker_weight: float | None = None, step_tol: float = STEP_TOL) -> WrenchEstimate:
        """Tip wrench W (.., 6) with which the rod under tau (.., 3n) has psi (.., 2n).

        ``joint_values`` q (.., 3n): estimate from (q, tau) instead (no
        tracker; ``psi`` is not used and may be None): W with which the rod
        under tau has the joint values q (``residual`` in m).  tau is
        corrected by the description's load-cell offsets and gains first
        (:meth:`~contwrench_ros.core.robot.Robot.corrected_joint_forces`).
        ``sliding`` (.., 3n): each backbone's sliding direction, as in
        :meth:`forward` (capstan friction with ``robot.friction_coefficient``).
        ``tracker_weight`` rho (m/rad) with ``joint_values`` and ``psi``: both fused, W fitting [q; rho w] (w
        the tilts of psi; rho = encoder noise / tracker noise, :func:`.inverse.tilt_weight`); ``residual`` in m.
        ``step_tol``: the convergence rule of :func:`.inverse.solve_inverse` (looser online: the rod worker).

        With ``stream`` (default) the batch is a time series: it is cut into
        up to BLOCK_SIZE chunks solved side by side, each sample warm-started
        from the one before it in its chunk (:func:`_stream_steps`); a sample
        that fails restarts cold.  Without it, blocks of BLOCK_SIZE samples
        start cold.  ``warm_start``: a previous estimate or base wrenches (.., 6).
        The result carries ``base_wrench`` (.., 6) for the next warm start.
        ``prior_options``: the estimator's options of the prior (its
        ``direction`` is used when ``direction`` is not given).  A batch of
        PARALLEL_ROWS samples or more without ``warm_start`` is split into
        contiguous shares between helper processes (each share a stream of
        its own; ``parallel`` False: all here); the results agree to the
        solver's tolerance, not bit for bit (a share's first sample starts cold).
        """
        if direction is None and prior_options is not None:
            direction = getattr(prior_options, "direction", None)
        if prior not in PRIORS:
            raise ValueError(f"prior: unknown prior {prior!r}; choose one of {', '.join(PRIORS)}")
        if not rcond > 0.0:
            raise ValueError(f"rcond: must be > 0, got {rcond}")
        steps = _steps(steps)
        u = unit_direction(direction) if prior == "direction" else None
        if tool_offset is not None:
            tool_offset = np.asarray(tool_offset, float).reshape(3)
            if not np.isfinite(tool_offset).all():
                raise ValueError("tool_offset: must be finite")
        from_q = joint_values is not None
        fused = tracker_weight is not None
        if fused and (not from_q or psi is None or not float(tracker_weight) > 0.0):
            raise ValueError("tracker_weight: fusing needs joint_values, psi and a weight > 0 (m/rad)")
        psi_f, shape = _batch(joint_values if from_q else psi, robot.n_joints if from_q else robot.n_config,
                              "q" if from_q else "psi")
        if fused:  # the measured values of a row: q (3n), then psi (2n)
            psi_f = np.concatenate([psi_f, _batch(psi, robot.n_config, "psi", shape)[0]], axis=1)
        tau_f, _ = _batch(tau, robot.n_joints, "tau", shape)
        if subtract_offsets:
            tau_f = robot.corrected_joint_forces(tau_f)
        N = psi_f.shape[0]
        sec = rod_sections(robot)
        sl_f = sliding_rows(sliding, robot.n_joints, shape, sec.friction)
        if parallel and warm_start is None and N >= PARALLEL_ROWS:
            return self._estimate_in_helpers(robot, psi_f, tau_f, shape, prior, u, tool_offset, rcond,
                                             steps, stream, from_q, sl_f, tracker_weight)
        base0 = _warm_base(warm_start, N)
        fields = {"wrench": np.zeros((N, 6)), "chi": np.zeros(N), "rank": np.zeros(N, np.int64),
                  "cond": np.full(N, 1e16), "residual": np.zeros(N), "valid": np.zeros(N, bool),
                  "reason": np.full(N, "", dtype=object), "base": np.zeros((N, 6))}
        finite = np.isfinite(psi_f).all(axis=1) & np.isfinite(tau_f).all(axis=1)
        fields["reason"][~finite] = "input: q or tau is not finite" if from_q else "input: psi or tau is not finite"
        tilts_at = robot.n_joints if fused else 0  # where psi starts in a row (fused: after q)
        bent = (np.abs(np.pi / 2 - psi_f[:, tilts_at::2]).max(axis=1) if N and (fused or not from_q)
                else np.zeros(N))
        wild = finite & (bent > np.pi)
        fields["reason"][wild] = "input: a bending angle beyond pi"
        rows = np.flatnonzero(finite & ~wild)
        if stream and base0 is None:
            schedule = _stream_steps(rows)
        else:
            schedule = ((rows[i:i + BLOCK_SIZE], None) for i in range(0, rows.size, BLOCK_SIZE))

        n2 = psi_f.shape[1]  # measured values: 2n tilts, 3n joint values, or both (fused)
        lin = [np.zeros((N, n2, 6)), np.zeros((N, 6, 6)), np.zeros((N, n2, 6)), np.zeros((N, 6, 6))]
        lin_given = _warm_sensitivity(warm_start, N, n2)
        lin_from = [None]  # rows whose sensitivities the current step's warm rows reuse
        sens = np.zeros((N, 6, robot.n_joints + robot.n_config))
        ambiguous, alternative = np.zeros(N, bool), np.zeros((N, 6))  # cold samples with several solutions

        def solve(rows_, b0):
            lin0 = None
            if b0 is not None:
                if lin_given is not None:
                    lin0 = tuple(a[rows_] for a in lin_given)
                elif lin_from[0] is not None:
                    lin0 = tuple(a[lin_from[0]] for a in lin)
            res = inverse_rows(rows_, b0, lin0)
            if b0 is None and ode.KINK_LOADS and not res[5].all():
                # a cold start that failed: again from the solution of the first revision's junction rule
                # (no kink loads), where strongly twisted poses leave the unloaded start's basin
                bad = np.flatnonzero(~res[5])
                with ode.first_revision_junctions():
                    start = inverse_rows(rows_[bad], None, None, final=False)
                good = np.flatnonzero(start[5])
                if good.size:
                    res = _merge_rows(res, inverse_rows(rows_[bad[good]], start[7][good], None), bad[good])
            if b0 is None and len(starts.COLD_STARTS) > 1 and prior == "min_norm":
                res = cold_starts(rows_, res)
            return res

        def cold_starts(rows_, res):
            # the other starts of a cold estimate (starts.py); the least-moment exact solution is kept
            sl = None if sl_f is None else sl_f[rows_]
            unloaded = solve_base(sec, tau_f[rows_], np.zeros((rows_.size, 6)), None, steps, sliding=sl)
            bases = starts.start_bases(sec, tau_f[rows_], unloaded,
                                       lambda: inverse_rows(rows_, None, None, final=False, prior_="force",
                                                            iterations=starts.FORCE_FIT_ITERATIONS),
                                       steps, sl)
            found = [res] + [inverse_rows(rows_, b, None) for b in bases.values()]
            pick, amb, alt = starts.choose(found, sec, from_q)
            for c in range(1, len(found)):
                take = np.flatnonzero(pick == c)
                if take.size:
                    res = _merge_rows(res, tuple(None if a is None else a[take] for a in found[c]), take)
            ambiguous[rows_] = amb
            alternative[rows_] = alt
            return res

        def inverse_rows(rows_, b0, lin0, final=True, prior_=prior, iterations=None):
            sl = None if sl_f is None else sl_f[rows_]
            if from_q:
                nq = robot.n_joints
                return solve_inverse(sec, robot, psi_f[rows_, nq:] if fused else None, tau_f[rows_], prior_, u,
                                     tool_offset, rcond, b0, steps, iterations, lin0=lin0,
                                     joint_values=psi_f[rows_, :nq], sliding=sl, final=final,
                                     tilt_weight=tracker_weight, step_tol=step_tol)
            return solve_inverse(sec, robot, psi_f[rows_], tau_f[rows_], prior_, u, tool_offset, rcond, b0, steps,
                                 iterations, lin0=lin0, sliding=sl, final=final, step_tol=step_tol)

        before = np.full(N, -1)  # a stream's row before each row (the secant predictor's second point)
        x_f = None  # a stream's measured values for the secant: tau, q and/or the tilts (psi's wrap by 2 pi)
        if stream and base0 is None:
            x_f = np.hstack([tau_f] + ([psi_f[:, :robot.n_joints]] if from_q else [])
                            + ([tilt_from_psi(psi_f[:, tilts_at:])] if fused or not from_q else []))
        for idx, prev in schedule:
            if base0 is not None:
                warm, b0 = np.ones(idx.size, bool), base0[idx]
            elif prev is not None:
                p = np.maximum(prev, 0)
                warm = (prev >= 0) & fields["valid"][p]
                before[idx] = np.where(warm, prev, -1)
                b0 = fields["base"][p]
                pp = before[p]
                sec2 = warm & (pp >= 0) & fields["valid"][np.maximum(pp, 0)]
                if sec2.any():  # along the branch (starts.secant_start)
                    i, j, k, b0 = idx[sec2], p[sec2], pp[sec2], b0.copy()
                    b0[sec2] = starts.secant_start(fields["base"][j], fields["base"][k], x_f[i], x_f[j], x_f[k])
            else:
                warm, b0 = np.zeros(idx.size, bool), None
            lin_from[0] = prev if prev is not None and base0 is None and warm.all() else None
            res = warm_or_cold(solve, idx, warm, b0, 5)
            for a, val in zip(lin, res[8:12]):
                a[idx] = val
            sens[idx] = res[12]
            W, chi, rank, cond, residual, conv, reason, base = res[:8]
            for key, val in zip(("wrench", "chi", "rank", "cond", "residual", "valid", "reason", "base"), res[:8]):
                fields[key][idx] = val
        fields["wrench"][~fields["valid"]] = 0.0
        base = fields.pop("base")
        est = WrenchEstimate(**{k: v.reshape(shape + v.shape[1:]) for k, v in fields.items()}, prior=prior,
                             model=self.name)
        est.base_wrench = base.reshape(shape + (6,))
        est.ambiguous = (ambiguous & fields["valid"]).reshape(shape)
        est.alternative_wrench = np.where(est.ambiguous.reshape(-1, 1), alternative, 0.0).reshape(shape + (6,))
        # the sensitivities at each solution, reused by a warm start from this estimate
        est.rod_sensitivity = tuple(a.reshape(shape + a.shape[1:]) for a in lin)
        est.wrench_sensitivity = np.where(fields["valid"][:, None, None], sens, 0.0).reshape(  # dW/d[tau, psi]
            shape + sens.shape[1:])  # at each solution (models/cosserat/sensitivity.py), zero where not valid
        return est

    def _estimate_in_helpers(self, robot, psi_f, tau_f, shape, prior, u, tool_offset, rcond, steps,
                             stream, from_q=False, sliding=None, tracker_weight=None) -> WrenchEstimate:
        """A large batch split between helper processes (:func:`_estimate_rows` on each share).

        The sliding directions travel as a row input beside psi and tau (zeros: none).
        """
        sl = np.zeros_like(tau_f) if sliding is None else sliding
        out, why = parallel.map_rows(_estimate_rows, (psi_f, tau_f, sl), _ROW_OUTPUTS,
                                     (robot, prior, u, tool_offset, rcond, steps, stream, from_q, tracker_weight),
                                     min_rows=PARALLEL_ROWS, wait=HELPER_WAIT)
        N = psi_f.shape[0]
        reason = np.full(N, "", dtype=object)
        reason[list(why)] = list(why.values())
        fields = {"wrench": out[:, :6], "chi": out[:, 6], "rank": out[:, 7].astype(np.int64),
                  "cond": out[:, 8], "residual": out[:, 9], "valid": out[:, 10] != 0.0, "reason": reason}
        est = WrenchEstimate(**{k: v.reshape(shape + v.shape[1:]) for k, v in fields.items()}, prior=prior,
                             model=self.name)
        est.base_wrench = out[:, 11:17].reshape(shape + (6,))
        est.rod_sensitivity = None  # not sent back: a warm start from it integrates its first Jacobian
        est.wrench_sensitivity = None  # not sent back either (a stream of one process has it)
        return est


def _estimate_rows(psi: np.ndarray, tau: np.ndarray, sliding: np.ndarray, robot: Robot, prior: str, direction,
                   tool_offset, rcond: float, steps: int, stream: bool, from_q: bool = False,
                   tracker_weight: float | None = None):
    """One share of a large batch, for :func:`~contwrench_ros.core.parallel.map_rows` (offsets already off;
    ``psi`` holds q with ``from_q``, q then psi with ``tracker_weight``; ``sliding`` (rows, 3n), zeros where
    no backbone slides)."""
    nq = robot.n_joints
    q = (psi[:, :nq] if tracker_weight is not None else psi) if from_q else None
    psi = psi[:, nq:] if tracker_weight is not None else (None if from_q else psi)
    est = CosseratModel().estimate(robot, psi, tau, prior=prior, direction=direction,
                                   tool_offset=tool_offset, rcond=float(rcond), subtract_offsets=False,
                                   steps=int(steps), stream=bool(stream), parallel=False,
                                   joint_values=q, sliding=sliding, tracker_weight=tracker_weight)
    out = np.column_stack([est.wrench, est.chi, est.rank, est.cond, est.residual, est.valid,
                           est.base_wrench])
    why = {int(j): str(est.reason[j]) for j in np.flatnonzero(~est.valid)}
    return out, why


def _arc_shape(psi: np.ndarray, L: np.ndarray, m: int, s_all: np.ndarray, shape: tuple) -> RodShape:
    """Untwisted circular arcs of a configuration (Rz(-d) Ry(phi s/L) Rz(d) along each segment)."""
    N = psi.shape[0]
    P = np.zeros((N, 1, 3))
    R = np.broadcast_to(np.eye(3), (N, 1, 3, 3)).copy()
    pos, rot = [P[:, 0]], [R[:, 0]]
    P0, R0 = P[:, 0], R[:, 0]
    frac = np.arange(1, m + 1) / m
    for t in range(len(L)):
        local, Rl = arc_frames(np.pi / 2 - psi[:, 2 * t], psi[:, 2 * t + 1], L[t], frac)
        Pg = P0[:, None] + np.einsum("nij,nmj->nmi", R0, local)
        Rg = np.einsum("nij,nmjk->nmik", R0, Rl)
        pos += list(np.moveaxis(Pg, 1, 0))
        rot += list(np.moveaxis(Rg, 1, 0))
        P0, R0 = Pg[:, -1], Rg[:, -1]
    Pa, Ra = np.stack(pos, 1), np.stack(rot, 1)
    return RodShape(s_all, Pa.reshape(shape + Pa.shape[1:]), Ra.reshape(shape + Ra.shape[1:]))


MODEL = CosseratModel()
