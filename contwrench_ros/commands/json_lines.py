"""JSON Lines in and out for the line-by-line commands (``estimate``, ``forward``).

:func:`decode_object` and :func:`vector` read one line's object and its
number vectors strictly (no NaN or Infinity tokens, no booleans as numbers),
raising :class:`LineError` with the problem named; ``ENCODER`` writes lines
that refuse non-finite numbers.

:func:`json_lines_io` opens the input (a file, or standard input for ``None``
or ``-``) and the output (standard output, or a file written atomically: a
hidden partial file beside it, moved into place only when the run completes,
removed otherwise), so a failed run never leaves half an output file.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import sys
from pathlib import Path
from typing import IO, Iterator

from contwrench_ros.cli import CommandError
from contwrench_ros.cli import output_path as checked_output

__all__ = ["json_lines_io", "LineError", "decode_object", "vector", "ENCODER"]


@contextlib.contextmanager
def json_lines_io(input_path: str | None, output_path: str | None) -> Iterator[tuple[IO[bytes], IO[str]]]:
    """``(source, sink)``: binary input lines and a text output; errors name the file."""
    if input_path is None or input_path == "-":
        source: IO[bytes] = sys.stdin.buffer
        close_source = False
    else:
        try:
            source = open(input_path, "rb")
        except OSError as exc:
            raise CommandError(f"{input_path}: cannot read input: {exc.strerror or exc}") from None
        close_source = True
    tmp_path: Path | None = None
    try:
        if output_path is None or output_path == "-":
            sink: IO[str] = sys.stdout
        else:
            target = checked_output(output_path, "--output")
            if target.is_dir():
                raise CommandError(f"{target}: is a directory, expected an output file name")
            tmp_path = target.with_name(f".{target.name}.partial{os.getpid()}")
            try:
                sink = open(tmp_path, "w", encoding="utf-8")
            except OSError as exc:
                raise CommandError(f"{target}: cannot write output: {exc.strerror or exc}") from None
        completed = False
        try:
            yield source, sink
            completed = True
        finally:
            if tmp_path is not None:
                sink.close()
                if completed:
                    os.replace(tmp_path, output_path)
                else:
                    tmp_path.unlink(missing_ok=True)
    finally:
        if close_source:
            source.close()


class LineError(ValueError):
    """One input line cannot be used; the message names the problem."""


def _reject_constant(token: str) -> float:
    raise LineError(f"non-finite number {token} is not allowed")


_NUMBER_TYPES = {int, float}
_DECODER = json.JSONDecoder(parse_constant=_reject_constant)
ENCODER = json.JSONEncoder(allow_nan=False)


def vector(sample: dict, key: str, size: int) -> list[float]:
    """``sample[key]`` as a list of ``size`` finite numbers; :class:`LineError` naming the problem."""
    if key not in sample:
        raise LineError(f"missing key {key!r}")
    value = sample[key]
    if not isinstance(value, list):
        raise LineError(f"{key}: expected a list of {size} numbers, got {type(value).__name__}")
    if len(value) != size:
        raise LineError(f"{key}: expected {size} values, got {len(value)}")
    # fast path: plain numbers with a finite sum (overflow or a bad value falls through to the check)
    try:
        if {*map(type, value)} <= _NUMBER_TYPES and math.isfinite(sum(value)):
            return value
    except OverflowError:  # an integer beyond the float range
        pass
    out = []
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise LineError(f"{key}[{i}]: expected a number, got {type(v).__name__} {json.dumps(v)[:40]}")
        try:
            f = float(v)
        except OverflowError:  # an integer literal beyond the float range
            f = math.inf
        if not math.isfinite(f):  # e.g. 1e400 overflows to inf
            raise LineError(f"{key}[{i}]: non-finite number {repr(v)[:40]} is not allowed")
        out.append(f)
    return out


def decode_object(raw: bytes, expected: str) -> dict:
    """The JSON object of one input line; :class:`LineError` naming the problem.

    ``expected`` describes the object in the message for a blank line (for
    example ``{"psi": [...], "tau": [...]}``).
    """
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise LineError(f"not valid UTF-8 ({exc.reason} at byte {exc.start})") from None
    if not text.strip():
        raise LineError(f"blank line (expected a JSON object {expected})")
    try:
        sample = _DECODER.decode(text)
    except LineError:
        raise
    except json.JSONDecodeError as exc:
        raise LineError(f"malformed JSON: {exc.msg} (column {exc.colno})") from None
    except RecursionError:
        raise LineError("malformed JSON: nested too deeply") from None
    except ValueError as exc:  # e.g. an integer literal beyond Python's digit limit
        raise LineError(f"malformed JSON: {str(exc).splitlines()[0][:80]}") from None
    if not isinstance(sample, dict):
        raise LineError(f"expected a JSON object, got {type(sample).__name__}")
    return sample
