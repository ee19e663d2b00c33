"""Statics: potential energy (14), its gradient, and forward statics (13).

Virtual work (11)-(13): ``J_nq^T tau + J_nx^T W_e = grad E``.  tau > 0 pushes
a backbone; ``W_e = [f; m]`` is applied by the environment on the distal end
disk, in {b1}, moment about the reference point (end-disk centre or tool).

Energy (14), per segment t with bending angle ``phi`` (constant curvature):

* primary backbone ``E I_p phi^2 / (2 L_t)``,
* secondary backbone i ``E I_s phi^2 / (2 L_ti)``, with the corrected length
  ``L_ti = L_t - r cos(delta_ti) (kappa phi - theta_c)`` of (25),
* gravity ``-gamma_t g . integral_0^L_t p(s) ds`` over the primary backbone.

With ``robot.nested_backbone_energy`` the secondary backbones of distal
segments also bend inside every proximal segment they run through (an
explicit option; the paper's form leaves them out).  The gradient is
analytic (checked against finite differences in the tests); the paper takes
it numerically, which :func:`numerical_energy_gradient` reproduces for the
baseline benchmark.
"""
from __future__ import annotations

import numpy as np

from contwrench_ros.models.constant_curvature.kinematics import (ConfigurationState, PoseComponents, _dg1_poly, _dg2_poly, _g1_poly, _g2_poly,
                         as_samples, evaluate)
from contwrench_ros.core.linalg import _add, _cross, _dot, _mtv, _mv, _sub
from contwrench_ros.core.robot import Robot

__all__ = [
    "potential_energy",
    "energy_gradient",
    "numerical_energy_gradient",
    "joint_forces_for_wrench",
    "pose_energy",
    "pose_energy_gradient",
    "state_energy_gradient",
]


def _elastic(pose: PoseComponents, k: int, with_energy: bool):
    """Energy and (dE/dphi, dE/ddelta) of segment k's backbones (14) with lengths (25)."""
    robot = pose.robot
    seg = pose.segments[k]
    const = robot.segment_constants[k]
    L, kappa, ei_p = const.lengths, const.kappas, const.ei_primary
    phi, a = seg.phi, seg.a
    half_phi2 = 0.5 * phi * phi
    dphi = ei_p / L * phi
    ddelta = 0.0 * phi
    energy = ei_p / L * half_phi2 if with_energy else None
    for r, ei in robot.bending_backbones[k]:
        for c, s in zip(seg.cos_i, seg.sin_i):
            inv_len = 1.0 / (L - r * c * a)  # 1 / L_ti
            w = ei * inv_len
            u = w * inv_len * half_phi2 * r  # -(phi^2/2) (E I / L_ti^2) dL_ti / d(.) / (dL_ti / r ...)
            dphi = dphi + w * phi + u * c * kappa
            ddelta = ddelta - u * s * a
            if with_energy:
                energy = energy + w * half_phi2
    return energy, dphi, ddelta


def _gravity_closed(phi, sp, omc, safe):
    safe2 = safe * safe
    return ((phi - sp) / safe2, omc / safe2, (phi * omc - 2.0 * (phi - sp)) / (safe2 * safe),
            (phi * sp - 2.0 * omc) / (safe2 * safe))


def _gravity_series(phi):
    p2 = phi * phi
    return phi * _g1_poly(p2), _g2_poly(p2), _dg1_poly(p2), phi * _dg2_poly(p2)


def _arc_integral(pose: PoseComponents, k: int):
    """``integral_0^L p(s) ds`` of segment k in {b_k}, and its theta and delta derivatives.

    ``integral = L^2 [cos d g1, -sin d g1, g2]`` with ``g1 = (phi - sin phi)/phi^2``,
    ``g2 = (1 - cos phi)/phi^2`` (series near phi = 0).
    """
    seg = pose.segments[k]
    L2 = float(pose.robot.lengths[k]) ** 2
    phi = seg.phi
    if isinstance(phi, np.ndarray):
        values = [np.array(v, dtype=float) for v in _gravity_closed(phi, seg.sp, seg.omc, seg.safe)]
        if np.any(seg.small):
            for v, series in zip(values, _gravity_series(phi[seg.small])):
                v[seg.small] = series
        g1, g2, dg1, dg2 = values
    elif seg.small:
        g1, g2, dg1, dg2 = _gravity_series(phi)
    else:
        g1, g2, dg1, dg2 = _gravity_closed(phi, seg.sp, seg.omc, seg.safe)
    c, s = seg.cd, seg.sd
    zero = 0.0 * phi
    integral = (L2 * c * g1, -L2 * s * g1, L2 * g2)
    d_theta = (-L2 * c * dg1, L2 * s * dg1, -L2 * dg2)  # d/dtheta = -d/dphi
    d_delta = (-L2 * s * g1, -L2 * c * g1, zero)
    return integral, (d_theta, d_delta)


def _gravity(pose: PoseComponents, with_gradient: bool):
    """Gravitational part of (14): energy and gradient (2n components).

    Moving psi_k moves every point distal to segment k's end rigidly with the
    twist of that end: ``dx = R_k J_kv dpsi + (R_k J_kw dpsi) x (x - P_k)``.
    """
    robot = pose.robot
    n = robot.n_segments
    g = tuple(float(v) for v in robot.gravity)
    gam = [float(v) for v in robot.gammas]
    L = [float(v) for v in robot.lengths]
    arcs = [_arc_integral(pose, k) for k in range(n)]
    # Q_t: integral of the backbone points of segment t in {b1}
    Q = [_add(tuple(L[t] * c for c in pose.P_base[t]), _mv(pose.R_base[t], arcs[t][0])) for t in range(n)]
    energy = 0.0
    for t in range(n):
        energy = energy - gam[t] * _dot(g, Q[t])
    if not with_gradient:
        return energy, None
    grad = [None] * (2 * n)
    mass_after = 0.0
    mom_after = (0.0, 0.0, 0.0)
    for k in range(n - 1, -1, -1):
        M = _sub(mom_after, tuple(mass_after * c for c in pose.P_end[k]))
        mxg = _cross(M, g)
        g_local = _mtv(pose.R_base[k], g)
        seg = pose.segments[k]
        for c in range(2):
            lin = _add(tuple(gam[k] * v for v in arcs[k][1][c]), tuple(mass_after * v for v in seg.jv[c]))
            grad[2 * k + c] = -(_dot(g_local, lin) + _dot(mxg, pose.w[k][c]))
        mass_after += gam[k] * L[k]
        mom_after = _add(mom_after, tuple(gam[k] * v for v in Q[k]))
    return energy, grad


def pose_energy(pose: PoseComponents):
    """Potential energy (14) [J] of a pose (float or vector)."""
    robot = pose.robot
    total = 0.0
    for k in range(robot.n_segments):
        total = total + _elastic(pose, k, True)[0]
    if robot.has_gravity:
        total = total + _gravity(pose, False)[0]
    return total


def pose_energy_gradient(pose: PoseComponents) -> list:
    """Analytic grad E (14) w.r.t. psi, 2n components (floats or vectors)."""
    robot = pose.robot
    grad = []
    for k in range(robot.n_segments):
        _, dphi, ddelta = _elastic(pose, k, False)
        grad += [-dphi, ddelta]  # dphi/dtheta = -1
    if robot.has_gravity:
        gravity = _gravity(pose, True)[1]
        grad = [a + b for a, b in zip(grad, gravity)]
    return grad


def state_energy_gradient(state: ConfigurationState) -> np.ndarray:
    """grad E (14) for an evaluated batch, (N, 2n)."""
    return np.stack([np.broadcast_to(c, (state.N,)) for c in pose_energy_gradient(state.pose)], axis=-1)


def potential_energy(robot: Robot, psi) -> np.ndarray:
    """Potential energy E (14) [J] for psi (..., 2n)."""
    state = evaluate(robot, psi)
    return state.restore(np.broadcast_to(pose_energy(state.pose), (state.N,)).copy())


def energy_gradient(robot: Robot, psi) -> np.ndarray:
    """Analytic grad E (14) [J/rad] for psi (..., 2n)."""
    state = evaluate(robot, psi)
    return state.restore(state_energy_gradient(state))


def numerical_energy_gradient(robot: Robot, psi, step: float = 1e-6) -> np.ndarray:
    """Central-difference grad E, as the paper computes it (baseline, tests)."""
    psi = np.asarray(psi, float)
    grad = np.empty(psi.shape)
    for i in range(psi.shape[-1]):
        e = np.zeros(psi.shape[-1])
        e[i] = step
        grad[..., i] = (potential_energy(robot, psi + e) - potential_energy(robot, psi - e)) / (2 * step)
    return grad


def joint_forces_for_wrench(robot: Robot, psi, wrench, preload=0.0, tool_offset=None,
                            return_residual: bool = False):
    """Forward statics (13): joint forces tau (..., 3n) that hold psi under ``wrench``.

    Solves ``J_nq^T tau = grad E - J_nx^T W`` in the least-squares,
    minimum-norm sense.  A force common to the three backbones of one segment
    does no work (it lies in the null space of J_nq^T), so it is an input:
    ``preload`` (scalar or (..., n), N per backbone) is added to each
    segment's three backbones.  The measured ``robot.load_cell_offsets`` are
    NOT added here (they belong to the load-cell model).  With
    ``return_residual`` also returns ``|J_nq^T tau - rhs|`` (..., ): nonzero
    where J_nq^T loses rank (a straight segment) and the wrench cannot be held.
    """
    state = evaluate(robot, psi, tool_offset)
    W = as_samples(wrench, 6, state.batch_shape, "wrench")
    rhs = state_energy_gradient(state) - np.einsum("nij,ni->nj", state.jacobian_x, W)
    JqT = state.jacobian_q.transpose(0, 2, 1)
    # solved through the factors (not an explicit pseudo-inverse): the sample bags'
    # joint forces are reproduced bit for bit by this order of operations
    U, s, Vt = np.linalg.svd(JqT, full_matrices=False)
    keep = s > 1e-12 * s[:, :1]
    s_inv = np.where(keep, 1.0 / np.where(keep, s, 1.0), 0.0)
    tau = np.einsum("nji,nj->ni", Vt, s_inv * np.einsum("nij,ni->nj", U, rhs))
    n = robot.n_segments
    try:
        pre = np.broadcast_to(np.asarray(preload, float), state.batch_shape + (n,)).reshape(-1, n)
    except ValueError:
        raise ValueError(f"preload: expected a scalar or {n} values per sample, got shape "
                         f"{np.shape(preload)}") from None
    tau = tau + np.repeat(pre, 3, axis=1)
    out = state.restore(tau)
    if return_residual:
        resid = np.linalg.norm(np.einsum("nij,nj->ni", JqT, tau) - rhs, axis=1)
        return out, state.restore(resid)
    return out
