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

from .kinematics import ConfigurationState, _dg1_series, _dg2_series, _g1_series, evaluate
from .robot import Robot

__all__ = [
    "potential_energy",
    "energy_gradient",
    "numerical_energy_gradient",
    "joint_forces_for_wrench",
    "state_energy",
    "state_energy_gradient",
]


def _routing(robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    """Secondary backbones inside each segment: radii and E I, (n, m) padded with E I = 0."""
    n = robot.n_segments
    if not robot.nested_backbone_energy:
        return robot.radii[:, None], robot.ei_secondary[:, None]
    radii = np.zeros((n, n))
    ei = np.zeros((n, n))
    for k in range(n):
        for j, t in enumerate(range(k, n)):
            radii[k, j] = robot.radii[t]
            ei[k, j] = robot.ei_secondary[t]
    return radii, ei


def _elastic_terms(state: ConfigurationState):
    robot = state.robot
    k = state._terms
    j = state._joint_terms
    phi = k["phi"]  # (N, n)
    radii, ei = _routing(robot)  # (n, m)
    # lengths of every secondary backbone in every segment: (N, n, m, 3)
    a = j["a"][..., None, None]
    ell = robot.lengths[:, None, None] - radii[..., None] * j["cos_i"][:, :, None, :] * a
    return phi, radii, ei, ell, j


def state_energy(state: ConfigurationState) -> np.ndarray:
    """Potential energy (14) for an evaluated batch, (N,) in joules."""
    robot = state.robot
    phi, radii, ei, ell, _ = _elastic_terms(state)
    phi2 = phi * phi
    energy = 0.5 * robot.ei_primary * phi2 / robot.lengths
    energy = energy + 0.5 * phi2 * np.sum(ei[..., None] / ell, axis=(-2, -1))
    total = energy.sum(axis=1)
    if robot.has_gravity:
        total = total - _gravity_moments(state)[0] @ robot.gravity
    return total


def _local_arc_integral(state: ConfigurationState):
    """``integral_0^L p(s) ds`` in {b_t} and its psi-derivatives, (N, n, 3) and (N, n, 3, 2)."""
    k = state._terms
    L2 = state.robot.lengths ** 2
    phi, safe, small, sp = k["phi"], k["safe"], k["small"], k["sp"]
    g1 = np.where(small, _g1_series(phi), (phi - sp) / (safe * safe))
    dg1 = np.where(small, _dg1_series(phi), (phi * k["omc"] - 2.0 * (phi - sp)) / safe**3)
    dg2 = np.where(small, _dg2_series(phi), (phi * sp - 2.0 * k["omc"]) / safe**3)
    c, s = k["cd"], k["sd"]
    integral = np.stack([L2 * c * g1, -L2 * s * g1, L2 * k["g2"]], axis=-1)
    d = np.zeros(c.shape + (3, 2))
    d[..., 0, 0], d[..., 1, 0], d[..., 2, 0] = -L2 * c * dg1, L2 * s * dg1, -L2 * dg2  # d/dtheta = -d/dphi
    d[..., 0, 1], d[..., 1, 1] = -L2 * s * g1, -L2 * c * g1
    return integral, d


def _gravity_moments(state: ConfigurationState):
    """Sum over segments of ``gamma_t integral p ds`` in {b1}, (N, 3), and the per-segment parts."""
    robot = state.robot
    local, d_local = _local_arc_integral(state)
    Q = robot.lengths[:, None] * state.base_positions + np.einsum(
        "ntij,ntj->nti", state.base_rotations, local
    )  # integral of the backbone points of each segment, (N, n, 3)
    weighted = robot.gammas[:, None] * Q
    return weighted.sum(axis=1), Q, d_local


def state_energy_gradient(state: ConfigurationState) -> np.ndarray:
    """Analytic ``grad E`` (14) with respect to psi, (N, 2n)."""
    robot = state.robot
    phi, radii, ei, ell, j = _elastic_terms(state)
    kappa = robot.kappas[:, None, None]
    cos_i = j["cos_i"][:, :, None, :]
    sin_i = j["sin_i"][:, :, None, :]
    a = j["a"][..., None, None]
    p = phi[..., None, None]
    w = ei[..., None] / ell  # E I / L_ti
    # dE/dphi and dE/ddelta of the secondary backbones (dL_ti/dphi = -r cos kappa, dL_ti/ddelta = r sin a)
    dphi_sec = np.sum(w * p + 0.5 * w / ell * p * p * radii[..., None] * cos_i * kappa, axis=(-2, -1))
    ddelta = np.sum(-0.5 * w / ell * p * p * radii[..., None] * sin_i * a, axis=(-2, -1))
    dphi = robot.ei_primary * phi / robot.lengths + dphi_sec
    grad = np.empty((phi.shape[0], 2 * robot.n_segments))
    grad[:, 0::2] = -dphi  # dphi/dtheta = -1
    grad[:, 1::2] = ddelta
    if robot.has_gravity:
        grad = grad + _gravity_gradient(state)
    return grad


def _gravity_gradient(state: ConfigurationState) -> np.ndarray:
    """Gradient of ``-sum_t gamma_t g . integral p ds`` (14), (N, 2n).

    Moving psi_k moves every point distal to segment k's end rigidly with the
    twist of that end: ``dx = R_k J_kv dpsi + (R_k J_kw dpsi) x (x - P_k)``.
    """
    robot = state.robot
    g = robot.gravity
    gam = robot.gammas
    _, Q, d_local = _gravity_moments(state)
    J = state.local_jacobian
    R_base = state.base_rotations
    N, n = Q.shape[:2]
    weighted = gam[:, None] * Q  # (N, n, 3)
    # suffix sums over t > k
    mass_after = np.concatenate([np.cumsum((gam * robot.lengths)[::-1])[::-1][1:], [0.0]])  # (n,)
    mom_after = np.concatenate([np.cumsum(weighted[:, ::-1], axis=1)[:, ::-1][:, 1:],
                                np.zeros((N, 1, 3))], axis=1)  # (N, n, 3)
    M = mom_after - mass_after[None, :, None] * state.end_positions
    lin = gam[None, :, None, None] * d_local + mass_after[None, :, None, None] * J[..., :3, :]
    g_local = np.einsum("i,ntij->ntj", g, R_base)  # R^T g per segment
    term1 = np.einsum("ntj,ntjc->ntc", g_local, lin)
    mxg_local = np.einsum("nti,ntij->ntj", np.cross(M, g), R_base)
    term2 = np.einsum("ntj,ntjc->ntc", mxg_local, J[..., 3:, :])
    return -(term1 + term2).reshape(N, 2 * n)


def potential_energy(robot: Robot, psi) -> np.ndarray:
    """Potential energy E (14) [J] for psi (..., 2n)."""
    state = evaluate(robot, psi)
    return state.restore(state_energy(state))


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
    W, _ = _as_flat(wrench, 6, state, "wrench")
    rhs = state_energy_gradient(state) - np.einsum("nij,ni->nj", state.jacobian_x, W)
    JqT = state.jacobian_q.transpose(0, 2, 1)
    U, s, Vt = np.linalg.svd(JqT, full_matrices=False)
    keep = s > 1e-12 * s[:, :1]
    s_inv = np.where(keep, 1.0 / np.where(keep, s, 1.0), 0.0)
    tau = np.einsum("nji,nj->ni", Vt, s_inv * np.einsum("nij,ni->nj", U, rhs))
    n = robot.n_segments
    pre = np.broadcast_to(np.asarray(preload, float), state.batch_shape + (n,) if np.ndim(preload) else ())
    pre = np.broadcast_to(pre, state.batch_shape + (n,)).reshape(-1, n)
    tau = tau + np.repeat(pre, 3, axis=1)
    out = state.restore(tau)
    if return_residual:
        resid = np.linalg.norm(np.einsum("nij,nj->ni", JqT, tau) - rhs, axis=1)
        return out, state.restore(resid)
    return out


def _as_flat(values, size: int, state: ConfigurationState, what: str):
    arr = np.asarray(values, float)
    if arr.shape[-1:] != (size,):
        raise ValueError(f"{what}: expected {size} values per sample, got shape {arr.shape}")
    arr = np.broadcast_to(arr, state.batch_shape + (size,)).reshape(-1, size)
    return arr, state.batch_shape
