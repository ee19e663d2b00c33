"""The wrench covariance (contwrench_ros.estimation.covariance): the linear map, the finite differences, the checks.

The Monte-Carlo consistency (NEES) tests are in test_covariance_nees.py.
"""
from __future__ import annotations

import numpy as np
import pytest

from contwrench_ros.estimation.covariance import (CONFIGURATION_STEP, estimate_with_covariance, noise_covariance)
from contwrench_ros.estimation.estimator import estimate_wrench
from contwrench_ros.models.constant_curvature.kinematics import THETA_0
from contwrench_ros.models import get_model
from contwrench_ros.models.base import Model
from contwrench_ros.core.robot import load_preset, simple_robot


@pytest.fixture(scope="module")
def robot():
    return load_preset()


def _poses(robot, count, rng, low=0.3, high=1.2):
    n = robot.n_segments
    psi = np.empty((count, 2 * n))
    psi[:, 0::2] = THETA_0 - rng.uniform(low, high, size=(count, n)) * rng.choice([-1, 1], size=(count, n))
    psi[:, 1::2] = rng.uniform(-np.pi, np.pi, size=(count, n))
    return psi


def _fd_wrench(robot, psi, tau, which, h, **kw):
    """Central differences of estimate_wrench in psi (which 0) or tau (1), step h: (6, k)."""
    base = (psi, tau)[which]
    cols = []
    for j in range(base.size):
        e = np.zeros(base.size)
        e[j] = h
        args_p = (psi + e, tau) if which == 0 else (psi, tau + e)
        args_m = (psi - e, tau) if which == 0 else (psi, tau - e)
        cols.append((estimate_wrench(robot, *args_p, **kw).wrench - estimate_wrench(robot, *args_m, **kw).wrench)
                    / (2 * h))
    return np.stack(cols, axis=-1)


def test_one_sample_equals_the_estimator_bit_for_bit(robot):
    rng = np.random.default_rng(1)
    offsets = robot.replace(load_cell_offsets=rng.normal(size=9))
    for k, (p, t) in enumerate(zip(_poses(robot, 30, rng), rng.normal(size=(30, 9)))):
        for rob, tool in ((robot, None), (offsets, [0.0, 0.0, 0.025] if k % 2 else None)):
            est, cov = estimate_with_covariance(rob, p, t, joint_force_std=0.1, tool_offset=tool)
            ref = estimate_wrench(rob, p, t, tool_offset=tool)
            assert np.array_equal(est.wrench, ref.wrench)
            assert est.chi == ref.chi and est.cond == ref.cond and est.residual == ref.residual
            assert cov.valid and cov.reason == ""


def test_joint_force_map_is_minus_Y_Jq_and_its_norm_is_chi(robot):
    rng = np.random.default_rng(2)
    psi, tau = _poses(robot, 5, rng), rng.normal(size=(5, 9))
    for p, t in zip(psi, tau):
        est, cov = estimate_with_covariance(robot, p, t, joint_force_std=0.3)
        G = cov.joint_force_map
        np.testing.assert_allclose(G, _fd_wrench(robot, p, t, 1, 1e-2), rtol=0, atol=1e-9 * np.abs(G).max())
        assert np.linalg.norm(G) == pytest.approx(float(est.chi), rel=1e-12)  # chi (23) is ||G||_F
        np.testing.assert_allclose(cov.covariance, 0.09 * G @ G.T, rtol=1e-13, atol=0)


def test_batch_equals_one_sample_and_keeps_the_batch_shape(robot):
    rng = np.random.default_rng(3)
    psi, tau = _poses(robot, 12, rng).reshape(3, 4, 6), rng.normal(size=(3, 4, 9))
    std = np.linspace(0.05, 0.2, 9)
    est, cov = estimate_with_covariance(robot, psi, tau, joint_force_std=std)
    assert cov.covariance.shape == (3, 4, 6, 6) and cov.valid.shape == (3, 4) and cov.stddev.shape == (3, 4, 6)
    for i in range(3):
        for j in range(4):
            _, one = estimate_with_covariance(robot, psi[i, j], tau[i, j], joint_force_std=std)
            scale = np.abs(one.covariance).max()
            np.testing.assert_allclose(cov.covariance[i, j], one.covariance, rtol=0, atol=1e-12 * scale)


def test_full_joint_force_covariance_matrix_is_used_as_given(robot):
    rng = np.random.default_rng(4)
    p, t = _poses(robot, 1, rng)[0], rng.normal(size=9)
    L = rng.normal(size=(9, 9)) * 0.05
    S = L @ L.T
    _, cov = estimate_with_covariance(robot, p, t, joint_force_covariance=S)
    G = cov.joint_force_map
    np.testing.assert_allclose(cov.covariance, G @ S @ G.T, rtol=1e-12, atol=1e-18)
    # a diagonal matrix is the same as the per-cell stds
    std = rng.uniform(0.01, 0.2, 9)
    _, a = estimate_with_covariance(robot, p, t, joint_force_covariance=np.diag(std ** 2))
    _, b = estimate_with_covariance(robot, p, t, joint_force_std=std)
    np.testing.assert_allclose(a.covariance, b.covariance, rtol=1e-13, atol=0)


def test_configuration_map_matches_an_independent_difference(robot):
    rng = np.random.default_rng(5)
    psi, tau = _poses(robot, 4, rng), rng.normal(size=(4, 9))
    est, cov = estimate_with_covariance(robot, psi, tau, joint_force_std=0.1, configuration_std=1e-3,
                                        tool_offset=[0.0, 0.0, 0.025])
    assert cov.valid.all()
    for i in range(4):
        D = cov.configuration_map[i]
        tool = {"tool_offset": [0.0, 0.0, 0.025]}
        # Richardson of steps 1e-4 and 2e-4 rad: an h^4 error, independent of the module's step
        ref = (4 * _fd_wrench(robot, psi[i], tau[i], 0, 1e-4, **tool) - _fd_wrench(robot, psi[i], tau[i], 0, 2e-4,
                                                                                 **tool)) / 3
        np.testing.assert_allclose(D, ref, rtol=0, atol=1e-6 * np.abs(D).max())
        _, one = estimate_with_covariance(robot, psi[i], tau[i], joint_force_std=0.1, configuration_std=1e-3,
                                          tool_offset=[0.0, 0.0, 0.025])  # the one-sample path
        np.testing.assert_allclose(one.configuration_map, D, rtol=0, atol=1e-9 * np.abs(D).max())
        G = cov.joint_force_map[i]
        P = 0.01 * G @ G.T + 1e-6 * D @ D.T
        np.testing.assert_allclose(cov.covariance[i], P, rtol=1e-10, atol=1e-14 * np.abs(P).max())


def test_load_cell_offsets_do_not_change_the_covariance(robot):
    rng = np.random.default_rng(6)
    psi, tau = _poses(robot, 3, rng), rng.normal(size=(3, 9))
    offsets = rng.normal(size=9) * 2.0
    shifted = robot.replace(load_cell_offsets=offsets)
    e_a, a = estimate_with_covariance(robot, psi, tau, 0.1, 1e-3)
    # the same corrected forces through the offsets: the same wrench and the same covariance
    e_d, d = estimate_with_covariance(shifted, psi, tau + offsets, 0.1, 1e-3)
    np.testing.assert_allclose(e_d.wrench, e_a.wrench, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(d.covariance, a.covariance, rtol=1e-7, atol=1e-9 * np.abs(a.covariance).max())
    # the same raw forces: the offsets move W, not dW/dtau
    e_b, b = estimate_with_covariance(shifted, psi, tau, 0.1)
    assert not np.allclose(e_b.wrench, e_a.wrench)
    np.testing.assert_allclose(b.joint_force_map, a.joint_force_map, rtol=1e-12, atol=1e-15)


def test_rejected_and_straight_samples_get_no_covariance_and_a_reason(robot):
    rng = np.random.default_rng(7)
    psi, tau = _poses(robot, 4, rng), rng.normal(size=(4, 9))
    psi[1, 0] = np.nan
    psi[2, 2] = THETA_0  # segment 2 straight: J_nx^T loses rank
    est, cov = estimate_with_covariance(robot, psi, tau, joint_force_std=0.1)
    assert np.isfinite(cov.covariance).all()
    assert list(cov.valid) == [True, False, True, True]
    assert "finite" in cov.reason[1] and not cov.covariance[1].any()
    assert est.rank[2] == 5 and np.linalg.matrix_rank(cov.covariance[2], tol=1e-12 * cov.covariance[2].max()) == 5
    est, cov = estimate_with_covariance(robot, psi, tau, joint_force_std=0.1, configuration_std=1e-3)
    assert list(cov.valid) == [True, False, False, True] and est.valid[2]
    assert "straight" in cov.reason[2] and "configuration noise" in cov.reason[2]
    assert np.isfinite(cov.covariance).all() and not cov.covariance[2].any()


def test_configuration_map_of_a_prior_is_that_of_its_solution(robot):
    rng = np.random.default_rng(11)
    psi, tau = _poses(robot, 3, rng), rng.normal(size=(3, 9))
    _, cov = estimate_with_covariance(robot, psi, tau, 0.1, 1e-3, prior="force")
    for i in range(3):
        D = cov.configuration_map[i]
        ref = (4 * _fd_wrench(robot, psi[i], tau[i], 0, 1e-4, prior="force")
               - _fd_wrench(robot, psi[i], tau[i], 0, 2e-4, prior="force")) / 3
        np.testing.assert_allclose(D, ref, rtol=0, atol=1e-6 * np.abs(D).max())
        assert not D[3:].any()  # a pure force: no torque


def test_priors_and_rank_deficient_robots_get_their_solution_operator():
    two = simple_robot([0.05, 0.04])
    rng = np.random.default_rng(8)
    psi, tau = _poses(two, 6, rng), rng.normal(size=(6, 6))
    for prior, kw, rank in (("min_norm", {}, 4), ("force", {}, 3), ("direction", {"direction": [1, 2, 0]}, 1)):
        est, cov = estimate_with_covariance(two, psi, tau, joint_force_std=0.1, prior=prior, **kw)
        assert cov.valid.all()
        for i in range(6):
            G = cov.joint_force_map[i]
            np.testing.assert_allclose(G, _fd_wrench(two, psi[i], tau[i], 1, 1e-2, prior=prior, **kw),
                                       rtol=0, atol=1e-9 * np.abs(G).max())
            P = cov.covariance[i]
            assert np.linalg.matrix_rank(P, tol=1e-10 * np.abs(P).max()) == rank
            if prior != "min_norm":  # a pure force: no torque variance
                assert not P[3:].any() and not P[:, 3:].any()


def test_a_linear_model_without_kinematics_gets_Jq_from_its_system(robot):
    cc = get_model("constant_curvature")

    class Other(Model):  # the same mechanics behind the bare interface: J_nq^T only through b(tau)
        name = "other_linear"

        def check(self, robot, psi, tau=None):
            return cc.check(robot, psi, tau)

        def linear_system(self, robot, psi, tau, tool_offset=None):
            return cc.linear_system(robot, psi, tau, tool_offset)

    rng = np.random.default_rng(9)
    psi, tau = _poses(robot, 3, rng), rng.normal(size=(3, 9))
    _, a = estimate_with_covariance(robot, psi, tau, 0.1, prior="force")
    _, b = estimate_with_covariance(robot, psi, tau, 0.1, prior="force", model=Other())
    np.testing.assert_allclose(b.joint_force_map, a.joint_force_map, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("kw, words", [
    ({"joint_force_std": [0.1] * 8}, ["joint_force_std", "9 values"]),
    ({"configuration_std": [0.1] * 5}, ["configuration_std", "6 values"]),
    ({"joint_force_std": -0.1}, ["joint_force_std", ">= 0"]),
    ({"configuration_std": float("nan")}, ["configuration_std", "finite"]),
    ({"joint_force_covariance": np.ones((9, 9)) - 2 * np.eye(9)}, ["joint_force_covariance", "semi-definite"]),
    ({"joint_force_covariance": np.ones((8, 8))}, ["joint_force_covariance", "9 x 9"]),
    ({"joint_force_std": 0.1, "joint_force_covariance": np.eye(9)}, ["not both"]),
])
def test_bad_noise_arguments_are_errors_naming_them(robot, kw, words):
    with pytest.raises(ValueError) as info:
        estimate_with_covariance(robot, [1.0, 0.0] * 3, [0.0] * 9, **kw)
    for w in words:
        assert w in str(info.value)


def test_noise_covariance_forms():
    np.testing.assert_array_equal(noise_covariance(0.5, 3, "x"), 0.25 * np.eye(3))
    np.testing.assert_array_equal(noise_covariance([1, 2, 3], 3, "x"), np.diag([1.0, 4.0, 9.0]))
    assert CONFIGURATION_STEP == pytest.approx(6.06e-6, rel=1e-2)


def test_a_model_with_its_own_estimate_gets_both_maps_by_differences(robot):
    """The path for models not linear in W (the rod): central differences of their estimate, here of a
    model whose estimate is the constant-curvature one, so both maps must match the linear path."""
    cc = get_model("constant_curvature")

    class ViaEstimate(Model):
        name = "cc_via_estimate"

        @staticmethod
        def estimate(robot, psi, tau, *, prior, prior_options, tool_offset, rcond, subtract_offsets):
            return estimate_wrench(robot, psi, tau, prior=prior, prior_options=prior_options,
                                   tool_offset=tool_offset, rcond=rcond, subtract_offsets=subtract_offsets,
                                   model=cc)

        def check(self, robot, psi, tau=None):
            return cc.check(robot, psi, tau)

    rng = np.random.default_rng(12)
    psi, tau = _poses(robot, 3, rng), rng.normal(size=(3, 9))
    _, a = estimate_with_covariance(robot, psi, tau, 0.1, 1e-3)
    _, b = estimate_with_covariance(robot, psi, tau, 0.1, 1e-3, model=ViaEstimate())
    assert b.valid.all()
    np.testing.assert_allclose(b.joint_force_map, a.joint_force_map, rtol=0,
                               atol=1e-8 * np.abs(a.joint_force_map).max())  # W linear in tau: rounding only
    np.testing.assert_allclose(b.configuration_map, a.configuration_map, rtol=0,
                               atol=1e-6 * np.abs(a.configuration_map).max())
