"""Calibration of friction and actuation compliance from a recording with moves (research.rod_friction, issue 28).

The data are the rod's (sim.rod_trajectory, 128 RK4 steps; the estimator's rod 64), with friction, compliance
and encoder noise; the fit is not told their values."""
import dataclasses

import numpy as np
import pytest

from contwrench_ros.core.robot import load_preset, load_robot, save_robot
from contwrench_ros.research.rod_calibration import RodCalibrationError, summary, wrench_errors
from contwrench_ros.research.rod_friction import calibrate_from_recording, recording_errors, still_stretches
from contwrench_ros.sim.rod_lab import NO_EFFECTS, rod_lab_truth
from contwrench_ros.sim.rod_trajectory import rod_lab_trajectory

NOMINAL = load_preset().replace(segments=tuple(dataclasses.replace(s, kappa=1.0, theta_c=0.0)
                                               for s in load_preset().segments))
EFFECTS = dataclasses.replace(NO_EFFECTS, friction_coefficient=0.08, compliance=4e-5, compliance_spread=0.2,
                              encoder_std=5e-6)


@pytest.fixture(scope="module")
def lab():
    truth, cells, _ = rod_lab_truth(NOMINAL, EFFECTS, seed=3)
    cal = rod_lab_trajectory(truth, cells, effects=EFFECTS, poses=6, hold_time=0.08, move_time=0.05, seed=5)
    test = rod_lab_trajectory(truth, cells, effects=EFFECTS, poses=6, loaded=True, back_and_forth=False,
                              hold_time=0.08, move_time=0.05, seed=6)
    return truth, cal, test


def test_holds_are_found_from_the_path_history(lab):
    truth, cal, _ = lab
    runs = still_stretches(truth, cal.samples.q, cal.samples.tau)
    assert len(runs) == 18                              # 6 targets, back and forth: 3 holds each
    for r in runs:                                      # each run lies in one hold (and its move's last sample)
        assert len(set(cal.waypoint[r].tolist())) == 1 and cal.holding[r[1:]].all()


def test_calibration_recovers_mu_and_the_compliance(lab, tmp_path):
    truth, cal, test = lab
    fit = calibrate_from_recording(NOMINAL, cal.samples.q, cal.samples.tau)
    r = fit.result
    n = NOMINAL.n_segments
    mu, mu_sigma = r.values[8 * n], r.uncertainty[8 * n]
    assert r.fitted[8 * n] and mu_sigma > 0
    # the band is seen: mu within a few sigma plus what the stuck (direction 0) backbones bias it by
    assert abs(mu - truth.friction_coefficient) < 5 * mu_sigma + 0.01, (mu, mu_sigma)
    k, k_sigma = r.values[8 * n + 1:], r.uncertainty[8 * n + 1:]
    assert r.fitted[8 * n + 1:].all() and np.all(k_sigma > 0)
    assert np.all(np.abs(k - truth.actuation_compliance) < 5 * k_sigma + 0.1 * truth.actuation_compliance), (
        k, k_sigma)
    # the lines of segment 1 carry the largest forces: their compliance is seen to a few per cent
    assert np.all(np.abs(k[:3] / truth.actuation_compliance[:3] - 1.0) < 0.1)
    # the file loads as any description, with mu and the compliance
    path = tmp_path / "cal.yaml"
    save_robot(r.robot, path)
    back = load_robot(path)
    assert back.friction_coefficient == pytest.approx(mu) and np.allclose(back.actuation_compliance, k)
    # friction compensated with the true directions beats the same calibrated robot told sliding 0; the
    # directions from the q history are judged too (they are what a user has: docs/models.md, their cost)
    s = test.samples
    from_q = recording_errors(r.robot, s.q, s.tau, s.wrench)
    held = from_q["index"]
    assert held.size >= 30 and summary(from_q)["valid"] > 0.8
    true = summary(wrench_errors(r.robot, s.tau[held], s.wrench[held], q=s.q[held], sliding=test.sliding[held]))
    zero = summary(recording_errors(r.robot, s.q, s.tau, s.wrench, use_sliding=False))
    assert true["force_median"] < zero["force_median"] and true["moment_median"] < zero["moment_median"]


def test_a_recording_without_holds_is_refused(lab):
    _, cal, _ = lab
    moving = ~cal.holding
    with pytest.raises(RodCalibrationError, match="holds"):
        calibrate_from_recording(NOMINAL, cal.samples.q[moving][::3], cal.samples.tau[moving][::3])
