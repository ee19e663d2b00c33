"""Experiment II of Xu & Simaan (2010), Section V-B: palpation and a surface-stiffness map.

The simulated phantom (a two-lobed dome with a hard nodule), its contact
model and the raster scan live in the simulation floor,
:mod:`contwrench_ros.sim.phantom`; they are re-exported here.  This module is the
analysis of a recording.

Stiffness map
-------------
:func:`stiffness_map` takes the configurations and joint forces of a
recording, estimates the wrench (17) at every sample (one vectorized call),
leaves out near-singular samples (large performance index chi), takes the
samples whose resistance force (minus the sensed force along the probe)
exceeds ``min_force`` as contact samples, and groups them into probed points
by time and tip position: a run of consecutive contact samples is cut where
the tip leaves a small radius (across the probe axis) around the point's
first sample.  So a recording with approach and release, one with pressed
samples only (back to back, the force never dropping between points) and a
sliding scan all give one point per probed place.  Each point's samples
within ``hold_fraction * depth`` of its deepest tip position (along the
mean force direction) give its mean tip position and ``stiffness = mean
resistance / depth``.  The map also says what it assumed: contacts, points,
the hold-sample threshold and the noise of the resistance force.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from contwrench_ros.estimation.estimator import estimate_wrench, performance_index
from contwrench_ros.models.constant_curvature.kinematics import evaluate
from contwrench_ros.sim.phantom import DEFAULT_DEPTH, PalpationPlan, Phantom, palpation_scenario, plan_palpation
from contwrench_ros.core.robot import Robot
from contwrench_ros.sim.simulation import PROBE_OFFSET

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
    """Probed points of a recording: tip position (M, 3) in {b1}, stiffness (M,) N/m, and what was assumed."""

    position: np.ndarray
    stiffness: np.ndarray
    force: np.ndarray        # (M,) mean resistance force [N]
    samples: np.ndarray      # (M,) hold samples averaged
    rejected: int            # samples the estimator rejected (invalid input)
    contacts_dropped: int    # candidate points with fewer than min_samples hold samples
    contacts: int = 0        # runs of consecutive contact samples
    contact_samples: int = 0  # samples above min_force
    min_samples: int = 1     # hold samples a point needed (given, or chosen from the recording)
    noise: float = float("nan")  # estimated std of the resistance force of one sample [N]
    noise_source: str = "not estimated"
    near_singular: int = 0   # samples left out because their chi exceeded chi_limit
    chi_limit: float = float("inf")  # max(max_chi, 30 x median chi) used

    @property
    def points_per_contact(self) -> float:
        """Mean probed points per contact run (1: approach and release; more: pressed back to back or sliding)."""
        return self.stiffness.size / self.contacts if self.contacts else 0.0


def _split_points(tip: np.ndarray, axis: np.ndarray, a: int, b: int, radius: float) -> list[tuple[int, int]]:
    """Split the contact run [a, b) into points: a new point starts where the tip is more than ``radius``
    from the point's first sample, measured across the probe axis (pressing along the axis keeps a point)."""
    out = []
    start = a
    for k in range(a + 1, b):
        d = tip[k] - tip[start]
        u = axis[start]
        if np.linalg.norm(d - (d @ u) * u) > radius:
            out.append((start, k))
            start = k
    out.append((start, b))
    return out


def _robust_std(x: np.ndarray) -> float:
    return float(1.4826 * np.median(np.abs(x - np.median(x))))


def stiffness_map(robot: Robot, psi: np.ndarray, tau: np.ndarray, depth: float, *,
                  probe_offset: Sequence[float] = PROBE_OFFSET, min_force: float = 0.03,
                  hold_fraction: float = 0.1, min_samples: int | None = None,
                  radius: float = 1e-3, max_chi: float = 10.0) -> StiffnessMap:
    """Stiffness at each probed point = resistance force / ``depth`` (Section V-B).

    ``psi`` (N, 2n) and ``tau`` (N, 3n) are paired samples in time order.
    The wrench (17) is estimated at every sample; the resistance is the force
    against the probe axis.  Contact samples (resistance above ``min_force``)
    are grouped into points by time *and* tip position: a run of consecutive
    contact samples is cut wherever the tip leaves a ``radius`` [m] (across
    the probe axis) around the point's first sample, so that approach /
    release recordings, recordings of pressed samples only (force never
    dropping between points) and sliding scans all give one point per
    probed place.  A point's hold samples are those within
    ``hold_fraction * depth`` of its deepest tip position along the mean
    force direction (the surface normal); points with fewer than
    ``min_samples`` hold samples are dropped (None: half the median count,
    at least 1, so that grazes during moves go and single pressed samples
    stay).  Samples whose performance index chi (at the probe tip) exceeds
    ``max(max_chi, 30 x the recording's median chi)`` lie near a singular
    surface of J_nx, where (17) amplifies the joint-force noise; they are
    left out of the points (counted in ``near_singular``; the limit used is
    ``chi_limit``).  The noise of the resistance is estimated from the
    samples out of contact (robust std), else from the scatter within points.
    """
    if not (np.isfinite(depth) and depth > 0):
        raise ValueError(f"depth: must be a finite number > 0 m, got {depth!r}")
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"radius: must be a finite number > 0 m, got {radius!r}")
    psi = np.asarray(psi, float)
    tau = np.asarray(tau, float)
    est = estimate_wrench(robot, psi, tau, tool_offset=probe_offset)
    state = evaluate(robot, np.where(est.valid[:, None], psi, np.pi / 4), probe_offset)
    tip = state.reference_point
    axis = state.tip_rotation[:, :, 2]
    force = np.where(est.valid[:, None], est.force, 0.0)
    resistance = -np.einsum("ni,ni->n", force, axis)
    chi = performance_index(robot, np.where(est.valid[:, None], psi, np.pi / 4), tool_offset=probe_offset)
    finite_chi = chi[est.valid & np.isfinite(chi)]
    chi_limit = max(float(max_chi), 30.0 * float(np.median(finite_chi))) if finite_chi.size else float(max_chi)
    singular = est.valid & ~(chi <= chi_limit)
    contact = est.valid & ~singular & (resistance > min_force)
    edges = np.diff(np.concatenate([[0], contact.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    candidates = []
    for a, b in zip(starts, stops):
        for p, q in _split_points(tip, axis, a, b, radius):
            idx = np.arange(p, q)
            u = -force[idx].sum(axis=0)
            u = u / np.linalg.norm(u) if np.linalg.norm(u) > 0 else axis[idx].mean(axis=0)
            advance = tip[idx] @ u
            candidates.append(idx[advance >= advance.max() - hold_fraction * depth])
    counts = np.array([c.size for c in candidates], int)
    if min_samples is None:
        min_samples = max(1, int(np.ceil(0.5 * np.median(counts)))) if counts.size else 1
    kept = [c for c in candidates if c.size >= min_samples]
    free = est.valid & ~singular & (resistance <= min_force) & (resistance > -min_force)
    noise, source = float("nan"), "not estimated (too few samples out of contact or repeated within points)"
    spread = [resistance[c] - resistance[c].mean() for c in kept if c.size >= 2]
    if free.sum() >= 10:
        noise, source = _robust_std(resistance[free]), f"{int(free.sum())} samples out of contact"
    elif spread:
        dev = np.concatenate(spread)
        dof = dev.size - len(spread)
        noise, source = float(np.sqrt(np.sum(dev**2) / dof)), f"scatter within {len(spread)} points"
    forces = np.array([resistance[c].mean() for c in kept], float)
    positions = np.reshape([tip[c].mean(axis=0) for c in kept], (-1, 3))
    return StiffnessMap(positions, forces / depth, forces, np.array([c.size for c in kept], int),
                        int((~est.valid).sum()), len(candidates) - len(kept), int(starts.size),
                        int(contact.sum()), int(min_samples), noise, source, int(singular.sum()), chi_limit)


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
