"""``contwrench estimate``: tip wrenches from JSON Lines samples (eqs. (15)-(17)).

Input: JSON Lines (standard input by default), one sample per line,
``{"psi": [2n numbers], "tau": [3n numbers]}``; other keys are ignored.
With ``--configuration-source joint_positions`` the lines are
``{"q": [3n numbers], "tau": [3n numbers]}`` (joint values, no tracker; every
model: constant curvature through psi(q), the rod by fitting its own q).
With ``--configuration-source fused`` (the rod only) the lines carry both,
``{"q": [3n], "psi": [2n], "tau": [3n]}``, and the rod fits q and the tracker's
end-disk tilts in one least squares, each weighed by its noise
(``--encoder-std`` m, ``--tracker-std`` rad, the sensors' data sheets).
Lines are independent samples (the rod starts each cold, from the unloaded
rod under its tau) unless ``--stream`` says they are one time series (warm
starts from the line before).  A line may carry ``"sliding": [3n]``, each
backbone's sliding direction (+1 toward the base, q decreasing; -1 away from
it; 0 unknown), for a model that models friction (the rod, with
``friction_coefficient`` > 0); with ``--stream`` and friction a line without
it gets the directions from the history of q (``--sliding-threshold``,
:mod:`contwrench_ros.estimation.sliding`), else 0.  Constant curvature ignores
them (a note on standard error says so once when mu > 0).
Output: JSON Lines (standard output by default), exactly one line per input
line and in input order::

    {"ok": true, "force": [fx, fy, fz], "torque": [mx, my, mz],
     "chi": x, "rank": k, "cond": c, "residual": e}
    {"ok": false, "error": "line 7: tau: expected 9 values, got 8"}

With ``--joint-force-std S`` (N: one value for every load cell, or 3n
comma-separated values) and optionally ``--configuration-std S`` (rad: one
value or 2n) each ok line also has ``"covariance"``: the 6x6 first-order
covariance of ``[force, torque]`` (nested rows, N^2 / N^2 m / N^2 m^2; see
:mod:`contwrench_ros.estimation.covariance`).  Where the estimate is fine but the
covariance is undefined (configuration noise at a straight segment) the
line stays ok, without ``"covariance"``, and says why in
``"covariance_error"``.

A bad line (malformed JSON, not an object, a missing key, a wrong vector
length, a non-number, a non-finite number -- the ``NaN``/``Infinity`` tokens
that Python's json module would accept included --, a configuration outside
the model range, a blank line) gives an error line naming the line number and
the problem; it never stops the run and is never dropped.

Lines are read in batches (``--batch-size``, cut short when no more input
is waiting, so a slow producer is answered line by line); each batch is validated line by
line and the valid rows go to :func:`contwrench_ros.estimation.estimator.estimate_wrench`
in one vectorized call; the batch's output is written and flushed before the
next batch is read.  With ``--output FILE`` the output goes to a hidden
temporary sibling that is renamed to FILE only when the run completes.

Standard error gets ``read N lines: M estimated, K rejected`` (N = M + K).
Exit code 0 when the run completed, rejected lines or not (``--strict``: 3 if
any line was rejected); 2 for unusable arguments, input file or robot file.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import select
import sys
from typing import IO, Any, Iterator

import numpy as np

from contwrench_ros.cli import CommandError, add_robot_argument, load_robot_argument, parse_vector
from contwrench_ros.commands.json_lines import ENCODER as _ENCODER, LineError, decode_object, json_lines_io
from contwrench_ros.commands.json_lines import vector as _vector
from contwrench_ros.estimation.sliding import DEFAULT_PATH_THRESHOLD, DEFAULT_SLIDING_THRESHOLD

NAME = "estimate"
DEFAULT_BATCH_SIZE = 4096
EXIT_REJECTED = 3


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``contwrench estimate``."""
    from contwrench_ros.estimation.estimator import PRIORS

    p = subparsers.add_parser(
        NAME,
        help="estimate tip wrenches from JSON Lines samples {\"psi\": [...], \"tau\": [...]}",
        description="Estimate the tip wrench (Xu & Simaan 2010, eqs. (15)-(17)) for every "
                    "JSON Lines sample {\"psi\": [2n], \"tau\": [3n]} read from --input (default "
                    "standard input). Writes one JSON line per input line, in order: "
                    "{\"ok\": true, \"force\", \"torque\", \"chi\", \"rank\", \"cond\", \"residual\"} "
                    "or {\"ok\": false, \"error\"}. A summary goes to standard error. Exit code 0 "
                    "when the run completed (3 with --strict if a line was rejected), 2 for "
                    "unusable arguments.",
    )
    add_robot_argument(p)
    p.add_argument("--input", metavar="FILE", default=None,
                   help="JSON Lines input (default: standard input; '-' also means standard input)")
    p.add_argument("--output", metavar="FILE", default=None,
                   help="JSON Lines output (default: standard output); written to a temporary "
                        "name and renamed when complete")
    p.add_argument("--prior", choices=PRIORS, default="min_norm",
                   help="prior for rank-deficient J_nx^T (16): min_norm (default), force "
                        "(pure force at the reference point), direction (force along --direction)")
    add_model_arguments(p)
    add_max_chi_argument(p)
    p.add_argument("--direction", metavar="X,Y,Z", default=None,
                   help="force direction in {b1} for --prior direction")
    add_covariance_arguments(p)
    p.add_argument("--configuration-source", choices=("psi", "joint_positions", "fused"), default="psi",
                   help="psi (default): lines {\"psi\", \"tau\"}; joint_positions: lines {\"q\", \"tau\"} "
                        "(joint values [m], no tracker); fused (the rod): lines {\"q\", \"psi\", \"tau\"}, "
                        "encoders and tracker in one fit (needs --encoder-std and --tracker-std)")
    p.add_argument("--encoder-std", type=float, default=None, metavar="M",
                   help="with --configuration-source fused: the encoders' noise, 1-sigma [m]")
    p.add_argument("--tracker-std", type=float, default=None, metavar="RAD",
                   help="with --configuration-source fused: the tracker's noise per end-disk angle, 1-sigma [rad]")
    p.add_argument("--stream", action="store_true",
                   help="the lines are one time series: the rod warm-starts each from the one before "
                        "(default: independent lines, each started cold)")
    p.add_argument("--sliding-threshold", type=float, default=DEFAULT_SLIDING_THRESHOLD, metavar="M",
                   help="with --stream and friction (friction_coefficient > 0): a line without \"sliding\" "
                        "gets each backbone's direction from the history of q and tau "
                        "(contwrench_ros.estimation.sliding): q through a dead band of M metres "
                        f"(default {DEFAULT_SLIDING_THRESHOLD:g})")
    p.add_argument("--sliding-path-threshold", type=float, default=DEFAULT_PATH_THRESHOLD, metavar="M",
                   help="with --stream and friction: a change of a backbone's path (the held q less the line's "
                        f"stretch c tau) larger than M metres turns its direction (default {DEFAULT_PATH_THRESHOLD:g})")
    p.add_argument("--batch-size", type=int, default=DEFAULT_BATCH_SIZE, metavar="K",
                   help=f"lines per vectorized batch (default {DEFAULT_BATCH_SIZE})")
    p.add_argument("--strict", action="store_true",
                   help="exit with code 3 if any line was rejected")
    p.set_defaults(run=run)
    return p


def add_covariance_arguments(parser: argparse.ArgumentParser) -> None:
    """``--joint-force-std S`` and ``--configuration-std S``, shared with ``contwrench process``."""
    parser.add_argument("--joint-force-std", metavar="S", default=None,
                        help="load-cell noise, 1-sigma [N]: one value or 3n comma-separated values; adds "
                             "the 6x6 wrench covariance to the output")
    parser.add_argument("--configuration-std", metavar="S", default=None,
                        help="configuration noise, 1-sigma [rad]: one value or 2n comma-separated values "
                             "(needs --joint-force-std)")


def covariance_options(args: argparse.Namespace, robot) -> dict[str, Any] | None:
    """``joint_force_std`` / ``configuration_std`` for :func:`~contwrench_ros.estimation.covariance.estimate_with_covariance`,
    or None when no covariance was asked for; a CommandError names a bad option."""
    if args.joint_force_std is None:
        if args.configuration_std is not None:
            raise CommandError("--configuration-std needs --joint-force-std (give 0 for none)")
        return None
    out = {}
    for option, key, size, unit in (("--joint-force-std", "joint_force_std", robot.n_joints, "N"),
                                    ("--configuration-std", "configuration_std", robot.n_config, "rad")):
        text = getattr(args, key)
        if text is None:
            continue
        values = parse_vector(text, None, option)
        if len(values) not in (1, size):
            raise CommandError(f"{option}: expected one value or {size} values (one per entry, in {unit}) "
                               f"for a {robot.n_segments}-segment robot, got {len(values)}")
        if any(v < 0.0 for v in values):
            raise CommandError(f"{option}: standard deviations must be >= 0, got {text!r}")
        out[key] = values[0] if len(values) == 1 else values
    return out


def add_model_arguments(parser: argparse.ArgumentParser) -> None:
    """``--tool-offset X,Y,Z`` and ``--rcond R``, shared with ``contwrench index``."""
    parser.add_argument("--tool-offset", metavar="X,Y,Z", default=None,
                        help="tool point in the distal end-disk frame [m], e.g. 0,0,0.025 (the "
                             "paper's probe); the torque is taken about it")
    parser.add_argument("--rcond", type=float, default=None,
                        help="relative singular-value cut-off of the pseudo-inverse (default 1e-6)")


def add_max_chi_argument(parser: argparse.ArgumentParser) -> None:
    """``--max-chi C``: the amplification limit of an answer (shared with ``contwrench process``)."""
    from contwrench_ros.estimation.estimator import DEFAULT_MAX_CHI

    parser.add_argument("--max-chi", type=float, default=DEFAULT_MAX_CHI, metavar="C",
                        help="reject a sample whose chi (23) exceeds C newtons per newton: a load-cell "
                             f"error of 1 N could move its wrench by up to C N (default {DEFAULT_MAX_CHI:g}; "
                             "inf: no limit)")


def max_chi_option(args: argparse.Namespace) -> dict[str, float]:
    """``max_chi`` keyword argument from :func:`add_max_chi_argument`."""
    if not args.max_chi > 0.0:
        raise CommandError(f"--max-chi: must be > 0 (N per N), got {args.max_chi}")
    return {"max_chi": args.max_chi}


def model_options(args: argparse.Namespace) -> dict[str, Any]:
    """``tool_offset`` and ``rcond`` keyword arguments from :func:`add_model_arguments`."""
    from contwrench_ros.estimation.estimator import DEFAULT_RCOND

    rcond = DEFAULT_RCOND if args.rcond is None else args.rcond
    if not (math.isfinite(rcond) and 0.0 < rcond < 1.0):
        raise CommandError(f"--rcond: must lie in (0, 1), got {rcond}")
    tool = None if args.tool_offset is None else parse_vector(args.tool_offset, 3, "--tool-offset")
    return {"tool_offset": tool, "rcond": rcond}


# --------------------------------------------------------------------------- parsing (json_lines has the rest)


def parse_line(raw: bytes, n_config: int, n_joints: int, key: str = "psi") -> tuple[list[float], list[float]]:
    """``(psi, tau)`` (or ``(q, tau)`` with ``key="q"``, then ``n_config`` is 3n) of one JSON Lines sample;
    :class:`LineError` naming the problem."""
    return parse_sample(raw, n_config, n_joints, key)[:2]


def parse_sample(raw: bytes, n_config: int, n_joints: int, key: str = "psi"):
    """``(psi or q, tau, sliding or None)`` of one line: :func:`parse_line` and the optional ``"sliding"``."""
    sample = decode_object(raw, '{"%s": [...], "tau": [...]}' % key)
    return _vector(sample, key, n_config), _vector(sample, "tau", n_joints), _sliding_field(sample, n_joints)


def _sliding_field(sample: dict, size: int) -> list[int] | None:
    """The optional ``"sliding": [3n]`` of a line (each -1, 0 or +1), or None; :class:`LineError` when bad."""
    if "sliding" not in sample:
        return None
    value = sample["sliding"]
    if not isinstance(value, list) or len(value) != size:
        got = f"{len(value)} values" if isinstance(value, list) else type(value).__name__
        raise LineError(f"sliding: expected a list of {size} values -1, 0 or +1 (one per backbone), got {got}")
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v not in (-1, 0, 1):
            raise LineError(f"sliding[{i}]: expected -1, 0 or +1, got {json.dumps(v)[:40]}")
    return [int(v) for v in value]


# --------------------------------------------------------------------------- batches


def _batches(stream: IO[bytes], size: int) -> Iterator[list[bytes]]:
    """Lines of ``stream`` in batches of at most ``size``.

    A batch is also cut short when no more input is waiting (a pipe or a
    terminal that has gone quiet), so a slow producer gets its answers at once
    while a file or a fast producer still fills whole vectorized batches.
    """
    fd = stream.fileno()
    pending: list[bytes] = []
    rest = b""
    while True:
        chunk = os.read(fd, 1 << 16)
        if not chunk:
            break
        lines = (rest + chunk).split(b"\n")
        rest = lines.pop()
        pending.extend(line.rstrip(b"\r") for line in lines)
        while len(pending) >= size:
            yield pending[:size]
            pending = pending[size:]
        if pending and not select.select([fd], [], [], 0.0)[0]:
            yield pending
            pending = []
    if rest:
        pending.append(rest.rstrip(b"\r"))
    for start in range(0, len(pending), size):
        yield pending[start:start + size]


def _result_line(est, i: int) -> dict[str, Any]:
    force = [float(v) for v in est.force[i]]
    torque = [float(v) for v in est.torque[i]]
    chi, cond, resid = float(est.chi[i]), float(est.cond[i]), float(est.residual[i])
    if not all(math.isfinite(v) for v in force + torque + [chi, cond, resid]):
        raise LineError("estimate is not finite (degenerate configuration)")
    record = {"ok": True, "force": force, "torque": torque, "chi": chi, "rank": int(est.rank[i]),
              "cond": cond, "residual": resid}
    ambiguous = getattr(est, "ambiguous", None)
    if ambiguous is not None and bool(np.reshape(ambiguous, -1)[i]):  # the rod: another wrench fits as well
        alt = np.reshape(est.alternative_wrench, (-1, 6))[i]
        record["ambiguous"] = {"force": [float(v) for v in alt[:3]], "torque": [float(v) for v in alt[3:]]}
    return record


def _add_covariance(record: dict[str, Any], cov, i: int) -> dict[str, Any]:
    if not cov.valid[i]:
        record["covariance_error"] = str(cov.reason[i])
        return record
    P = cov.covariance[i]
    if not np.isfinite(P).all():  # never: the covariance of a finite estimate is finite; kept as a guard
        record["covariance_error"] = "covariance is not finite"
        return record
    record["covariance"] = P.tolist()
    return record


def _batch_sliding(robot, from_q: bool, x: np.ndarray, tau: np.ndarray, given: list, tracker) -> np.ndarray | None:
    """The sliding directions (N, 3n) of a batch's valid rows, or None (no line has one, no tracker).

    A line's own ``"sliding"`` counts; the others get the tracker's (``--stream`` with friction: the
    history of q, the backbone paths' q or constant curvature's q(psi)) or 0 (unknown).
    """
    from contwrench_ros.estimation.sliding import line_stretch
    from contwrench_ros.models.constant_curvature.kinematics import joint_values

    if tracker is None and all(g is None for g in given):
        return None
    out = np.zeros((x.shape[0], robot.n_joints), np.int8)
    if tracker is not None:  # q from the lines with the lines' stretch c tau, or q(psi) without
        with np.errstate(all="ignore"):
            q, stretch = (x, line_stretch(robot, tau)) if from_q else (joint_values(robot, x), None)
        out[:] = tracker.series(q, stretch)
    for j, g in enumerate(given):
        if g is not None:
            out[j] = g
    return out


def process_batch(robot, lines: list[bytes], first_line: int, options: dict,
                  noise: dict | None = None, tracker=None) -> list[dict[str, Any]]:
    """Output records for one batch, in order; one ``estimate_wrench`` call on the valid rows
    (``estimate_with_covariance`` with ``noise``).  ``tracker``: a
    :class:`~contwrench_ros.estimation.sliding.SlidingTracker` that gives the lines without a ``"sliding"``
    their backbones' sliding directions from the history of q (``--stream`` with friction)."""
    from contwrench_ros.estimation.covariance import estimate_with_covariance
    from contwrench_ros.estimation.estimator import estimate_from_joint_values, estimate_wrench

    options = dict(options)
    source = options.pop("configuration_source", "psi")
    from_q = source in ("joint_positions", "fused")
    stream = options.pop("stream", None)
    records: list[dict[str, Any] | None] = [None] * len(lines)
    rows, psis, taus, given, tracked = [], [], [], [], []
    for k, raw in enumerate(lines):
        try:
            if source == "fused":
                sample = decode_object(raw, '{"q": [...], "psi": [...], "tau": [...]}')
                psi, tau, sliding = (_vector(sample, "q", robot.n_joints), _vector(sample, "tau", robot.n_joints),
                                     _sliding_field(sample, robot.n_joints))
                tracked.append(_vector(sample, "psi", robot.n_config))
            else:
                psi, tau, sliding = parse_sample(raw, robot.n_joints if from_q else robot.n_config,
                                                 robot.n_joints, "q" if from_q else "psi")
        except LineError as exc:
            records[k] = {"ok": False, "error": f"line {first_line + k}: {exc}"}
            continue
        rows.append(k)
        psis.append(psi)
        taus.append(tau)
        given.append(sliding)
    if source == "fused" and rows:
        options["psi"] = np.array(tracked, float)
    if rows:
        sliding = _batch_sliding(robot, from_q, np.array(psis, float), np.array(taus, float), given, tracker)
        if sliding is not None:
            options["sliding"] = sliding
        if from_q:
            est, cov = estimate_from_joint_values(robot, np.array(psis), np.array(taus), stream=bool(stream),
                                                  **options), None
        elif noise is None:
            est, cov = estimate_wrench(robot, np.array(psis), np.array(taus), stream=stream, **options), None
        else:
            est, cov = estimate_with_covariance(robot, np.array(psis), np.array(taus), **noise, **options)
        for j, k in enumerate(rows):
            if not est.valid[j]:
                records[k] = {"ok": False, "error": f"line {first_line + k}: {est.reason[j]}"}
                continue
            try:
                records[k] = _result_line(est, j)
                if cov is not None:
                    _add_covariance(records[k], cov, j)
            except LineError as exc:
                records[k] = {"ok": False, "error": f"line {first_line + k}: {exc}"}
    return records  # type: ignore[return-value]


# --------------------------------------------------------------------------- run


def _options(args: argparse.Namespace) -> dict[str, Any]:
    options: dict[str, Any] = {"prior": args.prior, **model_options(args), **max_chi_option(args)}
    if args.prior == "direction":
        if args.direction is None:
            raise CommandError("--prior direction needs --direction X,Y,Z")
        direction = parse_vector(args.direction, 3, "--direction")
        if not any(direction):
            raise CommandError("--direction: must be a nonzero vector")
        options["direction"] = direction
    elif args.direction is not None:
        raise CommandError("--direction is only used with --prior direction")
    if args.batch_size < 1:
        raise CommandError(f"--batch-size: must be >= 1, got {args.batch_size}")
    options["configuration_source"] = args.configuration_source
    options.update(_fusion(args))
    options["stream"] = bool(args.stream)
    for flag, value in (("--sliding-threshold", args.sliding_threshold),
                        ("--sliding-path-threshold", args.sliding_path_threshold)):
        if not (math.isfinite(value) and value >= 0.0):
            raise CommandError(f"{flag}: must be a finite number >= 0 m, got {value}")
    return options


def _fusion(args: argparse.Namespace) -> dict[str, float]:
    """``tracker_weight`` for ``--configuration-source fused`` (from the two noise levels), else {}."""
    from contwrench_ros.models.cosserat.inverse import tilt_weight

    given = [flag for flag, v in (("--encoder-std", args.encoder_std), ("--tracker-std", args.tracker_std))
             if v is not None]
    if args.configuration_source != "fused":
        if given:
            raise CommandError(f"{given[0]} is only used with --configuration-source fused")
        return {}
    for flag, value, unit in (("--encoder-std", args.encoder_std, "m"), ("--tracker-std", args.tracker_std, "rad")):
        if value is None or not (math.isfinite(value) and value > 0.0):
            raise CommandError(f"--configuration-source fused needs {flag}: the sensor's noise, a finite "
                               f"number > 0 {unit}, got {value}")
    return {"tracker_weight": tilt_weight(args.encoder_std, args.tracker_std)}


def _friction(args: argparse.Namespace, robot):
    """The tracker of the sliding directions (``--stream`` and friction), or None; says once on standard
    error when the model ignores the robot's friction."""
    from contwrench_ros.estimation.estimator import friction_ignored, model_of
    from contwrench_ros.estimation.sliding import SlidingTracker

    note = friction_ignored(robot, model_of(robot))
    if note:
        print(f"contwrench estimate: {note}", file=sys.stderr)
    if args.stream and robot.friction_coefficient > 0.0:
        return SlidingTracker(robot.n_joints, args.sliding_threshold, args.sliding_path_threshold)
    return None


def run(args: argparse.Namespace) -> int:
    """Estimate every line of the input; see the module docstring."""
    options = _options(args)
    robot = load_robot_argument(args)
    noise = covariance_options(args, robot)
    if noise is not None and options["configuration_source"] != "psi":
        raise CommandError("--joint-force-std: the covariance is computed from psi; not available with "
                           f"--configuration-source {options['configuration_source']}")
    if options["configuration_source"] == "fused" and robot.model != "cosserat":
        raise CommandError(f"--configuration-source fused: the encoders and the tracker are fused by the rod; "
                           f"use --model cosserat (the robot's model is {robot.model})")

    tracker = _friction(args, robot)
    n_read = n_ok = 0
    with json_lines_io(args.input, args.output) as (source, sink):
        for batch in _batches(source, args.batch_size):
            records = process_batch(robot, batch, n_read + 1, options, noise, tracker)
            n_read += len(batch)
            n_ok += sum(1 for r in records if r["ok"])
            sink.write("".join(_ENCODER.encode(r) + "\n" for r in records))
            sink.flush()
    n_bad = n_read - n_ok
    print(f"contwrench estimate: read {n_read} lines: {n_ok} estimated, {n_bad} rejected",
          file=sys.stderr)
    return EXIT_REJECTED if (args.strict and n_bad) else 0
