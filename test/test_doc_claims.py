"""What the research pictures claim to show, checked against the numbers the commands print."""
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

BAGS = Path(__file__).resolve().parents[1] / "bags"


def test_calibrate_residual_plot_shows_per_sample_rms_matching_the_printed_rms(tmp_path):
    p = subprocess.run([sys.executable, "-m", "contwrench_ros", "calibrate", str(BAGS / "sweep"),
                        "--out", str(tmp_path / "cal.yaml")], capture_output=True, text=True)
    assert p.returncode in (0, 1), p.stderr
    before, after = map(float, re.search(r"whitened residual RMS: ([0-9.e+-]+) before, ([0-9.e+-]+) after",
                                         p.stdout).groups())
    data = np.genfromtxt(tmp_path / "cal.residuals.csv", delimiter=",", names=True)
    # the plotted per-sample values are RMS over each sample's 2n rows: their RMS is the printed one
    assert abs(np.sqrt(np.mean(data["before_the_fit"] ** 2)) / before - 1) < 1e-3
    assert abs(np.sqrt(np.mean(data["after_the_fit"] ** 2)) / after - 1) < 1e-3


def test_experiment1_errors_csv_keeps_one_unit_per_column(tmp_path):
    subprocess.run([sys.executable, "-m", "contwrench_ros", "experiment1", "--trials", "1", "--out",
                    str(tmp_path)], check=True, capture_output=True)
    header = (tmp_path / "errors.csv").read_text().splitlines()[0].split(",")
    units = [h.rsplit("[", 1)[1] for h in header if "[" in h]
    assert set(units) == {"g]", "mN m]"} and len(units) == 12, header
