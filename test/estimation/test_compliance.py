"""Actuation compliance compensated where q is used (issue 28): q_measured = q_path + c tau.

Consistency checks: the data are made by the constant-curvature model the estimate uses (psi -> q_path,
wrench -> tau), so they show that the compensation undoes the stretch, not how accurate a model is.
"""
from __future__ import annotations

import json

import numpy as np

from contwrench_ros.core.robot import load_preset
from contwrench_ros.estimation.estimator import estimate_from_joint_values, path_joint_values
from contwrench_ros.models import get_model
from contwrench_ros.models.constant_curvature.inverse_kinematics import joint_commands
from contwrench_ros.models.constant_curvature.kinematics import joint_values
from contwrench_ros.sim.scenarios import table3_pose

PLAIN = load_preset()
C = 4e-5  # m/N per actuation line: 30 N stretch a line by 1.2 mm
COMPLIANT = PLAIN.replace(actuation_compliance=np.full(PLAIN.n_joints, C) * np.linspace(0.8, 1.2, PLAIN.n_joints))
CC = get_model("constant_curvature")
EPS = np.finfo(float).eps


def _samples(rng, count=12):
    """Loaded poses: psi (N, 6), q_path (N, 9), tau (N, 9) [N] with a 20 N preload, the wrench (N, 6)."""
    psi = np.array([table3_pose(i % 3) for i in range(count)]) + rng.normal(0, 0.05, (count, PLAIN.n_config))
    W = np.concatenate([rng.normal(0, 0.5, (count, 3)), rng.normal(0, 0.01, (count, 3))], axis=1)
    tau = np.array([CC.joint_forces_for_wrench(PLAIN, p, w, preload=20.0) for p, w in zip(psi, W)])
    return psi, joint_values(PLAIN, psi), tau, W


def _dW_dq(q, tau, h=1e-7):
    """|dW/dq| (N, 6, 9) of the plain estimate by central differences (the bound's sensitivity)."""
    cols = []
    for j in range(q.shape[1]):
        e = np.zeros(q.shape[1])
        e[j] = h
        up = estimate_from_joint_values(PLAIN, q + e, tau).wrench
        down = estimate_from_joint_values(PLAIN, q - e, tau).wrench
        cols.append((up - down) / (2 * h))
    return np.abs(np.stack(cols, axis=-1))


def test_compliant_data_with_the_compliant_description_give_the_plain_wrench():
    psi, q_path, tau, W = _samples(np.random.default_rng(3))
    q_measured = q_path + COMPLIANT.actuation_compliance * tau  # what the encoders read (tau < 0 pulls)
    assert np.abs(q_measured - q_path).max() > 5e-4  # the stretch is not small: half a millimetre or more
    plain = estimate_from_joint_values(PLAIN, q_path, tau)
    compensated = estimate_from_joint_values(COMPLIANT, q_measured, tau)
    assert plain.valid.all() and compensated.valid.all()
    # q_path comes back up to two roundings of q_path + c tau; the wrench moves by at most |dW/dq| times
    # that (doubled for the curvature of W(q) and the differences' error)
    dq = 2 * EPS * (np.abs(q_path) + np.abs(COMPLIANT.actuation_compliance * tau))
    bound = 2 * np.einsum("nij,nj->ni", _dW_dq(q_path, tau), dq) + 4 * EPS * np.abs(plain.wrench)
    assert (np.abs(compensated.wrench - plain.wrench) <= bound).all()
    np.testing.assert_allclose(plain.wrench, W, atol=1e-6)  # and both are the wrench that made the data
    # without the compensation the same data are far off: the test can fail
    uncompensated = estimate_from_joint_values(PLAIN, q_measured, tau)
    err = np.linalg.norm(np.where(uncompensated.valid[:, None], uncompensated.wrench - W, np.inf)[:, :3], axis=1)
    assert np.median(err) > 0.05 and (err > 1e3 * bound[:, :3].max()).all()


def test_path_joint_values_uses_the_corrected_joint_forces():
    rng = np.random.default_rng(4)
    _, q_path, tau, _ = _samples(rng, 4)
    offsets = rng.normal(0, 0.3, PLAIN.n_joints)
    robot = COMPLIANT.replace(load_cell_offsets=offsets)
    measured_tau = tau + offsets  # the load cells read the line force plus their offset
    q_measured = q_path + robot.actuation_compliance * tau
    back = path_joint_values(robot, q_measured, measured_tau)
    np.testing.assert_allclose(back, q_path, rtol=0, atol=8 * EPS * np.abs(q_measured).max())
    raw = path_joint_values(robot, q_measured, measured_tau, subtract_offsets=False)
    assert np.abs(raw - q_path).max() > 100 * EPS * np.abs(q_measured).max()  # the offsets matter
    np.testing.assert_array_equal(path_joint_values(PLAIN, q_measured, tau), q_measured)  # no compliance


def test_joint_commands_add_the_stretch_that_the_estimate_takes_off():
    psi, q_path, tau, _ = _samples(np.random.default_rng(5), 6)
    command = joint_commands(COMPLIANT, psi, tau)
    np.testing.assert_allclose(command - q_path, COMPLIANT.actuation_compliance * tau, rtol=0,
                               atol=4 * EPS * np.abs(command).max())
    np.testing.assert_allclose(path_joint_values(COMPLIANT, command, tau), q_path, rtol=0,
                               atol=4 * EPS * np.abs(command).max())
    np.testing.assert_array_equal(joint_commands(COMPLIANT, psi), q_path)  # no forces given: the path


def test_estimate_lines_with_q_are_compensated():
    from contwrench_ros.commands.estimate import process_batch

    psi, q_path, tau, W = _samples(np.random.default_rng(6), 5)
    q_measured = q_path + COMPLIANT.actuation_compliance * tau
    lines = [json.dumps({"q": q.tolist(), "tau": t.tolist()}).encode() for q, t in zip(q_measured, tau)]
    options = {"prior": "min_norm", "tool_offset": None, "rcond": 1e-6, "max_chi": 500.0,
               "configuration_source": "joint_positions", "stream": False}
    records = process_batch(COMPLIANT, lines, 1, options)
    force = np.array([r["force"] for r in records])
    np.testing.assert_allclose(force, W[:, :3], atol=1e-6)
    wrong = process_batch(PLAIN, lines, 1, options)
    assert all(not r["ok"] or np.linalg.norm(np.array(r["force"]) - w[:3]) > 0.05 for r, w in zip(wrong, W))
