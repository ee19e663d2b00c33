"""`make demo`'s program: the three installed nodes, the estimate printed beside the truth."""
from __future__ import annotations

import os
import re
import subprocess
import sys


def test_demo_runs_the_graph_and_ends_by_itself(install_prefix, tmp_path):
    env = dict(os.environ, CONTWRENCH_INSTALL_PREFIX=str(install_prefix), PYTHONUNBUFFERED="1")
    result = subprocess.run(
        [sys.executable, "-P", "-m", "contwrench_ros.demo", "--seconds", "6"],
        capture_output=True, text=True, timeout=180, env=env, cwd=tmp_path,
        stdin=subprocess.DEVNULL, start_new_session=True)
    out = result.stdout + result.stderr
    assert result.returncode == 0, out
    received = re.search(r"received wrench (\d+), wrench_truth (\d+)", out)
    assert received and int(received.group(1)) > 100 and int(received.group(2)) > 100, out
    paired = int(re.search(r"paired with truth (\d+)", out).group(1))
    assert paired > 100, out
    # with the default 0.005 N load-cell noise the error is small but not zero
    rms = re.search(r"RMS error \|force\| ([0-9.]+) mN, \|torque\| ([0-9.]+) mN m", out)
    assert rms and 0.0 < float(rms.group(1)) < 50.0, out
    assert "load_cell_sim exit 0, wrench_estimator exit 0, haptic_bridge exit 0" in out, out
