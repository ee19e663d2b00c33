"""``contwrench forward``: the configuration under joint forces and a tip wrench (forward statics (13)).

Input: JSON Lines (standard input by default), one case per line,
``{"tau": [3n numbers], "wrench": [6 numbers]}`` (``wrench`` optional,
default zero: [fx, fy, fz, mx, my, mz] in {b1} about the end-disk centre);
other keys are ignored.  Output: JSON Lines, exactly one line per input line
and in input order::

    {"ok": true, "psi": [2n], "twist": [n], "q": [3n], "tip_position": [3],
     "tip_rotation": [[3], [3], [3]], "residual": e}
    {"ok": false, "error": "line 4: no convergence: ..."}

The mechanics model is the robot description's ``model:`` or ``--model``:
``constant_curvature`` solves the statics (15) for psi (Newton with a line
search; twist 0, q and the tip pose from the arcs), ``cosserat`` solves the
rod.  Each line starts from the previous line's solution (a stream changes
little between lines); after a line that fails the next one starts cold.  A
bad line (malformed JSON, a missing or wrong-length vector, a non-finite
number, no convergence) gets ``ok: false`` and never stops the run.
"""
from __future__ import annotations

import argparse
import math
import sys
from typing import Any

import numpy as np

from contwrench_ros.cli import add_robot_argument, load_robot_argument
from contwrench_ros.commands.json_lines import ENCODER as _ENCODER, LineError, decode_object
from contwrench_ros.commands.json_lines import vector as _vector
from contwrench_ros.commands.json_lines import json_lines_io

NAME = "forward"


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``contwrench forward``."""
    p = subparsers.add_parser(
        NAME,
        help="configuration under joint forces and a tip wrench: JSON Lines {\"tau\", \"wrench\"}",
        description="Forward statics (13) of Xu & Simaan 2010 for every JSON Lines case "
                    "{\"tau\": [3n], \"wrench\": [6] (optional, zero)} read from --input (default "
                    "standard input), with the robot's mechanics model (--model constant_curvature or "
                    "cosserat). Writes one line per input line, in order: {\"ok\": true, \"psi\", "
                    "\"twist\", \"q\", \"tip_position\", \"tip_rotation\", \"residual\"} or "
                    "{\"ok\": false, \"error\"}. Each line is warm-started from the previous solution.")
    add_robot_argument(p)
    p.add_argument("--input", metavar="FILE", default=None,
                   help="JSON Lines input (default: standard input; '-' also means standard input)")
    p.add_argument("--output", metavar="FILE", default=None,
                   help="JSON Lines output (default: standard output); written to a temporary "
                        "name and renamed when complete")
    p.set_defaults(run=run)
    return p


def parse_case(raw: bytes, n_joints: int) -> tuple[list[float], list[float]]:
    """``(tau, wrench)`` of one input line; :class:`LineError` naming the problem."""
    case = decode_object(raw, '{"tau": [...], "wrench": [...]}')
    tau = _vector(case, "tau", n_joints)
    wrench = _vector(case, "wrench", 6) if case.get("wrench") is not None else [0.0] * 6
    return tau, wrench


def solution_record(sol) -> dict[str, Any]:
    """The output line of one converged solution (a batch of one); LineError if not finite."""
    record = {
        "ok": True,
        "psi": sol.psi[0].tolist(), "twist": sol.twist[0].tolist(), "q": sol.q[0].tolist(),
        "tip_position": sol.tip_position[0].tolist(), "tip_rotation": sol.tip_rotation[0].tolist(),
        "residual": float(sol.residual[0]),
    }
    flat = record["psi"] + record["twist"] + record["q"] + record["tip_position"] + sum(record["tip_rotation"], [])
    if not all(math.isfinite(v) for v in flat + [record["residual"]]):
        raise LineError("solution is not finite")
    return record


class ForwardStream:
    """Forward statics of a stream of cases, each warm-started from the previous converged one."""

    def __init__(self, robot) -> None:
        from contwrench_ros.models import get_model

        self.robot = robot
        self.model = get_model(robot.model)
        self.previous = None

    def solve(self, tau: list[float], wrench: list[float]) -> dict[str, Any]:
        """The output record (without the line number) of one case."""
        try:
            sol = self.model.forward(self.robot, np.array([tau]), np.array([wrench]), warm_start=self.previous)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            self.previous = None
            raise LineError(f"forward statics failed: {exc}") from None
        if not bool(sol.converged[0]):
            self.previous = None
            reason = "" if sol.reason is None else str(sol.reason[0])
            raise LineError(reason or "forward statics did not converge")
        record = solution_record(sol)
        self.previous = sol
        return record


def run(args: argparse.Namespace) -> int:
    """Solve every line of the input; see the module docstring."""
    robot = load_robot_argument(args)
    stream = ForwardStream(robot)
    n_read = n_ok = 0
    with json_lines_io(args.input, args.output) as (source, sink):
        for raw in source:
            n_read += 1
            try:
                tau, wrench = parse_case(raw.rstrip(b"\r\n"), robot.n_joints)
                record = stream.solve(tau, wrench)
                n_ok += 1
            except LineError as exc:
                stream.previous = None  # the next line starts cold
                record = {"ok": False, "error": f"line {n_read}: {exc}"}
            sink.write(_ENCODER.encode(record) + "\n")
            sink.flush()
    print(f"contwrench forward: read {n_read} lines: {n_ok} solved, {n_read - n_ok} rejected "
          f"(model {robot.model})", file=sys.stderr)
    return 0
