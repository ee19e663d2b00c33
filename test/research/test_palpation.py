"""Experiment II: phantom, palpation scenario, and the stiffness map recovered from a bag."""
import subprocess
import sys

import numpy as np
import pytest

from contwrench_ros.research.palpation import Phantom, locate_nodule, palpation_scenario, stiffness_map
from contwrench_ros.core.robot import load_preset
from contwrench_ros.sim.scenarios import PAPER_RESOLUTION, LoadCellModel


def test_phantom_geometry_and_stiffness():
    ph = Phantom()
    n = ph.inward_normal(0.01, 0.0)
    assert n[2] > 0 and n[0] < 0 and np.linalg.norm(n) == pytest.approx(1.0)  # tilts toward the dome centre
    nx, ny = ph.nodule_position
    assert ph.stiffness(nx, ny) == pytest.approx(ph.hard_stiffness)
    assert ph.stiffness(-0.02, 0.015) == pytest.approx(ph.soft_stiffness, rel=1e-6)
    P = np.array([0.01, 0.0, ph.surface_z(0.01, 0.0)]) + 0.5e-3 * n
    assert ph.penetration(P) == pytest.approx(0.5e-3, rel=1e-3)
    assert ph.penetration(P - 1e-3 * n) == 0.0


@pytest.fixture(scope="module")
def scan():
    return palpation_scenario(load_preset(), rate=200.0, seed=1,
                              load_cell=LoadCellModel(noise_std=0.005, resolution=PAPER_RESOLUTION))


def test_truth_force_is_stiffness_times_depth_at_holds(scan):
    f = np.linalg.norm(scan.wrench[:, :3], axis=1)
    assert f.max() <= Phantom().hard_stiffness * 0.5e-3 * 1.01
    assert np.isfinite(scan.tau).all()


def test_stiffness_map_finds_the_nodule_and_the_soft_tissue(scan):
    ph = Phantom()
    m = stiffness_map(load_preset(), scan.psi, scan.tau, 0.5e-3)
    assert m.stiffness.size == 99  # one per scan point
    where = locate_nodule(m.position, m.stiffness)
    assert np.linalg.norm(where - ph.nodule_position) < 2e-3
    soft = m.stiffness[np.linalg.norm(m.position[:, :2] - ph.nodule_position, axis=1) > 0.012]
    assert np.median(soft) == pytest.approx(ph.soft_stiffness, rel=0.03)
    assert np.all(np.abs(soft - ph.soft_stiffness) < 0.1 * ph.soft_stiffness)


def test_wrong_depth_scales_the_stiffness(scan):
    a = stiffness_map(load_preset(), scan.psi, scan.tau, 0.5e-3)
    b = stiffness_map(load_preset(), scan.psi, scan.tau, 1.0e-3, hold_fraction=0.05)  # same samples
    assert b.stiffness.size == a.stiffness.size
    assert np.allclose(b.stiffness, 0.5 * a.stiffness, rtol=1e-12)


def test_palpation_command_from_a_synth_bag(tmp_path):
    bag = tmp_path / "bag"
    env_cmd = [sys.executable, "-m", "contwrench_ros"]
    subprocess.run(env_cmd + ["synth", "--scenario", "palpation", "--out", str(bag), "--rate", "200",
                              "--noise-std", "0.005", "--seed", "1"], check=True, capture_output=True)
    out = subprocess.run(env_cmd + ["palpation", str(bag), "--depth", "0.0005", "--out", str(tmp_path / "o")],
                         check=True, capture_output=True, text=True).stdout
    assert "read = 3960 used + 0 rejected" in out
    data = np.genfromtxt(tmp_path / "o" / "stiffness.csv", delimiter=",", names=True)
    assert data.dtype.names == ("x", "y", "z", "stiffness") and data.size == 99
    i = np.argmax(data["stiffness"])
    assert np.hypot(data["x"][i] - 0.012, data["y"][i] + 0.008) < 4e-3
    assert (tmp_path / "o" / "stiffness.png").stat().st_size > 1000


def test_palpation_command_rejects_bad_depth(tmp_path):
    p = subprocess.run([sys.executable, "-m", "contwrench_ros", "palpation", str(tmp_path), "--depth", "-1",
                        "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert p.returncode == 2 and "--depth" in p.stderr
    for flag, value in (("--radius", "0"), ("--max-chi", "nan"), ("--min-samples", "0")):
        p = subprocess.run([sys.executable, "-m", "contwrench_ros", "palpation", str(tmp_path), flag, value,
                            "--out", str(tmp_path / "o")], capture_output=True, text=True)
        assert p.returncode == 2 and flag in p.stderr


def test_sample_bag_gives_the_documented_map(tmp_path):
    from pathlib import Path

    from contwrench_ros.commands.palpation import load_bag_samples

    bag = Path(__file__).resolve().parents[2] / "bags" / "palpation"
    assert sum(p.stat().st_size for p in bag.iterdir()) < 5 * 2**20
    samples = load_bag_samples(str(bag), load_preset())
    assert samples.psi.shape == (3960, 6) and not samples.rejected.total()
    m = stiffness_map(load_preset(), samples.psi, samples.tau, 0.5e-3)
    assert m.stiffness.size == 99
    assert np.linalg.norm(locate_nodule(m.position, m.stiffness) - Phantom().nodule_position) < 1e-3
    assert np.median(m.stiffness) == pytest.approx(300.0, rel=0.01)


@pytest.fixture(scope="module")
def lab_forms():
    """The three forms of a lab recording of the default phantom, made by the Table II robot.

    The stiffness map is judged against the phantom's own stiffness, which the estimator never sees.
    """
    from contwrench_ros.sim.lab_recordings import lab_palpation_recording

    robot, ph = load_preset(), Phantom()
    return {"approach": lab_palpation_recording(robot, ph, "approach", seed=3),
            "pressed": lab_palpation_recording(robot, ph, "pressed", samples_per_point=2, seed=4),
            "sliding": lab_palpation_recording(robot, ph, "sliding", step=1.5e-3, seed=5)}


@pytest.mark.parametrize("form", ["approach", "pressed", "sliding"])
def test_every_recording_form_maps_the_phantom(lab_forms, form):
    ph = Phantom()
    rec = lab_forms[form]
    m = stiffness_map(load_preset(), rec.psi, rec.tau, 0.5e-3)
    if form == "sliding":
        # one contact per row (a near-singular sample left out splits one), cut into points
        assert 9 <= m.contacts <= 9 + m.near_singular and m.stiffness.size > 200
    else:
        assert m.stiffness.size == 99                        # one point per pressed place
        assert m.contacts == 1 if form == "pressed" else m.contacts >= 99  # + grazes during moves
    assert np.linalg.norm(locate_nodule(m.position, m.stiffness) - ph.nodule_position) < 3e-3
    truth = ph.stiffness(m.position[:, 0], m.position[:, 1])
    assert np.median(np.abs(m.stiffness / truth - 1)) < 0.03
    assert np.all(np.abs(m.stiffness / truth - 1) < 0.1)
    i = np.argmax(m.stiffness)
    assert m.stiffness[i] == pytest.approx(truth[i], rel=0.05)  # the peak's stiffness
    if form == "pressed":
        assert np.isfinite(m.noise) and "within" in m.noise_source  # no free samples: scatter within points
    else:
        assert 0 < m.noise < 0.01 and "out of contact" in m.noise_source


def test_pressed_points_back_to_back_are_not_one_point(lab_forms):
    rec = lab_forms["pressed"]
    res = stiffness_map(load_preset(), rec.psi, rec.tau, 0.5e-3)
    contact = res.contact_samples
    assert contact == len(rec) and res.contacts == 1    # the force never drops between points
    big = stiffness_map(load_preset(), rec.psi, rec.tau, 0.5e-3, radius=0.5)
    assert big.stiffness.size == 1                       # a radius beyond the scan merges them all


def test_palpation_command_prints_what_it_assumed(tmp_path, lab_forms):
    from contwrench_ros.io.bags import write_bag
    from contwrench_ros.commands.synth import scenario_series

    write_bag(str(tmp_path / "bag"), scenario_series(lab_forms["pressed"], load_preset(), 1_000_000_000))
    out = subprocess.run([sys.executable, "-m", "contwrench_ros", "palpation", str(tmp_path / "bag"),
                          "--out", str(tmp_path / "o")], check=True, capture_output=True, text=True).stdout
    assert "in 1 contacts -> 99 probed points" in out and "pressed back to back or sliding" in out
    assert "resistance-force noise" in out and "scatter within 99 points" in out
    data = np.genfromtxt(tmp_path / "o" / "stiffness.csv", delimiter=",", names=True)
    assert data.size == 99
