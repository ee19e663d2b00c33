"""Experiment II of Xu & Simaan (2010), Section V-B: palpation and a surface-stiffness map.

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
``pen = max(0, dz cos(slope))`` (``dz`` the height of P beyond the surface
point straight above or below it, ``cos(slope)`` from the surface normal
there; exact to first order in the depth) and the tissue pushes back along its
outward normal with ``f = stiffness(P) pen`` (a linear spring per point, the
paper's "stiffness = resistance force over probed depth").

Trajectory
----------
A boustrophedon raster of ``grid`` points over the scan area.  At each point
the probe approaches along the surface normal from ``clearance`` outside the
surface, presses to ``depth``, holds, retracts, and moves to the next point
(four equal phases).  The configurations at the keyframes come from the IK of
:mod:`contwrench_ros.inverse_kinematics` (tip position + probe along the
normal), in between psi is interpolated with a smooth step.

Stiffness map
-------------
:func:`stiffness_map` takes the configurations and joint forces of a
recording, estimates the wrench (17) at every sample (one vectorized call),
finds each contact as a run of samples whose resistance force (minus the
sensed force along the probe) exceeds ``min_force``, keeps the samples of the
run within ``hold_fraction * depth`` of its deepest probe-tip position, and
reports their mean tip position and ``stiffness = mean resistance / depth``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .estimation import estimate_wrench
from .kinematics import evaluate
from .phantom import DEFAULT_DEPTH, PalpationPlan, Phantom, palpation_scenario, plan_palpation
from .robot import Robot
from .simulation import PROBE_OFFSET

__all__ = [
    "Phantom",
    "PalpationPlan",
    "StiffnessMap",
    "plan_palpation",
    "palpation_scenario",
    "stiffness_map",
    "locate_nodule",
    "DEFAULT_DEPTH",
]


@dataclass(eq=False)
class StiffnessMap:
    """Probed points of a recording: tip position (M, 3) in {b1}, stiffness (M,) N/m."""

    position: np.ndarray
    stiffness: np.ndarray
    force: np.ndarray        # (M,) mean resistance force [N]
    samples: np.ndarray      # (M,) hold samples averaged
    rejected: int            # samples the estimator rejected (invalid input)
    contacts_dropped: int    # runs above min_force that had too few hold samples


def stiffness_map(robot: Robot, psi: np.ndarray, tau: np.ndarray, depth: float, *,
                  probe_offset: Sequence[float] = PROBE_OFFSET, min_force: float = 0.03,
                  hold_fraction: float = 0.1, min_samples: int = 3) -> StiffnessMap:
    """Stiffness at each probed point = resistance force / ``depth`` (Section V-B).

    ``psi`` (N, 2n) and ``tau`` (N, 3n) are paired samples in time order.
    """
    if not (np.isfinite(depth) and depth > 0):
        raise ValueError(f"depth: must be a finite number > 0 m, got {depth!r}")
    psi = np.asarray(psi, float)
    tau = np.asarray(tau, float)
    est = estimate_wrench(robot, psi, tau, tool_offset=probe_offset)
    state = evaluate(robot, np.where(est.valid[:, None], psi, np.pi / 4), probe_offset)
    tip = state.reference_point
    axis = state.tip_rotation[:, :, 2]
    resistance = np.where(est.valid, -np.einsum("ni,ni->n", est.force, axis), 0.0)
    contact = resistance > min_force
    # runs of consecutive contact samples
    edges = np.diff(np.concatenate([[0], contact.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    positions, values, forces, counts = [], [], [], []
    dropped = 0
    for a, b in zip(starts, stops):
        u = axis[a:b].mean(axis=0)
        u /= np.linalg.norm(u)
        advance = tip[a:b] @ u
        hold = advance >= advance.max() - hold_fraction * depth
        if hold.sum() < min_samples:
            dropped += 1
            continue
        positions.append(tip[a:b][hold].mean(axis=0))
        f = resistance[a:b][hold].mean()
        forces.append(f)
        values.append(f / depth)
        counts.append(int(hold.sum()))
    return StiffnessMap(np.reshape(positions, (-1, 3)), np.asarray(values, float), np.asarray(forces, float),
                        np.asarray(counts, int), int((~est.valid).sum()), dropped)


def locate_nodule(position: np.ndarray, stiffness: np.ndarray) -> np.ndarray:
    """x, y (m) of the stiff region: centroid of the points above the half-way stiffness, weighted by excess."""
    stiffness = np.asarray(stiffness, float)
    if stiffness.size == 0:
        raise ValueError("stiffness map is empty: no probed points")
    half = 0.5 * (stiffness.min() + stiffness.max())
    weight = np.maximum(stiffness - half, 0.0)
    if weight.sum() == 0:
        return np.asarray(position)[int(np.argmax(stiffness)), :2]
    return (np.asarray(position)[:, :2] * weight[:, None]).sum(axis=0) / weight.sum()
