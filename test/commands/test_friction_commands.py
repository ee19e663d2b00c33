"""``contwrench process`` and ``contwrench estimate`` with friction and actuation compliance (issue 28).

The bags are made by ``synth`` (constant curvature, the model that estimates: consistency checks); the
compliance is added to their joint positions here (q_measured = q_path + c tau).
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from contwrench_ros.cli import main as cli_main
from contwrench_ros.commands.estimate import process_batch
from contwrench_ros.core.robot import load_preset, save_robot
from contwrench_ros.io.bags import read_bag, write_bag
from contwrench_ros.models.constant_curvature.kinematics import joint_values
from contwrench_ros.estimation.sliding import SlidingTracker, sliding_series, unknown_rows
from contwrench_ros.sim.scenarios import table3_pose

ROBOT = load_preset("xu_simaan_2010")
C = 4e-5  # m/N


def _robot_file(tmp_path: Path, name: str, **changes) -> Path:
    path = tmp_path / f"{name}.yaml"
    save_robot(ROBOT.replace(**changes), path)
    return path


def _summary(out: Path) -> dict:
    return json.loads(out.with_name(out.name + ".summary.json").read_text())


def _compliant_bag(tmp_path: Path) -> Path:
    bag = tmp_path / "in"
    assert cli_main(["synth", "--scenario", "table3", "--rate", "40", "--preload", "5", "--out", str(bag)]) == 0
    data = read_bag(bag)
    jf = data.joint_forces
    measured = dataclasses.replace(jf, position=jf.position + C * jf.effort)  # the lines stretch
    out = tmp_path / "compliant"
    write_bag(out, {"/joint_forces": measured, "/configuration": data.configuration,
                    "/wrench_truth": data.wrench_truth})
    return out


def test_process_compensates_the_compliance_and_counts_unknown_directions(tmp_path, capsys):
    bag = _compliant_bag(tmp_path)
    compliant = _robot_file(tmp_path, "compliant", actuation_compliance=C, friction_coefficient=0.08)
    plain = _robot_file(tmp_path, "plain")
    ok, wrong = tmp_path / "ok", tmp_path / "wrong"
    assert cli_main(["process", str(bag), "--out", str(ok), "--robot", str(compliant),
                     "--configuration-source", "joint_positions"]) == 0
    assert "does not model friction" in capsys.readouterr().out
    assert cli_main(["process", str(bag), "--out", str(wrong), "--robot", str(plain),
                     "--configuration-source", "joint_positions"]) == 0
    good, bad = _summary(ok), _summary(wrong)
    assert good["error"]["force_p99"] < 1e-6  # the same numbers the estimate made the data from
    assert bad["error"]["force_median"] > 1e3 * max(good["error"]["force_p99"], 1e-9)  # uncompensated
    assert "friction" not in bad
    # the directions come from the paths' q, as the tracker would give them sample by sample
    jf = read_bag(bag).joint_forces
    q_path = jf.position - C * jf.effort
    tracker = SlidingTracker(ROBOT.n_joints)
    signs = np.array([tracker.update(q) for q in q_path])
    fr = good["friction"]
    assert fr["sliding_unknown"] == int(unknown_rows(signs).sum()) > 0
    assert fr["friction_coefficient"] == 0.08 and fr["note"].startswith("model 'constant_curvature'")


def test_process_with_the_configuration_topic_tracks_q_of_psi(tmp_path):
    bag = tmp_path / "in"
    assert cli_main(["synth", "--scenario", "table3", "--rate", "40", "--out", str(bag)]) == 0
    robot = _robot_file(tmp_path, "mu", friction_coefficient=0.05)
    out = tmp_path / "est"
    assert cli_main(["process", str(bag), "--out", str(out), "--robot", str(robot),
                     "--sliding-threshold", "1e-5"]) == 0
    data = read_bag(bag)
    psi = data.configuration.position  # synth pairs each joint-force sample with its own configuration
    expected = sliding_series(joint_values(ROBOT, psi), 1e-5)[0]
    assert _summary(out)["friction"]["sliding_unknown"] == int(unknown_rows(expected).sum())
    assert cli_main(["process", str(bag), "--out", str(tmp_path / "x"), "--robot", str(robot),
                     "--sliding-threshold", "-1"]) == 2


def _options(**more):
    return {"prior": "min_norm", "tool_offset": None, "rcond": 1e-6, "max_chi": 500.0,
            "configuration_source": "psi", "stream": False, **more}


def _lines(count=4):
    psi = np.array([table3_pose(i % 3) for i in range(count)])
    from contwrench_ros.models import get_model

    tau = np.array([get_model("constant_curvature").joint_forces_for_wrench(ROBOT, p, [0.1, 0, 0.2, 0, 0, 0])
                    for p in psi])
    return psi, tau, [{"psi": p.tolist(), "tau": t.tolist()} for p, t in zip(psi, tau)]


def test_estimate_lines_take_a_sliding_field_and_bad_ones_are_answered_with_its_name():
    _, _, samples = _lines()
    samples[0]["sliding"] = [1, -1, 0] * 3
    samples[1]["sliding"] = [1, 2, 0] * 3
    samples[2]["sliding"] = [1, 0]
    samples[3]["sliding"] = "up"
    records = process_batch(ROBOT, [json.dumps(s).encode() for s in samples], 1, _options())
    assert len(records) == 4 and records[0]["ok"]
    assert records[1] == {"ok": False, "error": "line 2: sliding[1]: expected -1, 0 or +1, got 2"}
    assert "line 3: sliding: expected a list of 9 values" in records[2]["error"]
    assert "line 4: sliding: expected a list of 9 values -1, 0 or +1 (one per backbone), got str" \
        == records[3]["error"]
    samples[1]["sliding"] = [True] * 9
    assert "sliding[0]" in process_batch(ROBOT, [json.dumps(samples[1]).encode()], 1, _options())[0]["error"]


def test_estimate_stream_with_friction_fills_in_the_tracker_directions():
    from contwrench_ros.commands.estimate import _batch_sliding

    psi, tau, samples = _lines(6)
    samples[4]["sliding"] = [0] * 9  # a line's own directions win over the tracker's
    robot = ROBOT.replace(friction_coefficient=0.08)
    given = [s.get("sliding") for s in samples]
    tracker = SlidingTracker(robot.n_joints)
    got = np.concatenate([_batch_sliding(robot, False, psi[a:b], tau[a:b], given[a:b], tracker)
                          for a, b in ((0, 3), (3, 6))])  # two batches: one history
    expected = sliding_series(joint_values(robot, psi))[0]
    expected[4] = 0
    np.testing.assert_array_equal(got, expected)
    assert (expected[1:] != 0).any()
    assert _batch_sliding(robot, False, psi, tau, [None] * 6, None) is None  # nothing to pass
    alone = _batch_sliding(robot, False, psi, tau, given, None)  # independent lines: their own or 0
    assert (alone[4] == 0).all() and (alone[[0, 1, 2, 3, 5]] == 0).all()
    lines = [json.dumps(s).encode() for s in samples]
    records = process_batch(robot, lines, 1, _options(stream=True), None, SlidingTracker(robot.n_joints))
    assert all(r["ok"] for r in records) and len(records) == 6


def test_estimate_stream_from_joint_positions_uses_the_encoder_and_the_stretch():
    from contwrench_ros.commands.estimate import _batch_sliding
    from contwrench_ros.estimation.sliding import line_stretch

    robot = ROBOT.replace(friction_coefficient=0.08, actuation_compliance=C)
    rng = np.random.default_rng(2)
    N = 40
    q = np.cumsum(rng.normal(0.0, 2e-5, (N, 9)), axis=0)   # encoder values [m]
    tau = -5.0 + np.cumsum(rng.normal(0.0, 0.5, (N, 9)), axis=0)
    tracker = SlidingTracker(robot.n_joints)
    got = np.concatenate([_batch_sliding(robot, True, q[a:b], tau[a:b], [None] * (b - a), tracker)
                          for a, b in ((0, 15), (15, N))])
    expected = sliding_series(q, stretch=line_stretch(robot, tau))[0]
    np.testing.assert_array_equal(got, expected)
    # the same encoder values with the stretch left in the path's q would turn some backbones otherwise
    assert (expected != sliding_series(q - line_stretch(robot, tau))[0]).any()
    assert cli_main(["estimate", "--sliding-path-threshold", "-1"]) == 2
