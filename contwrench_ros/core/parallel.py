"""Large batches on every core: rows of a batch evaluated in child processes, through shared memory.

A batch estimate is many short numpy calls, and numpy holds the GIL between
them, so on the 2-core project machine a second thread adds 0-20 % while a
second process doubles the throughput (``bench/bench_floor.py`` measures
both).  :func:`map_rows` therefore splits a large batch by rows between
child processes, one per CPU, of the standard library's executor
(:class:`contwrench_ros.core.pool.ChildPool`, a spawned
``concurrent.futures.ProcessPoolExecutor``):

* the children ("helpers") are started on the first batch that is large
  enough, or by :func:`start_helpers`, and kept for the life of this
  process; each imports the modules it will run first.  Until they are
  ready, batches run here, so no call waits for a start-up (``wait``: as
  long as a caller is willing to);
* with a helper per CPU, this process only hands out the rows and collects
  the results; with fewer ready helpers it takes an equal share itself.
  Equal shares: sharing by the speed each process showed on the previous
  batch was tried, and on this noisy machine it chased the noise;
* a share's rows travel through a block of
  :mod:`multiprocessing.shared_memory`, one block per helper slot, kept and
  grown when a larger share needs it (a child maps a block once): the
  helper evaluates its rows in place and writes its outputs next to them.
  What is pickled is the function's name, the block's name and the plain
  arguments.  A batch of more than ROUND_ROWS_PER_HELPER rows per helper
  goes in rounds, so a block stays near 14 MB; where shared memory is short
  (a container's 64 MB ``/dev/shm``), that share runs here;
* a share whose helper fails or dies runs here, so a batch never loses rows
  (a bug in the evaluated function then raises here, with its own
  traceback); the pool replaces a dead child on the next batch.

The children's settings (one BLAS thread, glibc's heap trimming off, Ctrl-C
ignored) are those of every child of the package (:mod:`contwrench_ros.core.child`).
``CONTWRENCH_WORKERS`` sets the number of processes that compute (1: no
helpers, everything here; default: the usable CPUs, at most 4).  POSIX only
(elsewhere batches run in one process).  No rclpy and no fork of this
process: the children are spawned, which is safe in a process that runs
DDS threads.
"""
from __future__ import annotations

import atexit
import concurrent.futures as cf
import importlib
import logging
import os
import threading
import time
from multiprocessing import shared_memory
from typing import Any, Callable, Sequence

import numpy as np

from contwrench_ros.core.pool import ChildPool, usable_cpus

__all__ = ["MIN_PARALLEL_ROWS", "ROUND_ROWS_PER_HELPER", "NoSharedMemory", "HelperFailed", "process_count",
           "map_rows", "start_helpers", "stop_helpers", "helper_pids"]

MIN_PARALLEL_ROWS = 32_768  # below this a batch is cheaper than a helper's start-up (docs/performance.md)
ROUND_ROWS_PER_HELPER = 65_536  # a larger batch goes in rounds: a helper's block stays at 14 MB for 26 floats a row
MAX_PROCESSES = 4
BLOCK_PREFIX = "contwrench-"  # the names of the shared-memory blocks (files in /dev/shm)
_log = logging.getLogger(__name__)

RowFunction = Callable[..., "tuple[np.ndarray, dict[int, Any]]"]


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
    return max(1, min(MAX_PROCESSES, usable_cpus()))


class HelperFailed(RuntimeError):
    """A helper's share failed; the message is its traceback."""


class NoSharedMemory(OSError):
    """No room for a share's rows in shared memory: that share runs in the calling process."""


class _Helpers:
    """The pool of this process, which of its children are ready, and the shared blocks by slot."""

    def __init__(self, count: int, modules: Sequence[str]) -> None:
        self.count = count
        self.pool = ChildPool(count, retries=0)
        self.owner = os.getpid()
        self.lock = threading.Lock()  # one batch at a time uses the helpers
        self.blocks: dict[int, shared_memory.SharedMemory] = {}
        self.warmups: list[cf.Future] = []
        self.generation = self.pool.restarts
        self.warm(modules)

    def warm(self, modules: Sequence[str]) -> None:
        """One import task per child (the pool starts a child per task while none is idle)."""
        self.generation = self.pool.restarts
        self.warmups = [self.pool.submit(_warm, tuple(modules)) for _ in range(self.count)]

    def ready(self, wait: float, modules: Sequence[str]) -> int:
        """Children that have imported their modules (waits at most ``wait`` s for all of them).

        Counted by finished import tasks: one child may have done two while
        the other still starts, and then its share waits for the first.
        """
        if self.pool.restarts != self.generation:  # a child died: the pool was renewed
            self.warm(modules)
        cf.wait(self.warmups, timeout=max(0.0, wait))
        return sum(f.done() and f.exception() is None for f in self.warmups)

    def block(self, slot: int, floats: int) -> np.ndarray:
        """The block of ``slot``, grown to at least ``floats`` floats (a new block, the old one unlinked)."""
        shm = self.blocks.get(slot)
        if shm is None or shm.size < floats * 8:
            if shm is not None:
                _release(shm)
            try:
                shm = shared_memory.SharedMemory(f"{BLOCK_PREFIX}{os.getpid()}-{slot}-{time.monotonic_ns()}",
                                                 create=True, size=floats * 8)
            except OSError as exc:
                raise NoSharedMemory(f"{floats * 8 / 1e6:.0f} MB of shared memory: {exc}") from exc
            try:  # allocate now: a full /dev/shm is an error here, not a SIGBUS on the first write
                os.posix_fallocate(shm._fd, 0, floats * 8)
            except (OSError, AttributeError) as exc:
                _release(shm)
                raise NoSharedMemory(f"{floats * 8 / 1e6:.0f} MB of shared memory: {exc}") from exc
            self.blocks[slot] = shm
        return np.ndarray((shm.size // 8,), dtype=float, buffer=shm.buf)

    def stop(self) -> None:
        self.pool.shutdown(cancel=True)
        for shm in self.blocks.values():
            _release(shm)
        self.blocks.clear()


def _release(shm: shared_memory.SharedMemory) -> None:
    try:
        shm.close()
    except BufferError:  # a view is still alive: the mapping goes with it
        pass
    try:
        shm.unlink()
    except FileNotFoundError:
        pass


_helpers: _Helpers | None = None
_state = threading.Lock()


def _live_helpers(modules: Sequence[str]) -> _Helpers:
    global _helpers
    with _state:
        if _helpers is not None and _helpers.owner != os.getpid():  # a forked child: they are the parent's
            _helpers = None
        if _helpers is None or _helpers.count != process_count():
            if _helpers is not None:
                _helpers.stop()
            _helpers = _Helpers(process_count(), modules)
        return _helpers


def start_helpers(wait: float = 0.0, modules: Sequence[str] = ("contwrench_ros.estimation.estimator",)) -> int:
    """Start the helpers now rather than on the first large batch; wait up to ``wait`` s; how many are ready."""
    if process_count() < 2:
        return 0
    return _live_helpers(modules).ready(wait, modules)


def stop_helpers() -> None:
    """Stop every helper process and free the shared blocks (the next large batch starts them again)."""
    global _helpers
    with _state:
        helpers, _helpers = _helpers, None
    if helpers is not None and helpers.owner == os.getpid():
        helpers.stop()


def helper_pids() -> list[int]:
    """The process ids of the running helpers (for tests and benchmarks)."""
    helpers = _helpers
    if helpers is None:
        return []
    return sorted({f.result() for f in helpers.warmups if f.done() and f.exception() is None})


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
    if N < min_rows or process_count() < 2:
        return func(*inputs, *args)
    helpers = _live_helpers([func.__module__])
    ready = helpers.ready(wait, [func.__module__])
    if ready == 0 or not helpers.lock.acquire(blocking=False):  # none ready, or another batch has them
        return func(*inputs, *args)
    try:
        step = ROUND_ROWS_PER_HELPER * ready
        if N <= step:
            return _split(helpers, ready, func, name, inputs, n_out, args)
        out, extras = np.empty((N, n_out)), {}
        for start in range(0, N, step):
            part, more = _split(helpers, ready, func, name, [x[start:start + step] for x in inputs], n_out, args)
            out[start:start + step] = part
            extras.update((start + row, value) for row, value in more.items())
        return out, extras
    finally:
        helpers.lock.release()


def _split(helpers: _Helpers, ready: int, func, name, inputs, n_out, args) -> tuple[np.ndarray, dict]:
    N = inputs[0].shape[0]
    widths = [x.shape[1] for x in inputs]
    here = ready < helpers.count  # with a helper per CPU this process only hands out and collects
    bounds = ([0] if not here else []) + np.linspace(0, N, ready + 1 + here).round().astype(int).tolist()
    jobs = []
    for slot, (lo, hi) in enumerate(zip(bounds[1:-1], bounds[2:])):
        try:
            buffer = helpers.block(slot, (hi - lo) * (sum(widths) + n_out))
            *views, result = _layout(buffer, hi - lo, widths, n_out)
            for view, x in zip(views, inputs):
                view[...] = x[lo:hi]
            future = helpers.pool.submit(_run_share, helpers.blocks[slot].name, hi - lo, widths, n_out, name, args)
            jobs.append((future, lo, hi, result))
        except NoSharedMemory as exc:  # the helper is fine: only this share runs here
            _log.warning("contwrench: %s; those rows run in this process", exc)
            jobs.append((None, lo, hi, None))
    out = np.empty((N, n_out))
    if here:
        out[:bounds[1]], extras = func(*(x[:bounds[1]] for x in inputs), *args)
    else:  # fault the result's pages in while the helpers work, not after
        out.fill(0.0)
        extras = {}
    for future, lo, hi, result in jobs:
        theirs = None
        if future is not None:
            try:
                theirs = future.result()
                out[lo:hi] = result
            except Exception as exc:  # noqa: BLE001 - a dead child or an error there: its rows run here
                _log.warning("contwrench helper process: job failed (%s: %s); its rows run in this process",
                             type(exc).__name__, exc)
                theirs = None
        if theirs is None:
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


# ---------------------------------------------------------------------- in the helper
_attached: dict[str, shared_memory.SharedMemory] = {}  # the blocks this helper has mapped, by name


def _warm(modules: Sequence[str]) -> int:
    """Import the modules a helper will run; its process id."""
    for module in modules:
        importlib.import_module(module)
    return os.getpid()


def _block_view(name: str) -> np.ndarray:
    if name not in _attached:
        for old in [k for k in _attached if k.rsplit("-", 1)[0] == name.rsplit("-", 1)[0]]:
            try:  # the parent grew that slot's block: the old one is unlinked
                _attached.pop(old).close()
            except BufferError:
                pass
        _attached[name] = shared_memory.SharedMemory(name)
    shm = _attached[name]
    return np.ndarray((shm.size // 8,), dtype=float, buffer=shm.buf)


def _run_share(block: str, rows: int, widths: Sequence[int], n_out: int, function: str, args: tuple) -> dict:
    """One share in a helper: ``function`` on the rows in ``block``, outputs written next to them."""
    module, _, qualname = function.partition(":")
    if not module.startswith("contwrench_ros.") or not qualname.isidentifier():
        raise ValueError(f"not a function of this package: {function!r}")
    func = getattr(importlib.import_module(module), qualname)
    *views, result = _layout(_block_view(block), rows, widths, n_out)
    result[...], extras = func(*views, *args)
    return extras
