"""The wrench_estimator's input loop without DDS: settings, CDR stamps, pairing, batching, rejections."""
from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from contwrench_ros.core.robot import load_preset
from contwrench_ros.estimation.estimator import estimate_wrench
from contwrench_ros.models import get_model
from contwrench_ros.online.estimator_core import BATCH_MIN_SAMPLES, EstimatorCore, age_origin, header_stamp_ns
from contwrench_ros.online.estimator_parameters import SCHEMA
from contwrench_ros.online.estimator_report import STALE, estimator_report
from contwrench_ros.online.estimator_settings import estimator_settings
from contwrench_ros.sim.scenarios import table3_pose

ROBOT = load_preset()
CC = get_model("constant_curvature")
T0 = 5_000_000_000  # node clock of the first sample [ns]
PERIOD = 1_000_000  # 1 kHz


def _parameters(**changes):
    p = dict(SCHEMA.defaults, joint_names=list(ROBOT.joint_names),
             configuration_names=list(ROBOT.configuration_names))
    p.update(changes)
    return p


class Recorder:
    """EstimatorOutputs that keeps what the core publishes and logs."""

    def __init__(self):
        self.wrenches, self.secondary, self.rejects, self.skips, self.rod = [], [], [], [], []
        self.due = False

    def estimate(self, psi, tau, **options):
        return estimate_wrench(ROBOT, psi, tau, **options), None

    def publish_wrench(self, stamp, wrench, covariance, received, psi=None, tau=None, raw=None):
        self.wrenches.append((stamp, np.array(wrench)))

    def publish_secondary(self, stamp, filtered, chi):
        self.secondary.append((stamp, chi))

    def markers_due(self, now):
        return self.due

    def offer_rod(self, stamp, psi, tau, raw, now):
        self.rod.append(stamp)

    def tare_done(self, offset):
        pass

    def rejected(self, reason, count, detail):
        self.rejects.append((reason, count, detail))

    def skipped(self, reason, n, total, detail):
        self.skips.append((reason, n, total))

    def time_jumped(self, topic):
        pass


def _msg(stamp, names, **fields):
    m = JointState(name=list(names), **{k: [float(v) for v in vals] for k, vals in fields.items()})
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
    return serialize_message(m)


def _core(**changes):
    out = Recorder()
    core = EstimatorCore(ROBOT, CC, estimator_settings(_parameters(**changes), ROBOT), out,
                         lambda raw: deserialize_message(raw, JointState), T0)
    return core, out


def _samples(k, wrench=(0.1, -0.05, 0.2, 0.0, 0.0, 0.0)):
    psi = np.array([table3_pose(i % 3) for i in range(k)])
    tau = CC.joint_forces_for_wrench(ROBOT, psi, np.tile(wrench, (k, 1)))
    return psi, tau


def test_header_stamp_is_read_from_the_cdr_bytes():
    raw = _msg(T0 + 123, ROBOT.joint_names, effort=np.zeros(9))
    assert header_stamp_ns(raw) == T0 + 123
    assert header_stamp_ns(raw[:11]) is None
    wall_offset = 10**18
    # on this node's clock: the stamp (moved to the wall clock) when older than the reception
    assert age_origin(raw, received=T0 + 500 + wall_offset, now=T0 + 1000, offset=wall_offset) == \
        T0 + 123 + wall_offset
    # not on this clock (2 s old): the reception alone
    assert age_origin(raw, received=7, now=T0 + 2_000_000_000, offset=wall_offset) == 7


def test_settings_name_the_bad_parameter():
    with pytest.raises(ValueError, match="prior: unknown prior 'nosuch'"):
        estimator_settings(_parameters(prior="nosuch"), ROBOT)
    with pytest.raises(ValueError, match="joint_names: 2 names"):
        estimator_settings(_parameters(joint_names=["a", "b"]), ROBOT)
    with pytest.raises(ValueError, match="force_direction: must be nonzero"):
        estimator_settings(_parameters(prior="direction", force_direction=[0.0, 0.0, 0.0]), ROBOT)
    # the rod has no psi(q), but fits its own q(tau, W) to the joint positions (issue 27)
    rod = estimator_settings(_parameters(configuration_source="joint_positions"), ROBOT.replace(model="cosserat"))
    cc = estimator_settings(_parameters(configuration_source="joint_positions"), ROBOT)
    assert rod.rod_from_q and rod.from_joint_positions and not cc.rod_from_q and cc.from_joint_positions


@pytest.mark.parametrize("k", [3, BATCH_MIN_SAMPLES + 3], ids=["single", "batched"])
def test_a_pass_publishes_what_estimate_wrench_gives_in_stamp_order(k):
    core, out = _core(max_output_age=0.0)
    psi, tau = _samples(k)
    wall = time.time_ns()
    configurations = [(_msg(T0 + i * PERIOD, ROBOT.configuration_names, position=psi[i]), wall) for i in range(k)]
    joint_forces = [(_msg(T0 + i * PERIOD, ROBOT.joint_names, effort=tau[i]), wall) for i in range(k)]
    assert core.answer(configurations, joint_forces, T0 + k * PERIOD, wall) == k
    assert [s for s, _ in out.wrenches] == [T0 + i * PERIOD for i in range(k)]
    expected = estimate_wrench(ROBOT, psi, tau).wrench
    scale = np.abs(tau).max() * 1e3  # the solve's condition bounds the rounding
    for (_, got), want in zip(out.wrenches, expected):
        assert np.abs(got - want).max() <= scale * np.finfo(float).eps
    assert core.batched_estimates == (1 if k >= BATCH_MIN_SAMPLES else 0)
    assert out.rod == [T0 + (k - 1) * PERIOD] and core.published == k


def test_a_tared_estimate_beyond_the_limits_is_rejected():
    """The raw estimate is plausible, the tare offset makes it implausible: checked after the tare only."""
    core, out = _core(max_wrench_force=2.0, configuration_source="joint_positions", max_output_age=0.0)
    psi, tau = _samples(3)
    q = CC.joint_values(ROBOT, psi)
    wall = time.time_ns()
    core.answer([], [(_msg(T0, ROBOT.joint_names, effort=tau[0], position=q[0]), wall)], T0, wall)
    assert len(out.wrenches) == 1 and core.tare.zero
    core.tare.start(1)
    core.tare.add(np.array([-1.9, 0.0, 0.0, 0.0, 0.0, 0.0]))  # an offset of -1.9 N in x
    assert not core.tare.zero
    core.answer([], [(_msg(T0 + PERIOD, ROBOT.joint_names, effort=tau[1], position=q[1]), wall)], T0 + PERIOD, wall)
    raw = estimate_wrench(ROBOT, psi[1], tau[1]).wrench
    assert np.linalg.norm(raw[:3]) <= 2.0 < np.linalg.norm(raw[:3] - core.tare.offset[:3])  # the premise
    assert len(out.wrenches) == 1 and core.rejections["implausible"] == 1


def test_implausible_and_old_samples_are_counted_not_published():
    core, out = _core(max_wrench_force=0.01)
    psi, tau = _samples(1)
    wall = time.time_ns()
    core.answer([(_msg(T0, ROBOT.configuration_names, position=psi[0]), wall)],
                [(_msg(T0, ROBOT.joint_names, effort=tau[0]), wall)], T0 + PERIOD, wall)
    assert not out.wrenches and core.rejections["implausible"] == 1
    core2, out2 = _core(output_age_reference="reception")
    old = wall - 1_000_000_000  # received 1 s ago, max_output_age 20 ms
    core2.answer([(_msg(T0, ROBOT.configuration_names, position=psi[0]), old)],
                 [(_msg(T0, ROBOT.joint_names, effort=tau[0]), old)], T0 + PERIOD, wall)
    assert not out2.wrenches and core2.skips["backlog"] == 1 and out2.skips[0][:2] == ("backlog", 1)


def test_joint_forces_wait_for_their_configuration_then_pair():
    core, out = _core(max_output_age=0.0)
    psi, tau = _samples(2)
    wall = time.time_ns()
    core.answer([(_msg(T0, ROBOT.configuration_names, position=psi[0]), wall)], [], T0, wall)
    # a joint-force sample newer than every configuration waits (held or pending) ...
    core.answer([], [(_msg(T0 + PERIOD, ROBOT.joint_names, effort=tau[1]), wall)], T0 + PERIOD, wall)
    assert not out.wrenches
    # ... and is paired with the configuration of its own stamp once that arrives
    core.answer([(_msg(T0 + PERIOD, ROBOT.configuration_names, position=psi[1]), wall)], [], T0 + PERIOD, wall)
    assert [s for s, _ in out.wrenches] == [T0 + PERIOD]
    want = estimate_wrench(ROBOT, psi[1], tau[1]).wrench
    assert np.abs(out.wrenches[0][1] - want).max() <= np.abs(tau).max() * 1e3 * np.finfo(float).eps


def test_psi_from_q_one_per_pass_matches_the_batch():
    """psi(q) and the estimate of one sample per pass (float paths) against one batched pass (vectors)."""
    k = BATCH_MIN_SAMPLES + 2
    psi = table3_pose(0) + 0.04 * np.sin(np.linspace(0.0, 3.0, k))[:, None]
    tau = np.array([CC.joint_forces_for_wrench(ROBOT, p, [0.3, -0.1, 0.2, 0.001, 0, 0], preload=10.0)
                    for p in psi])
    q = CC.joint_values(ROBOT, psi)
    wall = time.time_ns()
    msgs = [(_msg(T0 + i * PERIOD, ROBOT.joint_names, effort=tau[i], position=q[i]), wall) for i in range(k)]
    single, out_single = _core(configuration_source="joint_positions", max_output_age=0.0)
    for i, item in enumerate(msgs):
        single.answer([], [item], T0 + (i + 1) * PERIOD, wall)
    batch, out_batch = _core(configuration_source="joint_positions", max_output_age=0.0)
    batch.answer([], msgs, T0 + k * PERIOD, wall)
    assert single.batched_estimates == 0 and batch.batched_estimates == 1
    assert [s for s, _ in out_single.wrenches] == [s for s, _ in out_batch.wrenches] == [T0 + i * PERIOD
                                                                                         for i in range(k)]
    one, many = np.array([w for _, w in out_single.wrenches]), np.array([w for _, w in out_batch.wrenches])
    # the two paths round differently: up to a hundred ulps of the joint forces, amplified by chi < 10
    assert np.abs(one - many).max() <= 10 * 100 * np.abs(tau).max() * np.finfo(float).eps


def test_bad_names_are_rejected_and_reported():
    core, out = _core(configuration_source="joint_positions")  # psi from q: no waiting for a configuration
    wall = time.time_ns()
    core.answer([], [(_msg(T0, ["x"] * 9, effort=np.zeros(9)), wall)], T0, wall)
    assert out.rejects and core.rejections.total == 1
    level, message, values = estimator_report(core, T0 + 10_000_000_000, {"markers_published": 0})
    assert level == STALE and "no joint forces" in message
    assert values["rejected_total"] == 1 and values["markers_published"] == 0
    assert values["joint_forces_received"] == 1 and values["published"] == 0
