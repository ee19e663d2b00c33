"""``contwrench experiment1``: Experiment I of Xu & Simaan (2010) (Table III) in simulation.

Applies the actual wrenches of Table III (the first row of each pair, see
:mod:`contwrench_ros.experiments`) to the robot model in the three
configurations, passes the joint forces through a load-cell model, estimates
the wrench with (17) and prints the table in the layout of Table III, followed
by the error statistics beside the paper's.  ``--out DIR`` also writes
``table3.csv`` (one row per wrench, actual and sensed), ``errors.csv`` and
``errors.png`` (sensed minus actual per component).
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..cli import CommandError, add_robot_argument, load_robot_argument, parse_vector

NAME = "experiment1"


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``contwrench experiment1``."""
    from ..experiments import DEFAULT_LOAD_CELL, GRAM_FORCE

    lc = DEFAULT_LOAD_CELL
    p = subparsers.add_parser(
        NAME,
        help="simulate Experiment I (Table III): known loads, load-cell model, estimated wrench",
        description="Experiment I of Xu & Simaan 2010 in simulation. In each of the three Table III "
                    "configurations the table's actual wrenches (weights of 15..45 g on a 25 mm probe; "
                    "the first row of each pair) are applied to the model, joint forces are generated "
                    "through a load-cell model (quantization, Gaussian noise, a friction-like error of "
                    "random sign, bias), the wrench is estimated with (17), and a table in the layout of "
                    "Table III is printed with the error statistics beside the paper's. "
                    "All load-cell options are in N (1 g = 0.00980665 N).",
    )
    add_robot_argument(p)
    p.add_argument("--resolution", type=float, default=lc.resolution, metavar="N",
                   help=f"load-cell quantization step [N] (default {lc.resolution:.4g} N = "
                        f"{lc.resolution / GRAM_FORCE:.2g} g, the paper's +-0.5 g; 0 = none)")
    p.add_argument("--noise-std", type=float, default=lc.noise_std, metavar="N",
                   help=f"Gaussian noise per channel [N] (default {lc.noise_std:.4g} N = "
                        f"{lc.noise_std / GRAM_FORCE:.2g} g)")
    p.add_argument("--friction", type=float, default=lc.friction, metavar="N",
                   help=f"friction-like error per channel [N], sign of the backbone's last motion, random "
                        f"per configuration and trial (default {lc.friction:.4g} N = {lc.friction / GRAM_FORCE:.2g} g; "
                        f"the paper estimates up to +-10 g)")
    p.add_argument("--bias", default=None, metavar="B1,B2,...",
                   help="constant load-cell bias per channel [N], 3n values (default none)")
    p.add_argument("--preload", type=float, default=0.0, metavar="N",
                   help="common-mode tension on every backbone [N] (default 0)")
    p.add_argument("--trials", type=int, default=100,
                   help="repetitions with fresh noise; the statistics cover all, the table shows the first "
                        "(default 100)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="also write table3.csv, errors.csv and errors.png into DIR")
    p.set_defaults(run=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run the simulated experiment and print the table."""
    from ..experiments import format_table, run_experiment1
    from ..scenarios import LoadCellModel, ScenarioError

    robot = load_robot_argument(args)
    for key in ("resolution", "noise_std", "friction", "preload"):
        value = getattr(args, key)
        if not math.isfinite(value) or (key != "preload" and value < 0):
            raise CommandError(f"--{key.replace('_', '-')}: must be a finite number"
                               f"{'' if key == 'preload' else ' >= 0'} [N], got {value}")
    if args.trials < 1:
        raise CommandError(f"--trials: must be >= 1, got {args.trials}")
    bias = None if args.bias is None else tuple(parse_vector(args.bias, robot.n_joints, "--bias"))
    try:
        model = LoadCellModel(noise_std=args.noise_std, resolution=args.resolution,
                              friction=args.friction, bias=bias)
    except ScenarioError as exc:
        raise CommandError(str(exc)) from None
    result = run_experiment1(robot, model, trials=args.trials, seed=args.seed, preload=args.preload)
    print(format_table(result))
    if args.out is not None:
        _write_outputs(Path(args.out), result)
        print(f"wrote {Path(args.out) / 'table3.csv'}, errors.csv, errors.png (simulated and paper errors)")
    return 0


def _write_outputs(out: Path, result) -> None:
    from ..experiments import PAPER_LOADS_G, TABLE3_SENSED
    from ..plots import save_bars, write_csv

    if out.exists() and not out.is_dir():
        raise CommandError(f"--out: {out} exists and is not a directory")
    n_pose, n_load = result.actual.shape[:2]
    pose = np.repeat(np.arange(1, n_pose + 1), n_load)
    load = np.tile(np.asarray(PAPER_LOADS_G), n_pose)
    actual = result.actual.reshape(-1, 6)
    sensed = result.first_trial.reshape(-1, 6)
    names = ("fx_g", "fy_g", "fz_g", "mx_mNm", "my_mNm", "mz_mNm")
    columns: dict[str, Any] = {"configuration": pose, "load_g": load}
    columns.update({f"actual_{k}": actual[:, i] for i, k in enumerate(names)})
    columns.update({f"sensed_{k}": sensed[:, i] for i, k in enumerate(names)})
    write_csv(out / "table3.csv", columns)
    labels = [f"c{p} {int(w)}g" for p, w in zip(pose, load)]
    keys = ("fx [g]", "fy [g]", "fz [g]", "mx [mN m]", "my [mN m]", "mz [mN m]")
    err = sensed - actual
    paper = TABLE3_SENSED.reshape(-1, 6) - actual
    save_bars(out / "errors", labels, {k: err[:, i] for i, k in enumerate(keys)},
              ylabel="sensed - actual", xlabel="Table III case: c1..c3 = configuration, then the load [g]",
              title="simulated (first trial): sensed - actual",
              compare={k: paper[:, i] for i, k in enumerate(keys)},
              compare_title="paper (Table III): sensed - actual")
