"""Property tests (hypothesis) of the mechanics core over random robots and inputs.

Hypothesis runs derandomized without a database (the ``ci`` profile of
test/conftest.py), so every machine replays the same examples; inputs that
once failed are pinned below as ``@example``.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from contwrench_ros.estimation.estimator import (DEFAULT_RCOND, PRIORS, estimate_wrench, performance_index,
                                                 solution_operator)
from contwrench_ros.estimation.priors import get_prior
from contwrench_ros.models import get_model
from contwrench_ros.models.constant_curvature.kinematics import THETA_0, jacobian_q, jacobian_x
from contwrench_ros.core.robot import load_preset, robot_from_dict
from contwrench_ros.models.constant_curvature.statics import energy_gradient, joint_forces_for_wrench
from test_estimation import agreement, chi_agreement


pytestmark = pytest.mark.filterwarnings("error")

SETTINGS = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _finite(lo, hi):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def robots(draw, n_min=1, n_max=4):
    """A random robot description, built through the YAML validation path."""
    n = draw(st.integers(n_min, n_max))
    radius = draw(_finite(0.001, 0.006))
    segments = []
    for _ in range(n):
        segments.append({
            "length": draw(_finite(0.015, 0.12)),
            "primary": {"bending_stiffness": draw(_finite(1e-5, 1e-2))},
            "secondary": {"bending_stiffness": draw(st.one_of(st.just(0.0), _finite(1e-6, 1e-2)))},
            "mass_per_length": draw(st.one_of(st.just(0.0), _finite(0.0, 0.1))),
            "kappa": draw(_finite(0.8, 1.3)),
            "theta_c": draw(_finite(-0.3, 0.3)),
        })
    gravity = draw(st.one_of(st.just([0.0, 0.0, 0.0]), st.lists(_finite(-10, 10), min_size=3, max_size=3)))
    return robot_from_dict({"name": "random", "backbone_radius": radius, "gravity": gravity,
                            "segments": segments}, "hypothesis")


def configurations(n, count, phi=(-math.pi, math.pi)):
    """(count, 2n) psi with bending angles in ``phi`` (straight poses included)."""
    angle = st.one_of(st.just(0.0), _finite(*phi))
    row = st.lists(st.tuples(angle, _finite(-10.0, 10.0)), min_size=n, max_size=n)
    return st.lists(row, min_size=count[0], max_size=count[1]).map(
        lambda rows: np.array([[v for phi_t, d in r for v in (THETA_0 - phi_t, d)] for r in rows]))


@st.composite
def robot_and_psi(draw, n_min=1, n_max=4, count=(1, 8), phi=(-math.pi, math.pi)):
    robot = draw(robots(n_min, n_max))
    return robot, draw(configurations(robot.n_segments, count, phi))


def _all_finite(est):
    return all(np.all(np.isfinite(np.asarray(v, float))) for v in (est.wrench, est.chi, est.cond, est.residual))


# Issue 23: segment 2 of a Table-II robot with theta_c 0.25 (kappa 1) bent by exactly 0.25 rad: J_nq^T loses
# rank: the forward's truncated SVD returns joint forces that do not hold W (1e-9 away tau is about 3e8 N).
TABLE_II_THETA_C = load_preset().with_segment_changes(1, theta_c=0.25, kappa=1.0)
RANK_LOSS_PSI = np.array([[THETA_0 - 1.0, 0.0, THETA_0 - 0.25, 0.0, THETA_0 - 1.0, 0.0]])


def _cancelling_terms(robot, psi, tau) -> np.ndarray:
    """||grad E|| + ||J_nq^T tau|| per sample: the terms whose difference is b (15)."""
    return (np.linalg.norm(energy_gradient(robot, psi), axis=1)
            + np.linalg.norm(np.einsum("nji,nj->ni", jacobian_q(robot, psi), tau), axis=1))


def _inverse_norm(robot, psi, est, tool=None) -> np.ndarray:
    """||(J_nx^T P)^+||_F of the solved system: cond / ||J_nx^T||_F (WrenchEstimate.cond)."""
    return np.minimum(est.cond, 1e16) / np.linalg.norm(jacobian_x(robot, psi, tool_offset=tool), axis=(1, 2))


@SETTINGS
@given(robot_and_psi(3, 4, count=(1, 6), phi=(0.2, 1.3)),
       st.lists(_finite(-1.0, 1.0), min_size=6, max_size=6),
       st.sampled_from([None, (0.0, 0.0, 0.025)]))
@example((TABLE_II_THETA_C, RANK_LOSS_PSI), [0.0, 0.0, 0.0, 0.0, 0.0, 1.0], None)
def test_estimate_inverts_forward_statics_where_full_rank(case, wrench, tool):
    robot, psi = case
    W = np.array(wrench) * [0.5, 0.5, 0.5, 0.01, 0.01, 0.01]
    assume(np.linalg.norm(W) > 1e-6)
    tau, held = joint_forces_for_wrench(robot, psi, np.broadcast_to(W, (psi.shape[0], 6)), tool_offset=tool,
                                        return_residual=True)
    est = estimate_wrench(robot, psi, tau, tool_offset=tool, max_chi=math.inf)
    # b = grad E - J_nq^T tau (15) is computed from terms that can be far larger than J_nx^T W (a stiff
    # robot, a tiny wrench): their rounding, eps (||grad E|| + ||J_nq^T tau||), reaches the wrench through
    # ||(J_nx^T)^-1|| = cond / ||J_nx^T||_F.  Relative error 1e-8 where the wrench dominates, that bound else.
    terms = _cancelling_terms(robot, psi, tau)
    # the premise: the forward's joint forces hold W (where J_nq^T loses rank they may not: no inverse then)
    holds = held <= 50 * np.finfo(float).eps * terms
    good = est.valid & (est.rank == 6) & (est.cond < 1e4) & holds
    assume(good.any())
    inverse_norm = _inverse_norm(robot, psi, est, tool)
    allowed = 1e-8 * np.linalg.norm(W) + 50 * np.finfo(float).eps * inverse_norm * terms
    err = np.linalg.norm(est.wrench - W, axis=1)
    assert (err[good] <= allowed[good]).all(), (err[good] / np.linalg.norm(W), est.cond[good])


@SETTINGS
@given(robot_and_psi(), st.sampled_from([None, (0.0, 0.0, 0.025), (0.01, -0.02, 0.0)]))
def test_chi_is_finite_and_nonnegative(case, tool):
    robot, psi = case
    chi = performance_index(robot, psi, tool)
    assert chi.shape == (psi.shape[0],)
    assert np.all(np.isfinite(chi)) and np.all(chi >= 0.0)


_wild = st.one_of(_finite(-1e300, 1e300), _finite(-1e3, 1e3), _finite(-1e13, 1e13),
                  st.sampled_from([0.0, 1e300, -1e300, 1e12, 1e6, 5e-324]))


@SETTINGS
@given(robots(), st.data(), st.sampled_from(PRIORS))
def test_no_nan_for_any_finite_input(robot, data, prior):
    rows = data.draw(st.integers(1, 5))
    psi = np.array(data.draw(st.lists(st.lists(_wild, min_size=robot.n_config, max_size=robot.n_config),
                                      min_size=rows, max_size=rows)))
    tau = np.array(data.draw(st.lists(st.lists(_wild, min_size=robot.n_joints, max_size=robot.n_joints),
                                      min_size=rows, max_size=rows)))
    est = estimate_wrench(robot, psi, tau, prior=prior, direction=(1.0, -2.0, 0.5))
    assert _all_finite(est)
    for i in range(rows):
        if est.valid[i]:
            assert est.reason[i] == ""
        else:
            assert isinstance(est.reason[i], str) and est.reason[i]
            np.testing.assert_array_equal(est.wrench[i], 0.0)


@SETTINGS
@given(robot_and_psi(count=(2, 8)), st.data(), st.sampled_from(PRIORS))
def test_batch_equals_single_sample(case, data, prior):
    robot, psi = case
    tau = np.array(data.draw(st.lists(st.lists(_finite(-50, 50), min_size=robot.n_joints,
                                               max_size=robot.n_joints),
                                      min_size=psi.shape[0], max_size=psi.shape[0])))
    kw = dict(prior=prior, direction=(0.0, 1.0, -1.0), max_chi=math.inf)
    batch = estimate_wrench(robot, psi, tau, **kw)
    assert _all_finite(batch)
    # a small wrench from much larger terms: both paths round b = grad E - J_nq^T tau (15) on its own, and
    # that rounding, eps (||grad E|| + ||J_nq^T tau||), reaches the wrench through the solution operator Y
    # (W = Y b: the truncated pseudo-inverse or the prior's)
    entry = get_prior(prior)
    system = get_model("constant_curvature").linear_system(robot, psi, tau, None)
    Y = solution_operator(system, prior, entry.options.build(direction=kw["direction"]), DEFAULT_RCOND)[0]
    cancel = 50 * np.finfo(float).eps * _cancelling_terms(robot, psi, tau) * np.linalg.norm(Y, axis=(1, 2))
    for i in range(psi.shape[0]):
        one = estimate_wrench(robot, psi[i], tau[i], **kw)
        scale = max(float(np.abs(one.wrench).max()), 1e-300)
        assert np.abs(batch.wrench[i] - one.wrench).max() <= agreement(one) * scale + cancel[i]
        assert batch.rank[i] == one.rank and batch.valid[i] == one.valid
        assert batch.chi[i] == pytest.approx(float(one.chi), rel=chi_agreement(one), abs=0)
