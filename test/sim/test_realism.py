"""The simulator's realism block (contwrench_ros.sim.realism, issue 28) and its synth options."""
import dataclasses

import numpy as np
import pytest

from contwrench_ros.cli import main as cli_main
from contwrench_ros.core.robot import load_preset
from contwrench_ros.io.bags import read_bag
from contwrench_ros.models.cosserat.outputs import psi_from_rotations
from contwrench_ros.sim.realism import Realism, psi_rotations, realistic_scenario
from contwrench_ros.sim.scenarios import ScenarioError, build_scenario

ROBOT = load_preset()
OPTIONS = {"rate": 100.0, "duration": 1.0, "seed": 2}


def test_off_by_default_and_the_same_numbers_as_the_plain_scenario():
    assert not Realism().active and str(Realism()) == "off (seed 0)"
    plain = build_scenario("sweep", ROBOT, **OPTIONS)
    same = realistic_scenario("sweep", ROBOT, Realism(), **OPTIONS)
    for key in ("tau", "q", "psi", "wrench", "tau_true"):
        assert np.array_equal(getattr(plain, key), getattr(same, key))


def test_load_cells_encoders_compliance_and_moduli():
    realism = Realism(actuation_compliance=4e-5, modulus_factors=(1.1, 0.9, 1.0), load_cell_bias_std=0.03,
                      load_cell_gain_std=0.01, seed=5)
    bias, gain = realism.load_cells(ROBOT.n_joints)
    assert np.all(bias != 0) and np.all(np.abs(gain - 1) < 0.05) and np.all(gain != 1)
    plant = realism.plant(ROBOT)
    # segment 1's backbones are 10 % stiffer, segment 2's 10 % softer
    assert plant.segments[0].primary.bending_stiffness == pytest.approx(1.1 * ROBOT.segments[0].primary.bending_stiffness)
    assert plant.segments[1].secondary.bending_stiffness == pytest.approx(0.9 * ROBOT.segments[1].secondary.bending_stiffness)
    made = build_scenario("sweep", plant, **OPTIONS)
    real = realistic_scenario("sweep", ROBOT, realism, **OPTIONS)
    # the data differ from the nominal robot's (other moduli), and the instruments are as documented
    nominal = build_scenario("sweep", ROBOT, **OPTIONS)
    assert np.abs(made.tau_true - nominal.tau_true).max() > 1e-3
    scale = np.abs(made.tau_true).max()
    assert np.abs(real.tau - (made.tau / gain + bias)).max() <= 1e-12 * scale
    assert np.abs(real.q - (made.q + 4e-5 * made.tau_true)).max() <= 1e-15 + 1e-12 * np.abs(real.q).max()
    noisy = realistic_scenario("sweep", ROBOT, Realism(encoder_noise=5e-6, load_cell_noise=0.003, seed=1), **OPTIONS)
    assert 4e-6 < (noisy.q - nominal.q).std() < 6e-6
    assert 2.5e-3 < (noisy.tau - nominal.tau).std() < 3.5e-3


def test_tracker_noise_rotates_the_end_disks():
    psi = build_scenario("sweep", ROBOT, **OPTIONS).psi
    back = psi_from_rotations(psi_rotations(psi))
    assert np.abs(back - psi).max() < 1e-9
    noisy = realistic_scenario("sweep", ROBOT, Realism(tracker_noise=np.radians(0.3), seed=3), **OPTIONS)
    d = noisy.psi[:, 0::2] - psi[:, 0::2]
    assert 1e-3 < d.std() < 2e-2


def test_bad_settings_are_named():
    with pytest.raises(ValueError, match="realism.encoder_noise"):
        Realism(encoder_noise=-1.0)
    with pytest.raises(ValueError, match="realism.modulus_factors"):
        Realism(modulus_factors=(1.0, 0.0))
    with pytest.raises(ScenarioError, match="friction_coefficient.*cosserat"):
        realistic_scenario("sweep", ROBOT, Realism(friction_coefficient=0.08), **OPTIONS)
    with pytest.raises(ScenarioError, match="modulus_factors: expected 1 or 3"):
        realistic_scenario("sweep", ROBOT, Realism(modulus_factors=(1.0, 1.1)), **OPTIONS)


def test_synth_writes_the_realism_blocks_numbers(tmp_path, capsys):
    out = tmp_path / "real"
    args = ["--rate", "100", "--duration", "1", "--seed", "2", "--load-cell-bias-std", "0.03",
            "--actuation-compliance", "4e-5", "--encoder-noise", "5e-6", "--realism-seed", "4"]
    assert cli_main(["synth", "--scenario", "sweep", "--out", str(out), *args]) == 0
    assert "realism" in capsys.readouterr().out
    want = realistic_scenario("sweep", ROBOT, Realism(actuation_compliance=4e-5, load_cell_bias_std=0.03,
                                                      encoder_noise=5e-6, seed=4), **OPTIONS)
    jf = read_bag(out).joint_forces
    assert np.array_equal(jf.effort, want.tau) and np.array_equal(jf.position, want.q)
    assert cli_main(["synth", "--scenario", "sweep", "--out", str(tmp_path / "x"), "--tracker-noise", "-1"]) == 2
    assert "--tracker-noise: must be" in capsys.readouterr().err
    assert cli_main(["synth", "--scenario", "sweep", "--out", str(tmp_path / "y"),
                     "--friction-coefficient", "0.08"]) == 2
    assert "cosserat" in capsys.readouterr().err
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_friction_in_the_rods_scenario_changes_the_paths_not_the_forces():
    rod = ROBOT.replace(model="cosserat")
    options = {"rate": 100.0, "duration": 0.6, "seed": 2, "solve_rate": 20.0}
    plain = realistic_scenario("sweep", rod, Realism(), **options)
    rough = realistic_scenario("sweep", rod, Realism(friction_coefficient=0.08), **options)
    assert np.array_equal(plain.tau_true, rough.tau_true)      # the same actuation forces drive both
    moved = np.abs(np.diff(plain.q, axis=0)).max() > 1e-5
    assert moved and np.abs(rough.q - plain.q).max() > 1e-6    # friction changes what the paths do
