"""JSON Lines in and out for the line-by-line commands (``estimate``, ``forward``).

:func:`json_lines_io` opens the input (a file, or standard input for ``None``
or ``-``) and the output (standard output, or a file written atomically: a
hidden partial file beside it, moved into place only when the run completes,
removed otherwise), so a failed run never leaves half an output file.
"""
from __future__ import annotations

import contextlib
import os
import sys
from pathlib import Path
from typing import IO, Iterator

from contwrench_ros.cli import CommandError
from contwrench_ros.cli import output_path as checked_output

__all__ = ["json_lines_io"]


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
