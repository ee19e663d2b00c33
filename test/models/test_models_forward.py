"""Both mechanics models behind the seam: registry, `estimate --model cosserat`, forward statics, `forward`.

Data here are made by the model that is then inverted (round trips of one
model, no accuracy claims); the rod runs only a handful of solves.
"""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from contwrench_ros.estimation.estimator import estimate_wrench
from contwrench_ros.models import MODELS, Model, WrenchEstimate, ForwardSolution
from contwrench_ros.core.robot import load_preset
from contwrench_ros.sim.scenarios import table3_pose

ROBOT = load_preset()
CC, ROD = MODELS.get("constant_curvature"), MODELS.get("cosserat")
W2 = np.array([[0.2, -0.1, 0.1, 0.001, 0.0, -0.001], [0.0, 0.3, 0.0, 0.0, 0.002, 0.0]])


def contwrench(*args, stdin: str = "") -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "contwrench_ros", *map(str, args)], input=stdin.encode(),
                          capture_output=True, timeout=600)


def records(proc) -> list[dict]:
    return [json.loads(line) for line in proc.stdout.decode().splitlines()]


def poses(k: int) -> np.ndarray:
    return np.stack([table3_pose(i % 3) for i in range(k)])


def test_models_lists_both_and_both_are_models():
    assert {"constant_curvature", "cosserat"} <= set(MODELS)
    assert isinstance(ROD, Model) and ROD.name == "cosserat" and ROD.estimate is not None
    assert CC.estimate is None  # linear in W: the estimator solves its system (15)


def test_rod_psi_only_questions_say_why_not():
    psi = poses(1)
    for call in (lambda: ROD.joint_values(ROBOT, psi), lambda: ROD.tip_pose(ROBOT, psi),
                 lambda: ROD.configuration_from_joint_values(ROBOT, np.zeros((1, 9))),
                 lambda: ROD.joint_forces_for_wrench(ROBOT, psi, np.zeros((1, 6)))):
        with pytest.raises(NotImplementedError, match="cosserat.*forward"):
            call()
    reasons = ROD.check(ROBOT, np.array([[np.nan] * 6, table3_pose(0)]), np.zeros((2, 9)))
    assert reasons[0] and reasons[1] == ""


def test_rod_results_are_the_seams_types():
    tau = CC.joint_forces_for_wrench(ROBOT, poses(1), np.zeros((1, 6)))
    sol = ROD.forward(ROBOT, tau)
    assert isinstance(sol, ForwardSolution) and sol.converged.all() and sol.base_wrench.shape == (1, 6)
    est = estimate_wrench(ROBOT.replace(model="cosserat"), sol.psi, tau)
    assert isinstance(est, WrenchEstimate) and est.model == "cosserat"
    assert np.abs(est.wrench).max() < 1e-8  # no wrench was applied


def test_cc_forward_then_cc_estimate_recovers_the_wrench():
    psi = poses(3)
    W = np.vstack([W2, [0.1, 0.1, -0.2, 0.0, 0.0, 0.001]])
    tau = CC.joint_forces_for_wrench(ROBOT, psi, W)
    sol = CC.forward(ROBOT, tau, W)
    assert sol.converged.all() and (sol.reason == "").all()
    assert np.abs(sol.twist).max() == 0.0
    np.testing.assert_allclose(sol.q, CC.joint_values(ROBOT, sol.psi))
    pos, rot = CC.tip_pose(ROBOT, sol.psi)
    np.testing.assert_allclose(sol.tip_position, pos)
    est = estimate_wrench(ROBOT, sol.psi, tau)
    np.testing.assert_allclose(est.wrench, W, atol=1e-8)
    # the equilibrium it reached holds the joint forces: (15) is satisfied there
    system = CC.linear_system(ROBOT, sol.psi, tau)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", system.A, W), system.b, atol=1e-12)


def test_cc_forward_warm_start_and_cold_start_agree_on_the_target():
    psi = poses(1)
    tau = CC.joint_forces_for_wrench(ROBOT, psi, W2[:1])
    cold = CC.forward(ROBOT, tau, W2[:1])
    warm = CC.forward(ROBOT, tau * 1.001, W2[:1], warm_start=cold)
    assert cold.converged.all() and warm.converged.all()
    np.testing.assert_allclose(cold.psi, psi, atol=1e-9)
    assert np.abs(warm.psi - cold.psi).max() < 0.05


def test_cc_forward_beyond_range_is_an_error_not_a_nan():
    sol = CC.forward(ROBOT, np.array([[100.0, -50.0, -50.0] * 3, [np.nan] * 9]))
    assert not sol.converged.any() and all(sol.reason)
    assert np.isfinite(sol.psi).all() and np.isfinite(sol.tip_rotation).all()


def test_estimate_command_with_the_rod_round_trips_and_rejects():
    tau = CC.joint_forces_for_wrench(ROBOT, poses(2), np.zeros((2, 6)))
    sol = ROD.forward(ROBOT, tau, W2)
    assert sol.converged.all()
    lines = [json.dumps({"psi": sol.psi[i].tolist(), "tau": tau[i].tolist()}) for i in range(2)]
    lines.append(json.dumps({"psi": [1.5, 0.0] * 3, "tau": [100.0, -50.0, -50.0] * 3}))  # beyond the rod's range
    lines.append(json.dumps({"psi": [1.5, 0.0] * 2, "tau": [0.0] * 9}))
    proc = contwrench("estimate", "--model", "cosserat", stdin="\n".join(lines) + "\n")
    assert proc.returncode == 0, proc.stderr
    out = records(proc)
    assert [r["ok"] for r in out] == [True, True, False, False]
    for r, w in zip(out[:2], W2):
        np.testing.assert_allclose(r["force"] + r["torque"], w, atol=1e-7)
        assert all(np.isfinite([r["chi"], r["cond"], r["residual"]]))
    assert out[2]["error"].startswith("line 3: ") and "range" in out[2]["error"]
    assert "NaN" not in proc.stdout.decode()


def test_forward_command_constant_curvature_answers_every_line_in_order():
    psi = poses(2)
    tau = CC.joint_forces_for_wrench(ROBOT, psi, W2)
    lines = [json.dumps({"tau": tau[0].tolist(), "wrench": W2[0].tolist()}), "{bad json",
             json.dumps({"tau": [100.0, -50.0, -50.0] * 3}),  # starts cold (after a bad line): beyond range
             json.dumps({"tau": tau[1].tolist(), "wrench": W2[1].tolist()}),
             json.dumps({"tau": [1.0] * 8}), "",
             json.dumps({"tau": tau[0].tolist(), "wrench": W2[0].tolist()})]
    proc = contwrench("forward", stdin="\n".join(lines) + "\n")
    assert proc.returncode == 0, proc.stderr
    out = records(proc)
    assert [r["ok"] for r in out] == [True, False, False, True, False, False, True]
    assert [r["error"].split(":")[0] for r in out if not r["ok"]] == ["line 2", "line 3", "line 5", "line 6"]
    assert "range" in out[2]["error"] and "expected 9 values" in out[4]["error"]
    for k in (0, 3, 6):
        r = out[k]
        assert len(r["psi"]) == 6 and len(r["twist"]) == 3 and len(r["q"]) == 9
        assert np.asarray(r["tip_rotation"]).shape == (3, 3)
        i = 1 if k == 3 else 0
        est = estimate_wrench(ROBOT, np.array(r["psi"]), tau[i])
        np.testing.assert_allclose(est.wrench, W2[i], atol=1e-8)


def test_forward_command_rod_matches_the_models_forward():
    tau = CC.joint_forces_for_wrench(ROBOT, poses(2), np.zeros((2, 6)))
    lines = [json.dumps({"tau": tau[i].tolist(), "wrench": W2[i].tolist()}) for i in range(2)]
    proc = contwrench("forward", "--model", "cosserat", stdin="\n".join(lines + ["[1, 2]"]) + "\n")
    assert proc.returncode == 0, proc.stderr
    out = records(proc)
    assert [r["ok"] for r in out] == [True, True, False]
    sol = ROD.forward(ROBOT, tau, W2)
    for i in range(2):
        np.testing.assert_allclose(out[i]["psi"], sol.psi[i], atol=1e-7)
        np.testing.assert_allclose(out[i]["twist"], sol.twist[i], atol=1e-7)
        np.testing.assert_allclose(out[i]["q"], sol.q[i], atol=1e-9)
        np.testing.assert_allclose(out[i]["tip_position"], sol.tip_position[i], atol=1e-9)
        np.testing.assert_allclose(out[i]["tip_rotation"], sol.tip_rotation[i], atol=1e-7)
