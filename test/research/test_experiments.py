"""Experiment I (Table III) in simulation: the table's reading and the simulated errors."""
import subprocess
import sys

import numpy as np
import pytest

from contwrench_ros.research.experiments import (DEFAULT_LOAD_CELL, GRAM_FORCE, PAPER_STATISTICS, TABLE3_ACTUAL,
                                        TABLE3_SENSED, format_table, paper_error_statistics,
                                        run_experiment1)
from contwrench_ros.core.robot import load_preset
from contwrench_ros.sim.scenarios import LoadCellModel


def test_actual_rows_are_forces_at_a_probe_tip():
    """Actual moments are perpendicular to the forces (m = d x f); the sensed rows are not all."""
    def cosines(rows):
        f, m = rows[..., :3], rows[..., 3:]
        return np.abs(np.sum(f * m, -1)) / np.linalg.norm(f, axis=-1) / np.linalg.norm(m, axis=-1)

    assert cosines(TABLE3_ACTUAL).max() < 0.08
    assert cosines(TABLE3_SENSED).max() > 0.5
    # magnitudes grow by the 10 g steps of the weights
    steps = np.diff(np.linalg.norm(TABLE3_ACTUAL[..., :3], axis=-1), axis=1)
    assert np.allclose(steps, 10.0, atol=0.6)


def test_paper_outlier_is_a_sensed_cell():
    # "column 4 row 10": m_x of the 45 g load of configuration 1
    assert TABLE3_SENSED[0, 3, 3] == pytest.approx(-6.3)
    assert abs(TABLE3_ACTUAL[0, 3, 3]) < 1.0


def test_paper_statistics_recomputed_from_the_table():
    s = paper_error_statistics()
    assert s.force_std_g == pytest.approx(0.89, abs=0.01)
    assert s.moment_std_mnm == pytest.approx(1.48, abs=0.01)
    assert s.count == 12


def test_ideal_load_cells_recover_the_applied_wrench():
    res = run_experiment1(load_preset(), LoadCellModel())
    assert np.allclose(res.sensed[0], TABLE3_ACTUAL, atol=1e-6)


def test_default_load_cell_reproduces_the_papers_force_spread():
    res = run_experiment1(load_preset(), DEFAULT_LOAD_CELL, trials=200, seed=3)
    s = res.statistics
    assert abs(s.force_std_g - PAPER_STATISTICS.force_std_g) < 0.25
    assert abs(s.force_mean_g) < 0.2
    # the moment errors of the paper are not explained by load-cell errors alone
    assert s.moment_std_mnm < 0.5 * PAPER_STATISTICS.moment_std_mnm


def test_friction_error_scales_the_force_error():
    robot = load_preset()
    small = run_experiment1(robot, LoadCellModel(friction=1 * GRAM_FORCE), trials=100, seed=1).statistics
    large = run_experiment1(robot, LoadCellModel(friction=4 * GRAM_FORCE), trials=100, seed=1).statistics
    assert large.force_std_g == pytest.approx(4 * small.force_std_g, rel=0.15)


def test_table_layout_and_command(tmp_path):
    text = format_table(run_experiment1(load_preset()))
    rows = [line.split() for line in text.splitlines()]
    assert sum(1 for r in rows if len(r) == 9 and r[1] == "actual") == 12
    assert sum(1 for r in rows if len(r) == 8 and r[0] == "sensed") == 12
    out = subprocess.run([sys.executable, "-m", "contwrench_ros", "experiment1", "--trials", "5",
                          "--out", str(tmp_path)], capture_output=True, text=True, check=True).stdout
    assert "paper (Section V-A)" in out and "-0.35" in out
    header = (tmp_path / "table3.csv").read_text().splitlines()
    assert len(header) == 13 and header[0].startswith("configuration,load_g,actual_fx_g")
    assert (tmp_path / "errors.png").stat().st_size > 1000


def test_command_rejects_negative_noise():
    p = subprocess.run([sys.executable, "-m", "contwrench_ros", "experiment1", "--noise-std", "-1"],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "--noise-std" in p.stderr
