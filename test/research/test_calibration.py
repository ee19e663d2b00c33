"""Calibration (Section IV as a fit): recover known parameters, flag unidentifiable ones."""
import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from contwrench_ros.research.calibration import apply_parameters, calibrate, nominal_parameters
from contwrench_ros.estimation.estimator import performance_index
from contwrench_ros.core.robot import load_preset, load_robot, save_robot
from contwrench_ros.models.constant_curvature.statics import joint_forces_for_wrench

SIGMA = 0.005
ALL = ("kappa", "theta_c", "stiffness_scale", "bias")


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
    res = calibrate(nominal, psi, tau, W, sigma=SIGMA, fit=ALL)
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
    res = calibrate(nominal, psi, tau, None, sigma=SIGMA, fit=ALL)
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
                                str(tmp_path / "cal.yaml"), "--sigma", str(SIGMA),
                                "--fit", ",".join(ALL)],
                         check=True, capture_output=True, text=True).stdout
    assert "500 joint-force samples read = 500 paired + 0 rejected" in out
    assert "not identifiable: the bias common" in out
    cal = load_robot(tmp_path / "cal.yaml")
    assert np.allclose(cal.kappas, [1.076, 1.075, 1.132], atol=2e-3)
    assert cal.ei_primary[0] == pytest.approx(1.1 * nominal.ei_primary[0], rel=2e-3)


def test_calibration_scenario_holds_near_singular_poses_and_known_wrenches():
    from contwrench_ros.research.calibration import calibration_scenario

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
    p = subprocess.run(cmd + [str(tmp_path), "--out", str(tmp_path / "r.yaml"), "--scale-prior", "-1"],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "--scale-prior" in p.stderr


def _lab(seed, poses=150, samples=3):
    from contwrench_ros.sim.lab_recordings import lab_calibration_recording, lab_truth

    nominal = _nominal()
    truth, bias = lab_truth(nominal, seed)  # the data come from this robot, not from the one fitted
    cal = lab_calibration_recording(truth, bias, poses=poses, samples_per_pose=samples, seed=seed)
    val = lab_calibration_recording(truth, bias, poses=80, samples_per_pose=1, loaded=True, seed=seed + 100)
    return nominal, truth, bias, cal, val


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lab_unloaded_recording_with_per_pose_preload(seed):
    """Target of issue 16: held-out loaded force error median <= 25 mN and >= 10x better than nominal.

    Data: lab_truth robot (kappa 1.03-1.15, theta_c 0.05-0.25 rad, biases ~30 mN), per-pose preload
    +-1 N per segment, 3 mN noise, 400 poses x 10 samples; fitted from kappa = 1, theta_c = 0.
    """
    from contwrench_ros.research.calibration import validation_errors

    nominal, truth, bias, cal, val = _lab(seed, poses=400, samples=10)
    common = cal.tau_true.reshape(-1, 3, 3).mean(axis=2)            # per sample and segment
    assert np.ptp(common, axis=0).min() > 1.0                         # the preload changes from pose to pose
    res = calibrate(nominal, cal.psi, cal.tau, None)  # sigma estimated, stiffness scale fixed
    assert res.poses == 400 and res.noise_within_poses == pytest.approx(0.003, rel=0.05)
    assert res.rms_after == pytest.approx(1.0, abs=0.1)
    z = (res.values[3:6] - truth.theta_cs) / res.uncertainty[3:6]
    assert np.all(np.abs(z) < 4)                                     # theta_c unbiased
    assert np.abs(res.values[:3] - truth.kappas).max() < 2e-3
    nominal_err = np.nanmedian(validation_errors(nominal, val.psi, val.tau, val.wrench)["force"])
    fitted_err = np.nanmedian(validation_errors(res.robot, val.psi, val.tau, val.wrench)["force"])
    assert fitted_err <= 0.025 and fitted_err < nominal_err / 10


def test_fit_reaches_the_likelihood_minimum_and_theta_c_is_seen():
    """The weights follow the trial parameters (Cholesky of sigma^2 J_nq^T J_nq at each trial)."""
    from contwrench_ros.research.calibration import _whitened_terms

    nominal, truth, bias, cal, _ = _lab(0, poses=100)
    res = calibrate(nominal, cal.psi, cal.tau, None, sigma=0.003)
    x_true = nominal_parameters(truth.replace(load_cell_offsets=bias))
    zero = np.zeros((len(cal.psi), 6))

    def cost(x):
        r, L = _whitened_terms(apply_parameters(nominal, x), cal.psi, cal.tau, zero, 0.003, None)
        return float(np.sum(np.einsum("nij,nj->ni", L, r) ** 2))

    assert cost(res.values) <= cost(x_true) + 1e-6  # no worse than the truth: the minimum was found
    shifted = x_true.copy()
    shifted[3:6] += 0.05
    assert cost(shifted) > cost(x_true) + 25        # the data do see theta_c, with the biases known


def test_scale_prior_and_bad_priors():
    nominal, truth, bias, cal, _ = _lab(2, poses=60)
    res = calibrate(nominal, cal.psi, cal.tau, None, priors={"stiffness_scale": 0.05})
    assert res.priors == {"stiffness_scale": 0.05}
    assert abs(res.values[6] - 1.0) < 3 * 0.05       # held near the nominal by the prior
    assert not res.identifiable[6]                   # zero-wrench data alone cannot fix it: reported
    assert 0 < res.uncertainty[6] <= 0.05 * 1.1      # the posterior std, bounded by the prior
    with pytest.raises(ValueError, match="priors"):
        calibrate(nominal, cal.psi, cal.tau, None, priors={"stiffness": 0.05})


def test_calibrate_command_validate_on_lab_bags(tmp_path):
    from contwrench_ros.io.bags import write_bag
    from contwrench_ros.commands.synth import scenario_series

    nominal, truth, bias, cal, val = _lab(3, poses=300, samples=5)
    save_robot(nominal, tmp_path / "nominal.yaml")
    write_bag(str(tmp_path / "unloaded"), scenario_series(cal, truth, 1_000_000_000))
    write_bag(str(tmp_path / "loaded"), scenario_series(val, truth, 1_000_000_000))
    out = subprocess.run([sys.executable, "-m", "contwrench_ros", "calibrate", str(tmp_path / "unloaded"),
                          "--wrench", "zero", "--robot", str(tmp_path / "nominal.yaml"), "--out",
                          str(tmp_path / "cal.yaml"), "--validate", str(tmp_path / "loaded")],
                         check=True, capture_output=True, text=True).stdout
    assert "assumed: 300 static poses" in out and "scatter within poses" in out
    assert "stiffness_scale fixed" in out and "identifiability: relative singular values" in out
    lines = {k: line for line in out.splitlines() for k in ("nominal", "fitted") if f"validation {k}" in line}
    med = {k: float(v.split("median ")[1].split(" mN")[0]) for k, v in lines.items()}
    assert med["fitted"] < med["nominal"] / 10


def test_lab_recordings_command_writes_a_calibration_set(tmp_path):
    out = subprocess.run([sys.executable, "-m", "contwrench_ros.sim.lab_recordings", "calibration", "--out",
                          str(tmp_path), "--poses", "40", "--samples-per-pose", "3", "--loaded-poses", "20"],
                         check=True, capture_output=True, text=True).stdout
    assert "unloaded (120 samples, 40 poses)" in out
    nominal, truth = load_robot(tmp_path / "nominal.yaml"), load_robot(tmp_path / "truth.yaml")
    assert np.all(nominal.kappas == 1.0) and np.all(nominal.theta_cs == 0.0)
    assert np.all((truth.kappas >= 1.03) & (truth.kappas <= 1.15))
    assert np.all((truth.theta_cs >= 0.05) & (truth.theta_cs <= 0.25)) and truth.has_load_cell_offsets
    assert (tmp_path / "unloaded" / "metadata.yaml").exists() and (tmp_path / "loaded" / "metadata.yaml").exists()


def test_a_fit_that_would_leave_the_accepted_range_stops_with_a_reason():
    # joint forces 10x what the robot needs: kappa would have to fall to about 0.1 (the bound is 0.2)
    nominal = _nominal()
    psi, tau, W = _data(nominal, np.random.default_rng(3), count=60, loaded=False)
    with pytest.raises(ValueError, match="leaves the range the robot description accepts: kappa_1"):
        calibrate(nominal, psi, 10.0 * tau, W, sigma=SIGMA, fit=("kappa", "theta_c"))
