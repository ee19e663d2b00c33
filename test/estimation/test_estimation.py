"""Wrench estimation (15)-(17): round trips, priors, singular poses, bad input, batches."""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from contwrench_ros.estimation.estimator import DEFAULT_MAX_CHI, PRIORS, check_samples, estimate_wrench
from contwrench_ros.models.constant_curvature.kinematics import THETA_0, jacobian_x
from contwrench_ros.core.robot import load_preset, simple_robot
from contwrench_ros.models.constant_curvature.statics import joint_forces_for_wrench


def agreement(one) -> float:
    """Relative agreement of the batch and single-sample wrench.

    One sample solves ``A [W | X] = [b | I]`` with LAPACK dgesv, a batch
    inverts its stack with numpy and applies X: both are LU solves with
    pivoting, so they agree to rounding times the condition number of J_nx^T.
    """
    return max(1e-12, 1e-15 * min(float(one.cond), 1e16))


def chi_agreement(one) -> float:
    """The same for chi, a quadratic form in the inverse (looser: both factors carry the error)."""
    return max(1e-12, 1e-13 * min(float(one.cond), 1e16))


# Every numpy warning (divide by zero, invalid value, ...) is a test failure here.
pytestmark = pytest.mark.filterwarnings("error")

WRENCH_SCALE = np.array([0.3, 0.3, 0.3, 0.005, 0.005, 0.005])  # N, N m: palpation-sized loads


def bent_configurations(rng, n, count, phi=(0.2, 1.3)):
    psi = np.empty((count, 2 * n))
    psi[:, 0::2] = THETA_0 - rng.uniform(*phi, (count, n))
    psi[:, 1::2] = rng.uniform(-math.pi, math.pi, (count, n))
    return psi


def relative_error(estimate, truth):
    return np.linalg.norm(estimate - truth, axis=-1) / np.linalg.norm(truth, axis=-1)


def robots_with(n):
    rng = np.random.default_rng(n)
    ideal = simple_robot(rng.uniform(0.03, 0.06, n))
    corrected = simple_robot(rng.uniform(0.03, 0.06, n), kappas=rng.uniform(1.0, 1.15, n),
                             theta_cs=rng.uniform(0.0, 0.2, n), mass_per_length=0.03,
                             gravity=(0.0, 0.0, -9.81))
    return [ideal, corrected] + ([load_preset()] if n == 3 else [])


# --------------------------------------------------------------------------- full-rank round trips


@pytest.mark.parametrize("n", [3, 4])
@pytest.mark.parametrize("tool", [None, (0.0, 0.0, 0.025)])
def test_round_trip_recovers_the_wrench(n, tool):
    rng = np.random.default_rng(20 + n)
    for robot in robots_with(n):
        psi = bent_configurations(rng, n, 400)
        W = rng.normal(0.0, WRENCH_SCALE, (400, 6))
        tau = joint_forces_for_wrench(robot, psi, W, preload=rng.uniform(0, 10, (400, n)), tool_offset=tool)
        # a consistency check of the algebra: no amplification limit (max_chi: test_observability.py)
        est = estimate_wrench(robot, psi, tau, tool_offset=tool, max_chi=math.inf)
        assert est.valid.all() and (est.rank == 6).all()
        good = est.cond < 1e4  # well-conditioned poses
        assert good.sum() > 200
        assert relative_error(est.wrench[good], W[good]).max() < 1e-9
        assert est.residual[good].max() < 1e-12


# --------------------------------------------------------------------------- n < 3 with priors


def test_two_segments_force_prior_recovers_a_pure_force():
    rng = np.random.default_rng(2)
    for robot in robots_with(2):
        for tool in (None, (0.0, 0.0, 0.025)):
            psi = bent_configurations(rng, 2, 200)
            f = rng.normal(0.0, 0.3, (200, 3))
            W = np.concatenate([f, np.zeros((200, 3))], axis=1)
            tau = joint_forces_for_wrench(robot, psi, W, tool_offset=tool)
            est = estimate_wrench(robot, psi, tau, prior="force", tool_offset=tool)
            assert (est.rank == 4).all()
            good = est.valid  # the prior's 3 unknowns observable: rank 3, chi within max_chi
            assert good.sum() > 100
            np.testing.assert_array_equal(good, est.chi <= DEFAULT_MAX_CHI)
            assert all("prior 'force'" in why and "exceeds max_chi" in why for why in est.reason[~good])
            assert relative_error(est.wrench[good], W[good]).max() < 1e-9
            np.testing.assert_array_equal(est.torque, 0.0)
            # without the prior the minimum-norm answer is a different wrench
            plain = estimate_wrench(robot, psi, tau, tool_offset=tool)
            assert relative_error(plain.wrench[good], W[good]).min() > 1e-3


def test_one_segment_direction_prior_recovers_force_along_direction():
    rng = np.random.default_rng(1)
    robot = load_preset("one_segment")
    u = np.array([0.3, -0.5, -0.8])
    u /= np.linalg.norm(u)
    psi = bent_configurations(rng, 1, 200)
    mag = rng.uniform(0.05, 0.5, 200)
    W = np.concatenate([mag[:, None] * u, np.zeros((200, 3))], axis=1)
    tau = joint_forces_for_wrench(robot, psi, W)
    est = estimate_wrench(robot, psi, tau, prior="direction", direction=2.0 * u)
    assert (est.rank == 2).all()
    # where u does almost no work (chi beyond max_chi) the sample is rejected
    assert est.valid.sum() > 190
    np.testing.assert_array_equal(est.valid, est.chi <= DEFAULT_MAX_CHI)
    assert relative_error(est.wrench[est.valid], W[est.valid]).max() < 1e-9


def test_one_segment_min_norm_recovers_wrench_in_the_row_space():
    rng = np.random.default_rng(3)
    robot = load_preset("one_segment")
    psi = bent_configurations(rng, 1, 200)
    Jx = jacobian_x(robot, psi)  # row space of J_nx^T = column space of J_nx
    W = np.einsum("nij,nj->ni", Jx, rng.normal(0.0, 0.1, (200, 2)))
    tau = joint_forces_for_wrench(robot, psi, W)
    est = estimate_wrench(robot, psi, tau, prior="min_norm")
    assert relative_error(est.wrench, W).max() < 1e-9
    # a wrench with a component outside the row space is not recovered by min_norm
    W_out = W + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.01])
    est_out = estimate_wrench(robot, psi, joint_forces_for_wrench(robot, psi, W_out))
    assert relative_error(est_out.wrench, W_out).min() > 1e-6


# --------------------------------------------------------------------------- singular poses


def test_straight_middle_segment_gives_rank_5_and_finite_wrench():
    robot = load_preset()
    rng = np.random.default_rng(5)
    psi = bent_configurations(rng, 3, 50)
    psi[:, 2] = THETA_0
    W = rng.normal(0.0, WRENCH_SCALE, (50, 6))
    tau = joint_forces_for_wrench(robot, psi, W)
    est = estimate_wrench(robot, psi, tau)
    assert est.valid.all()
    assert (est.rank == 5).all()
    assert np.all(np.isfinite(est.wrench)) and np.all(np.isfinite(est.chi))
    assert np.all(np.abs(est.wrench) < 1e3)
    assert np.isfinite(est.cond).all() and np.isfinite(est.residual).all()


@pytest.mark.parametrize("phi", [0.0, 1e-9, 1e-6])
@pytest.mark.parametrize("prior", PRIORS)
def test_all_segments_straight_is_handled_by_every_prior(phi, prior):
    robot = load_preset()
    psi = np.tile([THETA_0 - phi, 0.4], 3) + np.array([0, 0, 0, 0.9, 0, 2.1])
    tau = np.array([1.0, -0.5, 0.2, 0.3, 0.1, -0.4, 0.2, 0.0, 0.1])
    est = estimate_wrench(robot, psi, tau, prior=prior, direction=(0.0, 0.0, -1.0))
    # min_norm answers; an axial force does (almost) no work there, so the force priors reject the sample
    assert est.valid == (prior == "min_norm")
    assert est.rank == 3
    for value in (est.wrench, est.chi, est.cond, est.residual):
        assert np.all(np.isfinite(value))
    if prior != "min_norm":
        why = str(est.reason)
        assert f"prior {prior!r}" in why and "not observable" in why
        np.testing.assert_array_equal(est.wrench, 0.0)


def test_one_and_two_segment_ranks():
    for n, rank in ((1, 2), (2, 4)):
        robot = simple_robot([0.05] * n)
        est = estimate_wrench(robot, np.tile([1.0, 0.3], n), np.zeros(3 * n))
        assert est.rank == rank


# --------------------------------------------------------------------------- bad input


BAD_SAMPLES = [
    ("psi NaN", [math.nan, 0.3, 1.2, -1.0, 1.1, 2.0], [0.0] * 9, "psi"),
    ("psi inf", [1.0, math.inf, 1.2, -1.0, 1.1, 2.0], [0.0] * 9, "psi"),
    ("tau NaN", [1.0, 0.3, 1.2, -1.0, 1.1, 2.0], [0.0] * 8 + [math.nan], "tau"),
    ("tau -inf", [1.0, 0.3, 1.2, -1.0, 1.1, 2.0], [-math.inf] + [0.0] * 8, "tau"),
    ("tau huge", [1.0, 0.3, 1.2, -1.0, 1.1, 2.0], [1e300] + [0.0] * 8, "tau"),
    ("psi huge", [1e300, 0.3, 1.2, -1.0, 1.1, 2.0], [0.0] * 9, "psi"),
    ("bent beyond pi", [THETA_0 - 3.5, 0.3, 1.2, -1.0, 1.1, 2.0], [0.0] * 9, "segment 1"),
    ("bent back beyond pi", [1.0, 0.3, 1.2, -1.0, THETA_0 + 3.3, 2.0], [0.0] * 9, "segment 3"),
]


def test_non_finite_and_out_of_range_inputs_are_rejected_with_reason():
    robot = load_preset()
    good_psi = np.array([1.0, 0.3, 1.2, -1.0, 1.1, 2.0])
    good_tau = joint_forces_for_wrench(robot, good_psi, [0.1, 0.2, -0.1, 0.001, 0.0, 0.002])
    psi = np.array([good_psi] + [row[1] for row in BAD_SAMPLES])
    tau = np.array([good_tau] + [row[2] for row in BAD_SAMPLES])
    est = estimate_wrench(robot, psi, tau)
    assert est.valid[0] and est.reason[0] == ""
    for k, (label, _, _, word) in enumerate(BAD_SAMPLES, start=1):
        assert not est.valid[k], label
        assert word in est.reason[k], (label, est.reason[k])
        np.testing.assert_array_equal(est.wrench[k], 0.0, err_msg=label)
    for value in (est.wrench, est.chi, est.cond, est.residual):
        assert np.all(np.isfinite(value))
    # the good row is not disturbed by the bad ones
    alone = estimate_wrench(robot, good_psi, good_tau)
    np.testing.assert_allclose(est.wrench[0], alone.wrench, rtol=0, atol=1e-12 * np.abs(alone.wrench).max())
    np.testing.assert_array_equal(check_samples(robot, psi, tau), est.reason)


def test_argument_errors_name_the_argument():
    robot = load_preset()
    psi, tau = np.full(6, 1.0), np.zeros(9)
    with pytest.raises(ValueError, match="prior"):
        estimate_wrench(robot, psi, tau, prior="magic")
    with pytest.raises(ValueError, match="direction"):
        estimate_wrench(robot, psi, tau, prior="direction")
    with pytest.raises(ValueError, match="direction"):
        estimate_wrench(robot, psi, tau, prior="direction", direction=(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="rcond"):
        estimate_wrench(robot, psi, tau, rcond=0.0)
    with pytest.raises(ValueError, match="tau: expected 9"):
        estimate_wrench(robot, psi, np.zeros(8))
    with pytest.raises(ValueError, match="psi: expected 6"):
        estimate_wrench(robot, np.zeros(4), tau)


# --------------------------------------------------------------------------- batches, offsets


@pytest.mark.parametrize("prior", PRIORS)
def test_batch_equals_single_sample(prior):
    rng = np.random.default_rng(9)
    robot = load_preset()
    psi = bent_configurations(rng, 3, 150, phi=(0.0, 1.4))
    psi[::10, 2] = THETA_0  # some singular rows in the batch
    tau = rng.normal(0.0, 2.0, (150, 9))
    kw = dict(prior=prior, direction=(0.2, 0.1, -1.0), tool_offset=(0.0, 0.0, 0.025))
    batch = estimate_wrench(robot, psi, tau, **kw)
    for i in range(150):
        one = estimate_wrench(robot, psi[i], tau[i], **kw)
        scale = max(np.abs(one.wrench).max(), 1e-300)
        assert np.abs(batch.wrench[i] - one.wrench).max() <= agreement(one) * scale, i
        assert batch.rank[i] == one.rank
        assert batch.chi[i] == pytest.approx(float(one.chi), rel=chi_agreement(one), abs=0)
        assert batch.valid[i] == one.valid


def test_batch_shape_is_kept():
    robot = load_preset()
    psi = np.full((2, 3, 6), 1.0)
    est = estimate_wrench(robot, psi, np.zeros((2, 3, 9)))
    assert est.wrench.shape == (2, 3, 6) and est.force.shape == (2, 3, 3) and est.torque.shape == (2, 3, 3)
    for name in ("chi", "rank", "cond", "residual", "valid", "reason"):
        assert getattr(est, name).shape == (2, 3), name


def test_load_cell_offsets_are_subtracted():
    rng = np.random.default_rng(11)
    robot = load_preset()
    offsets = rng.normal(0.0, 0.5, 9)
    shifted = robot.replace(load_cell_offsets=offsets)
    psi = bent_configurations(rng, 3, 50)
    W = rng.normal(0.0, WRENCH_SCALE, (50, 6))
    tau = joint_forces_for_wrench(robot, psi, W)
    measured = tau + offsets
    good = estimate_wrench(shifted, psi, measured)
    reference = estimate_wrench(robot, psi, tau)
    np.testing.assert_allclose(good.wrench, reference.wrench, rtol=0,
                               atol=1e-10 * np.abs(reference.wrench).max())
    raw = estimate_wrench(shifted, psi, measured, subtract_offsets=False)
    assert np.abs(raw.wrench - reference.wrench).max() > 1e-3
    np.testing.assert_allclose(raw.wrench, estimate_wrench(robot, psi, measured).wrench, rtol=1e-12, atol=1e-15)


def test_single_sample_inputs_of_any_sequence_type_agree():
    """The one-sample fast path takes arrays, lists and tuples alike, and gives 0-d fields."""
    robot = load_preset()
    psi = np.array([1.0, 0.3, 1.2, -1.0, 1.1, 2.0])
    tau = joint_forces_for_wrench(robot, psi, [0.1, 0.2, -0.1, 0.001, 0.0, 0.002], preload=0.5)
    ref = estimate_wrench(robot, np.stack([psi, psi]), np.stack([tau, tau]))  # the batch path
    for p, t in ((psi, tau), (psi.tolist(), tau.tolist()), (tuple(psi), tuple(tau))):
        one = estimate_wrench(robot, p, t)
        assert one.wrench.shape == (6,)
        for name in ("chi", "rank", "cond", "residual", "valid", "reason"):
            assert np.shape(getattr(one, name)) == (), name
        assert one.valid and one.reason == "" and int(one.rank) == 6
        np.testing.assert_allclose(one.wrench, ref.wrench[0], rtol=0,
                                   atol=agreement(one) * np.abs(one.wrench).max())
        assert float(one.chi) == pytest.approx(float(ref.chi[0]), rel=chi_agreement(one))
    # integers are converted; a rejected sample goes to the general path, which names the reason
    np.testing.assert_allclose(estimate_wrench(robot, [0, 0, 0, 0, 0, 0], [0] * 9).wrench,
                               estimate_wrench(robot, np.zeros(6), np.zeros(9)).wrench)
    bad = estimate_wrench(robot, psi, np.full(9, math.nan))
    assert not bad.valid and "tau" in str(bad.reason)


@pytest.mark.parametrize("prior", ["force", "direction"])
def test_prior_at_a_pose_that_does_no_work_rejects_without_overflow(prior):
    """A direction column of 1e-160 once overflowed in (A u)^+ (found by the property tests)."""
    robot = simple_robot([0.0625])
    psi = np.array([[THETA_0, 0.0], [THETA_0 - 1e-158, 6.1e-158], [THETA_0 - 0.7, 0.3]])
    tau = np.array([[0.1, 0.0, -0.1]] * 3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        est = estimate_wrench(robot, psi, tau, prior=prior, direction=(0.0, 0.0, 1.0))
    assert list(est.valid) == [False, False, True]
    assert np.isfinite(est.wrench).all() and np.isfinite(est.chi).all() and np.isfinite(est.cond).all()
    assert (est.chi[:2] == 1e16).all() and est.chi[2] < 1e16 and (est.cond[:2] >= 1e3).all()
    np.testing.assert_array_equal(est.wrench[:2], 0.0)
