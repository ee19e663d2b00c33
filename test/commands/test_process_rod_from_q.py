"""``contwrench process`` with the rod from joint positions, the sliding directions of the encoders, the lab
trajectory bags of ``sim.lab_recordings rod_trajectory`` and ``plot`` with actuation compliance (issue 28).

The lab set is the rod's (``models.cosserat`` at 128 RK4 steps, every effect of ``sim.rod_lab.LAB_EFFECTS``),
kept tiny (3 targets back and forth, 2 loaded poses, holds of 0.05 s): these are consistency and round-trip
checks, not accuracy figures (bench/accuracy_process.py has those).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from contwrench_ros.cli import main as cli_main
from contwrench_ros.core.robot import load_preset, load_robot, save_robot
from contwrench_ros.estimation.estimator import estimate_from_joint_values, estimate_wrench
from contwrench_ros.estimation.sliding import DEFAULT_SLIDING_THRESHOLD, path_sliding, sliding_series, unknown_rows
from contwrench_ros.io.bags import read_bag, write_bag
from contwrench_ros.models.constant_curvature.kinematics import joint_values
from contwrench_ros.sim import lab_recordings

ROBOT = load_preset("xu_simaan_2010")
# The command and the direct call run the same float64 numbers (a bag stores float64 exactly) through the same
# solve over the same rows; what may differ is summation order, a few ulps of |W| <= 1 N and |chi| ~ 10.
SAME = 1e-9


@pytest.fixture(scope="module")
def lab_set(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("lab") / "set"
    assert lab_recordings.main(["rod_trajectory", "--out", str(out), "--poses", "3", "--loaded-poses", "2",
                                "--hold-time", "0.05", "--seed", "0"]) == 0
    return out


def _summary(out: Path) -> dict:
    return json.loads(out.with_name(out.name + ".summary.json").read_text())


def _inputs(bag: Path, robot):
    data = read_bag(bag)
    jf = data.joint_forces
    return data, jf.stamp_ns, jf.position, jf.effort


def _balanced(s: dict) -> None:
    assert s["balanced"] and s["inputs_read"] == s["outputs_written"] + s["inputs_rejected"]
    assert s["inputs_rejected"] == sum(s["rejected_by_reason"].values())


def test_rod_from_q_gives_the_wrenches_of_estimate_from_joint_values(lab_set, tmp_path):
    robot = load_robot(lab_set / "truth.yaml")  # the rod with mu and compliance
    assert robot.model == "cosserat" and robot.friction_coefficient > 0 and robot.has_actuation_compliance
    bag = lab_set / "loaded"
    data, stamp, q, tau = _inputs(bag, robot)
    S = path_sliding(robot, q, tau, DEFAULT_SLIDING_THRESHOLD)
    for start, stream in (("cold", False), ("stream", True)):
        out = tmp_path / start
        assert cli_main(["process", str(bag), "--out", str(out), "--robot", str(lab_set / "truth.yaml"),
                         "--configuration-source", "joint_positions", "--rod-start", start]) == 0
        s = _summary(out)
        _balanced(s)
        assert s["rod_start"] == start and s["model"] == "cosserat"
        assert s["friction"]["sliding_source"] == "encoder positions of /joint_forces"
        est = estimate_from_joint_values(robot, q, tau, stream=stream, sliding=S)
        assert s["outputs_written"] == int(est.valid.sum()) > 0
        assert s["friction"]["sliding_unknown"] == int(unknown_rows(S)[est.valid].sum())
        w = read_bag(out).wrench
        np.testing.assert_array_equal(w.stamp_ns, stamp[est.valid])
        got = np.concatenate([w.force, w.torque], axis=1)
        assert np.abs(got - est.wrench[est.valid]).max() <= SAME * (1.0 + np.abs(est.wrench).max())
        chi = read_bag(out).performance_index.value
        assert np.abs(chi - est.chi[est.valid]).max() <= SAME * (1.0 + est.chi.max())
        reasons = {f"estimate: {r}" for r in est.reason[~est.valid]}
        assert set(s["rejected_by_reason"]) == reasons


def test_topic_mode_takes_the_directions_of_the_encoders_with_the_rod(lab_set, tmp_path):
    robot = load_robot(lab_set / "truth.yaml")
    bag = lab_set / "loaded"
    data, stamp, q, tau = _inputs(bag, robot)
    np.testing.assert_array_equal(data.configuration.stamp_ns, stamp)  # each sample paired with its own psi
    out = tmp_path / "topic"
    assert cli_main(["process", str(bag), "--out", str(out), "--robot", str(lab_set / "truth.yaml")]) == 0
    s = _summary(out)
    _balanced(s)
    assert s["friction"]["sliding_source"] == "encoder positions of /joint_forces"
    est = estimate_wrench(robot, data.configuration.position, tau, sliding=path_sliding(robot, q, tau))
    w = read_bag(out).wrench
    got = np.concatenate([w.force, w.torque], axis=1)
    assert np.abs(got - est.wrench[est.valid]).max() <= SAME * (1.0 + np.abs(est.wrench).max())


def _synth_bag(tmp_path: Path, positions) -> Path:
    """A synth bag (constant curvature, table3 at 40 Hz) whose /joint_forces positions are ``positions(q)``."""
    bag = tmp_path / "synth"
    if not bag.exists():
        assert cli_main(["synth", "--scenario", "table3", "--rate", "40", "--out", str(bag)]) == 0
    data = read_bag(bag)
    jf = dataclasses.replace(data.joint_forces, position=positions(data.joint_forces.position))
    out = tmp_path / f"synth_{len(list(tmp_path.iterdir()))}"
    write_bag(out, {"/joint_forces": jf, "/configuration": data.configuration, "/wrench_truth": data.wrench_truth})
    return out


def test_topic_mode_directions_from_encoders_when_present_else_from_q_of_psi(tmp_path):
    robot_file = tmp_path / "mu.yaml"
    save_robot(ROBOT.replace(friction_coefficient=0.05), robot_file)
    still = _synth_bag(tmp_path, np.zeros_like)  # encoders that never move: every direction stays unknown
    out = tmp_path / "still"
    assert cli_main(["process", str(still), "--out", str(out), "--robot", str(robot_file)]) == 0
    s = _summary(out)
    assert s["friction"]["sliding_source"] == "encoder positions of /joint_forces"
    assert s["friction"]["sliding_unknown"] == s["outputs_written"] > 0
    bare = _synth_bag(tmp_path, lambda q: None)  # no positions: constant curvature's q(psi) of /configuration
    out = tmp_path / "bare"
    assert cli_main(["process", str(bare), "--out", str(out), "--robot", str(robot_file)]) == 0
    s = _summary(out)
    assert s["friction"]["sliding_source"] == "constant curvature's q(psi) of /configuration"
    expected = sliding_series(joint_values(ROBOT, read_bag(bare).configuration.position),
                              DEFAULT_SLIDING_THRESHOLD)[0]
    assert s["friction"]["sliding_unknown"] == int(unknown_rows(expected).sum()) < s["outputs_written"]


def test_the_lab_trajectory_set_round_trips_through_calibrate_and_process(lab_set, tmp_path, capsys):
    cal = tmp_path / "cal.yaml"
    assert cli_main(["calibrate", str(lab_set / "unloaded"), "--wrench", "zero", "--robot",
                     str(lab_set / "nominal.yaml"), "--model", "cosserat", "--fit-friction", "--fit-compliance",
                     "--out", str(cal)]) == 0
    fitted = load_robot(cal)
    assert fitted.friction_coefficient > 0.0 and fitted.has_actuation_compliance
    assert fitted.configuration_source == "joint_positions"  # fitted from the encoders' q
    n_samples = len(read_bag(lab_set / "loaded").joint_forces)
    for source in ("joint_positions", "topic", None):
        out = tmp_path / str(source)
        assert cli_main(["process", str(lab_set / "loaded"), "--out", str(out), "--robot", str(cal),
                         "--model", "cosserat"] + ([] if source is None else ["--configuration-source", source])) == 0
        s = _summary(out)
        _balanced(s)
        assert s["configuration_source"] == (source or "joint_positions")  # no flag: the description's
        assert s["inputs_read"] == n_samples and s["outputs_written"] > n_samples // 2
        assert s["error"]["count"] == s["outputs_written"] and np.isfinite(s["error"]["force_median"])
    default, explicit = read_bag(tmp_path / "None").wrench, read_bag(tmp_path / "joint_positions").wrench
    np.testing.assert_array_equal(default.stamp_ns, explicit.stamp_ns)
    assert np.abs(default.force - explicit.force).max() <= SAME  # the same rows through the same solve
    capsys.readouterr()
    # an existing set is not replaced silently; with --overwrite it is
    with pytest.raises(SystemExit) as exc:
        lab_recordings.main(["rod_trajectory", "--out", str(lab_set), "--poses", "1", "--loaded-poses", "1"])
    assert exc.value.code == 2 and "pass --overwrite" in capsys.readouterr().err


def test_plot_takes_psi_from_q_with_the_actuation_compliance_taken_off(tmp_path):
    from contwrench_ros.commands.plot import _configurations

    c = 4e-5  # m/N: the lines stretch, the encoders read q_path + c tau
    bag = _synth_bag(tmp_path, lambda q: q)
    data = read_bag(bag)
    measured = tmp_path / "measured"
    jf = data.joint_forces
    write_bag(measured, {"/joint_forces": dataclasses.replace(jf, position=jf.position + c * jf.effort)})
    args = argparse.Namespace(bag=str(measured), configuration_source="joint_positions", max_time_difference=0.01)
    psi_true = data.configuration.position
    psi, found = _configurations(args, ROBOT.replace(actuation_compliance=c), read_bag(measured))
    assert found.all()
    # q exact to the rounding of q + c tau - c tau (~1e-19 m); psi(q) in closed form: far below 1e-9 rad
    assert np.abs(psi - psi_true).max() < 1e-9
    psi_raw, _ = _configurations(args, ROBOT, read_bag(measured))
    assert np.abs(psi_raw - psi_true).max() > 1e3 * np.abs(psi - psi_true).max() + 1e-6  # uncompensated


def test_rod_from_q_rejects_a_sample_without_finite_q_with_a_reason(lab_set, tmp_path):
    data = read_bag(lab_set / "loaded")
    jf = data.joint_forces
    position = jf.position.copy()
    position[3, 4] = np.nan  # an encoder value lost
    bag = tmp_path / "gap"
    write_bag(bag, {"/joint_forces": dataclasses.replace(jf, position=position), "/wrench_truth": data.wrench_truth})
    out = tmp_path / "est"
    assert cli_main(["process", str(bag), "--out", str(out), "--robot", str(lab_set / "truth.yaml"),
                     "--configuration-source", "joint_positions"]) == 0
    s = _summary(out)
    _balanced(s)
    assert s["rejected_by_reason"].get("estimate: input: q or tau is not finite") == 1
    assert jf.stamp_ns[3] not in read_bag(out).wrench.stamp_ns
