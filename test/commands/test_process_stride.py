"""``contwrench process --model cosserat --stride K`` (issue 25): the rod every K-th sample, the rest continued."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from contwrench_ros.cli import main as cli_main
from contwrench_ros.core.robot import load_preset
from contwrench_ros.models.cosserat import MODEL
from contwrench_ros.online.rod_stride import strided_rod_estimate

ROBOT = load_preset()


def _rod_stream(count: int):
    """A slow rod-made stream (64 steps): psi, tau and the wrench."""
    t = np.linspace(0.0, 1.0, count)
    tau = 3.0 * np.array([-1.0, 0.5, 0.5, -0.8, 0.3, 0.5, -0.5, 0.2, 0.3]) * (1 + 0.02 * t[:, None])
    wrench = np.array([0.3, -0.2, 0.4, 0.002, -0.003, 0.001]) * (1 + 0.1 * np.sin(3 * t[:, None]))
    sol = MODEL.forward(ROBOT.replace(model="cosserat"), tau, wrench, steps=64, stream=True)
    assert sol.converged.all()
    return sol.psi, tau, wrench


def test_a_strided_estimate_solves_every_kth_sample_and_continues_the_rest_close_to_full_solves():
    psi, tau, _ = _rod_stream(41)
    full = MODEL.estimate(ROBOT.replace(model="cosserat"), psi, tau, parallel=False)
    est, counts = strided_rod_estimate(ROBOT, psi, tau, 10)
    assert counts["rod_solves"] == 5 and counts["served"]["anchor"] == 5 and not counts["flagged"]
    assert est.valid.all() and est.wrench.shape == (41, 6)
    anchors = np.arange(0, 41, 10)
    # anchors: the same solve warm-started from another sample, to the solver's tolerance
    assert np.abs(est.wrench[anchors] - full.wrench[anchors]).max() <= 1e-6
    force = np.linalg.norm((est.wrench - full.wrench)[:, :3], axis=1)
    # the first interval holds W_rod(x0) (no curvature known yet), later ones the first-order answer
    assert force[11:].max() <= 5e-3 and np.median(force[11:]) <= 1e-3
    one, counts_one = strided_rod_estimate(ROBOT, psi, tau, 1)
    assert counts_one["rod_solves"] == 41 and np.abs(one.wrench - full.wrench).max() <= 1e-6


def test_a_failed_first_anchor_leaves_its_samples_without_an_estimate_and_says_why():
    psi, tau, _ = _rod_stream(12)
    psi = psi.copy()
    psi[0] = np.nan
    est, counts = strided_rod_estimate(ROBOT, psi, tau, 5)
    assert not est.valid[:5].any() and est.valid[5:].all()
    assert "not finite" in est.reason[0] and "stride" in est.reason[1]
    assert np.isfinite(est.wrench).all() and not est.wrench[:5].any()


def test_process_with_stride_writes_every_sample_and_counts_the_rod_solves(tmp_path: Path, capsys):
    bag = tmp_path / "sweep"
    assert cli_main(["synth", "--scenario", "sweep", "--model", "cosserat", "--rate", "20", "--duration", "2",
                     "--out", str(bag)]) == 0
    out = tmp_path / "strided"
    assert cli_main(["process", str(bag), "--model", "cosserat", "--stride", "4", "--out", str(out)]) == 0
    summary = json.loads(out.with_name(out.name + ".summary.json").read_text())
    assert summary["stride"]["K"] == 4 and summary["stride"]["rod_solves"] == -(-summary["inputs_read"] // 4)
    assert summary["balanced"] and "force_p99" in summary["error"]
    assert "stride 4" in capsys.readouterr().out
    # refused with a one-line error: another model, a bad K
    assert cli_main(["process", str(bag), "--stride", "4", "--out", str(tmp_path / "cc")]) == 2
    assert "--stride" in capsys.readouterr().err
    assert cli_main(["process", str(bag), "--model", "cosserat", "--stride", "0", "--out", str(tmp_path / "z")]) == 2
