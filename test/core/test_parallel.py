"""Large batches split between this process and real helper processes (contwrench_ros.core.parallel).

The helpers are the children of a ``concurrent.futures`` pool (contwrench_ros.core.pool); the rows
travel through ``multiprocessing.shared_memory``.
"""
from __future__ import annotations

import glob
import logging
import dataclasses
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
import os

import numpy as np
import pytest

from contwrench_ros.core import parallel
from contwrench_ros.estimation.estimator import DEFAULT_MAX_CHI, estimate_wrench
from contwrench_ros.models.constant_curvature.kinematics import THETA_0
from contwrench_ros.core.robot import load_preset

N = parallel.MIN_PARALLEL_ROWS + 8_000  # large enough for the helpers, small enough to be quick
FIELDS = ("wrench", "chi", "rank", "cond", "residual", "valid", "reason")


@pytest.fixture(scope="module")
def batch():
    rng = np.random.default_rng(77)
    robot = load_preset()
    psi = np.empty((N, 6))
    psi[:, 0::2] = THETA_0 - rng.uniform(0.1, 1.3, (N, 3))
    psi[:, 1::2] = rng.uniform(-math.pi, math.pi, (N, 3))
    psi[N // 3, 2] = THETA_0  # a straight segment (the SVD path) in this process's share
    psi[N - 5, 0] = THETA_0  # and one in the helper's
    tau = rng.normal(scale=0.5, size=(N, 9))
    tau[7, 4] = np.nan  # rejected rows in both shares
    psi[N - 100, 3] = np.inf
    psi[N - 200, 0] = THETA_0 - 4.0  # bending angle beyond pi
    return robot, psi, tau


@pytest.fixture
def helpers(monkeypatch):
    """Two computing processes (two helpers), started and ready; stopped afterwards."""
    monkeypatch.setenv("CONTWRENCH_WORKERS", "2")
    parallel.stop_helpers()
    assert parallel.start_helpers(wait=60.0) == 2, "the helper processes did not become ready"
    yield parallel.helper_pids()
    parallel.stop_helpers()


def one_process(robot, psi, tau, monkeypatch):
    with monkeypatch.context() as m:
        m.setenv("CONTWRENCH_WORKERS", "1")
        return estimate_wrench(robot, psi, tau)


def cpu_ticks(pid: int) -> int:
    """User + system CPU time of a process, in clock ticks (/proc/<pid>/stat)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return int(fields[11]) + int(fields[12])


def assert_same(a, b):
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape and x.dtype == y.dtype, name
        assert np.array_equal(x, y), f"{name} differs between one and two processes"


def test_split_batch_equals_one_process(batch, helpers, monkeypatch):
    robot, psi, tau = batch
    before = [cpu_ticks(pid) for pid in helpers]
    two = estimate_wrench(robot, psi, tau)
    assert all(cpu_ticks(pid) > t for pid, t in zip(helpers, before)), "a helper did no work"
    assert_same(two, one_process(robot, psi, tau, monkeypatch))
    assert not two.valid[7] and "joint forces" in two.reason[7]
    assert not two.valid[N - 100] and "configuration psi" in two.reason[N - 100]
    assert not two.valid[N - 200] and "exceeds pi" in two.reason[N - 200]
    assert two.rank[N // 3] == 5 and two.rank[N - 5] == 5  # straight segments, both shares
    amplified = two.chi > DEFAULT_MAX_CHI  # rejected by max_chi, the same in both shares
    assert all("exceeds max_chi" in why for why in two.reason[amplified])
    assert int(two.valid.sum()) == N - 3 - int(amplified.sum())
    assert np.isfinite(two.wrench).all()


def test_batch_shape_is_kept(batch, helpers):
    robot, psi, tau = batch
    est = estimate_wrench(robot, psi.reshape(2, N // 2, 6), tau.reshape(2, N // 2, 9))
    assert est.wrench.shape == (2, N // 2, 6) and est.reason.shape == (2, N // 2)
    assert est.reason[0, 7] != "" and est.reason[1, N // 2 - 100] != ""


def test_dead_helper_loses_no_rows(batch, helpers, monkeypatch, caplog):
    robot, psi, tau = batch
    os.kill(helpers[0], signal.SIGKILL)
    while _alive(helpers[0]):
        time.sleep(0.01)
    with caplog.at_level(logging.WARNING, logger="contwrench_ros.core.parallel"):
        est = estimate_wrench(robot, psi, tau)  # the pool is broken: its shares run here
    assert "job failed" in caplog.text
    assert_same(est, one_process(robot, psi, tau, monkeypatch))
    assert parallel.start_helpers(wait=60.0) == 2, "the pool was not renewed"  # the next batch has helpers again
    assert helpers[0] not in parallel.helper_pids()
    assert_same(estimate_wrench(robot, psi, tau), one_process(robot, psi, tau, monkeypatch))


def test_helper_error_is_reported_and_rows_run_here(batch, helpers, monkeypatch, caplog):
    robot, psi, tau = batch
    monkeypatch.setattr(parallel, "_function_name", lambda func: "contwrench_ros.estimation.estimator:no_such_function")
    with caplog.at_level(logging.WARNING, logger="contwrench_ros.core.parallel"):
        est = estimate_wrench(robot, psi, tau)
    assert "AttributeError" in caplog.text and "no_such_function" in caplog.text
    monkeypatch.undo()
    assert_same(est, one_process(robot, psi, tau, monkeypatch))
    assert parallel.helper_pids() == helpers  # an error in a job is not a dead helper


def test_shared_memory_is_freed_and_stop_ends_the_helpers(batch, helpers):
    robot, psi, tau = batch
    estimate_wrench(robot, psi, tau)
    assert glob.glob(f"/dev/shm/{parallel.BLOCK_PREFIX}{os.getpid()}-*")  # kept for the next batch
    parallel.stop_helpers()
    assert glob.glob(f"/dev/shm/{parallel.BLOCK_PREFIX}{os.getpid()}-*") == []
    deadline = time.monotonic() + 30
    while any(_alive(pid) for pid in helpers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(_alive(pid) for pid in helpers) and parallel.helper_pids() == []


def test_small_batches_and_one_worker_start_no_helper(batch, monkeypatch):
    robot, psi, tau = batch
    parallel.stop_helpers()
    monkeypatch.setenv("CONTWRENCH_WORKERS", "2")
    estimate_wrench(robot, psi[:parallel.MIN_PARALLEL_ROWS - 1], tau[:parallel.MIN_PARALLEL_ROWS - 1])
    assert parallel._helpers is None
    monkeypatch.setenv("CONTWRENCH_WORKERS", "1")
    estimate_wrench(robot, psi, tau)
    assert parallel._helpers is None


@pytest.mark.parametrize("value", ["0", "two", "-3", "1.5"])
def test_bad_worker_count_names_the_variable(batch, monkeypatch, value):
    robot, psi, tau = batch
    monkeypatch.setenv("CONTWRENCH_WORKERS", value)
    with pytest.raises(ValueError, match="CONTWRENCH_WORKERS"):
        estimate_wrench(robot, psi, tau)


def test_only_package_functions_run_in_helpers():
    with pytest.raises(ValueError, match="module-level function of contwrench_ros"):
        parallel.map_rows(np.sum, (np.zeros((4, 2)),), 1)


@pytest.mark.parametrize("how", ["parent killed", "ctrl-c to the group"])
def test_helpers_end_with_their_parent(tmp_path, how, ctrl_c_child):
    """No helper outlives its parent: killed outright (no atexit) or by Ctrl-C, which helpers ignore."""
    script = tmp_path / "parent.py"
    script.write_text(textwrap.dedent("""
        import os, sys, time
        os.environ["CONTWRENCH_WORKERS"] = "2"
        from contwrench_ros.core import parallel
        assert parallel.start_helpers(wait=60.0) == 2
        print(" ".join(str(pid) for pid in parallel.helper_pids()), flush=True)
        time.sleep(120)
    """))
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, **ctrl_c_child)
    try:
        pids = [int(p) for p in parent.stdout.readline().split()]
        assert len(pids) == 2 and all(_alive(pid) for pid in pids)
        if how == "parent killed":
            parent.kill()
        else:
            os.killpg(parent.pid, signal.SIGINT)
        stderr = parent.communicate(timeout=60)[1]   # well before the parent's own 120 s sleep ends
        deadline = time.monotonic() + 60
        while any(_alive(pid) for pid in pids) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(_alive(pid) for pid in pids), "a helper outlived its parent"
        assert stderr.count("Traceback") <= (how != "parent killed"), stderr  # the parent's own KeyboardInterrupt only
    finally:
        if parent.poll() is None:
            os.killpg(parent.pid, signal.SIGKILL)
            parent.wait()


def _alive(pid: int) -> bool:
    """True while the process exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_a_large_batch_goes_in_rounds(batch, helpers, monkeypatch):
    robot, psi, tau = batch
    monkeypatch.setattr(parallel, "ROUND_ROWS_PER_HELPER", 6_000)  # three rounds of 12,000 rows and a rest
    parallel._helpers.stop()  # fresh blocks, then only as large as one round's share
    parallel.stop_helpers()
    assert parallel.start_helpers(wait=60.0) == 2
    est = estimate_wrench(robot, psi, tau)
    blocks = parallel._helpers.blocks.values()
    assert len(blocks) == 2 and all(b.size <= 8 * 6_000 * (6 + 9 + 11) + 4096 for b in blocks)
    assert_same(est, one_process(robot, psi, tau, monkeypatch))


def test_no_shared_memory_runs_the_share_here(batch, helpers, monkeypatch, caplog):
    robot, psi, tau = batch
    parallel._helpers.blocks.clear()  # force new blocks, which cannot be made

    def no_memory(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(parallel.shared_memory, "SharedMemory", no_memory)
    with caplog.at_level(logging.WARNING, logger="contwrench_ros.core.parallel"):
        est = estimate_wrench(robot, psi, tau)
    assert "MB of shared memory" in caplog.text and "No space left" in caplog.text
    assert parallel.helper_pids() == helpers  # the helpers are kept
    monkeypatch.undo()
    assert_same(est, one_process(robot, psi, tau, monkeypatch))


def test_helpers_get_the_model_the_prior_options_and_an_exact_robot(batch, helpers, monkeypatch):
    """Issue 12: the job carries the model's name, the prior's options and robot_to_dict, not fields."""
    robot, psi, tau = batch
    # a robot whose E I no longer follows from its tube, with offsets: it must reach the helpers bit for bit
    seg = robot.segments[1]
    odd = robot.with_segment_changes(
        1, primary=dataclasses.replace(seg.primary, bending_stiffness=seg.primary.bending_stiffness * 1.01))
    odd = odd.replace(load_cell_offsets=np.linspace(-0.01, 0.02, 9))
    kw = dict(prior="direction", direction=(0.3, -0.2, 1.0), model="constant_curvature")
    two = estimate_wrench(odd, psi, tau, **kw)
    with monkeypatch.context() as m:
        m.setenv("CONTWRENCH_WORKERS", "1")
        one = estimate_wrench(odd, psi, tau, **kw)
    assert_same(two, one)
    assert two.model == "constant_curvature" and two.prior == "direction"
    unobservable = [r for r in two.reason if "prior 'direction'" in r]
    assert int(two.valid.sum()) == N - 3 - len(unobservable)
