"""Settings of a child process of :class:`contwrench_ros.core.pool.ChildPool`, made on import.

Imported first in every local child (before numpy, unless the parent's main
script imported numpy at its top):

* one BLAS/OpenMP thread: a child is one core's worth of work;
* glibc's heap trimming off and its mmap threshold fixed (``mallopt``): with
  the defaults a batch's temporaries go back to the kernel after each block
  and are faulted in again, about 5000 page faults per 100,000 samples, a
  fifth of a block's time on the project machine;
* Ctrl-C ignored: a terminal's SIGINT reaches the whole process group, and
  the parent decides (it ends its children when it stops);
* ``CONTWRENCH_WORKERS=1``: a child computes its rows itself and starts no
  helpers of its own;
* it ends when its parent is gone (killed outright, no clean-up): a watch
  thread sees the parent process change and exits.  The pool's pipes do not
  say so, since every child holds their write ends too.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import threading
import time

for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")
os.environ["CONTWRENCH_WORKERS"] = "1"

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters
TRIM_THRESHOLD = 256 * 1024 * 1024
MMAP_THRESHOLD = 32 * 1024 * 1024


def _tune_malloc() -> bool:
    """glibc: trim only above 256 MB free, mmap only blocks above 32 MB; False elsewhere."""
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        return bool(libc.mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD)) and bool(
            libc.mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD))
    except (OSError, AttributeError):  # not glibc
        return False


MALLOC_TUNED = _tune_malloc()
try:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
except ValueError:  # imported outside the main thread (a Dask worker's task): leave its signals alone
    pass


PARENT_CHECK_S = 0.5


def _end_with_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(PARENT_CHECK_S)
    os._exit(0)  # nothing to hand back to: the parent is gone


threading.Thread(target=_end_with_parent, args=(os.getppid(),), name="end-with-parent", daemon=True).start()
