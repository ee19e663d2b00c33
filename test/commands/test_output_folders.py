"""Every command that writes handles a missing output folder the same way (issue 23).

A missing parent directory is exit 2 with "parent directory ... does not exist", before any work
(``contwrench_ros/cli.py`` ``output_path``; ``synth`` through the bag writer), never a traceback.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

BAGS = Path(__file__).resolve().parents[2] / "bags"
LINE = json.dumps({"psi": [1.0, 0.3, 1.1, -0.4, 1.2, 0.9], "tau": [0.1] * 9}) + "\n"


def _commands(missing: Path) -> dict[str, list[str]]:
    return {
        "synth": ["synth", "--scenario", "table3", "--out", str(missing / "bag")],
        "process": ["process", str(BAGS / "table3"), "--out", str(missing / "out")],
        "calibrate": ["calibrate", str(BAGS / "sweep"), "--out", str(missing / "cal.yaml")],
        "map": ["map", "--out", str(missing / "map")],
        "palpation": ["palpation", str(BAGS / "palpation"), "--out", str(missing / "palp")],
        "plot": ["plot", str(BAGS / "table3"), "--out", str(missing / "plot")],
        "experiment1": ["experiment1", "--trials", "1", "--out", str(missing / "e1")],
        "estimate": ["estimate", "--output", str(missing / "out.jsonl")],
        "forward": ["forward", "--output", str(missing / "out.jsonl")],
    }


@pytest.mark.parametrize("name", sorted(_commands(Path("x"))))
def test_a_missing_output_folder_is_exit_2_naming_it(tmp_path, name):
    missing = tmp_path / "new" / "dir"
    args = _commands(missing)[name]
    proc = subprocess.run([sys.executable, "-m", "contwrench_ros", *args], input=LINE, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr
    assert "parent directory" in proc.stderr and "does not exist" in proc.stderr, proc.stderr
    assert str(missing) in proc.stderr
    assert not (tmp_path / "new").exists()  # nothing written
