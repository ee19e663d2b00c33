"""``estimate --configuration-source joint_positions`` / ``--stream`` and ``calibrate --model cosserat``
(issue 27), run as the installed command line runs them."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

import contwrench_ros

from contwrench_ros.core.robot import load_preset, load_robot
from contwrench_ros.models.constant_curvature.kinematics import joint_values
from contwrench_ros.models.constant_curvature.statics import joint_forces_for_wrench
from contwrench_ros.models.cosserat import MODEL
from contwrench_ros.sim.rod_lab import _pose_forces

PRESET = load_preset()
ENV = dict(os.environ, PYTHONPATH=os.pathsep.join([str(Path(contwrench_ros.__file__).resolve().parents[1])]
                                                  + [p for p in [os.environ.get("PYTHONPATH")] if p]))


def contwrench(*args, stdin: str = "") -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "contwrench_ros", *map(str, args)], input=stdin.encode(),
                          capture_output=True, env=ENV, timeout=600)


def _lines(key, values, tau):
    return "".join(json.dumps({key: a.tolist(), "tau": t.tolist()}) + "\n" for a, t in zip(values, tau))


def test_rod_estimate_from_joint_positions_answers_every_line(tmp_path):
    """Consistency check: lines made by the rod that estimates (same model, same steps)."""
    rng = np.random.default_rng(0)
    tau = _pose_forces(PRESET, rng, 6, np.radians(40.0), 0.5)
    W = np.column_stack([rng.normal(0.0, 0.1, (6, 3)), np.zeros((6, 3))])
    sol = MODEL.forward(PRESET.replace(model="cosserat"), tau, W)
    text = _lines("q", sol.q, tau) + '{"q": [1, 2], "tau": []}\n' + _lines("psi", sol.psi[:1], tau[:1])
    run = contwrench("estimate", "--model", "cosserat", "--configuration-source", "joint_positions", stdin=text)
    assert run.returncode == 0, run.stderr.decode()
    out = [json.loads(line) for line in run.stdout.decode().splitlines()]
    assert len(out) == 8
    ok = [o for o in out[:6] if o["ok"]]
    assert len(ok) >= 5
    good = sum(np.abs(np.array(o["force"]) - W[i, :3]).max() < 1e-5 for i, o in enumerate(out[:6]) if o["ok"])
    assert good >= 5
    assert not out[6]["ok"] and "q: expected 9 values, got 2" in out[6]["error"]
    assert not out[7]["ok"] and "missing key 'q'" in out[7]["error"]


def test_rod_estimate_line_with_two_exact_wrenches_says_ambiguous():
    """Consistency check: a psi line of bench/rod_branch_check.py (seed 27, line 133) that two wrenches fit."""
    tau = np.array([[5.539744, -6.706609, -1.412108, 4.747572, -3.017381, -2.207038, 0.746654, -1.109196,
                     0.842416]])
    W = np.array([[0.215008, -0.049839, -0.024156, 9e-06, -0.000104, -0.000139]])
    sol = MODEL.forward(PRESET.replace(model="cosserat"), tau, W)
    run = contwrench("estimate", "--model", "cosserat", stdin=_lines("psi", sol.psi, tau))
    assert run.returncode == 0, run.stderr.decode()
    out = json.loads(run.stdout.decode())
    assert out["ok"] and np.abs(np.array(out["force"]) - W[0, :3]).max() < 1e-6
    other = np.array(out["ambiguous"]["force"] + out["ambiguous"]["torque"])
    assert np.abs(other[:3] - W[0, :3]).max() > 0.01
    assert np.linalg.norm(other[3:]) > np.linalg.norm(out["torque"])


def test_constant_curvature_estimate_from_joint_positions_and_stream_flag():
    rng = np.random.default_rng(1)
    psi = np.empty((5, 6))
    psi[:, 0::2] = np.pi / 2 - rng.uniform(0.2, 1.0, (5, 3))
    psi[:, 1::2] = rng.uniform(-np.pi, np.pi, (5, 3))
    W = np.column_stack([rng.normal(0.0, 0.2, (5, 3)), np.zeros((5, 3))])
    tau = joint_forces_for_wrench(PRESET, psi, W)
    q = joint_values(PRESET, psi)
    by_q = contwrench("estimate", "--configuration-source", "joint_positions", stdin=_lines("q", q, tau))
    by_psi = contwrench("estimate", "--stream", stdin=_lines("psi", psi, tau))
    assert by_q.returncode == 0 and by_psi.returncode == 0
    fq = np.array([json.loads(line)["force"] for line in by_q.stdout.decode().splitlines()])
    fp = np.array([json.loads(line)["force"] for line in by_psi.stdout.decode().splitlines()])
    assert np.abs(fq - W[:, :3]).max() < 1e-6 and np.abs(fp - W[:, :3]).max() < 1e-6


def test_calibrate_cosserat_writes_a_robot_every_command_reads(tmp_path):
    out = tmp_path / "set"
    made = subprocess.run([sys.executable, "-m", "contwrench_ros.sim.lab_recordings", "rod", "--out", str(out),
                           "--poses", "24", "--samples-per-pose", "1", "--loaded-poses", "3"],
                          capture_output=True, env=ENV, timeout=600)
    assert made.returncode == 0, made.stderr.decode()
    cal = tmp_path / "cal.yaml"
    run = contwrench("calibrate", out / "unloaded", "--wrench", "zero", "--robot", out / "nominal.yaml",
                     "--out", cal, "--validate", out / "loaded")
    assert run.returncode == 0, run.stderr.decode()
    text = run.stdout.decode()
    assert "bending_scale_1" in text and "validation fitted" in text and "not identifiable" in text
    robot = load_robot(cal)
    assert robot.model == "cosserat" and all(s.rod is not None for s in robot.segments)
    assert np.any(robot.load_cell_gains != 1.0) and np.any(robot.load_cell_offsets != 0.0)
    # every command reads it: the constant-curvature estimator too (gains and offsets applied)
    cc = contwrench("estimate", "--robot", cal, "--model", "constant_curvature",
                    stdin=_lines("psi", np.full((1, 6), 1.0), np.zeros((1, 9))))
    assert cc.returncode == 0 and json.loads(cc.stdout.decode())["ok"]
    # a fit against a bound writes nothing and exits 2 naming the parameter
    bad = contwrench("calibrate", out / "unloaded", "--wrench", "zero", "--robot", out / "nominal.yaml",
                     "--model", "constant_curvature", "--out", tmp_path / "cc.yaml")
    if bad.returncode != 0:
        assert bad.returncode == 2 and "at its bound" in bad.stderr.decode()
        assert not (tmp_path / "cc.yaml").exists()
    else:
        load_robot(tmp_path / "cc.yaml")   # a file that was written loads


def test_rod_estimate_fused_answers_every_line_and_names_what_it_needs():
    """Consistency check (the rod that estimates made the lines): ``--configuration-source fused`` takes
    lines with q, psi and tau, answers each (a line without psi is an error line), and refuses to run
    without the two noise levels or without the rod."""
    rng = np.random.default_rng(7)
    tau = _pose_forces(PRESET, rng, 4, np.radians(40.0), 0.5)
    W = np.column_stack([rng.normal(0.0, 0.1, (4, 3)), np.zeros((4, 3))])
    sol = MODEL.forward(PRESET.replace(model="cosserat"), tau, W)
    text = "".join(json.dumps({"q": q.tolist(), "psi": p.tolist(), "tau": t.tolist()}) + "\n"
                   for q, p, t in zip(sol.q, sol.psi, tau)) + _lines("q", sol.q[:1], tau[:1])
    fused = ("estimate", "--model", "cosserat", "--configuration-source", "fused")
    run = contwrench(*fused, "--encoder-std", "5e-6", "--tracker-std", "0.005", stdin=text)
    assert run.returncode == 0, run.stderr
    out = [json.loads(line) for line in run.stdout.decode().splitlines()]
    assert len(out) == 5 and [o["ok"] for o in out] == [True] * 4 + [False]
    assert "psi" in out[4]["error"] and out[4]["error"].startswith("line 5:")
    got = np.array([o["force"] + o["torque"] for o in out[:4]])
    exact = np.array([o["residual"] for o in out[:4]]) < 1e-9  # m: the q rows may stop in a local minimum
    assert exact.sum() >= 3 and np.abs(got - W)[exact].max() < 1e-6
    for args, named in ((("--encoder-std", "5e-6"), "--tracker-std"), (("--tracker-std", "0"), "--encoder-std")):
        bad = contwrench(*fused, *args, stdin=text)
        assert bad.returncode == 2 and named in bad.stderr.decode()
    cc = contwrench("estimate", "--configuration-source", "fused", "--encoder-std", "5e-6", "--tracker-std",
                    "0.005", stdin=text)
    assert cc.returncode == 2 and "--model cosserat" in cc.stderr.decode()
    stray = contwrench("estimate", "--tracker-std", "0.005", stdin=text)
    assert stray.returncode == 2 and "only used with --configuration-source fused" in stray.stderr.decode()
