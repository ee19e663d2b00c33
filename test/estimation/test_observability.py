"""Issue 23: a sample is rejected only by rank (against rcond) or by its amplification chi (max_chi).

The data set is made by the Cosserat rod (the plant), estimated with the
constant-curvature model and the ``force`` prior, as in the issue: a
2-segment robot (the first two segments of Table II), force-only loads,
the rod's end-disk orientations and the joint forces exact.  What is judged
here is which samples are answered, not the accuracy (the rod is not the
model estimated with).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from contwrench_ros.core.robot import load_preset, robot_from_dict, robot_to_dict
from contwrench_ros.estimation.covariance import estimate_with_covariance
from contwrench_ros.estimation.estimator import DEFAULT_MAX_CHI, DEFAULT_RCOND, PRIORS, estimate_wrench
from contwrench_ros.models import MODELS

CC, ROD = MODELS["constant_curvature"], MODELS["cosserat"]
STRAIGHTISH = [1.5707, 0.0, 1.5707963, 0.0, math.pi / 2, 0.0]  # the nearly straight robot
ONE_CELL = [0.1] + [0.0] * 8  # 0.1 N on one load cell


def two_segments():
    d = robot_to_dict(load_preset())
    d["segments"] = d["segments"][:2]
    return robot_from_dict(d)


@pytest.fixture(scope="module")
def rod_data_set():
    """57 samples of the rod under force-only loads: (robot, psi, tau, force)."""
    robot = two_segments()
    rng = np.random.default_rng(23)
    M = 57
    target = np.empty((M, 4))
    target[:, 0::2] = math.pi / 2 - rng.uniform(0.02, 1.0, (M, 2))
    target[:, 1::2] = rng.uniform(-math.pi, math.pi, (M, 2))
    f = rng.normal(0.0, 0.3, (M, 3))
    W = np.concatenate([f, np.zeros((M, 3))], axis=1)
    tau = CC.joint_forces_for_wrench(robot, target, W)  # actuation; the rod decides the pose
    sol = ROD.forward(robot.replace(model="cosserat"), tau, W)
    assert sol.converged.all()
    return robot, sol.psi, tau, f


def test_default_max_chi_rejects_the_amplified_case_and_accepts_chi_10():
    assert 10.0 < DEFAULT_MAX_CHI < 891.0


def test_every_rod_sample_below_max_chi_is_answered_by_the_force_prior(rod_data_set):
    robot, psi, tau, f = rod_data_set
    est = estimate_wrench(robot, psi, tau, prior="force")
    below = est.chi <= DEFAULT_MAX_CHI
    assert below.all(), est.chi.max()  # the data set is what the issue describes: ordinary poses
    assert est.valid[below].all(), est.reason[~est.valid]
    assert (est.rank == 4).all()
    # the old rule (condition of a system mixing metres and radians against 1/sqrt(rcond)) rejected some
    assert (est.cond > 1.0 / math.sqrt(DEFAULT_RCOND)).sum() >= 3
    assert np.isfinite(est.wrench).all() and (est.torque == 0.0).all()
    # a limit below some of their chi rejects exactly those, naming chi and the limit
    limit = float(np.median(est.chi))
    low = estimate_wrench(robot, psi, tau, prior="force", max_chi=limit)
    np.testing.assert_array_equal(low.valid, est.chi <= limit)
    for why, chi in zip(low.reason[~low.valid], est.chi[~low.valid]):
        assert f"chi {chi:.3g} N per N exceeds max_chi {limit:.3g}" in why
    np.testing.assert_array_equal(low.wrench[~low.valid], 0.0)
    # the covariance path answers the same samples
    both, cov = estimate_with_covariance(robot, psi, tau, joint_force_std=0.01, prior="force", max_chi=limit)
    np.testing.assert_array_equal(both.valid, low.valid)


@pytest.mark.parametrize("prior", ["force", "direction"])
def test_the_amplified_straight_case_is_rejected_naming_chi(prior):
    robot = load_preset()
    est = estimate_wrench(robot, STRAIGHTISH, ONE_CELL, prior=prior, direction=(0.0, 0.0, 1.0))
    assert not est.valid and est.rank < 6  # J_nx^T rank-deficient, the prior's system is not
    assert est.chi > DEFAULT_MAX_CHI
    why = str(est.reason)
    assert f"prior {prior!r}" in why and f"chi {float(est.chi):.3g} N per N exceeds max_chi" in why
    assert "1.5707" in why  # the pose
    assert (est.wrench == 0.0).all()
    # without the limit the prior answers: 0.1 N on one load cell reads as tens of newtons
    loose = estimate_wrench(robot, STRAIGHTISH, ONE_CELL, prior=prior, direction=(0.0, 0.0, 1.0),
                            max_chi=math.inf)
    assert loose.valid and np.linalg.norm(loose.force) > 10.0


def test_min_norm_answers_the_straight_case_within_max_chi():
    est = estimate_wrench(load_preset(), STRAIGHTISH, ONE_CELL)
    assert est.valid and est.chi < DEFAULT_MAX_CHI and np.linalg.norm(est.force) < 1.0


@pytest.mark.parametrize("prior", PRIORS)
def test_the_same_rule_for_single_samples_batches_and_every_prior(prior):
    robot = load_preset()
    rng = np.random.default_rng(7)
    psi = np.empty((300, 6))
    psi[:, 0::2] = math.pi / 2 - rng.uniform(0.0, 1.3, (300, 3))
    psi[:, 1::2] = rng.uniform(-math.pi, math.pi, (300, 3))
    tau = rng.normal(0.0, 0.5, (300, 9))
    loose = estimate_wrench(robot, psi, tau, prior=prior, direction=(0.3, 0.2, 0.9), max_chi=math.inf)
    limit = float(np.median(loose.chi[loose.valid]))
    kw = dict(prior=prior, direction=(0.3, 0.2, 0.9), max_chi=limit)
    batch = estimate_wrench(robot, psi, tau, **kw)
    amplified = loose.valid & (loose.chi > limit)
    assert amplified.sum() > 100
    np.testing.assert_array_equal(batch.valid, loose.valid & ~amplified)
    assert all(f"exceeds max_chi {limit:.3g}" in why for why in batch.reason[amplified])
    for k in np.flatnonzero(amplified)[:5].tolist() + np.flatnonzero(batch.valid)[:5].tolist():
        one = estimate_wrench(robot, psi[k], tau[k], **kw)
        assert bool(one.valid) == bool(batch.valid[k]) and str(one.reason) == batch.reason[k]


def test_the_rod_follows_the_same_rule():
    robot = two_segments().replace(model="cosserat")
    tau = np.array([-1.0, 0.5, 0.5, 0.3, -0.6, 0.3])
    f = np.array([0.15, -0.1, 0.05])
    sol = ROD.forward(robot, tau, np.concatenate([f, np.zeros(3)]), steps=16)
    est = estimate_wrench(robot, sol.psi, tau, prior="force")
    assert est.valid and est.chi < DEFAULT_MAX_CHI
    low = estimate_wrench(robot, sol.psi, tau, prior="force", max_chi=0.5 * float(est.chi))
    assert not low.valid and "exceeds max_chi" in str(low.reason) and (low.wrench == 0.0).all()


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan])
def test_a_bad_max_chi_is_an_error_naming_it(bad):
    with pytest.raises(ValueError, match="max_chi"):
        estimate_wrench(load_preset(), STRAIGHTISH, ONE_CELL, prior="force", max_chi=bad)
