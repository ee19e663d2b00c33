"""``contwrench synth``: write a simulated experiment to a rosbag2 bag.

The scenario (``contwrench_ros.sim.scenarios``) is built exactly as the live
``load_cell_sim`` node builds it, so the same scenario, settings and seed give
the same numbers.  Topics: ``/joint_forces`` (effort = measured tau [N],
position = q [m]), ``/configuration`` (position = psi [rad]) and
``/wrench_truth`` (the applied wrench, {b1}), all stamped
``start_time + t``.  The bag is written atomically (``bags.write_bag``).

With ``--model cosserat`` the scenario's poses are targets: their
constant-curvature actuation forces (zero load, plus ``--preload``) drive
the Cosserat rod, solved at ``--solve-rate`` Hz (and at every edge of a held
or jumping stretch) and interpolated in between
(:func:`contwrench_ros.sim.simulation.plant_samples`); a progress bar goes to
standard error.  The constant-curvature default is unchanged.
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path
import numpy as np

from contwrench_ros.cli import CommandError, add_robot_argument, load_robot_argument, parse_vector
from contwrench_ros.sim.simulation import scenario_series

NAME = "synth"
DEFAULT_START_TIME = 1_700_000_000.0  # s; header stamp of the first sample
DEFAULT_FRAME_ID = "b1"

#: The sample bags shipped in ``bags/`` (``bags/make_samples.sh`` regenerates them):
#: name -> ``contwrench synth`` arguments (fixed seeds, so the arrays are reproducible).
SAMPLE_BAGS = {
    "table3": ["--scenario", "table3", "--rate", "100", "--noise-std", "0.005",
               "--resolution", "0.0049", "--seed", "1"],
    "sweep": ["--scenario", "sweep", "--rate", "100", "--noise-std", "0.005", "--seed", "2"],
    "palpation": ["--scenario", "palpation", "--rate", "200", "--noise-std", "0.005",
                  "--resolution", "0.0049", "--seed", "1"],
}


def add_parser(subparsers) -> None:
    """Register ``synth`` and its arguments."""
    from contwrench_ros.sim.scenarios import SCENARIOS

    p = subparsers.add_parser(
        NAME, help="write a simulated experiment (joint forces, configuration, truth) to a bag",
        description="Simulate a scenario (forward statics (13) of Xu & Simaan 2010 plus a "
                    "load-cell model) and write /joint_forces, /configuration and "
                    "/wrench_truth to a rosbag2 bag. Same numbers as the load_cell_sim node "
                    "for the same scenario and seed.")
    p.add_argument("--scenario", required=True, choices=sorted(SCENARIOS), help="scenario name")
    add_robot_argument(p)
    p.add_argument("--out", metavar="BAG_DIR", default=None,
                   help="bag directory to create (default: ./<scenario>)")
    p.add_argument("--rate", type=float, default=1000.0, help="sample rate [Hz] (default 1000)")
    p.add_argument("--duration", type=float, default=None,
                   help="length [s] (default: the scenario's own, e.g. 12 for table3)")
    p.add_argument("--noise-std", type=float, default=0.0, help="load-cell Gaussian noise [N]")
    p.add_argument("--resolution", type=float, default=0.0,
                   help="load-cell quantization step [N] (paper: 0.0049 = 0.5 g; 0 = none)")
    p.add_argument("--friction", type=float, default=0.0,
                   help="friction-like offset [N], sign of each backbone's last motion")
    p.add_argument("--bias", metavar="B1,...", default=None,
                   help="constant load-cell offsets [N], one per backbone (3n values)")
    p.add_argument("--preload", type=float, default=0.0,
                   help="common-mode tension per backbone [N] (in the null space of J_nq^T)")
    p.add_argument("--seed", type=int, default=0, help="seed of the load-cell noise (default 0)")
    p.add_argument("--solve-rate", type=float, default=None, metavar="HZ",
                   help="with a model other than constant_curvature (e.g. --model cosserat): rate [Hz] at "
                        "which that model is solved along the scenario, interpolated in between "
                        "(default 50)")
    p.add_argument("--tool-offset", metavar="X,Y,Z", default=None,
                   help="point (end-disk frame) [m] the truth wrench is taken about "
                        "(default: the end disk)")
    g = p.add_argument_group("realism", "what a real robot adds (contwrench_ros.sim.realism; each off by default, "
                                        "seeded by --realism-seed; the load_cell_sim parameters realism.*)")
    g.add_argument("--friction-coefficient", type=float, default=0.0, metavar="MU",
                   help="capstan friction of the spacer disks (needs --model cosserat)")
    g.add_argument("--actuation-compliance", type=float, default=0.0, metavar="M_PER_N",
                   help="stretch of each actuation line: q = path length change + this x tau")
    g.add_argument("--modulus-factors", default=None, metavar="F1,...",
                   help="each segment's backbone moduli times this (one value, or one per segment)")
    g.add_argument("--load-cell-bias-std", type=float, default=0.0, metavar="N",
                   help="std of each load cell's constant bias [N]")
    g.add_argument("--load-cell-gain-std", type=float, default=0.0, metavar="REL",
                   help="std of each load cell's relative gain error (tau_measured = tau / gain + bias)")
    g.add_argument("--load-cell-noise", type=float, default=0.0, metavar="N",
                   help="load-cell noise [N] after gain and bias (beside --noise-std)")
    g.add_argument("--tracker-noise", type=float, default=0.0, metavar="RAD",
                   help="rotation noise of each end disk's frame [rad per axis]")
    g.add_argument("--encoder-noise", type=float, default=0.0, metavar="M", help="noise on each q [m]")
    g.add_argument("--realism-seed", type=int, default=0, help="seed of the realism draws (default 0)")
    p.add_argument("--start-time", type=float, default=DEFAULT_START_TIME,
                   help=f"stamp of the first sample [s] (default {DEFAULT_START_TIME:.0f})")
    p.add_argument("--frame-id", default=DEFAULT_FRAME_ID,
                   help=f"frame_id of /wrench_truth (default {DEFAULT_FRAME_ID})")
    p.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="bag storage")
    p.add_argument("--overwrite", action="store_true", help="replace an existing bag")
    p.set_defaults(run=run)


def _check_finite(value: float, what: str, minimum: float = 0.0, strict: bool = False) -> None:
    if not math.isfinite(value) or value < minimum or (strict and value == minimum):
        sign = ">" if strict else ">="
        raise CommandError(f"{what}: must be a finite number {sign} {minimum:g}, got {value}")


def run(args: argparse.Namespace) -> int:
    """Build the scenario and write the bag; prints one summary line."""
    from contwrench_ros.io.bags import BagError, write_bag
    from contwrench_ros.sim.realism import realistic_scenario
    from contwrench_ros.sim.scenarios import LoadCellModel, ScenarioError

    robot = load_robot_argument(args)
    _check_finite(args.rate, "--rate", strict=True)
    if args.duration is not None:
        _check_finite(args.duration, "--duration", strict=True)
    for flag, value in (("--noise-std", args.noise_std), ("--resolution", args.resolution),
                        ("--friction", args.friction)):
        _check_finite(value, flag)
    if not math.isfinite(args.preload):
        raise CommandError(f"--preload: must be finite, got {args.preload}")
    if not (0.0 <= args.start_time < 2.0**31 - 3600):
        raise CommandError(f"--start-time: must lie in [0, 2^31) s, got {args.start_time}")
    tool = None if args.tool_offset is None else parse_vector(args.tool_offset, 3, "--tool-offset")
    bias = None if args.bias is None else tuple(parse_vector(args.bias, robot.n_joints, "--bias"))
    out = Path(args.out if args.out is not None else args.scenario)
    realism = _realism(args)
    try:
        model = LoadCellModel(noise_std=args.noise_std, resolution=args.resolution,
                              friction=args.friction, bias=bias)
        extra = {} if args.solve_rate is None else {"solve_rate": args.solve_rate}
        samples = realistic_scenario(args.scenario, robot, realism, rate=args.rate, duration=args.duration,
                                 load_cell=model, seed=args.seed, preload=args.preload,
                                 tool_offset=tool, progress=ProgressBar(f"synth {args.scenario} ({robot.model})"),
                                 **extra)
    except ScenarioError as exc:
        raise CommandError(str(exc)) from None
    series = scenario_series(samples, robot, int(round(args.start_time * 1e9)), args.frame_id)
    try:
        write_bag(out, series, storage=args.storage, overwrite=args.overwrite)
    except BagError as exc:
        raise CommandError(str(exc).replace("pass overwrite=True", "pass --overwrite")) from None
    print(f"contwrench synth: wrote {out} ({args.storage}): scenario {args.scenario}, "
          f"{len(samples)} samples x 3 topics at {args.rate:g} Hz, {len(samples) / args.rate:g} s, "
          f"seed {args.seed}, robot {robot.name}"
          + ("" if robot.model == "constant_curvature" else f", model {robot.model}")
          + (f", realism {realism}" if realism.active else ""))
    return 0


def _realism(args: argparse.Namespace):
    """The realism block of the ``--friction-coefficient`` ... ``--realism-seed`` options."""
    from contwrench_ros.sim.realism import Realism

    factors = (1.0,) if args.modulus_factors is None else tuple(
        parse_vector(args.modulus_factors, None, "--modulus-factors"))
    try:
        return Realism(args.friction_coefficient, args.actuation_compliance, factors, args.load_cell_bias_std,
                       args.load_cell_gain_std, args.load_cell_noise, args.tracker_noise, args.encoder_noise,
                       args.realism_seed)
    except ValueError as exc:
        name, _, rest = str(exc).partition(":")
        flag = "--realism-seed" if name == "realism.seed" else "--" + name.removeprefix("realism.").replace("_", "-")
        raise CommandError(flag + ":" + rest) from None



class ProgressBar:
    """``progress(done, total)`` callback drawing one updating line on standard error."""

    def __init__(self, label: str, width: int = 30) -> None:
        self.label, self.width = label, width
        self.started = None

    def __call__(self, done: int, total: int) -> None:
        import sys
        import time

        if self.started is None:
            self.started = time.monotonic()
        filled = int(self.width * done / max(total, 1))
        elapsed = time.monotonic() - self.started
        eta = elapsed / done * (total - done) if done else float("nan")
        end = "\n" if done >= total else ""
        sys.stderr.write(f"\r{self.label}: [{'#' * filled}{'.' * (self.width - filled)}] {done}/{total} solves, "
                         f"{elapsed:.0f} s, ~{eta:.0f} s left{end}")
        sys.stderr.flush()


def make_sample_bags(directory, overwrite: bool = True) -> list[Path]:
    """(Re)write the :data:`SAMPLE_BAGS` into ``directory``; returns their paths."""
    from contwrench_ros.cli import main as cli_main

    paths = []
    for name, arguments in SAMPLE_BAGS.items():
        path = Path(directory) / name
        argv = [NAME, *arguments, "--out", str(path)] + (["--overwrite"] if overwrite else [])
        code = cli_main(argv)
        if code != 0:
            raise RuntimeError(f"contwrench synth {' '.join(argv[1:])}: exit code {code}")
        paths.append(path)
    return paths
