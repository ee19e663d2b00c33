"""Monte-Carlo consistency (NEES) of the reported wrench covariance.

The constant-curvature model makes the data (forward statics (13)) and the
constant-curvature estimator estimates it: these tests check the
propagation of known noise through the estimator (first order), not the
model's accuracy.  For a consistent covariance and Gaussian noise
NEES = e^T P^+ e follows chi-square(rank P): mean rank P, 95 % of the
samples below its 95 % point.  With K draws the sample mean has a standard
deviation sqrt(2 dof / K) and the 95 % fraction sqrt(0.95 * 0.05 / K); the
tolerances below are about 4 of them (seeded: the draws are the same each
run).  The estimate is linear in tau, so with joint-force noise alone NEES
is chi-square exactly; configuration noise of 5e-4 rad and 1e-3 rad is
small enough for first order to hold (at 3e-3 rad with 0.001 N the mean
NEES is already near 7.7: second order shows) (bench/bench_covariance_nees.py
reports 1,500 and more poses).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from contwrench_ros.estimation.covariance import estimate_with_covariance, nees
from contwrench_ros.estimation.estimator import estimate_wrench
from contwrench_ros.models.constant_curvature.kinematics import THETA_0
from contwrench_ros.core.robot import load_preset, simple_robot
from contwrench_ros.models.constant_curvature.statics import joint_forces_for_wrench

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import bench_covariance_nees as mc  # noqa: E402  (the benchmark's data: the same draws, more of them)

K = 2000


def _check(value, dof, expected_dof):
    assert (dof == expected_dof).all()
    k = value.size
    mean_tol = 4 * np.sqrt(2 * expected_dof / k)
    frac_tol = 4 * np.sqrt(0.95 * 0.05 / k)
    assert abs(value.mean() - expected_dof) < mean_tol, value.mean()
    assert abs(np.mean(value <= chi2.ppf(0.95, expected_dof)) - 0.95) < frac_tol


@pytest.fixture(scope="module")
def table_ii():
    robot = load_preset()
    rng = np.random.default_rng(2010)
    return robot, rng, *mc.draws(robot, K, rng)


def test_joint_force_noise_alone_is_consistent(table_ii):
    robot, rng, psi, wrench, tau = table_ii
    value, dof, dropped = mc.run_case(robot, psi, wrench, tau, np.linspace(0.02, 0.1, 9), 0.0, rng)
    assert dropped <= 0.01 * K  # singular poses (rank 5) among the random ones are judged apart
    _check(value, dof, 6)


@pytest.mark.parametrize("tau_std, psi_std", [(0.005, 5e-4), (0.005, 1e-3), (0.001, 5e-4)])
def test_configuration_noise_added_is_consistent(table_ii, tau_std, psi_std):
    """Small joint-force noise: the configuration part is 2 to 50 times the joint-force part of P."""
    robot, rng, psi, wrench, tau = table_ii
    value, dof, dropped = mc.run_case(robot, psi, wrench, tau, tau_std, psi_std, rng)
    assert dropped <= 0.01 * K  # singular poses (rank 5): no covariance with configuration noise
    _check(value, dof, 6)


def test_an_understated_covariance_fails_the_check(table_ii):
    """The check can fail: configuration noise left out of P gives NEES far above 6."""
    robot, rng, psi, wrench, tau = table_ii
    psi_meas = psi + rng.normal(size=psi.shape) * 1e-3
    tau_meas = tau + rng.normal(size=tau.shape) * 0.005
    est, cov = estimate_with_covariance(robot, psi_meas, tau_meas, joint_force_std=0.005)
    value, dof = nees(est.wrench[est.valid] - wrench[est.valid], cov.covariance[est.valid])
    assert np.median(value[dof == 6]) > 12


def _poses(robot, count, rng):
    n = robot.n_segments
    psi = np.empty((count, 2 * n))
    psi[:, 0::2] = THETA_0 - rng.uniform(0.3, 1.2, size=(count, n)) * rng.choice([-1.0, 1.0], size=(count, n))
    psi[:, 1::2] = rng.uniform(-np.pi, np.pi, size=(count, n))
    return psi


@pytest.mark.parametrize("segments, prior, kw, rank, psi_std", [
    ([0.05, 0.04], "min_norm", {}, 4, 0.0),
    ([0.05, 0.04], "force", {}, 3, 0.0),
    ([0.05, 0.04], "force", {}, 3, 5e-4),
    ([0.05], "min_norm", {}, 2, 0.0),
    ([0.05], "direction", {"direction": [0.3, -1.0, 0.2]}, 1, 0.0),
])
def test_rank_deficient_robots_and_priors_are_consistent_on_the_range(segments, prior, kw, rank, psi_std):
    """1-2 segments: P is the covariance of the prior's solution, singular; NEES on its range, dof = rank."""
    robot = simple_robot(segments)
    rng = np.random.default_rng(len(segments) * 10 + rank)
    psi = _poses(robot, K, rng)
    force = rng.normal(size=(K, 3)) * 0.2
    if prior == "direction":
        u = np.asarray(kw["direction"]) / np.linalg.norm(kw["direction"])
        force = force[:, :1] * u
    wrench = np.concatenate([force, np.zeros((K, 3)) if prior != "min_norm" else rng.normal(size=(K, 3)) * 5e-3],
                            axis=1)
    tau = joint_forces_for_wrench(robot, psi, wrench, preload=1.0)
    clean = estimate_wrench(robot, psi, tau, prior=prior, **kw)  # the prior's noise-free solution
    assert clean.valid.mean() > 0.9  # poses where the prior's unknowns are not observable are rejected
    psi, tau, wrench, reference = psi[clean.valid], tau[clean.valid], wrench[clean.valid], clean.wrench[clean.valid]
    if prior != "min_norm":  # the data fit the prior: its solution is the wrench that made them
        np.testing.assert_allclose(reference, wrench, rtol=0, atol=1e-9)
    std = np.linspace(0.03, 0.08, robot.n_joints)
    est, cov = estimate_with_covariance(robot, psi + rng.normal(size=psi.shape) * psi_std,
                                        tau + rng.normal(size=tau.shape) * std, joint_force_std=std,
                                        configuration_std=psi_std or None, prior=prior, **kw)
    assert cov.valid.all()
    value, dof = nees(est.wrench - reference, cov.covariance)
    if psi_std == 0.0:
        _check(value, dof, rank)
    else:  # the prior's range moves with psi, so its own rank holds only to first order: judge on P's rank
        assert (dof >= rank).all()
        _check(value, dof, int(np.median(dof)))
