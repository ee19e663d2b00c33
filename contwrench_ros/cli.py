"""The ``contwrench`` command line: a thin adapter over the mechanics core.

Each subcommand lives in ``contwrench_ros/commands/<name>.py`` and provides
``add_parser(subparsers)`` (registering its own arguments and ``--help``)
and ``run(args) -> int``.  Every subcommand that needs a robot takes
``--robot ROBOT.yaml`` (default: the installed Table II preset) and
``--model NAME`` (the mechanics model, default the description's ``model:``).
Output files are named by ``--out PATH`` (``estimate`` writes its JSON Lines
to ``--output FILE`` or standard output).  Errors are one line on standard error,
naming the file and the problem, with exit code 2 (bad input) or 1 (failure).
"""
from __future__ import annotations

import argparse
from pathlib import Path
import importlib
import sys
from typing import Sequence

# Subcommands in the order ``contwrench --help`` lists them (``archive`` adds the options of many
# recordings to ``process``: it is no subcommand of its own).
SUBCOMMANDS = (
    "estimate", "forward", "index", "synth", "process", "archive", "experiment1", "map", "palpation",
    "calibrate", "plot",
)


class CommandError(Exception):
    """A subcommand cannot go on; the message is printed as one line."""

    def __init__(self, message: str, exit_code: int = 2) -> None:
        super().__init__(message)
        self.exit_code = exit_code


def output_path(text: str, option: str = "--out") -> Path:
    """An output path of a command, checked before any work: its parent directory must exist.

    The one rule of every writer (``synth``, ``process``, ``calibrate``, ``map``, ``palpation``,
    ``plot``, ``experiment1``, ``estimate``/``forward --output``): a missing parent is exit 2 with
    "parent directory ... does not exist"; an output directory itself may be new (it is created).
    """
    out = Path(text)
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise CommandError(f"{option} {out}: parent directory {parent} does not exist")
    return out


def add_robot_argument(parser: argparse.ArgumentParser) -> None:
    """``--robot ROBOT.yaml`` with the Table II preset as default, and ``--model NAME``."""
    parser.add_argument("--robot", metavar="ROBOT.yaml", default=None,
                        help="robot description (default: the installed Table II preset xu_simaan_2010)")
    parser.add_argument("--model", metavar="NAME", default=None,
                        help="mechanics model that estimates or simulates (default: the robot "
                             "description's model:, else constant_curvature)")


def load_robot_argument(args: argparse.Namespace):
    """The Robot named by ``--robot`` (or the default preset), its model set by ``--model``.

    CommandError on failure, naming the file or listing the models.
    """
    from contwrench_ros.core.robot import RobotDescriptionError, load_preset, load_robot

    try:
        robot = load_preset() if args.robot is None else load_robot(args.robot)
    except RobotDescriptionError as exc:
        raise CommandError(str(exc)) from None
    from contwrench_ros.models import get_model

    name = getattr(args, "model", None)
    where = "--" if name is not None else f"{args.robot or 'the default preset'}: "
    try:  # get_model's ValueError: "model: unknown model 'x'; the models are: ..."
        robot = robot.replace(model=get_model(robot.model if name is None else name).name)
    except ValueError as exc:
        raise CommandError(f"{where}{exc}") from None
    return robot


def parse_vector(text: str, size: int | None, what: str) -> list[float]:
    """Parse ``"a,b,c"`` into floats; CommandError naming ``what`` on failure."""
    import math

    try:
        values = [float(v) for v in text.replace(" ", "").split(",") if v != ""]
    except ValueError:
        raise CommandError(f"{what}: expected comma-separated numbers, got {text!r}") from None
    if size is not None and len(values) != size:
        raise CommandError(f"{what}: expected {size} values, got {len(values)}")
    if not all(math.isfinite(v) for v in values):
        raise CommandError(f"{what}: values must be finite, got {text!r}")
    return values


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="contwrench",
        description="Intrinsic wrench sensing for multi-segment continuum robots "
                    "(Xu & Simaan, IEEE T-RO 2010): estimate tip wrenches from backbone loads, "
                    "evaluate the performance index, process bags, reproduce the paper.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in SUBCOMMANDS:
        try:
            module = importlib.import_module(f"contwrench_ros.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"contwrench_ros.commands.{name}":
                raise
            continue
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``contwrench`` and ``python -m contwrench_ros``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except CommandError as exc:
        print(f"contwrench {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
