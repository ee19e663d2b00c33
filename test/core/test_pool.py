"""The package's one child-process machinery (contwrench_ros.core.pool): a lost worker loses no task."""
from __future__ import annotations

import operator
import os
import signal
import sys
import time

import pytest

from contwrench_ros.core.pool import ChildPool, SchedulerError, usable_cpus

pytestmark = pytest.mark.processes


def children() -> set[int]:
    """Process ids of this process's pool children (/proc/<pid>/task/*/children; not the resource tracker)."""
    found: set[int] = set()
    for task in os.listdir(f"/proc/{os.getpid()}/task"):
        try:
            with open(f"/proc/{os.getpid()}/task/{task}/children") as f:
                found.update(int(p) for p in f.read().split())
        except FileNotFoundError:  # that thread ended since the listing
            continue
    return {pid for pid in found if b"spawn_main" in _cmdline(pid)}


def _cmdline(pid: int) -> bytes:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read()
    except FileNotFoundError:
        return b""


def test_a_task_whose_worker_is_killed_runs_again():
    before = children()
    with ChildPool(1) as pool:
        assert pool.submit(operator.add, 2, 3).result(timeout=120) == 5
        worker = next(iter(children() - before))
        task = pool.submit(time.sleep, 1.0)
        time.sleep(0.2)  # the task is running
        os.kill(worker, signal.SIGKILL)
        assert task.result(timeout=120) is None  # ran again on a fresh pool
        assert pool.restarts == 1 and worker not in children()
        assert pool.submit(operator.mul, 6, 7).result(timeout=120) == 42


def test_a_task_that_keeps_killing_its_worker_fails_after_the_retries():
    from concurrent.futures.process import BrokenProcessPool

    with ChildPool(1, retries=1) as pool:
        with pytest.raises(BrokenProcessPool):
            pool.submit(os._exit, 3).result(timeout=120)
        assert pool.restarts == 2  # the first run and its one retry each broke a pool
        assert pool.submit(operator.add, 1, 1).result(timeout=120) == 2


def test_an_exception_is_the_tasks_own_and_is_not_retried():
    with ChildPool(1) as pool:
        with pytest.raises(ZeroDivisionError):
            pool.submit(operator.truediv, 1, 0).result(timeout=120)
        assert pool.restarts == 0


def test_children_do_not_run_the_callers_main_script_again(tmp_path):
    script = tmp_path / "no_guard.py"
    script.write_text("import operator, sys\nfrom contwrench_ros.core.pool import ChildPool\n"
                      "print('main ran', flush=True)\n"
                      "with ChildPool(1) as pool:\n    print(pool.submit(operator.add, 1, 2).result())\n")
    import subprocess

    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["main", "ran", "3"]


def test_workers_and_scheduler_are_checked():
    assert usable_cpus() == len(os.sched_getaffinity(0))
    with pytest.raises(ValueError, match="workers"):
        ChildPool(0)
    pytest.importorskip("distributed")
    with pytest.raises(SchedulerError, match="unknown address scheme"):
        ChildPool(scheduler="nosuch://host:1")
