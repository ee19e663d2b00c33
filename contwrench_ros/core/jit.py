"""The package's numba wrapper: ``njit`` with an on-disk cache where one is writable.

Shared by the compiled fast paths of the models (the Cosserat shooting pass,
:mod:`contwrench_ros.models.cosserat.jit`, and the constant-curvature
single-sample kernel, :mod:`contwrench_ros.models.constant_curvature._jit_one`).
``cache=True`` stores the machine code in ``__pycache__`` next to the
compiled module, or in numba's user cache directory (``NUMBA_CACHE_DIR`` or
``~/.cache/numba``) when that is not writable; where neither is writable
numba refuses to cache and the kernels are compiled without a cache, once
per process, which is logged.  ``CONTWRENCH_NO_JIT=1`` in the environment
(:data:`NO_JIT_ENV`) makes the models run their numpy / float paths.
numba is an optional dependency: this module imports it on the first
:func:`njit`, so that a module with compiled kernels fails to import
(ImportError) without it and its caller falls back.
"""
from __future__ import annotations

import logging
import os

__all__ = ["njit", "NO_JIT_ENV", "jit_requested"]

NO_JIT_ENV = "CONTWRENCH_NO_JIT"
_STATE = {"cached": True}  # False once no cache directory was writable (compiled once per process)


def jit_requested() -> bool:
    """False when ``CONTWRENCH_NO_JIT`` is set to anything but '' or '0'."""
    return os.environ.get(NO_JIT_ENV, "").strip() in ("", "0")


def njit(*signature, **options):
    """numba.njit with ``cache=True``, or without a cache where numba finds no writable cache directory.

    A signature (numba's string form) compiles eagerly, at decoration, and
    makes the kernel refuse other argument types instead of compiling them.
    """
    import numba

    def wrap(fn):
        try:
            return numba.njit(*signature, cache=True, **options)(fn)
        except RuntimeError as exc:  # "cannot cache function ...: no locator available"
            if _STATE["cached"]:
                logging.getLogger(__name__).info("numba cache unavailable (%s); compiling once per process", exc)
            _STATE["cached"] = False
            return numba.njit(*signature, cache=False, **options)(fn)
    return wrap
