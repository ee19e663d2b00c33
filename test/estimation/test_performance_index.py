"""The performance index chi (23), (24): the paper's statements about it, and the bound (22)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from contwrench_ros.estimation.estimator import error_bound, estimate_wrench, performance_index
from contwrench_ros.models.constant_curvature.kinematics import THETA_0, jacobian_q, jacobian_x
from contwrench_ros.core.robot import load_preset, simple_robot

PROBE = (0.0, 0.0, 0.025)  # the paper's 25 mm probe


def with_radius(robot, radius):
    for t in range(robot.n_segments):
        robot = robot.with_segment_changes(t, pitch_radius=radius)
    return robot


def test_chi_is_the_frobenius_norm_of_eq_23():
    robot = load_preset()
    psi = np.array([1.0, 0.3, 1.2, -1.0, 1.1, 2.0])
    A = jacobian_x(robot, psi).T
    expected = np.linalg.norm(np.linalg.pinv(A) @ jacobian_q(robot, psi).T, "fro")
    assert performance_index(robot, psi) == pytest.approx(expected, rel=1e-12)
    assert estimate_wrench(robot, psi, np.zeros(9)).chi == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("name", ["xu_simaan_2010", "one_segment"])
def test_chi_is_proportional_to_pitch_radius(name):
    # r scales J_nq only (paper, Sec. III-E): doubling r doubles chi exactly, up to rounding
    robot = load_preset(name)
    rng = np.random.default_rng(1)
    n = robot.n_segments
    psi = np.empty((100, 2 * n))
    psi[:, 0::2] = THETA_0 - rng.uniform(0.1, 1.3, (100, n))
    psi[:, 1::2] = rng.uniform(-math.pi, math.pi, (100, n))
    r = robot.radii[0]
    chi = performance_index(robot, psi, PROBE)
    for factor in (2.0, 0.5, 1.7):
        scaled = performance_index(with_radius(robot, r * factor), psi, PROBE)
        np.testing.assert_allclose(scaled, factor * chi, rtol=1e-12)


def test_one_segment_chi_depends_on_theta_not_delta():
    """Fig. 4(a): over a grid, chi varies along theta_1L and hardly along delta_1.

    Measured: the largest spread along delta at fixed theta is ~1e-18 (rounding:
    chi of one segment does not depend on delta at all), the smallest spread
    along theta at fixed delta ~1.6e-4, so the ratio is below 1e-10.
    """
    robot = load_preset("one_segment")
    theta = np.linspace(THETA_0 - 1.2, THETA_0 - 0.05, 30)
    delta = np.linspace(0.0, 2 * math.pi, 37)
    T, D = np.meshgrid(theta, delta, indexing="ij")
    chi = performance_index(robot, np.stack([T, D], axis=-1))
    along_delta = np.ptp(chi, axis=1).max()
    along_theta = np.ptp(chi, axis=0).min()
    assert along_theta > 1e-5
    assert along_delta < 1e-6 * along_theta
    # monotone in the bending angle over this range: chi falls (slightly) as the segment straightens
    assert np.all(np.diff(chi[:, 0]) < 0)


@pytest.mark.parametrize("theta", [THETA_0 - 0.3, THETA_0 - 0.8, THETA_0 - 1.2])
def test_slimmer_segment_senses_better(theta):
    """Fig. 4(b): chi decreases as L_1/r grows at fixed theta_1L (delta_1 = 0).

    At fixed L (varying r) the decrease is the 1/r proportionality above; at
    fixed r (varying L) it is real but weak in SI units: the angular rows of
    J_1x (O(1)) dominate its velocity rows (O(L)) for L of centimetres.
    """
    ratios = np.array([5.0, 10.0, 20.0, 40.0, 80.0])
    r = 0.003
    by_length = np.array([performance_index(simple_robot([k * r], pitch_radius=r), [theta, 0.0])
                          for k in ratios])
    assert np.all(np.diff(by_length) < 0)
    L = 0.05
    by_radius = np.array([performance_index(simple_robot([L], pitch_radius=L / k), [theta, 0.0])
                          for k in ratios])
    assert np.all(np.diff(by_radius) < 0)
    np.testing.assert_allclose(by_radius * ratios, by_radius[0] * ratios[0], rtol=1e-12)


def test_table_ii_chi_at_table_iii_configurations_lies_in_the_papers_span():
    """The paper reports chi from 0.21 to 0.76 over its palpation scans (Fig. 3).

    Measured here with the 25 mm probe at the three configurations of
    Table III (theta_tL, delta_t in degrees as printed): 0.346, 0.383, 0.360.
    """
    robot = load_preset()
    table_iii = np.deg2rad([[60, -45, 30, 0, 10, 150], [50, 90, 75, 30, 10, 60], [60, -150, 60, 45, 10, 60]])
    chi = performance_index(robot, table_iii, PROBE)
    assert np.all((chi >= 0.21) & (chi <= 0.76)), chi


def test_table_ii_chi_over_palpation_like_poses_is_plausible():
    """Random bent poses (every segment bent 20..60 degrees, any delta), 25 mm probe.

    Measured (seed 1, 5000 poses): 5th percentile 0.30, median 0.57, 95th 4.9;
    the tail comes from poses near a singular combination of segments.
    """
    robot = load_preset()
    rng = np.random.default_rng(1)
    psi = np.empty((5000, 6))
    psi[:, 0::2] = THETA_0 - np.deg2rad(rng.uniform(20, 60, (5000, 3)))
    psi[:, 1::2] = rng.uniform(-math.pi, math.pi, (5000, 3))
    chi = performance_index(robot, psi, PROBE)
    assert np.all(np.isfinite(chi)) and np.all(chi > 0)
    low, median = np.percentile(chi, [5, 50])
    assert 0.1 < low < median < 1.0


def test_chi_is_finite_and_nonnegative_at_singular_poses():
    robot = load_preset()
    psi = np.array([[THETA_0, 0.0] * 3, [1.0, 0.3, THETA_0, 0.0, 1.1, 2.0]])
    chi = performance_index(robot, psi)
    assert np.all(np.isfinite(chi)) and np.all(chi >= 0)


@pytest.mark.parametrize("name", ["xu_simaan_2010", "one_segment"])
def test_error_bound_holds_for_random_joint_force_errors(name):
    """(22): ||dW|| <= chi ||d tau|| (Frobenius bound), for every sample and every error."""
    robot = load_preset(name)
    rng = np.random.default_rng(4)
    n = robot.n_segments
    N = 300
    psi = np.empty((N, 2 * n))
    psi[:, 0::2] = THETA_0 - rng.uniform(0.0, 1.4, (N, n))
    psi[:, 1::2] = rng.uniform(-math.pi, math.pi, (N, n))
    tau = rng.normal(0.0, 1.0, (N, 3 * n))
    worst = 0.0
    for scale in (1e-3, 0.1, 10.0):
        dtau = rng.normal(0.0, scale, (N, 3 * n))
        base = estimate_wrench(robot, psi, tau)
        moved = estimate_wrench(robot, psi, tau + dtau)
        dW = np.linalg.norm(moved.wrench - base.wrench, axis=1)
        bound = error_bound(base.chi, dtau)
        np.testing.assert_allclose(bound, base.chi * np.linalg.norm(dtau, axis=1), rtol=1e-15)
        assert np.all(dW <= bound * (1 + 1e-9)), (dW / bound).max()
        worst = max(worst, float((dW / bound).max()))
    assert worst > 0.05  # the bound is not vacuous (it can be approached)


def test_error_bound_accepts_a_norm():
    assert error_bound(0.5, 2.0) == 1.0
    np.testing.assert_allclose(error_bound(np.array([0.5, 2.0]), np.array([2.0, 3.0])), [1.0, 6.0])
