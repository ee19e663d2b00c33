"""The palpation phantom and its scan, as a simulated scenario (Section V-B of Xu & Simaan 2010).

Phantom
-------
:class:`Phantom` is a smooth two-lobed dome (like a prostate's lobe pair,
with a shallow median groove) facing the robot: in {b1} the tissue surface is
``z = apex_z + height - h(x - cx, y - cy)``, so the dome's top is nearest to the
robot and the tissue lies at larger z.  ``h`` is
``height (1 - rho^2)^2 (1 - groove exp(-(x'/(groove_width a))^2))`` with
``rho^2 = (x'/a)^2 + (y'/b)^2``.  The scanned area is ``scan_size`` (50 x 40
mm as in the paper) around the centre.  Soft tissue has ``soft_stiffness``
(N/m); a hard nodule at ``nodule_center`` (phantom coordinates) adds
``(hard - soft) exp(-(d / nodule_radius)^2)``.

Contact model: the probe tip at P penetrates the surface by
``pen = max(0, dz cos(slope))`` and the tissue pushes back along its outward
normal with ``f = stiffness(P) pen`` (a linear spring per point).

Trajectory
----------
A boustrophedon raster of ``grid`` points over the scan area; at each point
the probe approaches along the surface normal, presses to ``depth``, holds,
retracts (four equal phases).  Keyframes come from the IK of
:mod:`contwrench_ros.models.constant_curvature.inverse_kinematics`, psi is interpolated between them
with a smooth step.  This module is simulation: the analysis of a recording
(stiffness map) is in :mod:`contwrench_ros.research.palpation`, which imports this one.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from contwrench_ros.models.constant_curvature.inverse_kinematics import solve_ik
from contwrench_ros.models.constant_curvature.kinematics import evaluate
from contwrench_ros.core.robot import Robot
from contwrench_ros.sim.simulation import PROBE_OFFSET, LoadCellModel, ScenarioError, ScenarioSamples, probe_tip_wrench, \
    samples_from_truth

__all__ = ["Phantom", "PalpationPlan", "plan_palpation", "palpation_scenario", "DEFAULT_DEPTH"]

DEFAULT_DEPTH = 0.5e-3  # the paper's probing depth [m]


@dataclass(frozen=True)
class Phantom:
    """A tissue phantom facing the robot; lengths in m in {b1}, stiffness in N/m."""

    center: tuple[float, float] = (0.0, 0.0)      # x, y of the dome's centre in {b1}
    apex_z: float = 0.128                          # z of the dome's top (nearest to the robot)
    semi_axes: tuple[float, float] = (0.040, 0.032)
    height: float = 0.008
    groove: float = 0.15
    groove_width: float = 0.12
    scan_size: tuple[float, float] = (0.050, 0.040)
    soft_stiffness: float = 300.0
    hard_stiffness: float = 1200.0
    nodule_center: tuple[float, float] = (0.012, -0.008)  # phantom coordinates (from the centre)
    nodule_radius: float = 0.005

    def __post_init__(self) -> None:
        for key in ("apex_z", "height", "nodule_radius", "soft_stiffness", "hard_stiffness"):
            value = getattr(self, key)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"phantom {key}: must be a finite number > 0, got {value!r}")

    def _h(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        a, b = self.semi_axes
        u = (x - self.center[0]) / a
        v = (y - self.center[1]) / b
        rho2 = np.minimum(u * u + v * v, 1.0)
        return self.height * (1.0 - rho2) ** 2 * (1.0 - self.groove * np.exp(-(u / self.groove_width) ** 2))

    def surface_z(self, x, y) -> np.ndarray:
        """z of the surface point at (x, y) in {b1}."""
        return self.apex_z + self.height - self._h(np.asarray(x, float), np.asarray(y, float))

    def inward_normal(self, x, y) -> np.ndarray:
        """Unit vector (..., 3) into the tissue at (x, y): the probe's pressing direction."""
        x = np.asarray(x, float)
        y = np.asarray(y, float)
        step = 1e-6
        hx = (self._h(x + step, y) - self._h(x - step, y)) / (2 * step)
        hy = (self._h(x, y + step) - self._h(x, y - step)) / (2 * step)
        n = np.stack([hx, hy, np.ones_like(hx)], axis=-1)
        return n / np.linalg.norm(n, axis=-1, keepdims=True)

    def stiffness(self, x, y) -> np.ndarray:
        """Surface stiffness [N/m] at (x, y) in {b1}."""
        dx = np.asarray(x, float) - self.center[0] - self.nodule_center[0]
        dy = np.asarray(y, float) - self.center[1] - self.nodule_center[1]
        bump = np.exp(-(dx * dx + dy * dy) / self.nodule_radius**2)
        return self.soft_stiffness + (self.hard_stiffness - self.soft_stiffness) * bump

    @property
    def nodule_position(self) -> np.ndarray:
        """x, y of the nodule in {b1}."""
        return np.asarray(self.center) + np.asarray(self.nodule_center)

    def penetration(self, points: np.ndarray) -> np.ndarray:
        """Depth [m] of points (..., 3) below the surface along its normal (0 outside)."""
        points = np.asarray(points, float)
        x, y = points[..., 0], points[..., 1]
        dz = points[..., 2] - self.surface_z(x, y)
        return np.maximum(dz * self.inward_normal(x, y)[..., 2], 0.0)

    def scan_points(self, grid: tuple[int, int]) -> np.ndarray:
        """Boustrophedon raster (M, 2) of ``grid = (nx, ny)`` x, y points over the scan area."""
        nx, ny = grid
        if nx < 1 or ny < 1:
            raise ValueError(f"grid: needs at least 1 x 1 points, got {grid}")
        xs = self.center[0] + np.linspace(-0.5, 0.5, nx) * self.scan_size[0] * (nx > 1)
        ys = self.center[1] + np.linspace(-0.5, 0.5, ny) * self.scan_size[1] * (ny > 1)
        rows = [np.stack([xs if j % 2 == 0 else xs[::-1], np.full(nx, y)], axis=1) for j, y in enumerate(ys)]
        return np.concatenate(rows)


@dataclass(eq=False)
class PalpationPlan:
    """Keyframes of a palpation scan: per point the approach and the pressed configuration."""

    points: np.ndarray       # (M, 3) surface points in {b1}
    normals: np.ndarray      # (M, 3) inward normals
    psi_approach: np.ndarray  # (M, 2n)
    psi_pressed: np.ndarray   # (M, 2n)
    ik_error: np.ndarray      # (M,) worst tip-position error [m] of the two keyframes
    reachable: np.ndarray     # (M,) bool


def plan_palpation(robot: Robot, phantom: Phantom, *, grid: tuple[int, int] = (11, 9),
                   depth: float = DEFAULT_DEPTH, clearance: float = 2e-3,
                   probe_offset: Sequence[float] = PROBE_OFFSET, ik_tolerance: float = 1e-6) -> PalpationPlan:
    """IK keyframes for a raster scan (vectorized: one IK solve per keyframe kind)."""
    xy = phantom.scan_points(grid)
    z = phantom.surface_z(xy[:, 0], xy[:, 1])
    points = np.column_stack([xy, z])
    normals = phantom.inward_normal(xy[:, 0], xy[:, 1])
    # approach keyframes one after the other, each started from the previous one, so that
    # neighbouring points use the same branch of the IK and the moves between them stay short
    first = solve_ik(robot, points[:1] - clearance * normals[:1], normals[:1], tool_offset=probe_offset)
    rows = [first]
    for k in range(1, points.shape[0]):
        target = points[k:k + 1] - clearance * normals[k:k + 1]
        step = solve_ik(robot, target, normals[k:k + 1], tool_offset=probe_offset, psi0=rows[-1].psi)
        if not step.converged[0]:
            step = solve_ik(robot, target, normals[k:k + 1], tool_offset=probe_offset)
        rows.append(step)
    approach = _stack_results(rows)
    pressed = solve_ik(robot, points + depth * normals, normals, tool_offset=probe_offset,
                       psi0=approach.psi)
    err = np.maximum(approach.position_error, pressed.position_error)
    reachable = (err <= ik_tolerance) & (pressed.direction_error <= 1e-4) & (approach.direction_error <= 1e-4)
    return PalpationPlan(points, normals, approach.psi, pressed.psi, err, reachable)


def _stack_results(rows):
    from contwrench_ros.models.constant_curvature.inverse_kinematics import IKResult

    return IKResult(np.concatenate([r.psi for r in rows]), np.concatenate([r.position_error for r in rows]),
                    np.concatenate([r.direction_error for r in rows]), np.concatenate([r.converged for r in rows]),
                    max(r.iterations for r in rows))


def _smoothstep(s: np.ndarray) -> np.ndarray:
    return s * s * (3.0 - 2.0 * s)


def palpation_scenario(robot: Robot, *, rate: float = 200.0, duration: float | None = None,
                       load_cell: LoadCellModel | None = None, seed: int | None = 0, preload=0.0,
                       tool_offset: Sequence[float] | None = None, phantom: Phantom | None = None,
                       grid: tuple[int, int] = (11, 9), depth: float = DEFAULT_DEPTH,
                       clearance: float = 2e-3, probe_offset: Sequence[float] = PROBE_OFFSET) -> ScenarioSamples:
    """Palpation of ``phantom`` (default :class:`Phantom`) as a scenario for ``contwrench synth``.

    ``duration`` (default 0.2 s per scan point) is split evenly over the
    points, each in four phases (move, press, hold, retract).  The truth wrench
    is the tissue's reaction at the probe tip (``probe_offset`` in the end-disk
    frame, the paper's 25 mm probe by default), expressed about
    ``tool_offset`` (the end disk when None or zero).  Raises ScenarioError if
    some scan point cannot be reached with the probe along the normal.
    """
    phantom = Phantom() if phantom is None else phantom
    if not (np.isfinite(depth) and depth > 0):
        raise ScenarioError(f"depth: must be a finite number > 0 m, got {depth!r}")
    plan = plan_palpation(robot, phantom, grid=grid, depth=depth, clearance=clearance,
                          probe_offset=probe_offset)
    if not plan.reachable.all():
        bad = np.flatnonzero(~plan.reachable)
        raise ScenarioError(f"scenario 'palpation': {bad.size} of {plan.points.shape[0]} scan points are out "
                            f"of reach of robot {robot.name!r} (first at x, y = "
                            f"{plan.points[bad[0], 0]:.4f}, {plan.points[bad[0], 1]:.4f} m)")
    M = plan.points.shape[0]
    duration = 0.2 * M if duration is None else float(duration)
    count = int(round(rate * duration))
    if count < 8 * M:
        raise ScenarioError(f"rate x duration: {count} samples for {M} scan points; need at least {8 * M}")
    time = np.arange(count) / rate
    phase_pos = time / duration * (4 * M)  # 4 phases per point
    k = np.minimum(phase_pos.astype(int), 4 * M - 1)
    point, phase = k // 4, k % 4
    s = _smoothstep(np.clip(phase_pos - k, 0.0, 1.0))[:, None]
    A, B = plan.psi_approach, plan.psi_pressed
    prev_A = A[np.maximum(point - 1, 0)]
    psi = np.where((phase == 0)[:, None], prev_A + s * (A[point] - prev_A), 0.0)
    psi = np.where((phase == 1)[:, None], A[point] + s * (B[point] - A[point]), psi)
    psi = np.where((phase == 2)[:, None], B[point], psi)
    psi = np.where((phase == 3)[:, None], B[point] + s * (A[point] - B[point]), psi)
    state = evaluate(robot, psi, probe_offset)
    tip = state.reference_point
    pen = phantom.penetration(tip)
    force = -(phantom.stiffness(tip[:, 0], tip[:, 1]) * pen)[:, None] * phantom.inward_normal(tip[:, 0], tip[:, 1])
    wrench = probe_tip_wrench(robot, psi, force, probe_offset=probe_offset, tool_offset=tool_offset)
    return samples_from_truth("palpation", robot, time, psi, wrench, load_cell=load_cell, seed=seed,
                              preload=preload, tool_offset=tool_offset)
