"""The estimator core with friction and actuation compliance (issue 28), without DDS.

With ``friction_coefficient`` > 0 the core tracks each backbone's sliding direction from the history of
q and hands it with every estimate and to the rod worker; the diagnostics count the samples whose
direction is still unknown and say that constant curvature ignores friction. Joint positions are
compensated for the actuation lines' stretch before psi(q).
"""
from __future__ import annotations

import time

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from contwrench_ros.core.robot import load_preset
from contwrench_ros.estimation.estimator import estimate_wrench
from contwrench_ros.models import get_model
from contwrench_ros.models.constant_curvature.kinematics import joint_values
from contwrench_ros.online.estimator_core import BATCH_MIN_SAMPLES, EstimatorCore
from contwrench_ros.online.estimator_parameters import SCHEMA
from contwrench_ros.online.estimator_report import estimator_report
from contwrench_ros.online.estimator_settings import estimator_settings
from contwrench_ros.estimation.sliding import line_stretch, sliding_series, unknown_rows
from contwrench_ros.sim.scenarios import table3_pose
from test_estimator_core import _msg  # the serialized JointState of the core's tests

ROBOT = load_preset().replace(friction_coefficient=0.08, actuation_compliance=3e-5)
CC = get_model("constant_curvature")
T0, PERIOD = 5_000_000_000, 1_000_000


class Recorder:
    """EstimatorOutputs keeping the options of every estimate and the sliding sent to the rod."""

    def __init__(self):
        self.calls, self.wrenches, self.rod = [], [], []

    def estimate(self, psi, tau, **options):
        self.calls.append((np.array(psi), options.get("sliding")))
        return estimate_wrench(ROBOT, psi, tau, **options), None

    def publish_wrench(self, stamp, wrench, covariance, received, psi=None, tau=None, raw=None):
        self.wrenches.append((stamp, np.array(psi)))

    def publish_secondary(self, stamp, filtered, chi):
        pass

    def markers_due(self, now):
        return False

    def offer_rod(self, stamp, psi, tau, raw, now, sliding=None):
        self.rod.append((stamp, sliding))

    def tare_done(self, offset):
        pass

    def rejected(self, reason, count, detail):
        pass

    def skipped(self, reason, n, total, detail):
        pass

    def time_jumped(self, topic):
        pass


def _core(robot=ROBOT, **changes):
    p = dict(SCHEMA.defaults, joint_names=list(robot.joint_names),
             configuration_names=list(robot.configuration_names), max_output_age=0.0)
    p.update(changes)
    out = Recorder()
    core = EstimatorCore(robot, CC, estimator_settings(p, robot), out,
                         lambda raw: deserialize_message(raw, JointState), T0)
    return core, out


def _trajectory(k):
    """A move from one pose toward another and back: psi (k, 6), tau (k, 9) holding it unloaded + 0.3 N."""
    s = np.sin(np.linspace(0.0, 2 * np.pi, k))[:, None]
    psi = table3_pose(0) + 0.05 * s * np.linspace(1.0, 2.0, ROBOT.n_config)
    tau = np.array([CC.joint_forces_for_wrench(ROBOT, p, [0.3, 0, 0, 0, 0, 0], preload=10.0) for p in psi])
    return psi, tau


@pytest.mark.parametrize("per_pass", [1, BATCH_MIN_SAMPLES + 3])
def test_configuration_topic_sliding_from_q_of_psi_in_every_estimate(per_pass):
    core, out = _core()
    k = 3 * (BATCH_MIN_SAMPLES + 3)
    psi, tau = _trajectory(k)
    wall = time.time_ns()
    for a in range(0, k, per_pass):
        idx = range(a, min(a + per_pass, k))
        core.answer([(_msg(T0 + i * PERIOD, ROBOT.configuration_names, position=psi[i]), wall) for i in idx],
                    [(_msg(T0 + i * PERIOD, ROBOT.joint_names, effort=tau[i]), wall) for i in idx],
                    T0 + (idx[-1] + 1) * PERIOD, wall)
    assert core.published == k
    expected = sliding_series(joint_values(ROBOT, psi), core.settings.sliding_threshold)[0]
    got = np.concatenate([np.reshape(s, (-1, ROBOT.n_joints)) for _, s in out.calls])
    np.testing.assert_array_equal(got, expected)  # pass after pass: one history, as for the whole series
    assert len({*expected.reshape(-1).tolist()}) == 3  # unknown at the start, then both ways
    assert out.rod and out.rod[-1][1] is not None
    np.testing.assert_array_equal(out.rod[-1][1], expected[-1])
    _, _, values = estimator_report(core, T0 + k * PERIOD, {})
    assert values["sliding_unknown"] == int(unknown_rows(expected).sum()) > 0
    assert values["friction"].startswith("model 'constant_curvature' does not model friction")


def test_joint_positions_are_compensated_and_give_the_directions():
    core, out = _core(configuration_source="joint_positions")
    k = BATCH_MIN_SAMPLES + 5
    psi, tau = _trajectory(k)
    q_measured = joint_values(ROBOT, psi) + ROBOT.actuation_compliance * tau
    wall = time.time_ns()
    core.answer([], [(_msg(T0 + i * PERIOD, ROBOT.joint_names, effort=tau[i], position=q_measured[i]), wall)
                     for i in range(k)], T0 + k * PERIOD, wall)
    assert core.published == k
    published_psi = np.array([p for _, p in out.wrenches])
    # psi from the paths' q: the actuation lines' stretch (up to 0.3 mm here) is taken off first
    np.testing.assert_allclose(published_psi, psi, rtol=0, atol=1e-9)
    # the directions: the measured q through the encoder's dead band, the lines' stretch c tau taken off
    expected = sliding_series(q_measured, core.settings.sliding_threshold, stretch=line_stretch(ROBOT, tau),
                              path_threshold=core.settings.sliding_path_threshold)[0]
    np.testing.assert_array_equal(out.calls[0][1], expected)
    assert (expected != 0).any()
    uncompensated = CC.configuration_from_joint_values(ROBOT, q_measured)
    assert np.abs(uncompensated - psi).max() > 1e-3  # the stretch matters: the check could fail


def test_joint_positions_one_per_pass_are_compensated_too():
    """One sample per pass (the one-sample branch of psi(q)): the same compensated psi as a batch."""
    core, out = _core(configuration_source="joint_positions")
    k = 5
    psi, tau = _trajectory(k)
    q_measured = joint_values(ROBOT, psi) + ROBOT.actuation_compliance * tau
    wall = time.time_ns()
    for i in range(k):
        core.answer([], [(_msg(T0 + i * PERIOD, ROBOT.joint_names, effort=tau[i], position=q_measured[i]), wall)],
                    T0 + (i + 1) * PERIOD, wall)
    assert core.published == k and core.batched_estimates == 0
    np.testing.assert_allclose(np.array([p for _, p in out.wrenches]), psi, rtol=0, atol=1e-9)


def test_without_friction_nothing_is_tracked_or_reported():
    core, out = _core(ROBOT.replace(friction_coefficient=0.0))
    psi, tau = _trajectory(3)
    wall = time.time_ns()
    core.answer([(_msg(T0 + i * PERIOD, ROBOT.configuration_names, position=psi[i]), wall) for i in range(3)],
                [(_msg(T0 + i * PERIOD, ROBOT.joint_names, effort=tau[i]), wall) for i in range(3)],
                T0 + 3 * PERIOD, wall)
    assert core.sliding is None and all(s is None for _, s in out.calls) and out.rod[-1][1] is None
    _, _, values = estimator_report(core, T0 + 3 * PERIOD, {})
    assert "sliding_unknown" not in values and "friction" not in values
