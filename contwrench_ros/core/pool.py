"""Child processes, one way: ``concurrent.futures`` executors that survive a lost worker.

Everything of this package that runs in another process goes through here:
the row batches of :mod:`contwrench_ros.core.parallel`, the online rod
worker (:mod:`contwrench_ros.online.rod_worker`) and the chunks of
``contwrench process DIR`` (:mod:`contwrench_ros.commands.archive`).

* :class:`ChildPool` is a :class:`concurrent.futures.ProcessPoolExecutor`
  whose children are *spawned* (never forked: a process that runs DDS
  threads must not fork) and import :mod:`contwrench_ros.core.child` first,
  which gives each child one BLAS thread (one core per process) and
  glibc's heap trimming off.  A task whose worker died (``BrokenProcessPool``)
  is submitted again to a fresh pool, up to ``retries`` times, so a killed
  child loses no task; any other exception is the task's own and reaches the
  caller with its traceback.
* With ``scheduler`` (the address of an existing Dask cluster,
  ``tcp://host:8786``) the same :meth:`ChildPool.submit` runs the task on the
  cluster (``distributed.Client.get_executor``); Dask re-runs a task whose
  worker died.  Dask is optional: without it only the local pool exists.

Tasks are module-level functions of this package and their arguments are
pickled; large arrays go through :mod:`multiprocessing.shared_memory`
(:mod:`contwrench_ros.core.parallel`).  No rclpy here.
"""
from __future__ import annotations

import concurrent.futures as cf
import os
import threading
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import context as _mp_context
from multiprocessing import spawn as _mp_spawn
from typing import Any, Callable

__all__ = ["ChildPool", "SchedulerError", "usable_cpus", "DEFAULT_RETRIES"]

DEFAULT_RETRIES = 2  # a task whose worker died runs again at most this often


_CHILD_NAME = "contwrench-child"


class _ChildProcess(_mp_context.SpawnProcess):
    """A spawned process that does not run the caller's main script again (see :func:`_preparation`)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.name = f"{_CHILD_NAME}-{self.name}"


class _ChildContext(_mp_context.SpawnContext):
    Process = _ChildProcess


_spawn_preparation = _mp_spawn.get_preparation_data


def _preparation(name: str) -> dict:
    """multiprocessing's spawn data, without the main script for this package's children.

    A spawned child normally imports the parent's ``__main__`` again, so a
    script without an ``if __name__ == "__main__":`` guard would run twice;
    the children here only run functions of this package, as the helpers
    started with ``subprocess`` did before, so a caller needs no guard.
    """
    data = _spawn_preparation(name)
    if name.startswith(_CHILD_NAME):
        data.pop("init_main_from_path", None)
        data.pop("init_main_from_name", None)
    return data


_mp_spawn.get_preparation_data = _preparation


class SchedulerError(RuntimeError):
    """The Dask scheduler cannot be reached, or Dask is not installed."""


def usable_cpus() -> int:
    """The CPUs this process may run on (``os.sched_getaffinity``), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # a system without it
        return max(1, os.cpu_count() or 1)


class ChildPool:
    """``workers`` spawned child processes (default the usable CPUs), or a Dask cluster.

    ``initializer(*initargs)`` runs once in each local child (not on Dask).
    Use as a context manager or call :meth:`shutdown`.
    """

    def __init__(self, workers: int | None = None, *, scheduler: str | None = None,
                 retries: int = DEFAULT_RETRIES, initializer: Callable | None = None,
                 initargs: tuple = ()) -> None:
        if workers is not None and workers < 1:
            raise ValueError(f"workers: expected a whole number >= 1, got {workers}")
        self.scheduler = scheduler
        self.retries = int(retries)
        self._initializer, self._initargs = initializer, initargs
        self._lock = threading.Lock()
        self._client = None
        self._closed = False
        if scheduler is not None:
            self._client = _dask_client(scheduler)
            self._executor = self._client.get_executor(pure=False)
            self.workers = max(1, sum(1 for _ in self._client.scheduler_info().get("workers", {})))
        else:
            self.workers = int(workers) if workers is not None else usable_cpus()
            self._executor = self._new_local()
        self.restarts = 0  # local pools replaced after a lost worker

    def _new_local(self) -> cf.ProcessPoolExecutor:
        return cf.ProcessPoolExecutor(self.workers, mp_context=_ChildContext(), initializer=_start_child,
                                      initargs=(self._initializer, self._initargs))

    def submit(self, fn: Callable, *args: Any) -> cf.Future:
        """``fn(*args)`` in a child; a future of its result (re-run where its worker died)."""
        outer: cf.Future = cf.Future()
        outer.set_running_or_notify_cancel()
        self._start(outer, fn, args, self.retries)
        return outer

    def _start(self, outer: cf.Future, fn: Callable, args: tuple, left: int) -> None:
        with self._lock:
            if self._closed:
                outer.set_exception(RuntimeError("the pool was shut down"))
                return
            executor = self._executor
        try:
            inner = executor.submit(fn, *args)
        except BrokenProcessPool:
            self._renew(executor)
            if left > 0:
                self._start(outer, fn, args, left - 1)
            else:
                outer.set_exception(BrokenProcessPool("the child processes died"))
            return
        except RuntimeError as exc:  # shut down meanwhile
            outer.set_exception(exc)
            return
        inner.add_done_callback(lambda done: self._settle(outer, done, executor, fn, args, left))

    def _settle(self, outer, done, executor, fn, args, left) -> None:
        if done.cancelled():
            outer.set_exception(cf.CancelledError("the task was cancelled"))
            return
        exc = done.exception()
        if isinstance(exc, BrokenProcessPool):
            self._renew(executor)
        if isinstance(exc, BrokenProcessPool) and left > 0:
            threading.Thread(target=self._start, args=(outer, fn, args, left - 1), daemon=True).start()
        elif exc is not None:
            outer.set_exception(exc)
        else:
            outer.set_result(done.result())

    def _renew(self, broken) -> None:
        """Replace a broken local pool (once, however many of its tasks report it)."""
        with self._lock:
            if self._closed or self._executor is not broken or self._client is not None:
                return
            self._executor = self._new_local()
            self.restarts += 1
        # not here: this may be the broken pool's own thread, which holds the lock its shutdown takes
        threading.Thread(target=broken.shutdown, kwargs={"wait": False, "cancel_futures": True},
                         daemon=True).start()

    @property
    def broken(self) -> bool:
        """A local pool whose child died and that no task has replaced yet (Dask: never)."""
        with self._lock:
            executor, client = self._executor, self._client
        return client is None and bool(getattr(executor, "_broken", False))

    def shutdown(self, cancel: bool = False) -> None:
        """End the children (``cancel``: drop the tasks not started)."""
        with self._lock:
            self._closed = True
            executor, client = self._executor, self._client
        if client is not None:
            executor.shutdown(wait=not cancel)
            client.close()
        else:
            executor.shutdown(wait=not cancel, cancel_futures=cancel)

    def __enter__(self) -> "ChildPool":
        return self

    def __exit__(self, *exc) -> None:
        self.shutdown(cancel=exc[0] is not None)


def _dask_client(address: str):
    try:
        from distributed import Client
        from distributed.comm.addressing import parse_address
        from distributed.comm.registry import backends
    except ImportError:
        raise SchedulerError("--scheduler needs Dask (pip install 'dask[distributed]'); "
                             "without it use --workers N") from None
    scheme = parse_address(address)[0]
    if scheme not in backends:  # said before a Client exists (a failed one hangs in its __del__)
        raise SchedulerError(f"Dask scheduler {address}: unknown address scheme {scheme!r} "
                             f"(known: {', '.join(sorted(backends))})")
    try:
        return Client(address, timeout=10, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise SchedulerError(f"Dask scheduler {address}: {exc}") from None


def _start_child(initializer, initargs) -> None:
    """First thing in a local child: the child's settings, then the caller's initializer."""
    from contwrench_ros.core import child  # noqa: F401 - its import sets the environment

    if initializer is not None:
        initializer(*initargs)
