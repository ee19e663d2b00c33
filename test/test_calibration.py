"""Calibration (Section IV as a fit): recover known parameters, flag unidentifiable ones."""
import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from contwrench_ros.calibration import apply_parameters, calibrate, nominal_parameters
from contwrench_ros.estimation import performance_index
from contwrench_ros.robot import load_preset, load_robot, save_robot
from contwrench_ros.statics import joint_forces_for_wrench

SIGMA = 0.005


def _nominal():
    r = load_preset()
    return r.replace(segments=tuple(dataclasses.replace(s, kappa=1.0, theta_c=0.0) for s in r.segments))


def _truth_parameters(nominal):
    x = nominal_parameters(nominal).copy()
    x[:3] = [1.076, 1.075, 1.132]
    x[3:6] = np.radians([7.2, 7.3, 12.7])
    x[6] = 1.1
    x[7:] = [0.02, -0.01, 0.015, 0.005, -0.02, 0.01]
    return x


def _data(truth, rng, count=300, loaded=True):
    psi = np.empty((count, 6))
    psi[:, 0::2] = np.pi / 2 - rng.uniform(0.2, 1.2, (count, 3))
    psi[:, 1::2] = rng.uniform(-np.pi, np.pi, (count, 3))
    W = np.concatenate([rng.normal(0, 0.2, (count, 3)), rng.normal(0, 0.005, (count, 3))], 1)
    W = W if loaded else np.zeros_like(W)
    tau = joint_forces_for_wrench(truth, psi, W, preload=0.5) + truth.load_cell_offsets
    return psi, tau + rng.normal(0, SIGMA, tau.shape), W


def test_recovers_known_parameters_with_near_singular_poses():
    nominal = _nominal()
    x_true = _truth_parameters(nominal)
    truth = apply_parameters(nominal, x_true)
    psi, tau, W = _data(truth, np.random.default_rng(0))
    assert performance_index(truth, psi).max() > 10  # the data holds near-singular poses
    res = calibrate(nominal, psi, tau, W, sigma=SIGMA)
    assert res.success and res.identifiable.all() and not res.weak_directions
    z = (res.values - x_true) / res.uncertainty
    assert np.all(np.abs(z) < 4.5)
    assert np.abs(res.values[:3] - x_true[:3]).max() < 1e-3       # kappa
    assert np.abs(res.values[3:6] - x_true[3:6]).max() < 2e-3     # theta_c [rad]
    assert abs(res.values[6] - 1.1) < 1e-3                        # stiffness scale
    assert np.abs(res.values[7:] - x_true[7:]).max() < 2e-3       # differential bias [N]
    assert res.rms_after == pytest.approx(1.0, abs=0.1)           # residuals at the noise level
    # near-singular poses are weighed by their noise model: no larger whitened residual there
    chi = performance_index(res.robot, psi)
    assert (chi > 5).sum() >= 10
    assert np.median(res.whitened_after[chi > 5]) < 1.5 * np.median(res.whitened_after[chi < 1])


def test_zero_wrench_data_cannot_separate_kappa_and_stiffness_scale():
    nominal = _nominal()
    truth = apply_parameters(nominal, _truth_parameters(nominal))
    psi, tau, _ = _data(truth, np.random.default_rng(1), loaded=False)
    res = calibrate(nominal, psi, tau, None, sigma=SIGMA)
    flagged = {name for d in res.weak_directions for name, _ in d["parameters"]}
    assert "stiffness_scale" in flagged and not res.identifiable[6]


def test_common_mode_bias_is_kept_from_the_input_robot():
    nominal = _nominal().replace(load_cell_offsets=np.full(9, 0.3))
    truth = apply_parameters(nominal, _truth_parameters(nominal))
    psi, tau, W = _data(truth, np.random.default_rng(2), count=150)
    res = calibrate(nominal, psi, tau, W, sigma=SIGMA)
    common = res.robot.load_cell_offsets.reshape(3, 3).mean(axis=1)
    assert np.allclose(common, 0.3)


def test_calibrate_command_on_a_synth_bag(tmp_path):
    nominal = _nominal()
    save_robot(nominal, tmp_path / "nominal.yaml")
    save_robot(apply_parameters(nominal, _truth_parameters(nominal)), tmp_path / "truth.yaml")
    bag = tmp_path / "bag"
    cmd = [sys.executable, "-m", "contwrench_ros"]
    subprocess.run(cmd + ["synth", "--scenario", "sweep", "--robot", str(tmp_path / "truth.yaml"), "--out",
                          str(bag), "--rate", "50", "--noise-std", str(SIGMA)], check=True, capture_output=True)
    out = subprocess.run(cmd + ["calibrate", str(bag), "--robot", str(tmp_path / "nominal.yaml"), "--out",
                                str(tmp_path / "cal.yaml"), "--sigma", str(SIGMA)],
                         check=True, capture_output=True, text=True).stdout
    assert "500 joint-force samples read = 500 paired + 0 rejected" in out
    assert "not identifiable: the bias common" in out
    cal = load_robot(tmp_path / "cal.yaml")
    assert np.allclose(cal.kappas, [1.076, 1.075, 1.132], atol=2e-3)
    assert cal.ei_primary[0] == pytest.approx(1.1 * nominal.ei_primary[0], rel=2e-3)


def test_calibration_scenario_holds_near_singular_poses_and_known_wrenches():
    from contwrench_ros.calibration import calibration_scenario

    robot = load_preset()
    sc = calibration_scenario(robot, rate=100.0, seed=4)
    assert len(sc) == 500 and np.abs(sc.wrench).max() > 0
    assert performance_index(robot, sc.psi).max() > 10
    res = calibrate(robot, sc.psi, sc.tau, sc.wrench, sigma=SIGMA)  # ideal load cells, true robot
    assert np.allclose(res.values, res.initial, atol=1e-6)


def test_calibrate_command_errors(tmp_path):
    cmd = [sys.executable, "-m", "contwrench_ros", "calibrate"]
    p = subprocess.run(cmd + [str(tmp_path / "missing"), "--out", str(tmp_path / "r.yaml")],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "missing" in p.stderr
    p = subprocess.run(cmd + [str(tmp_path), "--out", str(tmp_path / "r.yaml"), "--sigma", "0"],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "--sigma" in p.stderr
