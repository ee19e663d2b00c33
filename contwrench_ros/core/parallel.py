"""Large batches on every core: helper processes that evaluate rows of a batch.

A batch estimate is many short numpy calls, and numpy holds the GIL between
them, so on the 2-core project machine a second thread adds 0-20 % while a
second process doubles the throughput (``bench/bench_floor.py`` measures
both).  :func:`map_rows` therefore splits a large batch by rows between
helper processes, one per CPU:

* a helper is ``python -m contwrench_ros.core.parallel MODULE...``, started on the
  first batch that is large enough and kept for the life of this process; it
  imports the modules it will run, says it is ready, then reads jobs (JSON
  lines) on its stdin and answers on its stdout.  The arguments of a job are
  plain values, arrays and robots, rebuilt field by field: nothing but data
  crosses the pipe.  Until the helpers are ready, batches run here, so no
  call waits for a start-up;
* with a helper per CPU, this process only hands out the rows and collects
  the results (and faults in the pages of the result meanwhile); with fewer
  ready helpers it takes an equal share itself.  Equal shares: sharing by
  the speed each process showed on the previous batch was tried, and on
  this noisy machine it chased the noise and finished later;
* a helper's rows travel through a buffer in shared memory (a file in
  ``/dev/shm``, allocated, mapped by both processes and unlinked at once),
  grown when a larger share needs it: the helper evaluates its rows in place
  and writes its outputs next to them.  A batch of more than
  ROUND_ROWS_PER_HELPER rows per helper goes in rounds, so a buffer stays
  near 14 MB; where shared memory is short (a container's 64 MB
  ``/dev/shm``), that share runs in the calling process;
* a helper that fails or dies is dropped and its rows are evaluated here, so
  a batch never loses rows (a bug in the evaluated function then raises
  here, with its own traceback); a helper is restarted at most once.

Helpers run with glibc's heap trimming and its dynamic mmap threshold
turned off (``GLIBC_TUNABLES``): with the defaults the blocks' temporaries
go back to the kernel and are faulted in again, about 5000 page faults per
100,000 samples, a fifth of the time of a block on this VM.  Only the
helpers get this, never the calling process.

``CONTWRENCH_WORKERS`` sets the number of processes that compute (1: no
helpers, everything here; default: the usable CPUs, at most 4).  POSIX only
(elsewhere batches run in one process).  No rclpy and no fork of this
process: helpers are started with ``subprocess``, which is safe in a
process that runs DDS threads.
"""
from __future__ import annotations

import atexit
import importlib
import json
import logging
import os
import select
import signal
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from contwrench_ros.core.robot import Robot, robot_from_dict, robot_to_dict

__all__ = ["MIN_PARALLEL_ROWS", "ROUND_ROWS_PER_HELPER", "NoSharedMemory", "HelperFailed", "process_count", "map_rows",
           "start_helpers", "stop_helpers"]

MIN_PARALLEL_ROWS = 32_768  # below this a batch takes ~60 ms here: not worth a helper's start-up
ROUND_ROWS_PER_HELPER = 65_536  # a larger batch goes in rounds: a helper's buffer stays at 14 MB for 26 floats a row
SHARED_MEMORY_DIR = "/dev/shm" if os.path.isdir("/dev/shm") else None  # None: the temporary directory
MAX_PROCESSES = 4
HELPER_MALLOC = "glibc.malloc.trim_threshold=268435456:glibc.malloc.mmap_threshold=33554432"
_READY = b"R"
PACKAGE_ROOT = str(Path(__file__).resolve().parents[2])  # the directory that holds this package
_log = logging.getLogger(__name__)

RowFunction = Callable[..., "tuple[np.ndarray, dict[int, Any]]"]
_FAILURES = (OSError, EOFError, ValueError)


def process_count() -> int:
    """Processes that compute a large batch (``CONTWRENCH_WORKERS``, or the usable CPUs up to 4)."""
    text = os.environ.get("CONTWRENCH_WORKERS", "").strip()
    if text:
        try:
            value = int(text)
        except ValueError:
            raise ValueError(f"CONTWRENCH_WORKERS: expected a whole number >= 1, got {text!r}") from None
        if value < 1:
            raise ValueError(f"CONTWRENCH_WORKERS: expected a whole number >= 1, got {value}")
        return value if os.name == "posix" else 1
    if os.name != "posix":
        return 1
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # a POSIX system without it
        cpus = os.cpu_count() or 1
    return max(1, min(MAX_PROCESSES, cpus))


def child_environment() -> dict[str, str]:
    """The environment of a ``python -m contwrench_ros...`` child (run with ``cwd=PACKAGE_ROOT``).

    This package first on PYTHONPATH, one BLAS thread (one core per process).
    The working directory matters: ``-m`` puts it first on sys.path, and a
    source tree there must not shadow the package this process imported.
    """
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (PACKAGE_ROOT, env.get("PYTHONPATH")) if p)
    env["OPENBLAS_NUM_THREADS"] = env["OMP_NUM_THREADS"] = "1"
    return env


class HelperFailed(RuntimeError):
    """A helper reported an exception; the message is its traceback."""


class NoSharedMemory(OSError):
    """No room for a share's rows in shared memory: that share runs in the calling process."""


class _Helper:
    """One helper process, the shared buffer it maps, and the lock that gives it one job at a time."""

    def __init__(self, modules: Sequence[str]) -> None:
        env = child_environment()
        env["GLIBC_TUNABLES"] = ":".join(p for p in (env.get("GLIBC_TUNABLES"), HELPER_MALLOC) if p)
        self.proc = subprocess.Popen([sys.executable, "-m", __name__, *modules], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, env=env, cwd=PACKAGE_ROOT)
        self.ready = False
        self.lock = threading.Lock()
        self.buffer = np.empty(0)

    def poll_ready(self, timeout: float = 0.0) -> bool:
        """True once the helper has said it is ready (waits at most ``timeout`` s)."""
        if not self.ready and self.proc.poll() is None:
            readable, _, _ = select.select([self.proc.stdout], [], [], timeout)
            if readable:
                self.ready = self.proc.stdout.read(1) == _READY
        return self.ready and self.proc.poll() is None

    def send(self, message: dict) -> None:
        write_json_line(self.proc.stdin, message)

    def receive(self):
        line = self.proc.stdout.readline()
        if not line:
            raise EOFError("the helper closed its output")
        reply = json.loads(line)
        if "error" in reply:
            raise HelperFailed(reply["error"])
        return reply["ok"]

    def reserve(self, size: int) -> np.ndarray:
        """The shared buffer, grown to at least ``size`` floats (a new file, mapped by both, unlinked).

        The file's space is allocated before it is mapped, so a full ``/dev/shm``
        (64 MB in a default container) is an OSError here (:class:`NoSharedMemory`),
        not a SIGBUS on the first write.
        """
        if self.buffer.size < size:
            try:
                fd, path = tempfile.mkstemp(prefix="contwrench-", suffix=".rows", dir=SHARED_MEMORY_DIR)
            except OSError as exc:
                raise NoSharedMemory(f"no file for shared rows in {SHARED_MEMORY_DIR}: {exc}") from exc
            try:
                try:
                    os.posix_fallocate(fd, 0, size * 8)
                except OSError as exc:
                    raise NoSharedMemory(f"{size * 8 / 1e6:.0f} MB of shared memory in {SHARED_MEMORY_DIR}: "
                                         f"{exc}") from exc
                buffer = np.memmap(path, dtype=float, mode="r+", shape=(size,))
                self.send({"map": path, "size": size})
                self.receive()
            finally:
                os.close(fd)
                os.unlink(path)  # both mappings outlive the name
            self.buffer = buffer
        return self.buffer

    def stop(self, timeout: float = 2.0) -> None:
        try:
            self.proc.stdin.close()  # end of jobs: the helper exits
            self.proc.wait(timeout)
        except (OSError, subprocess.TimeoutExpired):
            self.proc.kill()
            self.proc.wait()
        finally:
            self.proc.stdout.close()


_helpers: list[_Helper] = []
_owner = os.getpid()
_starts = 0  # helpers started by this process
_state = threading.Lock()


def _live_helpers(wanted: int, modules: Sequence[str] = ()) -> list[_Helper]:
    """The helpers of this process, started up to ``wanted``; dead ones dropped."""
    global _owner, _starts
    with _state:
        if os.getpid() != _owner:  # a forked child: the helpers belong to the parent
            _helpers.clear()
            _owner, _starts = os.getpid(), 0
        for h in [h for h in _helpers if h.proc.poll() is not None]:
            _helpers.remove(h)
            _log.warning("contwrench helper process %d exited (code %s); batches use one process less",
                         h.proc.pid, h.proc.returncode)
        while len(_helpers) < wanted and _starts < 2 * wanted:  # one that keeps failing is not restarted
            _starts += 1
            try:
                _helpers.append(_Helper(modules))
            except OSError as exc:
                _log.warning("contwrench helper process could not start (%s); batches run in one process", exc)
                break
        return list(_helpers[:wanted])


def start_helpers(wait: float = 0.0, modules: Sequence[str] = ("contwrench_ros.estimation.estimator",)) -> int:
    """Start the helpers now rather than on the first large batch; wait up to ``wait`` s; how many are ready."""
    helpers = _live_helpers(process_count(), modules) if process_count() > 1 else []
    deadline = time.monotonic() + wait
    return sum(h.poll_ready(max(0.0, deadline - time.monotonic())) for h in helpers)


def stop_helpers() -> None:
    """Stop every helper process (the next large batch starts them again)."""
    global _starts
    with _state:
        helpers = list(_helpers) if os.getpid() == _owner else []
        _helpers.clear()
        _starts = 0
    for h in helpers:
        h.stop()


atexit.register(stop_helpers)


def _function_name(func: RowFunction) -> str:
    name = f"{func.__module__}:{func.__qualname__}"
    if not func.__module__.startswith("contwrench_ros.") or "." in func.__qualname__:
        raise ValueError(f"map_rows: {name} must be a module-level function of contwrench_ros")
    return name


def map_rows(func: RowFunction, inputs: Sequence[np.ndarray], n_out: int,
             args: tuple = (), min_rows: int = MIN_PARALLEL_ROWS, wait: float = 0.0) -> tuple[np.ndarray, dict]:
    """``func(*inputs, *args)`` over a batch, split by rows between the ready helpers (and this process).

    ``func`` is a module-level function of this package that takes float
    arrays with one row per sample (n, k_i) and returns float outputs
    (n, n_out) and a dict {row: value} of extras (for instance the reasons
    of rejected rows), each row independent of the others.  Returns the
    outputs (N, n_out) and the extras of all rows, as if ``func`` had run on
    the whole batch here.  Batches below ``min_rows`` run here.  ``wait``:
    seconds to wait for helpers that are still starting (worth it where a
    row costs milliseconds, as for the rod), else only the ready ones help.
    """
    name = _function_name(func)
    N = inputs[0].shape[0]
    helpers = []
    if N >= min_rows and process_count() > 1:
        deadline = time.monotonic() + wait
        helpers = [h for h in _live_helpers(process_count(), [func.__module__])
                   if h.poll_ready(max(0.0, deadline - time.monotonic())) and h.lock.acquire(False)]
    if not helpers:
        return func(*inputs, *args)
    try:
        step = ROUND_ROWS_PER_HELPER * len(helpers)
        if N <= step:
            return _split(func, name, inputs, n_out, args, helpers)
        out, extras = np.empty((N, n_out)), {}
        for start in range(0, N, step):
            part, more = _split(func, name, [x[start:start + step] for x in inputs], n_out, args, helpers)
            out[start:start + step] = part
            extras.update((start + row, value) for row, value in more.items())
        return out, extras
    finally:
        for h in helpers:
            h.lock.release()


def _split(func, name, inputs, n_out, args, helpers) -> tuple[np.ndarray, dict]:
    helpers = [h for h in helpers if h in _helpers]  # one dropped in an earlier round stays out
    N = inputs[0].shape[0]
    widths = [x.shape[1] for x in inputs]
    here = len(helpers) < process_count()  # with a helper per CPU this process only hands out and collects
    bounds = ([0] if not here else []) + np.linspace(0, N, len(helpers) + 1 + here).round().astype(int).tolist()
    jobs = []
    for h, lo, hi in zip(helpers, bounds[1:-1], bounds[2:]):
        try:
            *views, result = _layout(h.reserve((hi - lo) * (sum(widths) + n_out)), hi - lo, widths, n_out)
            for view, x in zip(views, inputs):
                view[...] = x[lo:hi]
            h.send({"rows": hi - lo, "widths": widths, "n_out": n_out, "function": name, "args": _encode(args)})
            jobs.append((h, lo, hi, result))
        except NoSharedMemory as exc:  # the helper is fine: only this share runs here
            _log.warning("contwrench: %s; those rows run in this process", exc)
            jobs.append((None, lo, hi, None))
        except (*_FAILURES, HelperFailed) as exc:
            _drop(h, f"job not sent ({exc})")
            jobs.append((None, lo, hi, None))
    out = np.empty((N, n_out))
    if here:
        out[:bounds[1]], extras = func(*(x[:bounds[1]] for x in inputs), *args)
    else:  # fault the result's pages in while the helpers work, not after
        out.fill(0.0)
        extras = {}
    for h, lo, hi, result in jobs:
        theirs = None
        if h is not None:
            try:
                theirs = dict(h.receive())
                out[lo:hi] = result
            except (*_FAILURES, HelperFailed) as exc:
                _drop(h, f"job failed:\n{exc}")
                theirs = None
        if theirs is None:  # the helper failed: its rows here
            out[lo:hi], theirs = func(*(x[lo:hi] for x in inputs), *args)
        extras.update({lo + j: v for j, v in theirs.items()})
    return out, extras


def _layout(buffer: np.ndarray, m: int, widths: Sequence[int], n_out: int) -> list[np.ndarray]:
    """Views (m, k_i) of each input, then (m, n_out) of the outputs, one after the other in ``buffer``."""
    views, offset = [], 0
    for k in [*widths, n_out]:
        views.append(buffer[offset:offset + m * k].reshape(m, k))
        offset += m * k
    return views


def _drop(h: _Helper, why: str) -> None:
    """Stop using a helper that failed; its rows, now and later, run elsewhere."""
    _log.warning("contwrench helper process %d: %s; its rows run in this process", h.proc.pid, why)
    with _state:
        if h in _helpers:
            _helpers.remove(h)
    h.proc.kill()
    h.proc.wait()


def write_json_line(stream, message: dict) -> None:
    """``message`` as one JSON line on the binary ``stream``, flushed (the helpers' protocol)."""
    stream.write(json.dumps(message).encode() + b"\n")
    stream.flush()


def _encode(value):
    """A job argument as JSON data: plain values, lists, mappings, float arrays, robots (their description)."""
    if isinstance(value, Robot):
        return {"robot": robot_to_dict(value)}  # robot_from_dict gives it back bit for bit
    if isinstance(value, dict):
        return {"mapping": {str(k): _encode(v) for k, v in value.items()}}
    if isinstance(value, np.ndarray):
        return {"array": value.tolist()}
    if isinstance(value, (list, tuple)):
        return [_encode(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f"map_rows: a {type(value).__name__} argument cannot be sent to a helper process")


_robots: dict[str, Robot] = {}  # the helper's robots, by description


def _decode(value):
    """The inverse of :func:`_encode` (lists stay lists)."""
    if isinstance(value, list):
        return [_decode(v) for v in value]
    if isinstance(value, dict) and "array" in value:
        return np.array(value["array"], dtype=float)
    if isinstance(value, dict) and "mapping" in value:
        return {k: _decode(v) for k, v in value["mapping"].items()}
    if isinstance(value, dict) and "robot" in value:
        key = json.dumps(value["robot"], sort_keys=True)
        if key not in _robots:
            _robots.clear()
            _robots[key] = robot_from_dict(value["robot"], source="robot sent to a helper")
        return _robots[key]
    return value


def _serve(stdin, stdout) -> None:
    """The helper's loop: one job per line on stdin, one reply per job on stdout, until EOF."""
    buffer = np.empty(0)
    for line in stdin:
        try:
            job = json.loads(line)
            if "map" in job:  # the parent's new shared buffer
                buffer = np.memmap(job["map"], dtype=float, mode="r+", shape=(job["size"],))
                reply = {"ok": None}
            else:
                module, _, qualname = job["function"].partition(":")
                if not module.startswith("contwrench_ros.") or not qualname.isidentifier():
                    raise ValueError(f"not a function of this package: {job['function']!r}")
                func = getattr(importlib.import_module(module), qualname)
                *views, result = _layout(buffer, job["rows"], job["widths"], job["n_out"])
                result[...], extras = func(*views, *_decode(job["args"]))
                reply = {"ok": sorted(extras.items())}
        except Exception:  # noqa: BLE001 - reported to the parent, which evaluates the rows itself
            reply = {"error": traceback.format_exc()}
        write_json_line(stdout, reply)


def _main(modules: Sequence[str]) -> None:
    """Helper entry point: import the modules, say ready, serve; stray prints go to stderr.

    Ctrl-C reaches the whole process group: the helper ignores it and ends
    with its parent (end of stdin), or quietly when the parent is gone.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    channel = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    for module in modules:
        importlib.import_module(module)
    channel.write(_READY)
    channel.flush()
    try:
        _serve(sys.stdin.buffer, channel)
    except BrokenPipeError:  # the parent died during a job
        os._exit(0)  # nothing to flush to


if __name__ == "__main__":
    _main(sys.argv[1:])
