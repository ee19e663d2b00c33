"""Kinematics (1)-(10), (25)-(26): finite differences, limits, inverse map, batches."""
from __future__ import annotations

import math

import numpy as np
import pytest

from contwrench_ros.models.constant_curvature.kinematics import (
    BETA,
    THETA_0,
    backbone_points,
    configuration_from_joint_values,
    disk_frames,
    forward_kinematics,
    jacobian_q,
    jacobian_x,
    joint_values,
)
from contwrench_ros.core.robot import load_preset, simple_robot

STEP = 1e-6
NEAR_STRAIGHT = (1e-3, 1e-6, 0.0)
TOOLS = (None, (0.0, 0.0, 0.025), (0.004, -0.003, 0.01))


def random_robot(rng: np.random.Generator, n: int, corrected: bool = True):
    lengths = rng.uniform(0.02, 0.06, n)
    kappas = rng.uniform(0.95, 1.15, n) if corrected else None
    theta_cs = rng.uniform(-0.1, 0.25, n) if corrected else None
    return simple_robot(lengths, pitch_radius=rng.uniform(0.002, 0.004), kappas=kappas, theta_cs=theta_cs)


def random_configurations(rng: np.random.Generator, n: int, count: int, near_straight=NEAR_STRAIGHT):
    """Bent poses plus poses where one segment (or all) is (nearly) straight."""
    psi = np.empty((count, 2 * n))
    psi[:, 0::2] = THETA_0 - rng.uniform(0.05, 1.4, (count, n))
    psi[:, 1::2] = rng.uniform(-math.pi, math.pi, (count, n))
    extra = []
    for phi in near_straight:
        for t in range(n):
            row = psi[rng.integers(count)].copy()
            row[2 * t] = THETA_0 - phi
            extra.append(row)
        row = psi[rng.integers(count)].copy()
        row[0::2] = THETA_0 - phi
        extra.append(row)
    return np.concatenate([psi, np.array(extra).reshape(-1, 2 * n)])


def vee(S: np.ndarray) -> np.ndarray:
    """Axial vector of the skew-symmetric part of S (..., 3, 3)."""
    A = 0.5 * (S - np.swapaxes(S, -1, -2))
    return np.stack([A[..., 2, 1], A[..., 0, 2], A[..., 1, 0]], axis=-1)


def numerical_twist_jacobian(robot, psi: np.ndarray, tool_offset=None, step: float = STEP) -> np.ndarray:
    """[dp/dpsi; vee(dR/dpsi R^T)] by central differences of forward_kinematics, (N, 6, 2n)."""
    N, m = psi.shape
    _, R = forward_kinematics(robot, psi, tool_offset)
    J = np.empty((N, 6, m))
    for i in range(m):
        e = np.zeros(m)
        e[i] = step
        p_plus, R_plus = forward_kinematics(robot, psi + e, tool_offset)
        p_minus, R_minus = forward_kinematics(robot, psi - e, tool_offset)
        J[:, :3, i] = (p_plus - p_minus) / (2 * step)
        J[:, 3:, i] = vee((R_plus - R_minus) / (2 * step) @ np.swapaxes(R, -1, -2))
    return J


# --------------------------------------------------------------------------- independent arc model


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def segment_rotation(phi: float, delta: float) -> np.ndarray:
    """(4): Rz(-delta) Ry(phi) Rz(delta)."""
    return rot_z(-delta) @ rot_y(phi) @ rot_z(delta)


def integrated_tip(robot, psi: np.ndarray, samples: int = 2001) -> tuple[np.ndarray, np.ndarray]:
    """Tip pose by integrating dp/ds = R(s) e_z along each constant-curvature arc (Simpson)."""
    from scipy.integrate import simpson

    P, R = np.zeros(3), np.eye(3)
    for t in range(robot.n_segments):
        L = robot.lengths[t]
        phi, delta = THETA_0 - psi[2 * t], psi[2 * t + 1]
        s = np.linspace(0.0, L, samples)
        tangents = np.array([segment_rotation(phi * si / L, delta)[:, 2] for si in s])
        P = P + R @ simpson(tangents, x=s, axis=0)
        R = R @ segment_rotation(phi, delta)
    return P, R


# --------------------------------------------------------------------------- J_nx, J_nq by finite differences


@pytest.mark.parametrize("n", [1, 2, 3, 4])
@pytest.mark.parametrize("tool", TOOLS)
def test_jacobian_x_matches_finite_differences(n, tool):
    rng = np.random.default_rng(100 + n)
    robot = random_robot(rng, n)
    psi = random_configurations(rng, n, 12)
    analytic = jacobian_x(robot, psi, tool)
    numeric = numerical_twist_jacobian(robot, psi, tool)
    assert analytic.shape == (psi.shape[0], 6, 2 * n)
    # position rows are O(L) [m], angular rows O(1): compare each block at its scale
    np.testing.assert_allclose(analytic[:, :3], numeric[:, :3], rtol=0, atol=1e-9)
    np.testing.assert_allclose(analytic[:, 3:], numeric[:, 3:], rtol=0, atol=1e-8)


def test_jacobian_x_of_table_ii_robot_with_probe():
    robot = load_preset()
    rng = np.random.default_rng(7)
    psi = random_configurations(rng, 3, 20)
    tool = (0.0, 0.0, 0.025)
    np.testing.assert_allclose(jacobian_x(robot, psi, tool), numerical_twist_jacobian(robot, psi, tool),
                               rtol=0, atol=1e-8)


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_jacobian_q_matches_finite_differences_of_joint_values(n):
    rng = np.random.default_rng(200 + n)
    robot = random_robot(rng, n)
    psi = random_configurations(rng, n, 12)
    analytic = jacobian_q(robot, psi)
    assert analytic.shape == (psi.shape[0], 3 * n, 2 * n)
    numeric = np.empty_like(analytic)
    for i in range(2 * n):
        e = np.zeros(2 * n)
        e[i] = STEP
        numeric[..., i] = (joint_values(robot, psi + e) - joint_values(robot, psi - e)) / (2 * STEP)
    np.testing.assert_allclose(analytic, numeric, rtol=0, atol=1e-10)


def test_jacobian_q_is_block_lower_triangular_with_eq_26_blocks():
    robot = load_preset()
    psi = np.array([1.1, 0.4, 1.2, -0.7, 0.9, 2.0])
    J = jacobian_q(robot, psi)
    r = robot.radii[0]
    for t in range(3):
        for k in range(3):
            block = J[3 * t:3 * t + 3, 2 * k:2 * k + 2]
            if k > t:
                np.testing.assert_array_equal(block, 0.0)
                continue
            theta, delta = psi[2 * k], psi[2 * k + 1]
            a = robot.kappas[k] * (THETA_0 - theta) - robot.theta_cs[k]
            angles = delta + np.arange(3) * BETA
            # (26) in this package's reading: d/dtheta of -r cos(delta_i) (kappa phi - theta_c)
            expected = r * np.stack([robot.kappas[k] * np.cos(angles), a * np.sin(angles)], axis=-1)
            np.testing.assert_allclose(block, expected, rtol=1e-13, atol=1e-18)


def test_joint_values_follow_corrected_length_formula():
    robot = simple_robot([0.05], kappas=[1.08], theta_cs=[0.1])
    theta, delta = 1.0, 0.3
    q = joint_values(robot, [theta, delta])
    angles = delta + np.arange(3) * BETA
    expected = -0.003 * np.cos(angles) * (1.08 * (THETA_0 - theta) - 0.1)
    np.testing.assert_allclose(q, expected, rtol=1e-14)
    assert abs(q.sum()) < 1e-15  # three backbones at 120 degrees: no common mode


# --------------------------------------------------------------------------- closed forms and limits


def model_md_single_segment_jacobian(L: float, theta: float, delta: float) -> np.ndarray:
    """The single-segment Jacobian (1) written out as a table (the paper's [12], eq. 6), for bent poses."""
    e = theta - THETA_0
    c, s = math.cos, math.sin
    return np.array([
        [L * c(delta) * (e * c(theta) - s(theta) + 1) / e**2, -L * s(delta) * (s(theta) - 1) / e],
        [-L * s(delta) * (e * c(theta) - s(theta) + 1) / e**2, -L * c(delta) * (s(theta) - 1) / e],
        [L * (e * s(theta) + c(theta)) / e**2, 0.0],
        [-s(delta), c(delta) * c(theta)],
        [-c(delta), -s(delta) * c(theta)],
        [0.0, s(theta) - 1],
    ])


@pytest.mark.parametrize("theta", [0.2, 0.7, 1.2, 1.45])
@pytest.mark.parametrize("delta", [-2.5, 0.0, 0.9])
def test_single_segment_jacobian_matches_model_md_table(theta, delta):
    robot = load_preset("one_segment")
    np.testing.assert_allclose(jacobian_x(robot, [theta, delta]),
                               model_md_single_segment_jacobian(0.05, theta, delta), rtol=0, atol=1e-13)


@pytest.mark.parametrize("delta", [0.0, 0.8, -2.2])
def test_straight_limit_of_velocity_rows(delta):
    L = 0.05
    robot = simple_robot([L])
    expected = np.array([[-L * math.cos(delta) / 2, 0.0], [L * math.sin(delta) / 2, 0.0], [0.0, 0.0]])
    J0 = jacobian_x(robot, [THETA_0, delta])
    np.testing.assert_allclose(J0[:3], expected, rtol=0, atol=1e-16)
    np.testing.assert_allclose(J0[3:, 1], 0.0, atol=1e-16)  # delta column vanishes: rank 1
    assert np.linalg.matrix_rank(J0) == 1
    # continuity: the closed form approaches the limit linearly in phi
    for phi in (1e-3, 1e-6):
        J = jacobian_x(robot, [THETA_0 - phi, delta])
        assert np.all(np.isfinite(J))
        np.testing.assert_allclose(J[:3], expected, rtol=0, atol=L * phi)


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_position_matches_numerical_integration_of_arcs(n):
    rng = np.random.default_rng(300 + n)
    robot = random_robot(rng, n)
    for psi in random_configurations(rng, n, 4, near_straight=(1e-6, 0.0)):
        p, R = forward_kinematics(robot, psi)
        p_ref, R_ref = integrated_tip(robot, psi)
        np.testing.assert_allclose(p, p_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(R, R_ref, rtol=0, atol=1e-13)


def test_straight_robot_points_along_z():
    robot = load_preset()
    psi = np.tile([THETA_0, 0.7], 3)
    p, R = forward_kinematics(robot, psi, tool_offset=(0.0, 0.0, 0.025))
    np.testing.assert_allclose(p, [0.0, 0.0, robot.lengths.sum() + 0.025], atol=1e-15)
    np.testing.assert_allclose(R, np.eye(3), atol=1e-15)


def test_segment_bends_toward_cos_delta_minus_sin_delta():
    robot = simple_robot([0.05])
    for delta in (0.0, 0.6, 2.0, -1.3):
        p, _ = forward_kinematics(robot, [THETA_0 - 0.8, delta])
        lateral = p[:2] / np.linalg.norm(p[:2])
        np.testing.assert_allclose(lateral, [math.cos(delta), -math.sin(delta)], atol=1e-14)


def test_tool_offset_is_a_point_in_the_end_disk_frame():
    robot = load_preset()
    psi = np.array([1.0, 0.3, 1.2, -1.0, 1.3, 2.0])
    offset = np.array([0.001, 0.002, 0.025])
    p0, R0 = forward_kinematics(robot, psi)
    p1, R1 = forward_kinematics(robot, psi, offset)
    np.testing.assert_allclose(p1, p0 + R0 @ offset, atol=1e-16)
    np.testing.assert_array_equal(R1, R0)


def test_rotations_are_orthonormal():
    rng = np.random.default_rng(4)
    robot = random_robot(rng, 4)
    psi = random_configurations(rng, 4, 200)
    _, R = forward_kinematics(robot, psi)
    eye = np.broadcast_to(np.eye(3), R.shape)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), eye, rtol=0, atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, rtol=0, atol=1e-14)
    _, frames = disk_frames(robot, psi)
    np.testing.assert_allclose(frames @ np.swapaxes(frames, -1, -2),
                               np.broadcast_to(np.eye(3), frames.shape), atol=1e-14)


def test_disk_frames_and_backbone_points_end_at_the_tip():
    robot = load_preset()
    psi = np.array([1.0, 0.3, 1.2, -1.0, 1.3, 2.0])
    P, R = disk_frames(robot, psi)
    p, Rt = forward_kinematics(robot, psi)
    assert P.shape == (4, 3) and R.shape == (4, 3, 3)
    np.testing.assert_allclose(P[0], 0.0)
    np.testing.assert_allclose(P[-1], p, atol=1e-16)
    np.testing.assert_allclose(R[-1], Rt, atol=1e-16)
    pts = backbone_points(robot, psi, 10)
    assert pts.shape == (31, 3)
    np.testing.assert_allclose(pts[-1], p, atol=1e-15)
    np.testing.assert_allclose(pts[10], P[1], atol=1e-15)


# --------------------------------------------------------------------------- inverse map q -> psi


@pytest.mark.parametrize("n", [1, 2, 3, 4])
@pytest.mark.parametrize("corrected", [False, True])
def test_configuration_from_joint_values_round_trip(n, corrected):
    rng = np.random.default_rng(400 + n + 10 * corrected)
    robot = random_robot(rng, n, corrected)
    psi = np.empty((300, 2 * n))
    # poses on the invertible branch: kappa phi - theta_c > 0
    a = rng.uniform(0.02, 1.3, (300, n))
    psi[:, 0::2] = THETA_0 - (a + robot.theta_cs) / robot.kappas
    psi[:, 1::2] = rng.uniform(-math.pi + 1e-3, math.pi - 1e-3, (300, n))
    q = joint_values(robot, psi)
    back = configuration_from_joint_values(robot, q)
    np.testing.assert_allclose(back, psi, rtol=0, atol=1e-10)
    np.testing.assert_allclose(joint_values(robot, back), q, rtol=0, atol=1e-15)


def test_inverse_map_returns_and_ignores_the_common_mode():
    robot = load_preset()
    psi = np.array([1.0, 0.3, 1.2, -1.0, 1.1, 2.0])
    q = joint_values(robot, psi)
    common = np.array([0.001, -0.0005, 0.002])
    back, found = configuration_from_joint_values(robot, q + np.repeat(common, 3), return_common_mode=True)
    np.testing.assert_allclose(back, psi, atol=1e-10)
    np.testing.assert_allclose(found, common, atol=1e-15)
    _, none = configuration_from_joint_values(robot, q, return_common_mode=True)
    np.testing.assert_allclose(none, 0.0, atol=1e-15)


def test_inverse_map_of_straight_segment_gives_delta_zero():
    robot = simple_robot([0.05, 0.04])
    psi = np.array([THETA_0, 1.3, 1.0, 0.5])
    back = configuration_from_joint_values(robot, joint_values(robot, psi))
    np.testing.assert_allclose(back, [THETA_0, 0.0, 1.0, 0.5], atol=1e-12)


# --------------------------------------------------------------------------- batch shapes


@pytest.mark.parametrize("shape", [(), (5,), (2, 3), (2, 1, 4)])
def test_any_leading_batch_shape(shape):
    rng = np.random.default_rng(5)
    robot = load_preset()
    count = int(np.prod(shape)) if shape else 1
    flat = random_configurations(rng, 3, count, near_straight=())[:count]
    psi = flat.reshape(shape + (6,))
    tool = (0.0, 0.0, 0.025)
    p, R = forward_kinematics(robot, psi, tool)
    Jx, Jq, q = jacobian_x(robot, psi, tool), jacobian_q(robot, psi), joint_values(robot, psi)
    assert p.shape == shape + (3,) and R.shape == shape + (3, 3)
    assert Jx.shape == shape + (6, 6) and Jq.shape == shape + (9, 6) and q.shape == shape + (9,)
    assert configuration_from_joint_values(robot, q).shape == shape + (6,)
    for idx, row in zip(np.ndindex(*shape) if shape else [()], flat):
        p1, R1 = forward_kinematics(robot, row, tool)
        np.testing.assert_allclose(p[idx], p1, rtol=1e-14, atol=1e-17)
        np.testing.assert_allclose(R[idx], R1, rtol=1e-14, atol=1e-16)
        np.testing.assert_allclose(Jx[idx], jacobian_x(robot, row, tool), rtol=1e-13, atol=1e-17)
        np.testing.assert_allclose(Jq[idx], jacobian_q(robot, row), rtol=1e-13, atol=1e-18)


@pytest.mark.parametrize("bad", [np.zeros(5), np.zeros((3, 7)), np.float64(1.0)])
def test_wrong_psi_length_is_a_clear_error(bad):
    with pytest.raises(ValueError, match=r"psi: expected 6 values"):
        forward_kinematics(load_preset(), bad)
