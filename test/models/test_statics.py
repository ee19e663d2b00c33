"""Statics (11)-(15): energy (14) and its gradient, forward statics (13), preload."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import simpson

from contwrench_ros.estimation.estimator import estimate_wrench
from contwrench_ros.models.constant_curvature.kinematics import BETA, THETA_0, jacobian_q, jacobian_x
from contwrench_ros.core.robot import load_preset, simple_robot
from contwrench_ros.models.constant_curvature.statics import (
    energy_gradient,
    joint_forces_for_wrench,
    numerical_energy_gradient,
    potential_energy,
)

GRAVITY = (0.3, -9.81, 1.2)


def random_robot(rng, n, *, gravity=False, nested=False, tendon=False):
    robot = simple_robot(
        rng.uniform(0.02, 0.06, n), pitch_radius=rng.uniform(0.002, 0.004),
        kappas=rng.uniform(0.95, 1.15, n), theta_cs=rng.uniform(-0.1, 0.25, n),
        mass_per_length=0.05 if gravity else 0.0, gravity=GRAVITY if gravity else (0, 0, 0),
    )
    if tendon:
        seg = robot.segments[0]
        robot = robot.with_segment_changes(0, secondary=type(seg.secondary)(0.0))
    return robot.replace(nested_backbone_energy=nested)


def configurations(rng, n, count):
    psi = np.empty((count, 2 * n))
    psi[:, 0::2] = THETA_0 - rng.uniform(0.05, 1.4, (count, n))
    psi[:, 1::2] = rng.uniform(-math.pi, math.pi, (count, n))
    rows = []
    for phi in (1e-3, 1e-6, 0.0):  # near-straight segments
        for t in range(n):
            row = psi[0].copy()
            row[2 * t] = THETA_0 - phi
            rows.append(row)
    return np.concatenate([psi, np.array(rows)])


def _residual_13(robot, psi, tau, W, tool=None):
    """J_nq^T tau + J_nx^T W - grad E, and the scale of its terms."""
    JqT_tau = np.einsum("nij,ni->nj", jacobian_q(robot, psi), tau)
    JxT_W = np.einsum("nij,ni->nj", jacobian_x(robot, psi, tool), W)
    grad = energy_gradient(robot, psi)
    scale = np.abs(JqT_tau).max() + np.abs(JxT_W).max() + np.abs(grad).max()
    return JqT_tau + JxT_W - grad, scale


# --------------------------------------------------------------------------- energy (14)


def test_single_segment_energy_matches_eq_14():
    robot = simple_robot([0.05], kappas=[1.07], theta_cs=[0.1])
    theta, delta = 0.9, 0.4
    phi = THETA_0 - theta
    ei = robot.ei_primary[0]
    lengths = 0.05 - 0.003 * np.cos(delta + np.arange(3) * BETA) * (1.07 * phi - 0.1)  # (25)
    expected = ei * phi**2 / (2 * 0.05) + np.sum(ei * phi**2 / (2 * lengths))
    assert potential_energy(robot, [theta, delta]) == pytest.approx(expected, rel=1e-14)


def _arc_points(robot, psi, samples):
    """Primary backbone points by the circular-arc formula, (n, samples, 3), and the s grids."""
    P, R = np.zeros(3), np.eye(3)
    points, grids = [], []
    for t in range(robot.n_segments):
        L, phi, d = robot.lengths[t], THETA_0 - psi[2 * t], psi[2 * t + 1]
        s = np.linspace(0.0, L, samples)
        ang = phi * s / L
        with np.errstate(invalid="ignore", divide="ignore"):
            lateral = np.where(ang == 0, 0.0, s * (1 - np.cos(ang)) / np.where(ang == 0, 1, ang))
            axial = np.where(ang == 0, s, s * np.sin(ang) / np.where(ang == 0, 1, ang))
        local = np.stack([math.cos(d) * lateral, -math.sin(d) * lateral, axial], axis=-1)
        points.append(P + local @ R.T)
        grids.append(s)
        cd, sd, cp, sp = math.cos(d), math.sin(d), math.cos(phi), math.sin(phi)
        Rz = np.array([[cd, -sd, 0], [sd, cd, 0], [0, 0, 1.0]])
        Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        P = points[-1][-1]
        R = R @ (Rz.T @ Ry @ Rz)
    return points, grids


def test_gravity_energy_matches_integral_over_backbone():
    robot = simple_robot([0.05, 0.04, 0.03], mass_per_length=0.04, gravity=GRAVITY)
    elastic = robot.replace(gravity=np.zeros(3))
    psi = np.array([1.0, 0.3, 1.2, -1.0, 1.1, 2.0])
    points, grids = _arc_points(robot, psi, 2001)
    integral = sum(simpson(p, x=s, axis=0) for p, s in zip(points, grids))
    expected = -0.04 * np.dot(GRAVITY, integral)
    gravity_part = potential_energy(robot, psi) - potential_energy(elastic, psi)
    assert gravity_part == pytest.approx(expected, rel=1e-10)


@pytest.mark.parametrize("n", [1, 2, 3, 4])
@pytest.mark.parametrize("variant", ["elastic", "gravity", "nested", "gravity+nested", "tendon"])
def test_analytic_energy_gradient_matches_numerical(n, variant):
    rng = np.random.default_rng(10 * n + len(variant))
    robot = random_robot(rng, n, gravity="gravity" in variant, nested="nested" in variant,
                         tendon=variant == "tendon")
    psi = configurations(rng, n, 15)
    analytic = energy_gradient(robot, psi)
    numeric = numerical_energy_gradient(robot, psi, step=1e-6)
    scale = np.abs(analytic).max()
    assert scale > 0
    np.testing.assert_allclose(analytic, numeric, rtol=0, atol=1e-7 * scale)


def test_nested_option_changes_the_energy_of_proximal_segments():
    robot = load_preset()
    psi = np.array([1.0, 0.3, 1.2, -1.0, 1.1, 2.0])
    plain = potential_energy(robot, psi)
    nested = potential_energy(robot.replace(nested_backbone_energy=True), psi)
    assert nested > plain  # extra bending energy of distal backbones inside proximal segments
    one = simple_robot([0.05])  # one segment: nothing is nested
    assert potential_energy(one.replace(nested_backbone_energy=True), [1.0, 0.3]) == potential_energy(one, [1.0, 0.3])


def test_straight_unloaded_robot_needs_no_joint_force():
    robot = load_preset()
    psi = np.tile([THETA_0, 0.4], 3)
    np.testing.assert_array_equal(energy_gradient(robot, psi), 0.0)
    np.testing.assert_allclose(joint_forces_for_wrench(robot, psi, np.zeros(6)), 0.0, atol=1e-15)


# --------------------------------------------------------------------------- forward statics (13)


@pytest.mark.parametrize("n", [1, 2, 3, 4])
@pytest.mark.parametrize("tool", [None, (0.0, 0.0, 0.025)])
def test_forward_statics_satisfies_eq_13(n, tool):
    rng = np.random.default_rng(50 + n)
    robot = random_robot(rng, n, gravity=True)
    psi = configurations(rng, n, 40)[:40]  # bent poses: J_nq^T has full row rank
    W = rng.normal(0.0, [0.3, 0.3, 0.3, 0.005, 0.005, 0.005], (40, 6))
    tau, resid = joint_forces_for_wrench(robot, psi, W, tool_offset=tool, return_residual=True)
    r13, scale = _residual_13(robot, psi, tau, W, tool)
    assert np.abs(r13).max() <= 1e-12 * scale
    assert resid.max() <= 1e-12 * scale


def test_forward_statics_reports_residual_where_wrench_cannot_be_held():
    # Table II corrections: at kappa phi = theta_c the corrected bending a of segment 2 is zero,
    # its delta column of J_nq^T vanishes, but the segment is bent, so J_nx^T's is not zero
    robot = load_preset()
    phi2 = robot.theta_cs[1] / robot.kappas[1]
    psi = np.array([1.0, 0.3, THETA_0 - phi2, 0.7, 1.1, 2.0])
    col = jacobian_x(robot, psi)[:, 3]
    W = np.concatenate([np.zeros(3), col[3:]]) * 0.05 / np.linalg.norm(col[3:])
    tau, resid = joint_forces_for_wrench(robot, psi, W, return_residual=True)
    assert np.all(np.isfinite(tau))
    assert resid > 1e-6
    r13, _ = _residual_13(robot, psi[None], tau[None], W[None])
    assert np.linalg.norm(r13) == pytest.approx(resid, rel=1e-6)


def test_preload_lies_in_the_null_space_of_jnq_transpose():
    rng = np.random.default_rng(8)
    robot = load_preset()
    psi = configurations(rng, 3, 30)[:30]
    W = rng.normal(0.0, 0.2, (30, 6))
    tau = joint_forces_for_wrench(robot, psi, W)
    preload = rng.uniform(-5.0, 20.0, (30, 3))
    loaded = joint_forces_for_wrench(robot, psi, W, preload=preload)
    np.testing.assert_allclose(loaded - tau, np.repeat(preload, 3, axis=1), rtol=0, atol=1e-12)
    JqT_diff = np.einsum("nij,ni->nj", jacobian_q(robot, psi), loaded - tau)
    assert np.abs(JqT_diff).max() <= 1e-14 * np.abs(loaded).max()
    # the estimator cannot see a preload: same wrench
    a = estimate_wrench(robot, psi, tau).wrench
    b = estimate_wrench(robot, psi, loaded).wrench
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-9 * np.abs(a).max())


def test_scalar_preload_adds_to_every_backbone():
    robot = load_preset()
    psi = np.array([1.0, 0.3, 1.2, -1.0, 1.1, 2.0])
    W = np.array([0.1, -0.2, 0.05, 0.0, 0.001, 0.0])
    base = joint_forces_for_wrench(robot, psi, W)
    np.testing.assert_allclose(joint_forces_for_wrench(robot, psi, W, preload=2.5) - base, 2.5, atol=1e-12)


def test_forward_statics_ignores_load_cell_offsets():
    robot = load_preset()
    shifted = robot.replace(load_cell_offsets=np.arange(9.0))
    psi = np.array([1.0, 0.3, 1.2, -1.0, 1.1, 2.0])
    W = np.array([0.1, -0.2, 0.05, 0.0, 0.001, 0.0])
    np.testing.assert_array_equal(joint_forces_for_wrench(shifted, psi, W), joint_forces_for_wrench(robot, psi, W))


def test_pushing_against_a_force_needs_positive_work():
    # virtual work (11): the joint forces do the work the environment's wrench takes out
    robot = load_preset()
    psi = np.array([1.0, 0.3, 1.2, -1.0, 1.1, 2.0])
    W = np.array([0.2, 0.1, -0.3, 0.0, 0.0, 0.0])
    dpsi = np.array([1e-4, -2e-4, 3e-4, 1e-4, -1e-4, 2e-4])
    tau = joint_forces_for_wrench(robot, psi, W)
    dq = jacobian_q(robot, psi) @ dpsi
    dx = jacobian_x(robot, psi) @ dpsi
    dE = energy_gradient(robot, psi) @ dpsi
    assert tau @ dq + W @ dx == pytest.approx(dE, rel=1e-10)
