"""Frames along a circular arc: the one drawing of a bent segment (positions and rotations).

A segment of length L bent by phi = pi/2 - theta_L in the plane of delta
(Xu & Simaan 2010, eqs. (3)-(4)) has, at arc fraction s in (0, 1], the
position ``L s [cos(delta) (1 - cos(s phi)) / (s phi), -sin(delta) (1 - cos(s phi)) / (s phi),
sin(s phi) / (s phi)]`` and the rotation ``Rz(-delta) Ry(s phi) Rz(delta)``
(a rotation by s phi about ``[sin(delta), cos(delta), 0]``) in the segment's
base frame. Used by the constant-curvature kinematics (backbone points), the
robot markers (frames along the backbone) and the rod model's straight start.

Example: ``arc_frames(np.array([np.pi / 2]), np.array([0.0]), 0.1, np.array([1.0]))``
gives the end at ``[0.0637, 0, 0.0637]`` m (a quarter circle of radius 0.0637 m).
"""
from __future__ import annotations

import numpy as np

__all__ = ["arc_frames", "SMALL_ANGLE"]

#: Below this bending angle s phi [rad] the series forms (s phi / 2, 1) replace the ratios.
SMALL_ANGLE = 1e-9


def arc_frames(phi: np.ndarray, delta: np.ndarray, length, fractions: np.ndarray,
               rotations: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """Positions (N, m, 3) and rotations (N, m, 3, 3) (or None) at ``fractions`` (m,) of N arcs.

    ``phi`` and ``delta`` are (N,) [rad]; ``length`` a scalar or (N,) [m];
    everything is in the base frame of the segment (see the module docstring).
    """
    phi_s = np.asarray(phi, float)[:, None] * np.asarray(fractions, float)[None, :]
    delta = np.asarray(delta, float)[:, None] * np.ones_like(phi_s)
    arc = np.asarray(length, float).reshape(-1, 1) * np.asarray(fractions, float)[None, :]
    cd, sd, cp, sp = np.cos(delta), np.sin(delta), np.cos(phi_s), np.sin(phi_s)
    small = np.abs(phi_s) < SMALL_ANGLE
    safe = np.where(small, 1.0, phi_s)
    lateral = np.where(small, 0.5 * phi_s, (1.0 - cp) / safe) * arc
    axial = np.where(small, 1.0, sp / safe) * arc
    positions = np.stack([cd * lateral, -sd * lateral, axial], axis=-1)
    if not rotations:
        return positions, None
    R = np.empty(phi_s.shape + (3, 3))
    R[..., 0, 0] = cd * cd * cp + sd * sd
    R[..., 0, 1] = -cd * sd * cp + cd * sd
    R[..., 0, 2] = cd * sp
    R[..., 1, 0] = -sd * cd * cp + sd * cd
    R[..., 1, 1] = sd * sd * cp + cd * cd
    R[..., 1, 2] = -sd * sp
    R[..., 2, 0] = -sp * cd
    R[..., 2, 1] = sp * sd
    R[..., 2, 2] = cp
    return positions, R
