"""Lab-like recordings made by the Cosserat rod (contwrench_ros.sim.rod_lab, issue 27)."""
import dataclasses

import numpy as np
import pytest

from contwrench_ros.core.robot import load_preset
from contwrench_ros.models.cosserat import MODEL, section_table
from contwrench_ros.sim.rod_lab import (HOLD_TOL, NO_EFFECTS, RodLabEffects, hold_means, rod_lab_recording,
                                        rod_lab_truth)

NOMINAL = load_preset().replace(segments=tuple(dataclasses.replace(s, kappa=1.0, theta_c=0.0)
                                               for s in load_preset().segments))


def test_truth_sections_carry_the_secret_modulus_factors_and_poisson_ratio():
    truth, cells, factor = rod_lab_truth(NOMINAL, RodLabEffects(), seed=3)
    nominal, lab = section_table(NOMINAL), section_table(truth)
    # the distal segment's rod is only its own backbones: its EI scales by its own factor
    assert abs(lab[-1, 0] / nominal[-1, 0] - factor[-1]) < 1e-12
    # torsion: GJ = EI / (1 + nu) per backbone, with the truth's nu (0.33), not the description's (0.3)
    assert np.allclose(lab[:, 1], lab[:, 0] / 1.33, rtol=1e-12)
    assert np.all(np.abs(factor - 1.0) <= 0.06) and np.any(factor != 1.0)
    assert np.all(np.abs(cells.gain - 1.0) < 0.05) and np.all(np.abs(cells.bias) < 0.2)
    assert truth.model == "cosserat" and all(s.rod is not None for s in truth.segments)


def test_loaded_poses_hold_the_joints_and_the_cells_read_gain_and_bias():
    effects = dataclasses.replace(NO_EFFECTS, bias_std=0.03, gain_std=0.01)
    truth, cells, _ = rod_lab_truth(NOMINAL, effects, seed=1)
    rec = rod_lab_recording(truth, cells, poses=3, samples_per_pose=2, loaded=True, effects=effects, seed=4)
    assert len(rec) == 6
    force = np.linalg.norm(rec.wrench[:, :3], axis=1)
    assert np.all((force >= 0.05) & (force <= 0.45)) and np.all(np.linalg.norm(rec.wrench[:, 3:], axis=1) <= 3e-3)
    # the cells: tau_measured = tau / gain + bias (no noise here)
    assert np.allclose(rec.tau, rec.tau_true / cells.gain + cells.bias, rtol=0, atol=1e-12)
    steps = effects.truth_steps
    loaded = MODEL.forward(truth, rec.tau_true, rec.wrench, steps=steps)
    unloaded_at_loaded_tau = MODEL.forward(truth, rec.tau_true, steps=steps)
    assert np.abs(loaded.q - rec.q).max() < 1e-8
    # held joints: the load changed tau, not q; the same tau without the load gives other joint values
    assert np.abs(unloaded_at_loaded_tau.q - rec.q).max() > 1e-5
    assert HOLD_TOL < 1e-8


def test_noise_effects_and_hold_means():
    truth, cells, _ = rod_lab_truth(NOMINAL, RodLabEffects(), seed=2)
    rec = rod_lab_recording(truth, cells, poses=4, samples_per_pose=5, effects=RodLabEffects(), seed=9)
    clean = rod_lab_recording(truth, cells, poses=4, samples_per_pose=5, effects=NO_EFFECTS, seed=9)
    dq = rec.q - clean.q
    assert 2e-6 < dq.std() < 10e-6           # 5 um encoder noise
    dpsi = rec.psi[:, 0::2] - clean.psi[:, 0::2]
    assert 1e-3 < dpsi.std() < 2e-2          # 0.3 deg on each end disk, on the bending angles
    means = hold_means(rec, 5)
    assert len(means) == 4
    assert np.allclose(means.q, rec.q.reshape(4, 5, -1).mean(axis=1))
    with pytest.raises(ValueError, match="samples_per_pose"):
        hold_means(rec, 3)
    with pytest.raises(ValueError, match="effect"):
        RodLabEffects().only("backlash")
    assert RodLabEffects().only("bias").gain_std == 0.0 and RodLabEffects().only("bias").bias_std == 0.03
