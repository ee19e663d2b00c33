"""The one arc drawing: positions and rotations along a bent segment (eqs. (3)-(4))."""
from __future__ import annotations

import numpy as np

from contwrench_ros.core.arcs import SMALL_ANGLE, arc_frames

EPS = np.finfo(float).eps


def _rodrigues(axis, angle):
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * K @ K


def test_quarter_circle_and_rotation_about_the_bending_axis():
    rng = np.random.default_rng(3)
    phi, delta = rng.uniform(-2.5, 2.5, 20), rng.uniform(-np.pi, np.pi, 20)
    s = np.array([0.25, 0.5, 1.0])
    P, R = arc_frames(phi, delta, 0.1, s)
    for n in range(20):
        for k, f in enumerate(s):
            axis = np.array([np.sin(delta[n]), np.cos(delta[n]), 0.0])
            assert np.abs(R[n, k] - _rodrigues(axis, f * phi[n])).max() <= 16 * EPS
        # the tangent at the end is the rotated z axis; the point lies on the circle of radius L/phi
    P1, _ = arc_frames(np.array([np.pi / 2]), np.array([0.0]), 0.1, np.array([1.0]))
    r = 0.1 / (np.pi / 2)
    assert np.abs(P1[0, 0] - [r, 0.0, r]).max() <= 4 * EPS * r


def test_straight_and_nearly_straight_arcs_agree():
    s = np.linspace(0.1, 1.0, 10)
    P0, R0 = arc_frames(np.array([0.0]), np.array([0.7]), 0.05, s)
    assert np.abs(P0[0, :, 2] - 0.05 * s).max() <= 4 * EPS * 0.05 and np.abs(P0[0, :, :2]).max() == 0.0
    assert np.abs(R0[0] - np.eye(3)).max() <= 4 * EPS
    tiny = 10 * SMALL_ANGLE  # just above the series switch: the ratios, continuous with it
    Pt, _ = arc_frames(np.array([tiny]), np.array([0.7]), 0.05, s)
    assert np.abs(Pt - P0).max() <= 0.05 * tiny
