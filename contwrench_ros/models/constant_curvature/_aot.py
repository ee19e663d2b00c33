"""Ahead-of-time build of the one-sample kernels (:mod:`._jit_one`) into the extension ``_cc_aot``.

``make build`` runs ``python -m contwrench_ros.models.constant_curvature._aot``
with the installed package: numba's ``pycc`` compiles :func:`._jit_one.estimate3`
and :func:`._jit_one.configuration` (the same Python source as the JIT pair)
into ``_cc_aot.<platform>.so`` next to this file.  Importing that module needs
no numba: a process that uses it keeps numba's import and LLVM out of its
resident memory (the figures: docs/performance.md, issue 24).  The module also exports ``stamp()``, a hash
of ``_jit_one.py``'s bytes at build time: :func:`.model.compiled_kernels`
uses the module only when the stamp matches the source beside it (an edited
kernel falls back to the JIT until the next build).  Needs a C compiler
(numba links the module with setuptools); without one the build says so and
the JIT path remains.
"""
from __future__ import annotations

import hashlib
import sys
import warnings
from pathlib import Path

__all__ = ["MODULE", "source_stamp", "build"]

MODULE = "_cc_aot"
_SOURCE = Path(__file__).with_name("_jit_one.py")
_STAMP = 0  # set by build() before compiling: numba reads a global as a constant at compile time


def _stamp() -> int:
    return _STAMP


def source_stamp() -> int:
    """A 56-bit hash of ``_jit_one.py`` (the kernels' source), as an int64."""
    return int.from_bytes(hashlib.sha256(_SOURCE.read_bytes()).digest()[:7], "little")


def build(directory: Path | None = None) -> Path:
    """Compile ``_cc_aot`` into ``directory`` (default: this package's directory); returns the file."""
    with warnings.catch_warnings():  # pycc is "pending deprecation" since numba 0.57 (still in 0.68)
        warnings.simplefilter("ignore")
        from numba.pycc import CC

    from contwrench_ros.models.constant_curvature import _jit_one

    global _STAMP
    directory = Path(directory or Path(__file__).parent)
    _STAMP = source_stamp()
    cc = CC(MODULE)
    cc.output_dir = str(directory)
    cc.verbose = False
    cc.export("estimate3", _jit_one.ESTIMATE_SIGNATURE)(_jit_one.estimate3)
    cc.export("configuration", _jit_one.CONFIGURATION_SIGNATURE)(_jit_one.configuration)
    cc.export("stamp", "int64()")(_stamp)
    cc.compile()
    return directory / cc.output_file


if __name__ == "__main__":
    print(build(Path(sys.argv[1]) if len(sys.argv) > 1 else None))  # the path, for the Makefile
