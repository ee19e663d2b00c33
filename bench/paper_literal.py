"""The paper's estimation method written literally with numpy matrices: the speed baseline.

This is what one writes from the paper and ``docs/conventions.md`` without
the package: each equation becomes a small numpy matrix expression.

* (4): ``b_t R g_t = Rot(z, -delta) Rot(y, theta_0 - theta_L) Rot(z, delta)``;
  the end-disk position of the circular arc; J_txpsi from the single-segment
  Jacobian of the paper's [12], eq. 6;
* (6)/(8) for any n: column block t of J_nx is
  ``[R_t (J_tv - (p_t->tip)^ J_tw); R_t J_tw]`` with skew matrices;
* (10) with (26): block (t, k) of J_nq is ``r_t [kappa_k cos(delta_ki), a_k sin(delta_ki)]``,
  ``a_k = kappa_k phi_k - theta_kc``, for k <= t;
* (14): the elastic energy with the corrected lengths (25),
  ``L_ti = L_t - r_t cos(delta_ti) a_t``;
* grad E "obtained numerically" (the paper's words): central differences;
* (17) with a generic pseudo-inverse (``np.linalg.pinv``, SVD) and chi (23)
  as ``|| pinv(J_nx^T) J_nq^T ||_F``.

Only what the benchmark needs: robots without gravity (the Table II preset
ignores it) and the paper's energy (no nested-backbone option).
"""
from __future__ import annotations

import math

import numpy as np

THETA_0 = math.pi / 2
BETA = 2.0 * math.pi / 3.0


def rot(axis: str, angle: float) -> np.ndarray:
    """Rot(n, angle) about a coordinate axis."""
    c, s = math.cos(angle), math.sin(angle)
    if axis == "y":
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def skew(p: np.ndarray) -> np.ndarray:
    """(p)^, the skew-symmetric matrix of p."""
    return np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])


def segment(theta: float, delta: float, L: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotation (4), end-disk position and J_txpsi (6 x 2) of one segment, in its base frame."""
    R = rot("z", -delta) @ rot("y", THETA_0 - theta) @ rot("z", delta)
    e = theta - THETA_0
    cd, sd, ct, st = math.cos(delta), math.sin(delta), math.cos(theta), math.sin(theta)
    p = L / e * np.array([cd * (st - 1.0), -sd * (st - 1.0), -ct])
    J = np.array([
        [L * cd * (e * ct - st + 1.0) / e ** 2, -L * sd * (st - 1.0) / e],
        [-L * sd * (e * ct - st + 1.0) / e ** 2, -L * cd * (st - 1.0) / e],
        [L * (e * st + ct) / e ** 2, 0.0],
        [-sd, cd * ct],
        [-cd, -sd * ct],
        [0.0, st - 1.0],
    ])
    return R, p, J


def jacobian_x(robot, psi: np.ndarray) -> np.ndarray:
    """J_nx (6 x 2n), the general form of (6) and (8): twist of the distal end disk in {b1}."""
    n = robot.n_segments
    R_base, P_end, J = [np.eye(3)], [], []
    P = np.zeros(3)
    for t in range(n):
        R_t, p_t, J_t = segment(psi[2 * t], psi[2 * t + 1], robot.lengths[t])
        P = P + R_base[t] @ p_t
        P_end.append(P)
        J.append(J_t)
        R_base.append(R_base[t] @ R_t)
    blocks = []
    for t in range(n):
        R = R_base[t]
        arm = R.T @ (P_end[-1] - P_end[t])  # p_t->tip in {b_t}
        Jv, Jw = J[t][:3], J[t][3:]
        blocks.append(np.vstack([R @ (Jv - skew(arm) @ Jw), R @ Jw]))
    return np.hstack(blocks)


def jacobian_q(robot, psi: np.ndarray) -> np.ndarray:
    """Coupled J_nq (3n x 2n) of (10) with the corrected J_tqpsi (26)."""
    n = robot.n_segments
    Jq = np.zeros((3 * n, 2 * n))
    for k in range(n):
        phi = THETA_0 - psi[2 * k]
        a = robot.kappas[k] * phi - robot.theta_cs[k]
        angles = psi[2 * k + 1] + BETA * np.arange(3)
        block = np.column_stack([robot.kappas[k] * np.cos(angles), a * np.sin(angles)])
        for t in range(k, n):
            Jq[3 * t:3 * t + 3, 2 * k:2 * k + 2] = robot.radii[t] * block
    return Jq


def energy(robot, psi: np.ndarray) -> float:
    """Elastic energy (14) [J] with the corrected backbone lengths (25)."""
    E = 0.0
    for t in range(robot.n_segments):
        phi = THETA_0 - psi[2 * t]
        L = robot.lengths[t]
        E += robot.ei_primary[t] * phi ** 2 / (2.0 * L)
        a = robot.kappas[t] * phi - robot.theta_cs[t]
        for i in range(3):
            L_ti = L - robot.radii[t] * math.cos(psi[2 * t + 1] + i * BETA) * a
            E += robot.ei_secondary[t] * phi ** 2 / (2.0 * L_ti)
    return E


def numerical_gradient(robot, psi: np.ndarray, step: float = 1e-7) -> np.ndarray:
    """grad E by central differences, as the paper obtains it."""
    grad = np.empty(psi.size)
    for i in range(psi.size):
        e = np.zeros(psi.size)
        e[i] = step
        grad[i] = (energy(robot, psi + e) - energy(robot, psi - e)) / (2.0 * step)
    return grad


def estimate(robot, psi, tau) -> tuple[np.ndarray, float]:
    """Sensed wrench (17) and chi (23) for one sample, the paper's way."""
    if robot.has_gravity or robot.nested_backbone_energy:
        raise NotImplementedError("the literal baseline covers the paper's energy without gravity")
    psi = np.asarray(psi, float)
    tau = np.asarray(tau, float)
    JxT_pinv = np.linalg.pinv(jacobian_x(robot, psi).T)
    JqT = jacobian_q(robot, psi).T
    wrench = JxT_pinv @ (numerical_gradient(robot, psi) - JqT @ tau)
    return wrench, float(np.linalg.norm(JxT_pinv @ JqT))
