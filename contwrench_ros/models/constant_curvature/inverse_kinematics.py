"""Numerical inverse kinematics: a tool-point position and a probe direction.

The palpation experiment (Xu & Simaan 2010, Sections III-D and V-B) needs the
configuration psi that puts the probe tip at a point of the tissue surface with
the probe along the surface normal: 3 position + 2 direction constraints, so a
6-DoF robot keeps one redundant freedom (the roll about the probe).

Method: damped least squares (Levenberg-Marquardt) on the task Jacobian
``[J_v; w J_w]`` built from J_nx (general (6), (8); ``kinematics.jacobian_x``
with the tool offset), with the error ``[p* - p; w (z x d*)]`` (``z`` the
probe axis of the end disk in {b1}, ``d*`` the wanted direction, ``w`` a
length that weighs radians against metres).  Every step runs on the whole
batch of targets at once; each target keeps its own damping, raised when a
step does not lower its error.  Starting points come from the nearest of a
fixed, seeded set of sampled configurations.  Bending angles are kept in
``[0, max_bending]`` (a negative bending angle is the same shape with delta
turned by pi) and delta in ``(-pi, pi]``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from contwrench_ros.models.constant_curvature.kinematics import THETA_0, evaluate, joint_values
from contwrench_ros.core.robot import Robot

__all__ = ["IKResult", "solve_ik", "canonical_configuration", "probe_axis", "joint_commands"]


@dataclass(eq=False)
class IKResult:
    """Solutions of :func:`solve_ik`, one row per target."""

    psi: np.ndarray              # (N, 2n)
    position_error: np.ndarray   # (N,) m
    direction_error: np.ndarray  # (N,) rad
    converged: np.ndarray        # (N,) bool
    iterations: int


def canonical_configuration(psi: np.ndarray) -> np.ndarray:
    """Same shapes with every bending angle >= 0 and delta in (-pi, pi]."""
    psi = np.array(psi, dtype=float)
    phi = THETA_0 - psi[..., 0::2]
    delta = psi[..., 1::2] + np.where(phi < 0.0, np.pi, 0.0)
    psi[..., 0::2] = THETA_0 - np.abs(phi)
    psi[..., 1::2] = np.pi - np.mod(np.pi - delta, 2.0 * np.pi)
    return psi


def joint_commands(robot: Robot, psi: np.ndarray, tau=None) -> np.ndarray:
    """The joint positions (..., 3n) [m] an actuator must reach for the configuration psi (..., 2n).

    The backbone paths' q(psi) (the constant-curvature map, ``kinematics.joint_values``) plus the
    stretch of the actuation lines under the joint forces tau (..., 3n) [N] (the corrected forces the
    lines carry; tension negative) that hold the pose: ``q = q_path + actuation_compliance * tau``
    (:meth:`~contwrench_ros.core.robot.Robot.measured_joint_values`); without tau or compliance, q_path.
    """
    q_path = joint_values(robot, np.asarray(psi, float))
    return q_path if tau is None else robot.measured_joint_values(q_path, np.asarray(tau, float))


def probe_axis(robot: Robot, psi: np.ndarray, axis: Sequence[float] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """Direction in {b1} (..., 3) of a unit ``axis`` of the distal end-disk frame."""
    state = evaluate(robot, psi)
    return state.restore(state.tip_rotation @ np.asarray(axis, float))


def _pose(robot: Robot, psi: np.ndarray, tool: np.ndarray, axis: np.ndarray):
    state = evaluate(robot, psi, tool)
    return state.reference_point, state.tip_rotation @ axis, state.jacobian_x


def _seed_configurations(robot: Robot, count: int, max_bending: float, rng_seed: int) -> np.ndarray:
    rng = np.random.default_rng(rng_seed)
    n = robot.n_segments
    phi = rng.uniform(0.0, max_bending, size=(count, n))
    delta = rng.uniform(-np.pi, np.pi, size=(count, n))
    psi = np.empty((count, 2 * n))
    psi[:, 0::2] = THETA_0 - phi
    psi[:, 1::2] = delta
    return psi


def solve_ik(robot: Robot, position, direction=None, *, tool_offset: Sequence[float] | None = None,
             axis: Sequence[float] = (0.0, 0.0, 1.0), psi0=None, direction_weight: float = 0.02,
             max_bending: float = np.radians(120.0), max_iterations: int = 200,
             position_tolerance: float = 1e-7, direction_tolerance: float = 1e-6,
             seeds: int = 4000, seed: int = 0, restarts: int = 8) -> IKResult:
    """Configurations that put the tool point at ``position`` (N, 3) with ``axis`` along ``direction``.

    ``direction`` (N, 3) in {b1} (normalized here) may be None for a
    position-only solve.  ``psi0`` (N, 2n) or (2n,) gives starting points;
    otherwise the nearest of ``seeds`` sampled configurations is used, and
    targets that did not converge are tried again from up to ``restarts``
    fresh seed sets (the best solution is kept).  ``converged`` is True where
    both errors are within ten times their tolerances.
    """
    kw = dict(tool_offset=tool_offset, axis=axis, direction_weight=direction_weight,
              max_bending=max_bending, max_iterations=max_iterations,
              position_tolerance=position_tolerance, direction_tolerance=direction_tolerance, seeds=seeds)
    best = _solve_once(robot, position, direction, psi0=psi0, seed=seed, **kw)
    pos = np.atleast_2d(np.asarray(position, dtype=float))
    dirs = None if direction is None else np.broadcast_to(np.asarray(direction, float), pos.shape)
    for attempt in range(1, restarts + 1 if psi0 is None else 1):
        todo = np.flatnonzero(~best.converged)
        if todo.size == 0:
            break
        again = _solve_once(robot, pos[todo], None if dirs is None else dirs[todo], psi0=None,
                            seed=seed + attempt, **kw)
        old = best.position_error[todo] + direction_weight * best.direction_error[todo]
        new = again.position_error + direction_weight * again.direction_error
        sel = new < old
        take = todo[sel]
        best.psi[take] = again.psi[sel]
        best.position_error[take] = again.position_error[sel]
        best.direction_error[take] = again.direction_error[sel]
        best.converged[take] = again.converged[sel]
        best.iterations = max(best.iterations, again.iterations)
    return best


def _solve_once(robot: Robot, position, direction, *, tool_offset, axis, psi0, direction_weight,
                max_bending, max_iterations, position_tolerance, direction_tolerance, seeds, seed) -> IKResult:
    target_p = np.atleast_2d(np.asarray(position, dtype=float))
    N = target_p.shape[0]
    if target_p.shape != (N, 3) or not np.isfinite(target_p).all():
        raise ValueError(f"position: expected finite (N, 3) values, got shape {target_p.shape}")
    use_dir = direction is not None
    if use_dir:
        target_d = np.broadcast_to(np.asarray(direction, dtype=float), (N, 3)).copy()
        norm = np.linalg.norm(target_d, axis=1, keepdims=True)
        if not (np.isfinite(norm).all() and (norm > 0).all()):
            raise ValueError("direction: every direction must be a finite nonzero vector")
        target_d /= norm
    else:
        target_d = np.zeros((N, 3))
    tool = np.zeros(3) if tool_offset is None else np.asarray(tool_offset, float).reshape(3)
    ax = np.asarray(axis, float).reshape(3)
    ax = ax / np.linalg.norm(ax)
    w = float(direction_weight) if use_dir else 0.0

    def errors(p, z, rows=slice(None)):
        ep = target_p[rows] - p
        ed = w * np.cross(z, target_d[rows]) if use_dir else np.zeros_like(ep)
        if use_dir:  # pointing backwards: cross product vanishes, push away with a perpendicular
            back = np.einsum("ni,ni->n", z, target_d[rows]) < 0.0
            if back.any():
                perp = np.cross(z[back], np.array([1.0, 0.0, 0.0]))
                small = np.linalg.norm(perp, axis=1) < 1e-6
                perp[small] = np.cross(z[back][small], np.array([0.0, 1.0, 0.0]))
                ed[back] = w * perp / np.linalg.norm(perp, axis=1, keepdims=True)
        return np.concatenate([ep, ed], axis=1)

    if psi0 is None:
        cand = _seed_configurations(robot, seeds, max_bending, seed)
        cp, cz, _ = _pose(robot, cand, tool, ax)
        cost = ((target_p[:, None, :] - cp[None]) ** 2).sum(-1)
        if use_dir:
            cost = cost + (w * (target_d[:, None, :] - cz[None])) ** 2 @ np.ones(3)
        psi = cand[np.argmin(cost, axis=1)].copy()
    else:
        psi = np.broadcast_to(np.asarray(psi0, dtype=float), (N, robot.n_config)).copy()
    psi = canonical_configuration(psi)

    p, z, J = _pose(robot, psi, tool, ax)
    e = errors(p, z)
    cost = np.einsum("ni,ni->n", e, e)
    lam = np.full(N, 1e-4)
    scale = np.array([1.0, 1.0, 1.0, w, w, w])
    done = np.zeros(N, dtype=bool)
    it = 0
    for it in range(1, max_iterations + 1):
        active = ~done
        if not active.any():
            break
        Ja = J[active] * scale[None, :, None]  # (M, 6, 2n)
        if not use_dir:
            Ja = Ja[:, :3]
        ea = e[active] if use_dir else e[active, :3]
        JJt = Ja @ Ja.transpose(0, 2, 1)
        k = JJt.shape[1]
        reg = (lam[active] * np.maximum(np.trace(JJt, axis1=1, axis2=2) / k, 1e-12))[:, None, None]
        step = np.einsum("nji,nj->ni", Ja, np.linalg.solve(JJt + reg * np.eye(k), ea[..., None])[..., 0])
        big = np.linalg.norm(step, axis=1, keepdims=True)
        step = step * np.minimum(1.0, 0.3 / np.maximum(big, 1e-300))
        trial = canonical_configuration(psi[active] + step)
        phi = THETA_0 - trial[:, 0::2]
        trial[:, 0::2] = THETA_0 - np.clip(phi, 0.0, max_bending)
        tp, tz, tJ = _pose(robot, trial, tool, ax)
        idx = np.flatnonzero(active)
        te = errors(tp, tz, idx)
        tcost = np.einsum("ni,ni->n", te, te)
        better = tcost < cost[active]
        acc = idx[better]
        psi[acc], p[acc], z[acc], J[acc] = trial[better], tp[better], tz[better], tJ[better]
        e[acc], cost[acc] = te[better], tcost[better]
        lam[acc] = np.maximum(lam[acc] * 0.3, 1e-9)
        lam[idx[~better]] *= 10.0
        pos_err = np.linalg.norm(e[:, :3], axis=1)
        dir_err = np.linalg.norm(e[:, 3:], axis=1) / w if use_dir else np.zeros(N)
        done = ((pos_err <= position_tolerance) & (dir_err <= direction_tolerance)) | (lam > 1e8)
    pos_err = np.linalg.norm(target_p - p, axis=1)
    if use_dir:
        dir_err = np.arccos(np.clip(np.einsum("ni,ni->n", z, target_d), -1.0, 1.0))
    else:
        dir_err = np.zeros(N)
    converged = (pos_err <= 10 * position_tolerance) & (dir_err <= 10 * direction_tolerance)
    return IKResult(psi, pos_err, dir_err, converged, it)
