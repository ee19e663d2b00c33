"""End-disk frames of a simulated robot and what a tracker makes of them (simulation floor).

A tracker sees each end disk's frame in the base frame {b1}; a segment's
configuration is read off the frames relative to its base disk
(cosserat.md, outputs).  Tracker noise is a small rotation of each seen frame.
"""
from __future__ import annotations

import numpy as np

__all__ = ["small_rotations", "absolute_disk_rotations", "psi_rotations"]


def small_rotations(rng: np.random.Generator, shape: tuple, std: float) -> np.ndarray:
    """Rotation matrices exp([w]x) with w ~ N(0, std^2) per axis, (*shape, 3, 3) (Rodrigues)."""
    w = rng.normal(0.0, std, shape + (3,))
    a = np.linalg.norm(w, axis=-1, keepdims=True)
    k = w / np.where(a > 0, a, 1.0)
    K = np.zeros(shape + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
    K = K - np.swapaxes(K, -1, -2)
    a = a[..., None]
    return np.eye(3) + np.sin(a) * K + (1.0 - np.cos(a)) * K @ K


def absolute_disk_rotations(relative: np.ndarray) -> np.ndarray:
    """End-disk rotations in {b1} (P, n, 3, 3) from each segment's relative rotation (P, n, 3, 3)."""
    P, n = relative.shape[:2]
    absolute = np.empty((P, n, 3, 3))
    R = np.broadcast_to(np.eye(3), (P, 3, 3))
    for t in range(n):
        R = R @ relative[:, t]
        absolute[:, t] = R
    return absolute


def psi_rotations(psi: np.ndarray) -> np.ndarray:
    """Each segment's end-disk rotation relative to its base disk (N, n, 3, 3) of an arc psi (N, 2n):
    R_t = Rz(-delta) Ry(phi) Rz(delta), phi = pi/2 - theta (cosserat.md, outputs)."""
    psi = np.asarray(psi, float)
    phi, delta = np.pi / 2 - psi[:, 0::2], psi[:, 1::2]

    def rz(a):
        c, s = np.cos(a), np.sin(a)
        z, o = np.zeros_like(a), np.ones_like(a)
        return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)

    c, s = np.cos(phi), np.sin(phi)
    z, o = np.zeros_like(phi), np.ones_like(phi)
    ry = np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)
    return rz(-delta) @ ry @ rz(delta)
