"""Research outputs follow the user's umask, as bags and ``process`` outputs do.

Each research command (experiment1, map, palpation, calibrate) runs as a
subprocess under a given umask; every file it writes must have mode
0666 & ~umask (0644 under umask 022, 0600 under umask 077).
"""
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

BAGS = Path(__file__).resolve().parents[2] / "bags"


def _run(umask: int, *args: str) -> str:
    return subprocess.run([sys.executable, "-m", "contwrench_ros", *args], capture_output=True, text=True,
                          check=True, preexec_fn=lambda: os.umask(umask)).stdout


def _commands(out: Path) -> dict[str, list[str]]:
    return {
        "experiment1": ["experiment1", "--trials", "2", "--out", str(out / "experiment1")],
        "map": ["map", "--out", str(out / "map"), "--resolution", "5", "--scan-grid", "3,2",
                "--ik-solutions", "1"],
        "palpation": ["palpation", str(BAGS / "palpation"), "--depth", "0.0005", "--out", str(out / "palpation")],
        "calibrate": ["calibrate", str(BAGS / "sweep"), "--out", str(out / "calibrate" / "cal.yaml")],
    }


def _files(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*") if p.is_file())


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600)])
def test_every_research_output_follows_the_umask(tmp_path, umask, mode):
    for name, args in _commands(tmp_path).items():
        (tmp_path / name).mkdir()
        try:
            _run(umask, *args)
        except subprocess.CalledProcessError as exc:
            if name != "calibrate" or exc.returncode != 1:  # 1 = fit did not converge, files still written
                raise AssertionError(f"{name}: exit {exc.returncode}: {exc.stderr[-2000:]}") from None
        written = _files(tmp_path / name)
        suffixes = {p.suffix for p in written}
        assert {".png", ".csv"} <= suffixes, f"{name} wrote {written}"
        modes = {p.name: oct(stat.S_IMODE(p.stat().st_mode)) for p in written}
        assert set(modes.values()) == {oct(mode)}, f"{name} under umask {umask:03o}: {modes}"
        assert not [p for p in written if p.name.startswith(".")], f"{name} left temporary files"


def test_atomic_write_helper_follows_the_umask_and_replaces(tmp_path):
    from contwrench_ros.research.plots import write_csv

    old = os.umask(0o027)
    try:
        path = write_csv(tmp_path / "a.csv", {"x": [1.0, 2.0]})
        assert stat.S_IMODE(path.stat().st_mode) == 0o640
        write_csv(path, {"y": [3.0]})
    finally:
        os.umask(old)
    assert path.read_text().splitlines() == ["y", "3"]
    assert [p.name for p in tmp_path.iterdir()] == ["a.csv"]
