"""Configuration outputs read off the rod's end-disk frames.

Per segment t, ``R_t`` is the end-disk rotation relative to the segment's
base disk (``R_1 = R(L_1)``, ``R_t = R(L_{t-1})^T R(L_t)``), and with the
convention of the constant-curvature model (bending toward
``[cos delta, -sin delta, 0]``):

* ``phi_t = arccos(R_t[2,2])``, ``delta_t = atan2(-R_t[1,2], R_t[0,2])``,
  ``theta_t = pi/2 - phi_t``;
* the twist gamma_t from ``R_t = Rz(-delta) Ry(phi) Rz(delta) Rz(gamma)``;
* the tilt ``w_t = phi_t [cos delta_t, -sin delta_t]``, smooth through the
  straight pose (delta is undefined there), is what the inverse matches.
"""
from __future__ import annotations

import numpy as np

__all__ = ["relative_rotations", "psi_from_rotations", "twist_from_rotations", "tilt_from_rotations",
           "tilt_from_psi"]

THETA_0 = np.pi / 2


def relative_rotations(disk_rotations: np.ndarray) -> np.ndarray:
    """R_t (.., n, 3, 3) from the end-disk rotations in {b1} (.., n, 3, 3)."""
    rel = disk_rotations.copy()
    rel[..., 1:, :, :] = np.swapaxes(disk_rotations[..., :-1, :, :], -1, -2) @ disk_rotations[..., 1:, :, :]
    return rel


def _angles(rel: np.ndarray):
    x, y, zz = rel[..., 0, 2], -rel[..., 1, 2], rel[..., 2, 2]
    phi = np.arctan2(np.hypot(x, y), zz)  # = arccos(R[2,2]) for orthonormal R, better conditioned
    delta = np.arctan2(y, x)
    return phi, delta


def psi_from_rotations(rel: np.ndarray) -> np.ndarray:
    """psi (.., 2n) = [theta_1, delta_1, ...] from R_t (.., n, 3, 3)."""
    phi, delta = _angles(rel)
    psi = np.empty(phi.shape[:-1] + (2 * phi.shape[-1],))
    psi[..., 0::2] = THETA_0 - phi
    psi[..., 1::2] = delta
    return psi


def twist_from_rotations(rel: np.ndarray) -> np.ndarray:
    """gamma_t (.., n) [rad] in (-pi, pi] from R_t."""
    phi, delta = _angles(rel)
    cd, sd, cp, sp = np.cos(delta), np.sin(delta), np.cos(phi), np.sin(phi)
    # M = Ry(phi)^T Rz(delta) R_t = Rz(delta + gamma); only its first column is needed
    a = cd * rel[..., 0, 0] - sd * rel[..., 1, 0]
    b = sd * rel[..., 0, 0] + cd * rel[..., 1, 0]
    c = rel[..., 2, 0]
    m00 = cp * a - sp * c
    m10 = b
    return np.angle(np.exp(1j * (np.arctan2(m10, m00) - delta)))


def tilt_from_rotations(rel: np.ndarray) -> np.ndarray:
    """w (.., 2n): phi_t [cos delta_t, -sin delta_t] per segment."""
    x, y, zz = rel[..., 0, 2], rel[..., 1, 2], rel[..., 2, 2]
    s = np.hypot(x, y)
    phi = np.arctan2(s, zz)
    scale = np.where(s > 1e-300, phi / np.where(s > 1e-300, s, 1.0), 1.0)
    w = np.empty(x.shape[:-1] + (2 * x.shape[-1],))
    w[..., 0::2] = scale * x
    w[..., 1::2] = scale * y
    return w


def tilt_from_psi(psi: np.ndarray) -> np.ndarray:
    """w (.., 2n) of a configuration psi (.., 2n)."""
    phi = THETA_0 - psi[..., 0::2]
    delta = psi[..., 1::2]
    w = np.empty(psi.shape)
    w[..., 0::2] = phi * np.cos(delta)
    w[..., 1::2] = -phi * np.sin(delta)
    return w
