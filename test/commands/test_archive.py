"""``contwrench process DIR --out DIR`` over many recordings: local workers and a real Dask LocalCluster.

The recordings are small (``contwrench synth`` at a low rate): two of the
constant-curvature model, one made and estimated with the rod.  Every
output is compared with a serial ``process BAG --out OUT`` of the same bag.
These tests start processes (workers, a Dask scheduler and its workers).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest


pytestmark = pytest.mark.processes

CLI = [sys.executable, "-P", "-m", "contwrench_ros"]
COMPONENTS = ("fx", "fy", "fz", "mx", "my", "mz")
# The tolerance docs/cli.md (Many recordings) documents: constant curvature equal to the CSV's 9 digits;
# the rod: at least ROD_SAME of the samples equal to 1e-6 N / 1e-7 N m; the others are poses where the
# rod's inverse has more than one root (cond(d psi / d W) of 1e3 and more) and a warm start (a chunk's
# overlap) and a cold one (a share's first sample) may end on different ones, both valid.
FORCE_TOLERANCE, TORQUE_TOLERANCE, ROD_SAME = 1e-6, 1e-7, 0.95


def cli(*args, check=True, **kw):
    result = subprocess.run(CLI + [str(a) for a in args], capture_output=True, text=True, timeout=300, **kw)
    if check:
        assert result.returncode == 0, result.stderr
    return result


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    """A folder of three recordings (one in a subfolder, one of the rod) and their serial outputs."""
    root = tmp_path_factory.mktemp("archive")
    folder = root / "in"
    (folder / "lab").mkdir(parents=True)
    cli("synth", "--scenario", "sweep", "--rate", "100", "--duration", "3", "--out", folder / "sweep")
    cli("synth", "--scenario", "table3", "--rate", "100", "--duration", "4", "--noise-std", "0.01",
        "--out", folder / "lab" / "table3")
    cli("synth", "--scenario", "sweep", "--model", "cosserat", "--rate", "100", "--duration", "2",
        "--out", folder / "rod")
    serial = root / "serial"
    serial.mkdir()
    cc = ("sweep", "sweep"), ("lab__table3", "lab/table3")
    for name, rel in cc:
        cli("process", folder / rel, "--out", serial / name, "--csv")
    cli("process", folder / "rod", "--out", serial / "rod", "--csv", "--model", "cosserat")
    return folder, serial


def read_csv(path: Path) -> np.ndarray:
    return np.genfromtxt(path, delimiter=",", names=True)


def assert_cc_equal(out: Path, serial: Path, name: str, serial_name: str | None = None):
    a, b = read_csv(out / f"{name}.csv"), read_csv(serial / f"{serial_name or name}.csv")
    assert a.shape == b.shape and np.array_equal(a["stamp_ns"], b["stamp_ns"])
    for c in COMPONENTS + ("chi", "rank"):
        assert np.array_equal(a[c], b[c]), f"{name}: {c} differs from the serial run"
    sa = json.loads((out / f"{name}.summary.json").read_text())
    sb = json.loads((serial / f"{serial_name or name}.summary.json").read_text())
    for key in ("inputs_read", "outputs_written", "inputs_rejected", "rejected_by_reason", "chi", "error"):
        assert sa[key] == sb[key], f"{name}: summary {key} differs"
    assert sa["output"] == str(out / name)


def assert_rod_equal(out: Path, serial: Path):
    """The rod: the same samples valid, and equal within the documented tolerance."""
    a, b = read_csv(out / "rod.csv"), read_csv(serial / "rod.csv")
    assert np.array_equal(a["stamp_ns"], b["stamp_ns"]), "not the same samples estimated"
    wa = np.column_stack([a[c] for c in COMPONENTS])
    wb = np.column_stack([b[c] for c in COMPONENTS])
    same = ((np.abs(wa - wb)[:, :3].max(axis=1) <= FORCE_TOLERANCE)
            & (np.abs(wa - wb)[:, 3:].max(axis=1) <= TORQUE_TOLERANCE))
    assert same.mean() >= ROD_SAME, f"only {same.mean():.1%} of the rod's samples agree to 1e-6 N"
    assert np.isfinite(wa).all() and np.array_equal(a["rank"], b["rank"])


def test_local_workers_equal_serial_runs_and_resume_keeps_them(recordings, tmp_path):
    folder, serial = recordings
    out = tmp_path / "out"
    done = cli("process", folder, "--out", out, "--csv", "--workers", "2", "--chunk", "64")
    assert "3 ok, 0 failed" in done.stdout
    # the rod is the robot of one recording only: the constant-curvature ones are compared here
    for name in ("sweep", "lab__table3"):
        assert_cc_equal(out, serial, name)
    table = json.loads((out / "summary.json").read_text())
    assert [r["name"] for r in table["recordings"]] == ["lab__table3", "rod", "sweep"]
    assert table["failed"] == 0
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    again = cli("process", folder, "--out", out, "--csv", "--resume")
    assert again.stdout.count(" kept ") == 3
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir() if "summary." not in p.name} == {
        k: v for k, v in before.items() if "summary." not in k}
    refused = cli("process", folder, "--out", out, check=False)
    assert refused.returncode == 2 and "--resume" in refused.stderr


def test_rod_recording_equals_a_serial_pass(recordings, tmp_path):
    folder, serial = recordings
    out = tmp_path / "out"
    cli("process", folder / "rod", "--out", out, "--csv", "--model", "cosserat", "--workers", "2",
        "--chunk", "64")
    assert_rod_equal(out, serial)
    s = json.loads((out / "rod.summary.json").read_text())
    assert s["inputs_read"] == s["outputs_written"] + s["inputs_rejected"] == 200


def test_a_failing_recording_is_named_and_the_others_are_written(recordings, tmp_path):
    folder, _ = recordings
    broken = tmp_path / "in" / "broken"
    broken.mkdir(parents=True)
    (broken / "metadata.yaml").write_text((folder / "sweep" / "metadata.yaml").read_text())
    for f in (folder / "sweep").glob("*.mcap"):
        (broken / f.name).write_bytes(b"not an mcap file")
    result = cli("process", folder / "sweep", broken, "--out", tmp_path / "out", check=False)
    assert result.returncode == 1
    assert "broken" in result.stdout and "failed" in result.stdout
    table = json.loads((tmp_path / "out" / "summary.json").read_text())
    status = {r["name"]: (r["status"], r["error"]) for r in table["recordings"]}
    assert status["sweep"] == ("done", "") and status["broken"][0] == "failed"
    assert "broken" in status["broken"][1] and (tmp_path / "out" / "sweep.summary.json").is_file()
    assert not (tmp_path / "out" / "broken").exists()


def test_resume_after_an_interrupt_redoes_only_what_was_not_written(recordings, tmp_path, ctrl_c_child):
    folder, serial = recordings
    # a third recording that can only start once one of the first two is written (one worker reads two
    # recordings at a time): the interrupt at the first summary finds at least it unwritten, on any
    # machine, however the first two's chunks interleave on the pool
    (tmp_path / "in").mkdir()
    cli("synth", "--scenario", "table3", "--rate", "100", "--duration", "2", "--out", tmp_path / "in" / "late")
    out = tmp_path / "out"
    args = ["process", str(folder / "rod"), str(folder / "sweep"), str(tmp_path / "in" / "late"), "--out", str(out),
            "--csv", "--workers", "1", "--chunk", "50", "--model", "cosserat"]
    # one worker, the rod for all: interrupted (Ctrl-C) as soon as the first recording is written
    proc = subprocess.Popen(CLI + args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            **ctrl_c_child)
    deadline = time.monotonic() + 120
    while not list(out.glob("*.summary.json")) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGINT)
    stdout, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, (stdout, err)
    assert "Traceback" not in err, err
    written = {p.name[:-len(".summary.json")]: (p.stat().st_mtime_ns, (out / p.name[:-13]).stat().st_ino)
               for p in out.glob("*.summary.json")}
    assert 1 <= len(written) <= 2 and "late" not in written, f"written before the interrupt: {sorted(written)}"
    assert not [p for p in out.iterdir() if p.name.startswith(".")], "temporary files left"
    result = cli(*args, "--resume")
    assert result.stdout.count(" kept ") == len(written) and "3 ok, 0 failed" in result.stdout, result.stdout
    for name, stat in written.items():  # kept as they were
        assert (out / f"{name}.summary.json").stat().st_mtime_ns == stat[0] and (out / name).stat().st_ino == stat[1]
    assert_rod_equal(out, serial)
    assert not [p for p in out.iterdir() if p.name.startswith(".")], "temporary files left"


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as c, distributed.Client(c) as client:
        yield c, client


def test_dask_cluster_equals_serial_runs_and_a_killed_worker_loses_nothing(recordings, cluster, tmp_path):
    folder, serial = recordings
    c, client = cluster
    out = tmp_path / "out"
    killed = []

    def kill_a_busy_worker():  # as soon as a worker computes a chunk, kill its process
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not killed:
            busy = [w for w, keys in client.processing().items() if keys]
            if busy:
                pid = client.run(os.getpid, workers=busy[:1])[busy[0]]
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
            time.sleep(0.02)

    killer = threading.Thread(target=kill_a_busy_worker, daemon=True)
    killer.start()
    result = cli("process", folder / "rod", "--out", out, "--csv", "--model", "cosserat",
                 "--scheduler", c.scheduler_address, "--chunk", "25")
    killer.join(5)
    assert killed, "no worker was seen busy"
    assert "1 ok, 0 failed" in result.stdout and c.scheduler_address in result.stdout
    assert_rod_equal(out, serial)
    cc = cli("process", folder / "sweep", folder / "lab", "--out", tmp_path / "cc", "--csv",
             "--scheduler", c.scheduler_address)
    assert "2 ok, 0 failed" in cc.stdout
    assert_cc_equal(tmp_path / "cc", serial, "sweep")
    assert_cc_equal(tmp_path / "cc", serial, "table3", "lab__table3")


def test_bad_arguments_are_one_clear_error(recordings, tmp_path):
    folder, _ = recordings
    empty = tmp_path / "empty"
    empty.mkdir()
    for args, words in (((empty, "--out", tmp_path / "o"), "not a rosbag2 bag"),  # one input: as process did
                        ((folder, empty, "--out", tmp_path / "o"), "holds no rosbag2 bag"),
                        ((folder, "--out", tmp_path / "o", "--workers", "0"), "--workers"),
                        ((folder, "--out", tmp_path / "o", "--scheduler", "nosuchprotocol://x"), "scheduler")):
        result = cli("process", *args, check=False)
        assert result.returncode in (1, 2) and words in result.stderr, result.stderr
