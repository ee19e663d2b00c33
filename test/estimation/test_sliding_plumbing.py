"""The sliding directions through the estimator (issue 28): the capability 'friction', checks, ignoring.

The package's rod models friction in another change; here a model that solves for itself and takes
``sliding`` (constant curvature behind it) stands in for it, so that what the estimator passes on is
seen: it records the directions it is given.
"""
from __future__ import annotations

import numpy as np
import pytest

from contwrench_ros.core.robot import load_preset
from contwrench_ros.estimation.covariance import estimate_with_covariance
from contwrench_ros.estimation.estimator import as_sliding, estimate_from_joint_values, estimate_wrench
from contwrench_ros.models import get_model
from contwrench_ros.models.base import friction_ignored
from contwrench_ros.models.constant_curvature.kinematics import joint_values
from contwrench_ros.models.constant_curvature.model import ConstantCurvature
from contwrench_ros.sim.scenarios import table3_pose

ROBOT = load_preset().replace(friction_coefficient=0.08)
CC = get_model("constant_curvature")


class FrictionStandIn(ConstantCurvature):
    """Constant curvature answered through ``estimate``, recording the ``sliding`` it gets."""

    name = "friction_stand_in"

    def __init__(self):
        self.seen = []

    def forward(self, robot, tau, wrench=None, warm_start=None, *, sliding=None):
        return super().forward(robot, tau, wrench, warm_start)

    def estimate(self, robot, psi, tau, *, prior, prior_options, tool_offset, rcond, subtract_offsets,
                 sliding=None, stream=None):
        self.seen.append(None if sliding is None else np.array(sliding))
        return estimate_wrench(robot, psi, tau, prior, tool_offset, None, rcond, subtract_offsets, model=CC,
                               prior_options=prior_options)


def _data(count=4):
    psi = np.array([table3_pose(i % 3) for i in range(count)])
    tau = np.array([CC.joint_forces_for_wrench(ROBOT, p, [0.2, -0.1, 0.3, 0, 0, 0]) for p in psi])
    sliding = np.resize([1, -1, 0], (count, ROBOT.n_joints))
    return psi, tau, sliding


def test_the_capability_comes_from_the_signature_or_the_list():
    stand_in = FrictionStandIn()
    assert stand_in.provides("friction") and "friction" in FrictionStandIn.capabilities
    assert not CC.provides("friction")
    assert friction_ignored(ROBOT, CC).startswith("model 'constant_curvature' does not model friction")
    assert friction_ignored(ROBOT, stand_in) == ""
    assert friction_ignored(ROBOT.replace(friction_coefficient=0.0), CC) == ""
    assert "friction" in CC.lacks("friction")


def test_a_model_with_friction_gets_the_directions_and_one_without_ignores_them():
    psi, tau, sliding = _data()
    stand_in = FrictionStandIn()
    est = estimate_wrench(ROBOT, psi, tau, model=stand_in, sliding=sliding)
    np.testing.assert_array_equal(stand_in.seen[-1], sliding)
    estimate_wrench(ROBOT, psi, tau, model=stand_in)
    assert stand_in.seen[-1] is None  # no directions: none passed
    plain = estimate_wrench(ROBOT, psi, tau)
    ignored = estimate_wrench(ROBOT, psi, tau, sliding=sliding)
    np.testing.assert_array_equal(ignored.wrench, plain.wrench)  # the same computation: sliding unused
    np.testing.assert_array_equal(est.wrench, plain.wrench)
    one = estimate_wrench(ROBOT, psi[0], tau[0], model=stand_in, sliding=sliding[0])
    assert stand_in.seen[-1].shape == (ROBOT.n_joints,) and one.valid


def test_joint_values_and_the_covariance_pass_them_on():
    psi, tau, sliding = _data(3)
    stand_in = FrictionStandIn()
    estimate_from_joint_values(ROBOT, joint_values(ROBOT, psi), tau, model=stand_in, sliding=sliding)
    np.testing.assert_array_equal(stand_in.seen[-1], sliding)
    stand_in.seen.clear()
    estimate_with_covariance(ROBOT, psi, tau, joint_force_std=0.01, model=stand_in, sliding=sliding)
    k = 2 * ROBOT.n_joints  # tau differences: each row's directions hold for its perturbed copies
    np.testing.assert_array_equal(stand_in.seen[0], sliding)
    np.testing.assert_array_equal(stand_in.seen[1], np.repeat(sliding, k, axis=0))


@pytest.mark.parametrize("bad, match", [
    (np.full((4, 9), 2), "values must be -1, 0 or \\+1"), (np.zeros((4, 8)), "expected 9 values"),
    (np.full((4, 9), np.nan), "values must be"), (np.zeros((3, 9)), "batch shape"),
    (np.full((4, 9), "a"), "expected numbers")])
def test_bad_directions_are_a_clear_error(bad, match):
    psi, tau, _ = _data()
    with pytest.raises(ValueError, match="sliding: " + match):
        estimate_wrench(ROBOT, psi, tau, sliding=bad)
    assert as_sliding(ROBOT, None) is None
