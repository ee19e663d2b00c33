"""``contwrench experiment1``: Experiment I of Xu & Simaan (2010) (Table III) in simulation.

Applies the actual wrenches of Table III (the first row of each pair, see
:mod:`contwrench_ros.research.experiments`) to the robot model in the three
configurations, passes the joint forces through a load-cell model, estimates
the wrench with (17) and prints the table in the layout of Table III, followed
by the error statistics beside the paper's.  ``--out DIR`` also writes
``table3.csv`` (one row per wrench, actual and sensed), ``errors.csv`` and
``errors.png`` (sensed minus actual per component).

``--model cosserat`` makes the data with the Cosserat rod (the targets'
constant-curvature actuation forces drive the rod under each wrench) and
estimates with constant curvature, the paper's method; ``--estimator
cosserat`` estimates with the rod, ``--estimator both`` prints the table of
the first and both estimators' statistics side by side (the rod estimator
solves the rod per sample: keep ``--trials`` small while it is slow).
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

from contwrench_ros.cli import CommandError, add_robot_argument, load_robot_argument, output_path, parse_vector

NAME = "experiment1"


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``contwrench experiment1``."""
    from contwrench_ros.research.experiments import DEFAULT_LOAD_CELL, GRAM_FORCE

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
    p.add_argument("--estimator", choices=("constant_curvature", "cosserat", "both"), default="constant_curvature",
                   help="model that estimates (default constant_curvature, the paper's); 'both' prints "
                        "both side by side. The data come from --model (or the robot description's model:)")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="also write table3.csv, errors.csv and errors.png into DIR")
    p.set_defaults(run=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run the simulated experiment and print the table."""
    from contwrench_ros.research.experiments import format_table, run_experiment1
    from contwrench_ros.sim.scenarios import LoadCellModel, ScenarioError

    if args.out is not None:
        output_path(args.out)  # before the run: a missing parent is exit 2 (cli.output_path)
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
    names = ("constant_curvature", "cosserat") if args.estimator == "both" else (args.estimator,)
    try:
        results = [run_experiment1(robot, model, trials=args.trials, seed=args.seed, preload=args.preload,
                                   estimator=name) for name in names]
    except ValueError as exc:
        raise CommandError(str(exc), exit_code=1) from None
    result = results[0]
    print(format_table(result))
    if len(results) > 1:
        print(compare_estimators(results))
    if args.out is not None:
        _write_outputs(Path(args.out), result)
        print(f"wrote {Path(args.out) / 'table3.csv'}, errors.csv, errors.png (simulated and paper errors)")
    return 0


def compare_estimators(results) -> str:
    """Error statistics of several estimators on the same data, one row each."""
    lines = [f"Side by side on the same data (made by the {results[0].data_model} model), "
             f"error = sensed - actual:",
             f"{'estimator':22} {'force mean [g]':>15} {'force std [g]':>14} "
             f"{'moment mean [mN m]':>19} {'moment std [mN m]':>18}"]
    for r in results:
        s = r.statistics
        lines.append(f"{r.estimator:22} {s.force_mean_g:15.2f} {s.force_std_g:14.2f} "
                     f"{s.moment_mean_mnm:19.2f} {s.moment_std_mnm:18.2f}"
                     + ("   (the data's own model: load-cell error only)" if r.estimator == r.data_model else ""))
    return "\n".join(lines)


def _write_outputs(out: Path, result) -> None:
    from contwrench_ros.research.experiments import PAPER_LOADS_G, TABLE3_SENSED
    from contwrench_ros.research.plots import save_bars, write_csv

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
