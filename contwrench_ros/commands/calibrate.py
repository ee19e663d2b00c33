"""``contwrench calibrate BAG --out ROBOT.yaml``: fit the model corrections to recorded data.

Section IV of Xu & Simaan (2010) as a tool (see :mod:`contwrench_ros.calibration`):
fits kappa_t, theta_tc, a bending-stiffness scale and the load-cell biases
by weighted least squares in the generalized-force space of (13), prints
each parameter with its 1-sigma uncertainty, the residuals and the
parameters the data cannot identify, and writes a robot description (with
``load_cell_offsets``) that the estimator loads, and beside it
``<ROBOT>.residuals.png`` / ``.csv``: each sample's whitened residual before
and after the fit against the sample's performance index chi (near-singular
poses have a large chi but, weighed by their noise model, no larger residual).
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..cli import CommandError, add_robot_argument, load_robot_argument, parse_vector

NAME = "calibrate"


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``contwrench calibrate``."""
    p = subparsers.add_parser(
        NAME,
        help="fit kappa, theta_c, a stiffness scale and load-cell biases to a bag; write ROBOT.yaml",
        description="Calibrate the model (Section IV of Xu & Simaan 2010) from a bag of /joint_forces and "
                    "/configuration with a known applied wrench: /wrench_truth when the bag has it (or with "
                    "--wrench truth), zero otherwise (--wrench zero). Weighted least squares in the "
                    "generalized-force space of (13), each sample whitened by its joint-force noise; prints "
                    "parameters with 1-sigma uncertainties, residuals and unidentifiable parameters, and "
                    "writes a robot description with load_cell_offsets, and beside it "
                    "ROBOT.residuals.png/.csv (whitened residual per sample against chi).",
    )
    p.add_argument("bag", metavar="BAG", help="rosbag2 directory")
    add_robot_argument(p)
    p.add_argument("--out", metavar="ROBOT.yaml", required=True, help="calibrated robot description to write")
    p.add_argument("--wrench", choices=("auto", "truth", "zero"), default="auto",
                   help="applied wrench: /wrench_truth (truth), zero, or truth when present (auto, default)")
    p.add_argument("--tool-offset", metavar="X,Y,Z", default=None,
                   help="point in the end-disk frame that /wrench_truth is taken about [m] (default end disk)")
    p.add_argument("--sigma", type=float, default=0.01, metavar="N",
                   help="joint-force noise per channel [N] used for weighting (default 0.01)")
    p.add_argument("--fit", default="kappa,theta_c,stiffness_scale,bias",
                   help="parameter groups to fit (default kappa,theta_c,stiffness_scale,bias)")
    p.add_argument("--max-samples", type=int, default=2000,
                   help="use at most this many samples, evenly spaced (default 2000)")
    p.add_argument("--max-time-difference", type=float, default=0.005, metavar="S",
                   help="largest stamp difference when pairing topics [s] (default 0.005)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.set_defaults(run=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run the fit and write the description."""
    from ..bags import read_bag
    from ..calibration import COMMON_MODE_NOTE, calibrate
    from ..robot import save_robot
    from ..recordings import load_bag_samples

    for key in ("sigma", "max_time_difference"):
        value = getattr(args, key)
        if not (math.isfinite(value) and value > 0):
            raise CommandError(f"--{key.replace('_', '-')}: must be a finite number > 0, got {value}")
    if args.max_samples < 1:
        raise CommandError(f"--max-samples: must be >= 1, got {args.max_samples}")
    out = Path(args.out)
    if out.exists() and not args.overwrite:
        raise CommandError(f"{out}: exists; pass --overwrite to replace it")
    if not out.parent.is_dir():
        raise CommandError(f"{out}: directory {out.parent} does not exist")
    robot = load_robot_argument(args)
    tool = None if args.tool_offset is None else parse_vector(args.tool_offset, 3, "--tool-offset")
    use_truth = args.wrench == "truth"
    if args.wrench == "auto":
        from ..bags import BagError

        try:
            truth = read_bag(args.bag, topics=["/wrench_truth"]).wrench_truth
        except BagError as exc:
            raise CommandError(str(exc)) from None
        use_truth = truth is not None and len(truth) > 0
    samples = load_bag_samples(args.bag, robot, max_time_difference=args.max_time_difference,
                               need_truth=use_truth)
    N = samples.psi.shape[0]
    if N < 3:
        raise CommandError(f"{args.bag}: only {N} usable samples; a fit needs more")
    pick = np.unique(np.linspace(0, N - 1, min(N, args.max_samples)).round().astype(int))
    groups = [g for g in args.fit.replace(" ", "").split(",") if g]
    try:
        result = calibrate(robot, samples.psi[pick], samples.tau[pick],
                           None if samples.wrench_truth is None else samples.wrench_truth[pick],
                           sigma=args.sigma, tool_offset=tool, fit=groups)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    rejected = sum(samples.rejected.values())
    print(f"{args.bag}: {samples.read} joint-force samples read = {N} paired + {rejected} rejected; "
          f"{pick.size} used in the fit; applied wrench: {'/wrench_truth' if use_truth else 'zero'}")
    print(f"{'parameter':18} {'initial':>12} {'fitted':>12} {'1-sigma':>10}")
    for name, x0, x, u, ok in zip(result.names, result.initial, result.values, result.uncertainty,
                                  result.identifiable):
        unc = "not identifiable" if not ok else f"{u:10.3g}"
        print(f"{name:18} {x0:12.6g} {x:12.6g} {unc:>10}")
    print(f"whitened residual RMS: {result.rms_before:.4g} before, {result.rms_after:.4g} after "
          f"(1 = the noise model with sigma {args.sigma:g} N); generalized-force residual median "
          f"{np.median(result.residual_generalized):.3g}, max {result.residual_generalized.max():.3g}")
    print(f"not identifiable: {COMMON_MODE_NOTE}")
    for weak in result.weak_directions:
        print("not identifiable: direction " + " ".join(f"{w:+.2f} {n}" for n, w in weak["parameters"])
              + f" (relative singular value {weak['singular_value']:.2g})")
    header = (f"Calibrated by contwrench calibrate from {args.bag} ({pick.size} samples, applied wrench "
              f"{'/wrench_truth' if use_truth else 'zero'}); whitened residual RMS {result.rms_after:.4g}.")
    try:
        save_robot(result.robot.replace(name=robot.name + "_calibrated"), out, header=header)
    except OSError as exc:
        raise CommandError(f"{out}: cannot write: {exc.strerror or exc}", 1) from None
    from ..estimation import performance_index
    from ..plots import save_scatter

    chi = performance_index(result.robot, samples.psi[pick], tool_offset=tool)
    stem = out.with_name(out.stem + ".residuals")
    save_scatter(stem, chi, {"before the fit": result.whitened_before, "after the fit": result.whitened_after},
                 xlabel="performance index chi of the sample's pose", x_name="chi",
                 ylabel="|whitened residual| (units of sigma)", logx=True, logy=True,
                 title=f"calibration residuals ({pick.size} samples)")
    print(f"wrote {out} and {stem}.png, {stem}.csv")
    return 0 if result.success else 1
