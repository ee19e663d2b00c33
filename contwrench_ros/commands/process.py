"""``contwrench process BAG --out OUT``: estimate the wrench of every sample of a bag.

Reads the whole bag at once (``bags.read_bag``), pairs each joint-force
sample with the configuration nearest in time (vectorized, ``np.searchsorted``)
or takes psi from the joint positions q, and runs the estimator (16)/(17) of
Xu & Simaan (2010) in ONE vectorized call over all samples.  Writes
``/wrench`` (stamp of the joint-force sample) and ``/performance_index`` (chi
(23)) to the bag ``OUT``, optionally ``OUT.csv``, and always
``OUT.summary.json``: the count balance (inputs read = outputs written +
inputs rejected, rejections by reason) and, when the bag has
``/wrench_truth``, the error statistics (estimate - truth, paired by stamp).

With ``--joint-force-std S`` (N; one value or 3n) and optionally
``--configuration-std S`` (rad; one value or 2n), as for ``contwrench
estimate``, each estimate also gets its first-order covariance
(:mod:`contwrench_ros.estimation.covariance`): the output bag gets ``/wrench_stddev``
(``geometry_msgs/WrenchStamped`` of the 1-sigma of each component, same
stamps and frame as ``/wrench``), the CSV the columns ``std_fx .. std_mz``
and the 36 entries ``cov_fx_fx, cov_fx_fy, .., cov_mz_mz`` of the 6x6
covariance, row-major (empty where a sample has no covariance), and the
summary a ``covariance`` entry (the noise, the median stds, the samples
without covariance by reason).  A sample whose estimate is fine but whose
covariance is undefined (configuration noise at a straight segment) keeps
its ``/wrench`` and has no ``/wrench_stddev``.

The rod from joint positions (issue 28).  With ``--model cosserat
--configuration-source joint_positions`` the rod fits its own q(tau, W) to
the encoders' q of /joint_forces, the actuation compliance c tau taken off
(:func:`contwrench_ros.estimation.estimator.estimate_from_joint_values`);
no /configuration is needed.  Each sample starts cold (``--rod-start cold``,
the default).  A bag is a stream, where issue 27 allows warm starts, but a
loaded hold follows an unloaded move: the first sample of a hold would be
warm-started from an unloaded neighbour, and a warm start that lands on
another equilibrium of the rod carries it along the hold.  Cold starts land
on the applied wrench's branch more often (issue 27: 287 of 300 lines
against 264), and each answer is independent of the samples before it; on
the lab bags of ``bench/accuracy_process.py`` the force error's p99 was 228
mN cold against 8.3 N warm (seed 1: a warm start kept a wrong equilibrium;
seeds 2, 3: 201 / 201 and 537 / 580 mN), the medians the same (docs/models.md,
"From the command line (issue 28)").  ``--rod-start stream`` warm-starts
each sample from the one before (somewhat faster).
``--stride`` is refused with the rod from q (its continuation works in the
tracker's state (psi, tau)), as is a covariance.

Sliding directions (issue 28, with ``friction_coefficient`` > 0): from the
recording's encoder positions when /joint_forces carries a position for
every joint (:func:`contwrench_ros.estimation.sliding.path_sliding`, the
path history, ``--sliding-threshold``), in either configuration source; else
from constant curvature's q(psi) of /configuration.  The summary's
``friction.sliding_source`` says which.

Nothing is left half-written: the CSV and the summary are written under
temporary names and renamed after the bag (itself atomic) is in place.
"""
from __future__ import annotations

import argparse
import json
import math
import os
from collections import Counter
from pathlib import Path

import numpy as np

from contwrench_ros.cli import CommandError, add_robot_argument, load_robot_argument, output_path, parse_vector
from contwrench_ros.commands.estimate import (add_covariance_arguments, add_max_chi_argument, covariance_options,
                                              max_chi_option)
from contwrench_ros.online.pairing import pair_nearest
from contwrench_ros.commands.recordings import bag_columns

NAME = "process"
DEFAULT_MAX_TIME_DIFFERENCE = 0.01  # s, as the wrench_estimator node
DEFAULT_FRAME_ID = "b1"
ROD_STARTS = ("stream", "cold")
DEFAULT_ROD_START = "cold"  # the rod from q: each sample cold (module docstring, "The rod from joint positions")
_COMPONENTS = ("fx", "fy", "fz", "mx", "my", "mz")


def add_parser(subparsers) -> None:
    """Register ``process`` and its arguments."""
    from contwrench_ros.estimation.estimator import PRIORS

    p = subparsers.add_parser(
        NAME, help="estimate the tip wrench of every sample of a bag (offline, vectorized)",
        description="Read /joint_forces and /configuration from a rosbag2 bag, estimate the "
                    "wrench (eqs. (16)/(17) of Xu & Simaan 2010) and write /wrench and "
                    "/performance_index to a new bag. With /wrench_truth in the input, "
                    "prints and saves the estimation error.")
    p.add_argument("bag", metavar="BAG_OR_DIR", nargs="+",
                   help="input bag directory (MCAP or sqlite3); several, or folders of bags: "
                        "see --workers (contwrench_ros.commands.archive)")
    p.add_argument("--out", metavar="OUT", required=True,
                   help="output bag directory; OUT.summary.json (and OUT.csv) beside it "
                        "(many inputs: the output folder)")
    add_robot_argument(p)
    p.add_argument("--prior", choices=PRIORS, default="min_norm",
                   help="prior for rank-deficient cases (default min_norm)")
    p.add_argument("--tool-offset", metavar="X,Y,Z", default=None,
                   help="estimate about this point of the end-disk frame [m] (default: end disk)")
    p.add_argument("--direction", metavar="X,Y,Z", default=None,
                   help="force direction in {b1} for --prior direction")
    add_max_chi_argument(p)
    p.add_argument("--max-time-difference", type=float, default=DEFAULT_MAX_TIME_DIFFERENCE,
                   metavar="S", help="largest |stamp difference| of a joint-force/configuration "
                   f"pair [s] (default {DEFAULT_MAX_TIME_DIFFERENCE})")
    p.add_argument("--configuration-source", choices=("topic", "joint_positions"), default=None,
                   help="psi from /configuration or from the joint positions q of /joint_forces (constant "
                        "curvature: psi(q); the rod fits its own q); default: the robot description's "
                        "configuration_source (calibrate --model cosserat writes joint_positions), else topic")
    p.add_argument("--rod-start", choices=ROD_STARTS, default=DEFAULT_ROD_START,
                   help="the rod from joint positions: each sample starts cold (default), or warm from the "
                        "sample before it (stream: the bag's consecutive stamps)")
    p.add_argument("--sliding-threshold", type=float, default=None, metavar="M",
                   help="with friction (friction_coefficient > 0 in the robot description): a backbone's "
                        "sliding direction is the sign of its last change of q (the encoders' when "
                        "/joint_forces has positions, else q(psi)) larger than M metres "
                        "(default 2e-5, as the node's sliding_threshold)")
    p.add_argument("--frame-id", default=None,
                   help=f"frame_id of /wrench (default: that of /wrench_truth, else {DEFAULT_FRAME_ID})")
    add_covariance_arguments(p)
    p.add_argument("--stride", type=int, default=1, metavar="K",
                   help="with --model cosserat: the rod solves every K-th sample, the rest are its answer "
                        "continued with its sensitivity (issue 25; default 1: every sample)")
    p.add_argument("--csv", action="store_true", help="also write OUT.csv")
    p.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="output storage")
    p.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    p.set_defaults(run=run)


def error_statistics(estimate: np.ndarray, truth: np.ndarray) -> dict:
    """Per-component mean/std/RMS of ``estimate - truth`` (N, 6), and force/torque norm RMS."""
    err = estimate - truth
    stats = {
        "count": int(err.shape[0]),
        "components": list(_COMPONENTS),
        "mean": err.mean(axis=0).tolist(),
        "std": err.std(axis=0).tolist(),
        "rms": np.sqrt((err ** 2).mean(axis=0)).tolist(),
        "max_abs": np.abs(err).max(axis=0).tolist(),
        "force_rms": float(np.sqrt((np.sum(err[:, :3] ** 2, axis=1)).mean())),
        "torque_rms": float(np.sqrt((np.sum(err[:, 3:] ** 2, axis=1)).mean())),
    }
    force = np.linalg.norm(err[:, :3], axis=1)
    stats.update({f"force_{name}": float(np.percentile(force, q)) for name, q in
                  (("median", 50), ("p90", 90), ("p99", 99))})
    return stats


def _refuse_existing(paths: list[Path], overwrite: bool) -> None:
    for path in paths:
        if path.exists() and not overwrite:
            raise CommandError(f"{path}: exists already; not overwriting (pass --overwrite)")


def _write_text_atomic_later(path: Path, text: str) -> Path:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(text, encoding="utf-8")
    return tmp


COVARIANCE_COLUMNS = tuple(f"std_{c}" for c in _COMPONENTS) + tuple(
    f"cov_{a}_{b}" for a in _COMPONENTS for b in _COMPONENTS)


def _csv_text(stamp_ns: np.ndarray, wrench: np.ndarray, chi: np.ndarray, rank: np.ndarray,
              cov=None) -> str:
    """The CSV; with ``cov`` (covariance (N, 6, 6), valid (N,)) the std and covariance columns too."""
    header = "stamp_ns,fx,fy,fz,mx,my,mz,chi,rank"
    rows = [f"{s},{w[0]:.9g},{w[1]:.9g},{w[2]:.9g},{w[3]:.9g},{w[4]:.9g},{w[5]:.9g},{c:.9g},{r}"
            for s, w, c, r in zip(stamp_ns.tolist(), wrench, chi.tolist(), rank.tolist())]
    if cov is not None:
        P, valid = cov
        header += "," + ",".join(COVARIANCE_COLUMNS)
        std = np.sqrt(np.maximum(np.diagonal(P, axis1=1, axis2=2), 0.0))
        empty = "," * len(COVARIANCE_COLUMNS)
        rows = [row + ("," + ",".join(f"{v:.9g}" for v in np.concatenate([sd, p.reshape(-1)])) if ok else empty)
                for row, sd, p, ok in zip(rows, std, P, valid.tolist())]
    return header + "\n" + "\n".join(rows) + ("\n" if rows else "")


def estimate_rows(robot, psi: np.ndarray, tau: np.ndarray, noise: dict | None, **options):
    """(estimate, covariance or None) of the paired rows: one call over all of them."""
    from contwrench_ros.estimation.covariance import estimate_with_covariance
    from contwrench_ros.estimation.estimator import estimate_wrench

    if noise is None:
        return estimate_wrench(robot, psi, tau, **options), None
    return estimate_with_covariance(robot, psi, tau, **noise, **options)


def run(args: argparse.Namespace, estimate=estimate_rows) -> int:
    """Process the bag; prints the summary; exit 0, or 1/2 with a one-line error.

    ``estimate(robot, psi, tau, noise, **options)`` computes the rows
    (:func:`estimate_rows`; ``contwrench process DIR`` passes one that cuts
    them into chunks for its workers).
    """
    from contwrench_ros.io.bags import BagError, ScalarSeries, WrenchSeries, read_bag, write_bag
    from contwrench_ros.models import require_capability

    robot = load_robot_argument(args)
    noise = covariance_options(args, robot)
    tool = None if args.tool_offset is None else parse_vector(args.tool_offset, 3, "--tool-offset")
    direction = None if args.direction is None else parse_vector(args.direction, 3, "--direction")
    if args.prior == "direction" and direction is None:
        raise CommandError("--prior direction needs --direction X,Y,Z")
    if not (math.isfinite(args.max_time_difference) and args.max_time_difference >= 0):
        raise CommandError(f"--max-time-difference: must be a finite number >= 0 s, "
                           f"got {args.max_time_difference}")
    bags = [args.bag] if isinstance(args.bag, (str, os.PathLike)) else list(args.bag)
    if len(bags) != 1:
        raise CommandError(f"{len(bags)} inputs: one bag here (several: contwrench_ros.commands.archive)")
    bag_in = Path(bags[0])
    out = output_path(args.out)
    csv_path = out.with_name(out.name + ".csv")
    summary_path = out.with_name(out.name + ".summary.json")
    if out.resolve() == bag_in.resolve():
        raise CommandError(f"{out}: is the input bag; choose another --out")
    _refuse_existing([out, summary_path] + ([csv_path] if args.csv else []), args.overwrite)
    if out.exists() and not (out / "metadata.yaml").is_file():
        raise CommandError(f"{out}: exists and is not a bag; refusing to replace it")

    source = args.configuration_source or robot.configuration_source or "topic"  # the flag, else the robot's
    use_topic = source == "topic"
    rod_from_q = not use_topic and robot.model == "cosserat"
    rod_stream = _rod_start(args) == "stream"
    if rod_from_q and noise is not None:
        raise CommandError("--joint-force-std / --configuration-std: no covariance with the rod from joint "
                           "positions (--model cosserat --configuration-source joint_positions)", 2)
    require = ["/joint_forces"] + (["/configuration"] if use_topic else [])
    try:
        data = read_bag(bag_in, topics=["/joint_forces", "/configuration", "/wrench_truth"],
                        require=require)
    except BagError as exc:
        raise CommandError(str(exc)) from None

    jf = data.joint_forces
    n_read = int(data.message_counts.get("/joint_forces", 0))
    reasons = Counter()
    for item in data.rejected:
        if item.topic == "/joint_forces":
            reasons[f"bag: {item.reason}"] += 1
    if len(jf) == 0:
        raise CommandError(f"{bag_in}: /joint_forces holds no usable message "
                           f"({n_read} read, {sum(reasons.values())} rejected)")
    tau = bag_columns(jf, "effort", robot.joint_names, f"{bag_in}: /joint_forces")
    stamp = jf.stamp_ns
    if use_topic:
        cfg = data.configuration
        if len(cfg) == 0:
            raise CommandError(f"{bag_in}: /configuration holds no usable message")
        psi_cfg = bag_columns(cfg, "position", robot.configuration_names, f"{bag_in}: /configuration")
        index, found = pair_nearest(stamp, cfg.stamp_ns, int(round(args.max_time_difference * 1e9)))
        psi = psi_cfg[index]
        reasons["no configuration within max_time_difference"] += int((~found).sum())
        q_enc = _encoder_positions(jf, robot)
    else:
        q_enc = bag_columns(jf, "position", robot.joint_names, f"{bag_in}: /joint_forces (joint positions)")
        found, psi = np.ones(len(jf), bool), None
        if not rod_from_q:
            try:  # a model whose configuration is a function of q (constant curvature: psi(q))
                model = require_capability(robot.model, "configuration", "--configuration-source joint_positions")
            except ValueError as exc:
                raise CommandError(str(exc), 2) from None
            from contwrench_ros.estimation.estimator import path_joint_values

            q = path_joint_values(robot, q_enc, tau)  # the backbone paths' q: actuation compliance taken off
            with np.errstate(all="ignore"):
                psi = model.configuration_from_joint_values(robot, q)

    rows = np.flatnonzero(found)
    stride = _stride(args, robot, noise, rod_from_q)
    stride_info = None
    sliding, sliding_source = _sliding(args, robot, rows, psi, q_enc, tau)
    try:
        kw = dict(prior=args.prior, tool_offset=tool, direction=direction, **max_chi_option(args))
        if sliding is not None:
            kw["sliding"] = sliding
        if rod_from_q:  # issue 28: the rod fits its own q(tau, W) to the encoders' q (compliance taken off)
            from contwrench_ros.estimation.estimator import estimate_from_joint_values

            est, cov = estimate_from_joint_values(robot, q_enc[rows], tau[rows], stream=rod_stream, **kw), None
        elif stride > 1:
            from contwrench_ros.online.rod_stride import strided_rod_estimate
            (est, stride_info), cov = strided_rod_estimate(robot, psi[rows], tau[rows], stride, **kw), None
        else:
            est, cov = estimate(robot, psi[rows], tau[rows], noise, **kw)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    finite = np.isfinite(est.wrench).all(axis=1) & np.isfinite(est.chi)
    ok = est.valid & finite
    for reason, count in Counter(est.reason[~est.valid].tolist()).items():
        reasons[f"estimate: {reason}"] += count
    reasons["estimate: non-finite result"] += int((est.valid & ~finite).sum())
    reasons = Counter({k: v for k, v in reasons.items() if v})
    good = rows[ok]
    wrench = est.wrench[ok]
    chi = est.chi[ok]
    n_written = int(good.size)
    n_rejected = int(sum(reasons.values()))
    if n_written == 0:
        raise CommandError(f"{bag_in}: no sample could be estimated ({n_read} read; rejected: "
                           + ", ".join(f"{k} {v}" for k, v in reasons.items()) + ")", exit_code=1)

    truth = data.wrench_truth
    frame_id = args.frame_id if args.frame_id is not None else (
        truth.frame_id if truth is not None and truth.frame_id else DEFAULT_FRAME_ID)
    summary: dict = {
        "input": str(bag_in), "output": str(out), "robot": robot.name, "prior": args.prior,
        "configuration_source": source, "model": robot.model,
        **({"rod_start": "stream" if rod_stream else "cold"} if rod_from_q else {}),
        "tool_offset": [0.0, 0.0, 0.0] if tool is None else tool,
        "inputs_read": n_read, "outputs_written": n_written, "inputs_rejected": n_rejected,
        "rejected_by_reason": dict(reasons),
        "balanced": n_read == n_written + n_rejected,
        "chi": {"min": float(chi.min()), "median": float(np.median(chi)), "max": float(chi.max())},
    }
    if stride_info is not None:
        summary["stride"] = {"K": stride, **stride_info}
    if sliding is not None:  # issue 28: friction matters
        from contwrench_ros.estimation.estimator import friction_ignored, model_of
        from contwrench_ros.estimation.sliding import unknown_rows

        summary["friction"] = {
            "friction_coefficient": robot.friction_coefficient, "sliding_threshold": _threshold(args),
            "sliding_source": sliding_source, "sliding_unknown": int(unknown_rows(sliding)[ok].sum()),
            "note": friction_ignored(robot, model_of(robot)) or None}
    cov_out = None
    if cov is not None:
        P, cov_ok = cov.covariance[ok], cov.valid[ok]
        std = np.sqrt(np.maximum(np.diagonal(P, axis1=1, axis2=2), 0.0))
        summary["covariance"] = {
            **{k: v for k, v in noise.items()},
            "samples_with_covariance": int(cov_ok.sum()),
            "samples_without_covariance": int((~cov_ok).sum()),
            "without_covariance_by_reason": dict(Counter(cov.reason[ok][~cov_ok].tolist())),
            "median_std": (np.median(std[cov_ok], axis=0).tolist() if cov_ok.any() else None),
            "components": list(_COMPONENTS),
        }
        cov_out = (P, cov_ok, std)
    if truth is not None and len(truth):
        t_index, t_found = pair_nearest(stamp[good], truth.stamp_ns,
                                        int(round(args.max_time_difference * 1e9)))
        truth_w = np.concatenate([truth.force, truth.torque], axis=1)[t_index[t_found]]
        summary["error"] = error_statistics(wrench[t_found], truth_w)
        summary["error"]["unpaired_estimates"] = int((~t_found).sum())

    series = {
        "/wrench": WrenchSeries(stamp_ns=stamp[good], force=wrench[:, :3], torque=wrench[:, 3:],
                                frame_id=frame_id),
        "/performance_index": ScalarSeries(stamp_ns=stamp[good], value=chi),
    }
    if cov_out is not None:
        P, cov_ok, std = cov_out
        series["/wrench_stddev"] = WrenchSeries(stamp_ns=stamp[good][cov_ok], force=std[cov_ok, :3],
                                                torque=std[cov_ok, 3:], frame_id=frame_id)
    staged: list[tuple[Path, Path]] = []
    try:
        staged.append((_write_text_atomic_later(summary_path, json.dumps(summary, indent=2) + "\n"),
                       summary_path))
        if args.csv:
            staged.append((_write_text_atomic_later(
                csv_path, _csv_text(stamp[good], wrench, chi, est.rank[ok],
                                    None if cov_out is None else cov_out[:2])), csv_path))
        try:
            write_bag(out, series, storage=args.storage, overwrite=args.overwrite)
        except BagError as exc:
            raise CommandError(str(exc).replace("pass overwrite=True", "pass --overwrite"),
                               exit_code=1) from None
        for tmp, final in staged:
            os.replace(tmp, final)
        staged = []
    finally:
        for tmp, _ in staged:
            tmp.unlink(missing_ok=True)
    _print_summary(summary)
    return 0


def _threshold(args: argparse.Namespace) -> float:
    from contwrench_ros.estimation.sliding import DEFAULT_SLIDING_THRESHOLD

    value = getattr(args, "sliding_threshold", None)
    value = DEFAULT_SLIDING_THRESHOLD if value is None else value
    if not (math.isfinite(value) and value >= 0.0):
        raise CommandError(f"--sliding-threshold: must be a finite number >= 0 m, got {value}")
    return value


def _encoder_positions(jf, robot) -> np.ndarray | None:
    """The encoders' q (N, 3n) of /joint_forces when its messages carry a position for every joint, else None."""
    if jf.position is None:
        return None
    try:
        return bag_columns(jf, "position", robot.joint_names, "/joint_forces")
    except CommandError:  # positions, but not for every joint of the robot
        return None


def _sliding(args: argparse.Namespace, robot, rows: np.ndarray, psi, q_enc, tau: np.ndarray):
    """(the sliding directions (len(rows), 3n) of the estimated rows, where they came from), (None, None) at mu 0.

    Issue 28.  With the encoders' q of every joint-force sample (``q_enc`` (N, 3n): the joint positions of
    /joint_forces) the directions follow the whole recording's path history,
    :func:`contwrench_ros.estimation.sliding.path_sliding` (actuation compliance taken off); without them
    (``--configuration-source topic`` and a bag whose /joint_forces has no positions) from constant
    curvature's q(psi) of the rows' paired /configuration (``psi`` (N, 2n)), which knows no compliance.
    """
    from contwrench_ros.estimation.sliding import path_sliding, sliding_series
    from contwrench_ros.models.constant_curvature.kinematics import joint_values

    threshold = _threshold(args)
    if not robot.friction_coefficient > 0.0:
        return None, None
    if q_enc is not None:
        return path_sliding(robot, q_enc, tau, threshold)[rows], "encoder positions of /joint_forces"
    with np.errstate(all="ignore"):
        q = joint_values(robot, psi[rows])
    return sliding_series(q, threshold)[0], "constant curvature's q(psi) of /configuration"


def _rod_start(args: argparse.Namespace) -> str:
    value = getattr(args, "rod_start", None) or DEFAULT_ROD_START
    if value not in ROD_STARTS:
        raise CommandError(f"--rod-start: one of {', '.join(ROD_STARTS)}, got {value!r}")
    return value


def _stride(args: argparse.Namespace, robot, noise, rod_from_q: bool = False) -> int:
    stride = int(getattr(args, "stride", 1))
    if stride < 1:
        raise CommandError(f"--stride: must be an integer >= 1, got {stride}")
    if stride > 1 and rod_from_q:
        raise CommandError(f"--stride {stride}: not with the rod from joint positions (--configuration-source "
                           f"joint_positions): the continuation between rod solves (online/rod_stride.py) works "
                           f"in the tracker's state (psi, tau); use --configuration-source topic or --stride 1", 2)
    if stride > 1 and robot.model != "cosserat":
        raise CommandError(f"--stride {stride}: only with the rod (--model cosserat); the model is {robot.model!r}")
    if stride > 1 and noise is not None:
        raise CommandError(f"--stride {stride}: not with a covariance (--joint-force-std / --configuration-std)")
    return stride


def _print_summary(summary: dict) -> None:
    rejected = ", ".join(f"{k}: {v}" for k, v in summary["rejected_by_reason"].items()) or "none"
    print(f"contwrench process: {summary['input']} -> {summary['output']} "
          f"(robot {summary['robot']}, prior {summary['prior']})")
    print(f"  inputs read {summary['inputs_read']} = outputs written {summary['outputs_written']} "
          f"+ inputs rejected {summary['inputs_rejected']} ({rejected})")
    c = summary["chi"]
    print(f"  chi min {c['min']:.4g}  median {c['median']:.4g}  max {c['max']:.4g}")
    st = summary.get("stride")
    if st:
        print(f"  stride {st['K']}: {st['rod_solves']} rod solves; samples served "
              + ", ".join(f"{k} {v}" for k, v in st["served"].items())
              + ("; flagged " + ", ".join(f"{k} {v}" for k, v in st["flagged"].items()) if st["flagged"] else ""))
    fr = summary.get("friction")
    if fr:
        print(f"  friction mu {fr['friction_coefficient']:g}: sliding directions from the {fr['sliding_source']}; "
              f"{fr['sliding_unknown']} samples with a backbone whose direction is still unknown"
              + (f"; {fr['note']}" if fr["note"] else ""))
    err = summary.get("error")
    if err:
        print(f"  error vs /wrench_truth over {err['count']} samples "
              f"(force [mN], torque [mN m]):")
        print("    " + " ".join(f"{name:>9}" for name in ("", *_COMPONENTS)))
        for key in ("mean", "std", "rms"):
            print("    " + f"{key:>9} " + " ".join(f"{1e3 * v:9.4f}" for v in err[key]))
        print(f"    |force| median {1e3 * err['force_median']:.4f} mN, p90 {1e3 * err['force_p90']:.4f} mN, "
              f"p99 {1e3 * err['force_p99']:.4f} mN")
        print(f"    |force| RMS {1e3 * err['force_rms']:.4f} mN, "
              f"|torque| RMS {1e3 * err['torque_rms']:.4f} mN m")
