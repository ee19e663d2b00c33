"""``contwrench calibrate BAG --out ROBOT.yaml``: fit the model corrections to recorded data.

Section IV of Xu & Simaan (2010) as a tool (see :mod:`contwrench_ros.research.calibration`):
fits kappa_t, theta_tc, the load-cell biases (and, on request, a
bending-stiffness scale) by maximum-likelihood weighted least squares in
the generalized-force space of (13), prints what it assumed about the
recording (static poses, noise), each parameter with its 1-sigma uncertainty, the residuals and the
parameters the data cannot identify, and writes a robot description (with
``load_cell_offsets``) that the estimator loads, and beside it
``<ROBOT>.residuals.png`` / ``.csv``: each sample's whitened residual before
and after the fit against the sample's performance index chi (near-singular
poses have a large chi but, weighed by their noise model, no larger residual),
one point per static pose.  ``--validate LOADED_BAG`` prints the wrench
errors of the input and the fitted robot on a recording with /wrench_truth.

With ``--model cosserat`` (or a description whose ``model:`` is cosserat) the
rod is calibrated instead (:mod:`contwrench_ros.research.rod_calibration`):
bending and torsion scales of its sections, load-cell offsets and gains, fitted
to the joint values q of /joint_forces (``position``); the output carries
``rod:`` sections, ``load_cell_offsets`` and ``load_cell_gains``, and
``--validate`` estimates from q (one cold estimate per sample).  A fit that
would leave the accepted range (a parameter on its bound) writes nothing and
exits with code 2, naming the parameter.
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

from contwrench_ros.cli import CommandError, add_robot_argument, load_robot_argument, output_path, parse_vector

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
    p.add_argument("--sigma", type=float, default=None, metavar="N",
                   help="joint-force noise per channel [N] used for weighting (default: estimated from the "
                        "scatter within static poses, 0.01 if every pose has one sample)")
    p.add_argument("--fit", default="kappa,theta_c,bias",
                   help="parameter groups to fit (default kappa,theta_c,bias; add stiffness_scale only with "
                        "loaded data: with zero wrench it trades with kappa)")
    p.add_argument("--scale-prior", type=float, default=None, metavar="STD",
                   help="fit the common stiffness scale with a Gaussian prior of this std around the input "
                        "robot's (e.g. 0.05)")
    p.add_argument("--validate", metavar="BAG", default=None,
                   help="loaded recording with /wrench_truth: print the force and moment errors of the wrench "
                        "estimated with the input and the fitted robot")
    p.add_argument("--max-samples", type=int, default=100000,
                   help="use at most this many samples, evenly spaced (default 100000; the samples of one "
                        "static pose are averaged, so the fit's cost grows with the poses, not the samples)")
    p.add_argument("--max-time-difference", type=float, default=0.005, metavar="S",
                   help="largest stamp difference when pairing topics [s] (default 0.005)")
    p.add_argument("--q-sigma", type=float, default=5e-6, metavar="M",
                   help="--model cosserat: encoder noise per joint value [m] for the weights (default 5e-6)")
    p.add_argument("--fit-friction", action="store_true",
                   help="--model cosserat: also fit the friction coefficient mu of the spacer disks (needs a "
                        "time-ordered recording with back-and-forth moves between held poses; the sliding "
                        "directions come from each backbone's path-length history)")
    p.add_argument("--fit-compliance", action="store_true",
                   help="--model cosserat: also fit the actuation compliance of each line [m/N] "
                        "(q = path length change + compliance x tau)")
    p.add_argument("--sliding-threshold", type=float, default=None, metavar="M",
                   help="with --fit-friction/--fit-compliance: a path-length change that turns a sliding "
                        "direction and ends a hold [m] (default 3e-5, six times 5 um of encoder noise)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.set_defaults(run=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run the fit and write the description."""
    from contwrench_ros.io.bags import read_bag
    from contwrench_ros.research.calibration import COMMON_MODE_NOTE, calibrate
    from contwrench_ros.commands.recordings import load_bag_samples

    for key in ("sigma", "max_time_difference", "scale_prior"):
        value = getattr(args, key)
        if value is not None and not (math.isfinite(value) and value > 0):
            raise CommandError(f"--{key.replace('_', '-')}: must be a finite number > 0, got {value}")
    if args.max_samples < 1:
        raise CommandError(f"--max-samples: must be >= 1, got {args.max_samples}")
    out = output_path(args.out)
    if out.exists() and not args.overwrite:
        raise CommandError(f"{out}: exists; pass --overwrite to replace it")
    robot = load_robot_argument(args)
    tool = None if args.tool_offset is None else parse_vector(args.tool_offset, 3, "--tool-offset")
    use_truth = args.wrench == "truth"
    if args.wrench == "auto":
        from contwrench_ros.io.bags import BagError

        try:
            truth = read_bag(args.bag, topics=["/wrench_truth"]).wrench_truth
        except BagError as exc:
            raise CommandError(str(exc)) from None
        use_truth = truth is not None and len(truth) > 0
    samples = load_bag_samples(args.bag, robot, max_time_difference=args.max_time_difference,
                               need_truth=use_truth)
    validation = None if args.validate is None else load_bag_samples(
        args.validate, robot, max_time_difference=args.max_time_difference, need_truth=True)  # fail early
    N = samples.psi.shape[0]
    if N < 3:
        raise CommandError(f"{args.bag}: only {N} usable samples; a fit needs more")
    if robot.model == "cosserat":
        return _run_rod(args, robot, samples, validation, use_truth, out)
    pick = np.unique(np.linspace(0, N - 1, min(N, args.max_samples)).round().astype(int))
    groups = [g for g in args.fit.replace(" ", "").split(",") if g]
    try:
        result = calibrate(robot, samples.psi[pick], samples.tau[pick],
                           None if samples.wrench_truth is None else samples.wrench_truth[pick],
                           sigma=args.sigma, tool_offset=tool, fit=groups,
                           priors=None if args.scale_prior is None else {"stiffness_scale": args.scale_prior})
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    rejected = sum(samples.rejected.values())
    print(f"{args.bag}: {samples.read} joint-force samples read = {N} paired + {rejected} rejected; "
          f"{pick.size} used in the fit; applied wrench: {'/wrench_truth' if use_truth else 'zero'}")
    print(f"{'parameter':18} {'initial':>12} {'fitted':>12} {'1-sigma':>10}")
    for name, x0, x, u, ok in zip(result.names, result.initial, result.values, result.uncertainty,
                                  result.identifiable):
        unc = f"{u:10.3g}" if ok else (f"{u:.3g} with the prior" if math.isfinite(u) else "not identifiable")
        print(f"{name:18} {x0:12.6g} {x:12.6g} {unc:>10}")
    noise = ("not estimated (one sample per pose)" if not math.isfinite(result.noise_within_poses)
             else f"{result.noise_within_poses * 1e3:.3g} mN per channel (scatter within poses)")
    print(f"assumed: {result.poses} static poses ({pick.size / result.poses:.3g} samples each on average); "
          f"noise {noise}; weights use sigma {result.sigma * 1e3:.3g} mN; residual RMS after the fit x sigma = "
          f"{result.rms_after * result.sigma * 1e3:.3g} mN; per-pose preload and the common-mode bias are in "
          f"the null space of J_nq^T and are not fitted")
    if "stiffness_scale" not in groups and args.scale_prior is None:
        print("assumed: stiffness_scale fixed at the input robot's (not fitted; --scale-prior or --fit to change)")
    for name, std in result.priors.items():
        print(f"prior: {name} ~ N({result.initial[result.names.index(name)]:g}, {std:g})")
    print(f"whitened residual RMS: {result.rms_before:.4g} before, {result.rms_after:.4g} after "
          f"(1 = the noise model); generalized-force residual per pose median "
          f"{np.median(result.residual_generalized):.3g}, max {result.residual_generalized.max():.3g}")
    print("identifiability: relative singular values of the whitened Jacobian "
          + " ".join(f"{v:.2g}" for v in result.singular_values))
    for a, b, c in result.correlations:
        print(f"identifiability: {a} and {b} correlated {c:+.3f}")
    print(f"not identifiable: {COMMON_MODE_NOTE}")
    for weak in result.weak_directions:
        print("not identifiable: direction " + " ".join(f"{w:+.2f} {n}" for n, w in weak["parameters"])
              + f" (relative singular value {weak['singular_value']:.2g})")
    header = (f"Calibrated by contwrench calibrate from {args.bag} ({pick.size} samples, applied wrench "
              f"{'/wrench_truth' if use_truth else 'zero'}); whitened residual RMS {result.rms_after:.4g}.")
    _save(result.robot.replace(name=robot.name + "_calibrated"), out, header)
    from contwrench_ros.estimation.estimator import performance_index
    from contwrench_ros.research.plots import save_scatter

    chi = performance_index(result.robot, samples.psi[pick][result.pose_first], tool_offset=tool)  # one per pose
    stem = out.with_name(out.stem + ".residuals")
    per_row = np.sqrt(2 * len(robot.segments))  # |W_k r_k| over 2n rows -> the pose's RMS (1 = noise model)
    save_scatter(stem, chi, {"before the fit": result.whitened_before / per_row,
                             "after the fit": result.whitened_after / per_row},
                 xlabel="performance index chi of the pose (SI)", x_name="chi",
                 ylabel="RMS of the pose's whitened residual [sigma]", logx=True, logy=None,
                 reference=(1.0, "noise model (1 sigma)"),
                 note=f"whitened residual RMS over all poses: {result.rms_before:.4g} before, "
                      f"{result.rms_after:.4g} after the fit",
                 title=f"calibration residuals per pose ({result.poses} poses, {pick.size} samples)")
    print(f"wrote {out} and {stem}.png, {stem}.csv")
    if validation is not None:
        _validate(args.validate, validation, robot, result.robot, tool)
    return 0 if result.success else 1


def _save(robot, out: Path, header: str) -> None:
    """Write the calibrated description (a CommandError with exit code 1 when the file cannot be written)."""
    from contwrench_ros.core.robot import save_robot

    try:
        save_robot(robot, out, header=header)
    except OSError as exc:
        raise CommandError(f"{out}: cannot write: {exc.strerror or exc}", 1) from None


def _validate(bag: str, samples, nominal, fitted, tool) -> None:
    """Print the wrench errors of the input and the fitted robot on a loaded recording."""
    from contwrench_ros.research.calibration import validation_errors

    print(f"validation on {bag}: {samples.psi.shape[0]} samples with /wrench_truth "
          f"(estimated about {'the end disk' if tool is None else 'the tool offset'})")
    rows = {}
    for label, rob in (("nominal", nominal), ("fitted", fitted)):
        e = validation_errors(rob, samples.psi, samples.tau, samples.wrench_truth, tool_offset=tool)
        f, m = e["force"][e["valid"]], e["moment"][e["valid"]]
        if f.size == 0:
            raise CommandError(f"{bag}: the estimator rejected every sample", 1)
        rows[label] = float(np.median(f))
        print(f"validation {label:8}: force error median {np.median(f) * 1e3:.3g} mN, 95th percentile "
              f"{np.percentile(f, 95) * 1e3:.3g} mN; moment error median {np.median(m) * 1e3:.3g} mN m "
              f"({int((~e['valid']).sum())} rejected)")
    print(f"validation: fitted force error median is {rows['nominal'] / max(rows['fitted'], 1e-300):.3g}x "
          f"smaller than nominal")


ROD_MAX_SAMPLES = 300  # a rod fit integrates every sample 16 times per iteration: evenly spaced samples


def _run_rod(args: argparse.Namespace, robot, samples, validation, use_truth: bool, out: Path) -> int:
    """``calibrate --model cosserat``: the rod's sections and load cells from joint values (see the docstring)."""
    from contwrench_ros.research.rod_calibration import RodCalibrationError, calibrate_rod, wrench_errors

    if not (math.isfinite(args.q_sigma) and args.q_sigma > 0):
        raise CommandError(f"--q-sigma: must be a finite number > 0, got {args.q_sigma}")
    if samples.q is None:
        raise CommandError(f"{args.bag}: /joint_forces carries no joint positions (q); the rod is calibrated "
                           f"from q")
    N = samples.q.shape[0]
    if args.fit_friction or args.fit_compliance:
        return _run_rod_friction(args, robot, samples, validation, use_truth, out)
    if args.sliding_threshold is not None:
        raise CommandError("--sliding-threshold: only with --fit-friction or --fit-compliance")
    pick = np.unique(np.linspace(0, N - 1, min(N, args.max_samples, ROD_MAX_SAMPLES)).round().astype(int))
    wrench = None if samples.wrench_truth is None else samples.wrench_truth[pick]
    try:
        result = calibrate_rod(robot, samples.q[pick], samples.tau[pick], wrench, q_sigma=args.q_sigma)
    except RodCalibrationError as exc:
        raise CommandError(f"{args.bag}: {exc}", 2) from None
    print(f"{args.bag}: {N} samples with joint values; {pick.size} used in the rod fit; applied wrench: "
          f"{'/wrench_truth' if use_truth else 'zero'}")
    _report_rod(args, robot, result, out, f"{pick.size} samples")
    if validation is not None:
        if validation.q is None:
            raise CommandError(f"{args.validate}: /joint_forces carries no joint positions (q)", 1)
        print(f"validation on {args.validate}: {validation.q.shape[0]} samples with /wrench_truth, rod from q, "
              f"one cold estimate per sample")
        for label, rob in (("nominal", robot), ("fitted", result.robot)):
            _print_validation(label, wrench_errors(rob, validation.tau, validation.wrench_truth, q=validation.q))
    return 0


def _print_validation(label: str, errors: dict) -> None:
    from contwrench_ros.research.rod_calibration import summary

    s = summary(errors)
    print(f"validation {label:8}: force error median {s['force_median'] * 1e3:.3g} mN, p90 "
          f"{s['force_p90'] * 1e3:.3g} mN, p99 {s['force_p99'] * 1e3:.3g} mN; moment error median "
          f"{s['moment_median'] * 1e3:.3g} mN m ({s['valid']:.1%} estimated)")


def _report_rod(args: argparse.Namespace, robot, result, out: Path, used: str) -> None:
    """Print the rod fit's parameters and write the description."""
    print(f"{'parameter':18} {'fitted':>12} {'1-sigma':>10}")
    for name, x, u, fitted in zip(result.names, result.values, result.uncertainty, result.fitted):
        print(f"{name:18} {x:12.6g} {(f'{u:10.3g}' if fitted else 'not fitted'):>10}")
    for note in result.notes:
        print(f"not identifiable: {note}")
    print(f"joint-value residual RMS: {result.rms_before * 1e6:.3g} um before, {result.rms_after * 1e6:.3g} um "
          f"after (encoder noise {args.q_sigma * 1e6:.3g} um)")
    header = (f"Rod calibrated by contwrench calibrate --model cosserat from {args.bag} ({used}); "
              f"joint-value residual RMS {result.rms_after * 1e6:.3g} um.")
    # fitted from the encoders' q: process estimates this robot from them unless told otherwise
    _save(result.robot.replace(name=robot.name + "_calibrated", configuration_source="joint_positions"), out,
          header)
    print(f"wrote {out}")


ROD_MAX_HOLDS = 120  # holds (one mean sample each) in a friction fit


def _run_rod_friction(args: argparse.Namespace, robot, samples, validation, use_truth: bool, out: Path) -> int:
    """``--fit-friction``/``--fit-compliance``: the rod with mu and the compliance from a time-ordered recording
    (:mod:`contwrench_ros.research.rod_friction`); validation at the held loaded samples."""
    from contwrench_ros.research.rod_calibration import RodCalibrationError
    from contwrench_ros.research.rod_friction import RECORDING_THRESHOLD, calibrate_from_recording, recording_errors

    threshold = RECORDING_THRESHOLD if args.sliding_threshold is None else args.sliding_threshold
    if not (math.isfinite(threshold) and threshold > 0):
        raise CommandError(f"--sliding-threshold: must be a finite number > 0, got {threshold}")
    try:
        fit = calibrate_from_recording(robot, samples.q, samples.tau, samples.wrench_truth, threshold=threshold,
                                       q_sigma=args.q_sigma, fit_friction=args.fit_friction,
                                       fit_compliance=args.fit_compliance, max_holds=ROD_MAX_HOLDS)
    except RodCalibrationError as exc:
        raise CommandError(f"{args.bag}: {exc}", 2) from None
    print(f"{args.bag}: {samples.q.shape[0]} samples with joint values; {fit.holds} holds (still within "
          f"{threshold:g} m), one mean sample each, in the rod fit; applied wrench: "
          f"{'/wrench_truth' if use_truth else 'zero'}; sliding directions from the path-length history, "
          f"{fit.passes} passes (directions turned between passes: {fit.changed_directions or 'none'})")
    _report_rod(args, robot, fit.result, out, f"{fit.holds} holds")
    if validation is not None:
        if validation.q is None:
            raise CommandError(f"{args.validate}: /joint_forces carries no joint positions (q)", 1)
        for label, rob in (("nominal", robot.replace(model="cosserat")), ("fitted", fit.result.robot)):
            e = recording_errors(rob, validation.q, validation.tau, validation.wrench_truth, threshold=threshold)
            if label == "nominal":
                print(f"validation on {args.validate}: {e['index'].size} held loaded samples of "
                      f"{validation.q.shape[0]}, rod from q, sliding directions from the path history, one cold "
                      f"estimate per sample")
            _print_validation(label, e)
    return 0
