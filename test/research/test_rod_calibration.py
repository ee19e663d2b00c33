"""Rod calibration on lab-like recordings (contwrench_ros.research.rod_calibration, issue 27).

Data: the Cosserat rod at twice the estimator's RK4 steps with secret
per-segment modulus factors, the truth's Poisson ratio 0.33 (torsion), load-cell
bias and gain, encoder and load-cell noise (sim/rod_lab.py).  The fit sees an
unloaded sweep; the estimate is judged on held-out loaded poses from q.
"""
import dataclasses

import numpy as np
import pytest

from contwrench_ros.core.robot import load_preset, robot_from_dict, robot_to_dict
from contwrench_ros.models.cosserat import section_table
from contwrench_ros.research.rod_calibration import (RodCalibrationError, calibrate_rod, summary,
                                                     wrench_errors)
from contwrench_ros.sim.rod_lab import RodLabEffects, hold_means, rod_lab_recording, rod_lab_truth

NOMINAL = load_preset().replace(segments=tuple(dataclasses.replace(s, kappa=1.0, theta_c=0.0)
                                               for s in load_preset().segments))


@pytest.fixture(scope="module")
def lab():
    effects = dataclasses.replace(RodLabEffects(), tracker_std=0.0)
    truth, cells, factor = rod_lab_truth(NOMINAL, effects, seed=1)
    sweep = hold_means(rod_lab_recording(truth, cells, poses=50, samples_per_pose=5, effects=effects, seed=5), 5)
    held = rod_lab_recording(truth, cells, poses=14, samples_per_pose=1, loaded=True, effects=effects, seed=7)
    result = calibrate_rod(NOMINAL, sweep.q, sweep.tau, q_sigma=5e-6 / np.sqrt(5))
    return truth, cells, result, held


def test_fit_recovers_the_sections_and_gains_and_writes_a_description_that_loads(lab):
    truth, cells, result, _ = lab
    ratio = section_table(truth)[:, 0] / section_table(NOMINAL)[:, 0]
    common = np.exp(np.mean(np.log(cells.gain)))      # the unloaded sweep cannot see this common factor
    fitted = result.values[:3]
    assert np.all(np.abs(fitted - ratio / common) < 0.01)
    assert np.all(np.abs(result.values[15:24] - cells.gain / common) < 0.005)
    assert result.rms_after < 0.3 * result.rms_before
    assert np.all(result.uncertainty[result.fitted] > 0)
    assert any("geometric mean" in note for note in result.notes)
    again = robot_from_dict(robot_to_dict(result.robot))
    assert again.model == "cosserat" and all(s.rod is not None for s in again.segments)
    assert np.array_equal(again.load_cell_gains, result.robot.load_cell_gains)


def test_calibrated_rod_from_q_is_accurate_on_held_out_loaded_poses(lab):
    truth, cells, result, held = lab
    nominal = summary(wrench_errors(NOMINAL, held.tau, held.wrench, q=held.q))
    fitted = summary(wrench_errors(result.robot, held.tau, held.wrench, q=held.q))
    assert fitted["valid"] >= 0.85
    assert fitted["force_median"] < 0.030 and fitted["moment_median"] < 0.6e-3
    assert fitted["force_median"] < 0.5 * nominal["force_median"]


def test_a_fit_on_a_bound_stops_with_a_reason():
    truth, cells, _ = rod_lab_truth(NOMINAL, dataclasses.replace(RodLabEffects(), modulus_spread=0.0), seed=2)
    sweep = rod_lab_recording(truth, cells, poses=12, samples_per_pose=1, seed=3)
    with pytest.raises(RodCalibrationError, match="leaves the accepted range"):
        calibrate_rod(NOMINAL, sweep.q, sweep.tau * 3.0, max_nfev=8)   # joint forces 3x what the rod holds


def test_error_percentiles_names_the_median_p90_p99_of_force_and_moment():
    from contwrench_ros.research.rod_calibration import error_percentiles

    row = error_percentiles(np.arange(101.0), np.arange(101.0) * 1e-3)
    assert (row["force_median"], row["force_p90"], row["force_p99"]) == (50.0, 90.0, 99.0)
    assert abs(row["moment_p90"] - 0.09) < 1e-15
    empty = error_percentiles(np.zeros(0), np.zeros(0))
    assert all(np.isnan(v) for v in empty.values()) and len(empty) == 6
