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
from typing import Any, Sequence

import numpy as np

from ...robot import Robot
from ..base import Model
from .inverse import PRIORS, solve_inverse
from .ode import DEFAULT_STEPS, shoot
from .outputs import psi_from_rotations, relative_rotations, twist_from_rotations
from .results import ForwardSolution, RodShape, WrenchEstimate
from .section import rod_sections, section_table
from .shooting import solve_base

__all__ = ["MODEL", "CosseratModel", "ForwardSolution", "WrenchEstimate", "RodShape", "section_table",
           "PRIORS", "DEFAULT_STEPS", "BLOCK_SIZE"]

BLOCK_SIZE = 32  # samples solved together (vectorized) in a batch


def _batch(values: Any, size: int, name: str, batch_shape: tuple | None = None):
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != size:
        raise ValueError(f"{name}: expected {size} values per sample, got shape {arr.shape}")
    shape = arr.shape[:-1]
    if batch_shape is not None and shape != batch_shape:
        try:
            arr = np.broadcast_to(arr, batch_shape + (size,))
        except ValueError:
            raise ValueError(f"{name}: batch shape {shape} does not match {batch_shape}") from None
        shape = batch_shape
    return np.ascontiguousarray(arr.reshape(-1, size)), shape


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
                points_per_segment: int | None = None) -> ForwardSolution:
        """Solve the rod under joint forces tau (.., 3n) and tip wrench (.., 6) [default zero].

        ``warm_start``: a previous :class:`ForwardSolution` or base wrenches (.., 6).
        Rows that do not converge (or whose input is not finite) get
        ``converged = False``, a ``reason`` and zero outputs, never NaN.
        """
        steps = _steps(steps)
        tau_f, shape = _batch(tau, robot.n_joints, "tau")
        W_f = np.zeros((tau_f.shape[0], 6)) if wrench is None else _batch(wrench, 6, "wrench", shape)[0]
        N, n = tau_f.shape[0], robot.n_segments
        sec = rod_sections(robot)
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
        for i in range(0, rows.size, BLOCK_SIZE):
            idx = rows[i:i + BLOCK_SIZE]
            b0 = None if base0 is None else base0[idx]
            sol = solve_base(sec, tau_f[idx], W_f[idx], b0, steps)
            if b0 is not None and not sol.converged.all():  # a warm start that failed restarts cold
                redo = np.flatnonzero(~sol.converged)
                cold = solve_base(sec, tau_f[idx[redo]], W_f[idx[redo]], None, steps)
                sol = _merge(sol, cold, redo)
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
        if points_per_segment is not None:
            result.shape = self.shape(robot, result, points_per_segment, steps=steps)
        return result

    # ------------------------------------------------------------------ shape
    def shape(self, robot: Robot, solution, points_per_segment: int = 20, *, tau=None,
              steps: int = DEFAULT_STEPS) -> RodShape:
        """Positions (.., n m + 1, 3) and frames (.., n m + 1, 3, 3) along the arc, base first.

        ``solution``: a :class:`ForwardSolution` (the rod re-integrated from its
        base wrench under its tau, or ``tau`` given), or a configuration psi
        (.., 2n), drawn as untwisted circular arcs (the rod's own shape needs
        tau and the wrench: pass a solution for it).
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
            fine = max(_steps(steps), m)
            fine = m * math.ceil(fine / m)
            shot = shoot(rod_sections(robot), tau_f, base, fine, record=True)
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
                 prior_options=None) -> WrenchEstimate:
        """Tip wrench W (.., 6) with which the rod under tau (.., 3n) has psi (.., 2n).

        A batch is solved in blocks of BLOCK_SIZE samples at once; with
        ``stream`` each block starts from the previous block's solutions (a
        stream changes little between them), a sample that fails restarts
        cold.  ``warm_start``: a previous estimate or base wrenches (.., 6).
        The result carries ``base_wrench`` (.., 6) for the next warm start.
        ``prior_options``: the estimator's options of the prior (its
        ``direction`` is used when ``direction`` is not given).
        """
        if direction is None and prior_options is not None:
            direction = getattr(prior_options, "direction", None)
        if prior not in PRIORS:
            raise ValueError(f"prior: unknown prior {prior!r}; choose one of {', '.join(PRIORS)}")
        if not rcond > 0.0:
            raise ValueError(f"rcond: must be > 0, got {rcond}")
        steps = _steps(steps)
        u = None
        if prior == "direction":
            if direction is None:
                raise ValueError("direction: the 'direction' prior needs a force direction")
            u = np.asarray(direction, float).reshape(3)
            norm = float(np.linalg.norm(u))
            if not math.isfinite(norm) or norm == 0.0:
                raise ValueError(f"direction: must be a finite nonzero vector, got {list(u)}")
            u = u / norm
        if tool_offset is not None:
            tool_offset = np.asarray(tool_offset, float).reshape(3)
            if not np.isfinite(tool_offset).all():
                raise ValueError("tool_offset: must be finite")
        psi_f, shape = _batch(psi, robot.n_config, "psi")
        tau_f, _ = _batch(tau, robot.n_joints, "tau", shape)
        if subtract_offsets and robot.has_load_cell_offsets:
            tau_f = tau_f - robot.load_cell_offsets
        N = psi_f.shape[0]
        sec = rod_sections(robot)
        base0 = _warm_base(warm_start, N)
        fields = {"wrench": np.zeros((N, 6)), "chi": np.zeros(N), "rank": np.zeros(N, np.int64),
                  "cond": np.full(N, 1e16), "residual": np.zeros(N), "valid": np.zeros(N, bool),
                  "reason": np.full(N, "", dtype=object), "base": np.zeros((N, 6))}
        finite = np.isfinite(psi_f).all(axis=1) & np.isfinite(tau_f).all(axis=1)
        fields["reason"][~finite] = "input: psi or tau is not finite"
        bent = np.abs(np.pi / 2 - psi_f[:, 0::2]).max(axis=1) if N else np.zeros(0)
        wild = finite & (bent > np.pi)
        fields["reason"][wild] = "input: a bending angle beyond pi"
        rows = np.flatnonzero(finite & ~wild)
        previous = None
        for i in range(0, rows.size, BLOCK_SIZE):
            idx = rows[i:i + BLOCK_SIZE]
            b0 = None
            if base0 is not None:
                b0 = base0[idx]
            elif stream and previous is not None:
                b0 = previous[:idx.size] if previous.shape[0] >= idx.size else \
                    np.concatenate([previous, np.repeat(previous[-1:], idx.size - previous.shape[0], 0)])
            res = solve_inverse(sec, robot, psi_f[idx], tau_f[idx], prior, u, tool_offset, rcond, b0, steps)
            if b0 is not None and not res[5].all():
                redo = np.flatnonzero(~res[5])
                cold = solve_inverse(sec, robot, psi_f[idx[redo]], tau_f[idx[redo]], prior, u, tool_offset, rcond,
                                     None, steps)
                res = tuple(_put(a, c, redo) for a, c in zip(res, cold))
            W, chi, rank, cond, residual, conv, reason, base = res
            for key, val in zip(("wrench", "chi", "rank", "cond", "residual", "valid", "reason", "base"), res):
                fields[key][idx] = val
            if conv.any():
                previous = np.where(conv[:, None], base, base[conv][-1])
        fields["wrench"][~fields["valid"]] = 0.0
        base = fields.pop("base")
        est = WrenchEstimate(**{k: v.reshape(shape + v.shape[1:]) for k, v in fields.items()}, prior=prior,
                             model=self.name)
        est.base_wrench = base.reshape(shape + (6,))
        return est


def _put(a: np.ndarray, c: np.ndarray, rows: np.ndarray) -> np.ndarray:
    a = a.copy()
    a[rows] = c
    return a


def _merge(sol, cold, rows):
    from .shooting import BaseSolve
    from .ode import Shot
    shot = Shot(*(_put(x, y, rows) for x, y in zip(sol.shot[:4], cold.shot[:4])),
                _put(sol.shot.ok, cold.shot.ok, rows), None)
    return BaseSolve(_put(sol.base, cold.base, rows), shot, _put(sol.jacobian, cold.jacobian, rows),
                     _put(sol.residual, cold.residual, rows), _put(sol.converged, cold.converged, rows),
                     _put(sol.reason, cold.reason, rows))


def _arc_shape(psi: np.ndarray, L: np.ndarray, m: int, s_all: np.ndarray, shape: tuple) -> RodShape:
    """Untwisted circular arcs of a configuration (Rz(-d) Ry(phi s/L) Rz(d) along each segment)."""
    N = psi.shape[0]
    P = np.zeros((N, 1, 3))
    R = np.broadcast_to(np.eye(3), (N, 1, 3, 3)).copy()
    pos, rot = [P[:, 0]], [R[:, 0]]
    P0, R0 = P[:, 0], R[:, 0]
    frac = np.arange(1, m + 1) / m
    for t in range(len(L)):
        phi = (np.pi / 2 - psi[:, 2 * t])[:, None] * frac
        d = psi[:, 2 * t + 1][:, None] * np.ones_like(frac)
        cd, sd, cp, sp = np.cos(d), np.sin(d), np.cos(phi), np.sin(phi)
        small = np.abs(phi) < 1e-8
        safe = np.where(small, 1.0, phi)
        lat = np.where(small, 0.5 * phi, (1 - cp) / safe) * L[t] * frac
        ax = np.where(small, 1.0, sp / safe) * L[t] * frac
        local = np.stack([cd * lat, -sd * lat, ax], -1)
        Rl = np.empty(phi.shape + (3, 3))
        # Rz(-d) Ry(phi) Rz(d)
        Rl[..., 0, 0] = cd * cd * cp + sd * sd
        Rl[..., 0, 1] = -cd * sd * cp + cd * sd
        Rl[..., 0, 2] = cd * sp
        Rl[..., 1, 0] = -sd * cd * cp + sd * cd
        Rl[..., 1, 1] = sd * sd * cp + cd * cd
        Rl[..., 1, 2] = -sd * sp
        Rl[..., 2, 0] = -sp * cd
        Rl[..., 2, 1] = sp * sd
        Rl[..., 2, 2] = cp
        Pg = P0[:, None] + np.einsum("nij,nmj->nmi", R0, local)
        Rg = np.einsum("nij,nmjk->nmik", R0, Rl)
        pos += list(np.moveaxis(Pg, 1, 0))
        rot += list(np.moveaxis(Rg, 1, 0))
        P0, R0 = Pg[:, -1], Rg[:, -1]
    Pa, Ra = np.stack(pos, 1), np.stack(rot, 1)
    return RodShape(s_all, Pa.reshape(shape + Pa.shape[1:]), Ra.reshape(shape + Ra.shape[1:]))


MODEL = CosseratModel()
