"""``contwrench estimate --joint-force-std`` and ``contwrench process --joint-force-std`` (no DDS)."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from contwrench_ros.io.bags import read_bag
from contwrench_ros.cli import main as cli_main
from contwrench_ros.estimation.covariance import estimate_with_covariance, nees
from contwrench_ros.models.constant_curvature.kinematics import THETA_0
from contwrench_ros.core.robot import load_preset

ROBOT = load_preset("xu_simaan_2010")
PSI = [1.0, 0.3, 0.9, -1.0, 1.2, 2.0]
TAU = [1.0, 2.0, 3.0, -1.0, 0.5, 0.2, 1.0, 1.0, 1.0]


def run_estimate(tmp_path: Path, lines: list[str], *extra: str) -> tuple[int, list[dict]]:
    src, dst = tmp_path / "in.jsonl", tmp_path / "out.jsonl"
    src.write_text("".join(line + "\n" for line in lines))
    code = cli_main(["estimate", "--input", str(src), "--output", str(dst), *extra])
    out = [json.loads(line) for line in dst.read_text().splitlines()] if dst.exists() else []
    return code, out


def test_estimate_adds_the_covariance_to_each_ok_line(tmp_path):
    straight = list(PSI)
    straight[2] = THETA_0
    lines = [json.dumps({"psi": PSI, "tau": TAU}), "not json", json.dumps({"psi": straight, "tau": TAU})]
    code, out = run_estimate(tmp_path, lines, "--joint-force-std", "0.05")
    assert code == 0 and len(out) == 3
    est, ref = estimate_with_covariance(ROBOT, PSI, TAU, joint_force_std=0.05)
    P = np.array(out[0]["covariance"])
    assert P.shape == (6, 6)
    # the command's batch path (LAPACK) and the one-sample path (the compiled LU, Y Y^T) round their own
    # ways: G agrees within 64 eps cond (test/models/test_cc_jit.py), so G S G^T within twice that
    bound = 128 * np.finfo(float).eps * float(est.cond) * np.abs(ref.covariance).max()
    assert np.abs(P - ref.covariance).max() <= bound
    assert out[1]["ok"] is False and "covariance" not in out[1]
    assert out[2]["ok"] and len(out[2]["covariance"]) == 6  # joint-force noise: defined at a straight pose too
    code, out = run_estimate(tmp_path, lines, "--joint-force-std", ",".join(["0.05"] * 9),
                             "--configuration-std", "1e-3")
    _, ref = estimate_with_covariance(ROBOT, PSI, TAU, joint_force_std=0.05, configuration_std=1e-3)
    np.testing.assert_allclose(np.array(out[0]["covariance"]), ref.covariance, rtol=1e-12, atol=0)
    assert out[2]["ok"] and "covariance" not in out[2] and "straight" in out[2]["covariance_error"]


def test_estimate_without_the_option_has_no_covariance(tmp_path):
    _, out = run_estimate(tmp_path, [json.dumps({"psi": PSI, "tau": TAU})])
    assert out[0]["ok"] and "covariance" not in out[0] and "covariance_error" not in out[0]


@pytest.mark.parametrize("extra, words", [
    (["--joint-force-std", "0.1,0.1"], ["--joint-force-std", "9 values", "got 2"]),
    (["--joint-force-std", "0.1", "--configuration-std", "1,2,3"], ["--configuration-std", "6 values"]),
    (["--joint-force-std", "-0.1"], ["--joint-force-std", ">= 0"]),
    (["--joint-force-std", "x"], ["--joint-force-std", "numbers"]),
    (["--configuration-std", "0.001"], ["--configuration-std needs --joint-force-std"]),
])
def test_estimate_rejects_bad_noise_options_naming_them(tmp_path, capsys, extra, words):
    code, out = run_estimate(tmp_path, [json.dumps({"psi": PSI, "tau": TAU})], *extra)
    assert code == 2 and not out
    err = capsys.readouterr().err
    for w in words:
        assert w in err


def test_process_writes_stddev_topic_csv_columns_and_summary(tmp_path):
    """Synthetic bag (constant-curvature scenario, load-cell noise 0.01 N) estimated by the same model:
    the reported covariance is checked for consistency with the noise, not the model's accuracy."""
    sigma = 0.01
    bag = tmp_path / "in"
    assert cli_main(["synth", "--scenario", "sweep", "--rate", "200", "--noise-std", str(sigma), "--seed", "5",
                     "--out", str(bag)]) == 0
    out = tmp_path / "est"
    assert cli_main(["process", str(bag), "--out", str(out), "--csv", "--joint-force-std", str(sigma)]) == 0
    result, source = read_bag(out), read_bag(bag)
    rows = list(csv.DictReader(out.with_name("est.csv").open()))
    assert "std_fx" in rows[0] and "cov_mz_mz" in rows[0] and "cov_fx_my" in rows[0]
    P = np.array([[float(r[f"cov_{a}_{b}"]) for a in ("fx", "fy", "fz", "mx", "my", "mz")
                   for b in ("fx", "fy", "fz", "mx", "my", "mz")] for r in rows]).reshape(-1, 6, 6)
    sd = np.array([[float(r[f"std_{c}"]) for c in ("fx", "fy", "fz", "mx", "my", "mz")] for r in rows])
    np.testing.assert_allclose(sd, np.sqrt(np.diagonal(P, axis1=1, axis2=2)), rtol=1e-8)
    W = np.array([[float(r[c]) for c in ("fx", "fy", "fz", "mx", "my", "mz")] for r in rows])
    truth = np.hstack([source.wrench_truth.force, source.wrench_truth.torque])
    value, dof = nees(W - truth, P, rcond=1e-7)  # CSV values carry 9 digits
    full = dof == 6
    assert full.mean() > 0.95 and abs(value[full].mean() - 6.0) < 4 * np.sqrt(12 / full.sum())
    summary = json.loads(out.with_name("est.summary.json").read_text())
    c = summary["covariance"]
    assert c["joint_force_std"] == sigma and c["samples_with_covariance"] == len(rows)
    assert c["samples_without_covariance"] == 0
    np.testing.assert_allclose(c["median_std"], np.median(sd, axis=0), rtol=1e-6)
    stddev = result["/wrench_stddev"]
    assert result.topics["/wrench_stddev"] == "geometry_msgs/msg/WrenchStamped"
    assert np.array_equal(stddev.stamp_ns, result.wrench.stamp_ns)
    np.testing.assert_allclose(np.hstack([stddev.force, stddev.torque]), sd, rtol=1e-8)
