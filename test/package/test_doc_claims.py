"""Claims of docs/build.md, docs/cli.md and docs/research.md (and of the pictures), checked by running what they name."""
import re
import subprocess
import sys
from pathlib import Path

import csv
import json

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
BAGS = REPO / "bags"
CLI = [sys.executable, "-m", "contwrench_ros"]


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


def test_index_prints_the_bare_number_docs_cli_shows():
    doc = (REPO / "docs" / "cli.md").read_text()
    line = re.search(r"contwrench index --psi (\S+) +# prints (\S+)\n", doc)
    assert line, "docs/cli.md: no `contwrench index --psi ... # prints ...` example"
    out = subprocess.run(CLI + ["index", "--psi", line.group(1)], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == out.strip().split()[0]  # one bare number, scriptable
    assert float(out) == pytest.approx(float(line.group(2)), rel=1e-12)
    js = json.loads(subprocess.run(CLI + ["index", "--psi=-0.2,0.3", "--robot", str(REPO / "config" / "one_segment.yaml"),
                                          "--json"], capture_output=True, text=True, check=True).stdout)
    assert set(js) == {"chi", "rank", "cond"} and js["rank"] == 2


def test_palpation_bag_error_comes_from_its_large_chi_samples(tmp_path):
    """docs/cli.md, 'Large chi': 92 samples above chi 5 carry the 417 mN; the rest have a few mN."""
    from contwrench_ros.io.bags import read_bag

    out = subprocess.run(CLI + ["process", str(BAGS / "palpation"), "--out", str(tmp_path / "palp"), "--csv",
                                "--max-chi", "inf"], capture_output=True, text=True, check=True).stdout
    assert "|force| RMS 417" in out or "|force| RMS 416.8" in out, out
    rows = list(csv.DictReader(open(tmp_path / "palp.csv")))
    assert list(rows[0])[7] == "chi"  # the doc's awk filter uses column 8
    truth = read_bag(BAGS / "palpation", ["/wrench_truth"]).wrench_truth
    where = {int(s): i for i, s in enumerate(truth.stamp_ns)}
    k = np.array([where[int(r["stamp_ns"])] for r in rows])
    err = np.array([[float(r[c]) for c in ("fx", "fy", "fz")] for r in rows]) - truth.force[k]
    chi = np.array([float(r["chi"]) for r in rows])
    high = chi > 5
    assert high.sum() == 92 and len(rows) == 3960 and round(chi.max()) == 1256
    rms = lambda e: float(np.sqrt(np.mean(np.sum(e ** 2, axis=1))))  # noqa: E731
    assert rms(err[~high]) < 0.005 and rms(err[high]) > 1.0
    assert np.sum(high & (np.linalg.norm(truth.force[k], axis=1) > 0.03)) == 30


def _make_n(*args: str) -> str:
    return subprocess.run(["make", "-n", "-C", str(REPO), "DOMAIN=42", *args], capture_output=True, text=True,
                          check=True).stdout


def test_make_bench_uses_python_p_and_a_short_soak_by_default():
    default = _make_n("bench")
    assert 'python -P "$script" $args' in default and "--seconds 60" in default
    assert "python \"$script\"" not in default
    assert "--seconds 600" in _make_n("bench", "SOAK_SECONDS=600")
    assert "--rate 200" in _make_n("demo", "DEMO_RATE=200") and "--rate" not in _make_n("demo")


def test_docs_build_lists_every_makefile_variable():
    make = (REPO / "Makefile").read_text()
    doc = (REPO / "docs" / "build.md").read_text()
    variables = set(re.findall(r"^([A-Z_]+) \?=", make, re.M)) | {"PYTHON", "DOMAIN"}
    missing = [v for v in sorted(variables) if f"| `{v}` |" not in doc]
    assert not missing, f"docs/build.md variables table lacks {missing}"


def test_research_map_figures_are_what_map_prints(tmp_path):
    doc = (REPO / "docs" / "research.md").read_text()
    si = subprocess.run(CLI + ["map", "--out", str(tmp_path / "si"), "--resolution", "9"], capture_output=True,
                        text=True, check=True).stdout
    assert "357 of 357 scan points reachable; chi min 0.094" in si and "83% within the paper's" in si, si
    assert "percentiles 5/25/50/75/95: 0.099 / 0.267 / 0.303 / 0.376 / 0.561, max 0.677" in si, si
    assert "all 357 points are reachable" in doc and "0.094 to 0.677, with a median of 0.303" in doc
    mm = subprocess.run(CLI + ["map", "--out", str(tmp_path / "mm"), "--length-unit", "mm", "--skip-palpation"],
                        capture_output=True, text=True, check=True).stdout
    quoted = re.search(r"L/r 5: ([0-9.]+), 10: ([0-9.]+), 15: ([0-9.]+), 20: ([0-9.]+), 30: ([0-9.]+)", doc)
    printed = re.search(r"L/r 5: ([0-9.]+), L/r 10: ([0-9.]+), L/r 15: ([0-9.]+), L/r 20: ([0-9.]+), "
                        r"L/r 30: ([0-9.]+)", mm)
    assert quoted and printed and quoted.groups() == printed.groups(), (quoted, mm)
    k1 = subprocess.run(CLI + ["map", "--out", str(tmp_path / "k1"), "--resolution", "5", "--ik-solutions", "1"],
                        capture_output=True, text=True, check=True)
    chi = np.genfromtxt(tmp_path / "k1" / "chi_palpation.csv", delimiter=",", names=True)["chi"]
    assert re.search(r"--ik-solutions 1` \(the first IK solution found\), 7 %\s+of the\s+points", doc)
    assert round(100 * np.mean(chi > 100)) == 7, k1.stdout


def test_research_experiment1_statistics_are_what_the_command_prints():
    doc = (REPO / "docs" / "research.md").read_text()
    out = subprocess.run(CLI + ["experiment1"], capture_output=True, text=True, check=True).stdout
    sim = re.search(r"^simulation +(\S+) +(\S+) +(\S+) +(\S+)$", out, re.M).groups()
    assert f"| simulation (defaults) | {' | '.join(sim)} |" in doc, sim
    chis = re.findall(r"\(chi = ([0-9.]+)\)", out)
    assert f"`chi` for the three configurations: {', '.join(chis)}." in doc, chis
