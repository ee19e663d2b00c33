"""``contwrench plot BAG --out DIR``: a bag at a glance, as PNG pictures.

Writes three pictures into DIR (created if needed):

- ``wrench.png``: the estimated force [N] and torque [N m] over time [s],
  one panel each, with the truth (``/wrench_truth``) dashed when recorded;
- ``quality.png``: the performance index chi (23) of every estimate and
  the cumulative count of joint-force samples that gave no wrench, by
  reason;
- ``shape.png``: the robot's backbone at a few instants (``--snapshots``),
  projected on the x-z, y-z and x-y planes of {b1} [mm], with the end disks
  and the force arrow of that instant.

The estimates are the bag's ``/wrench`` (and ``/performance_index``) when it
has them (recorded live), else they are computed offline as ``contwrench
process`` does (its pairing and the core's vectorized ``estimate_wrench``);
``--source`` forces one or the other.  The shape needs ``/configuration``
(or, with ``--configuration-source joint_positions``, the joint positions
in ``/joint_forces``: constant curvature's psi(q) of the backbone paths'
q, the actuation compliance ``c tau`` taken off as ``contwrench process``
does, ``estimation.estimator.path_joint_values``).  Lines of more than :data:`MAX_LINE_POINTS` samples
are thinned for drawing by keeping each bucket's minimum and maximum, so
spikes stay visible; lines are broken where samples are missing (a step
longer than :data:`GAP_FACTOR` times the median step).

A progress bar goes to standard error when it is a terminal (``--no-progress``
turns it off).  PNGs are written atomically (``plots``' writer).
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from contwrench_ros.cli import CommandError, add_robot_argument, load_robot_argument, output_path, parse_vector

NAME = "plot"
OUTPUTS = ("wrench.png", "quality.png", "shape.png")
MAX_LINE_POINTS = 4000
GAP_FACTOR = 5.0  # a step this many times the median step breaks a line
DEFAULT_SNAPSHOTS = 4
_AXES = ("x", "y", "z")


def add_parser(subparsers) -> None:
    """Register ``plot`` and its arguments."""
    from contwrench_ros.estimation.estimator import PRIORS
    from contwrench_ros.commands.process import DEFAULT_MAX_TIME_DIFFERENCE

    p = subparsers.add_parser(
        NAME, help="PNG pictures of a bag: wrench (and truth) over time, chi, rejections, shape",
        description="Draw a bag's estimated wrench beside the truth (/wrench_truth), chi and the "
                    "rejected samples over time, and the robot's shape at a few instants. Uses the "
                    "bag's /wrench when recorded, else estimates offline like 'contwrench process'.")
    p.add_argument("bag", metavar="BAG", help="input bag directory (MCAP or sqlite3)")
    p.add_argument("--out", metavar="DIR", required=True,
                   help="output directory for " + ", ".join(OUTPUTS))
    add_robot_argument(p)
    p.add_argument("--source", choices=("auto", "recorded", "offline"), default="auto",
                   help="estimates from the bag's /wrench (recorded) or computed here (offline); "
                        "auto: recorded when the bag has /wrench")
    p.add_argument("--prior", choices=PRIORS, default="min_norm", help="offline estimation prior")
    p.add_argument("--tool-offset", metavar="X,Y,Z", default=None,
                   help="wrench reference point in the end-disk frame [m] (offline, and arrows)")
    p.add_argument("--max-time-difference", type=float, default=DEFAULT_MAX_TIME_DIFFERENCE,
                   metavar="S", help=f"pairing window [s] (default {DEFAULT_MAX_TIME_DIFFERENCE})")
    p.add_argument("--configuration-source", choices=("topic", "joint_positions"), default="topic",
                   help="psi from /configuration (default) or from the q of /joint_forces")
    p.add_argument("--snapshots", type=int, default=DEFAULT_SNAPSHOTS, metavar="K",
                   help=f"instants drawn in shape.png (default {DEFAULT_SNAPSHOTS})")
    p.add_argument("--no-progress", action="store_true",
                   help="no progress bar (it is only shown when standard error is a terminal)")
    p.add_argument("--overwrite", action="store_true", help="replace existing pictures")
    p.set_defaults(run=run)


class Progress:
    """A one-line progress bar on ``stream`` (only when ``enabled``)."""

    def __init__(self, total: int, enabled: bool, stream=None, width: int = 30) -> None:
        self.total, self.enabled, self.width = max(int(total), 1), enabled, width
        self.stream = sys.stderr if stream is None else stream
        self.done = 0

    def step(self, label: str, amount: int = 1) -> None:
        self.done = min(self.done + amount, self.total)
        if self.enabled:
            filled = self.width * self.done // self.total
            self.stream.write(f"\r[{'#' * filled}{'.' * (self.width - filled)}] "
                              f"{100 * self.done // self.total:3d}% {label:<28}")
            if self.done >= self.total:
                self.stream.write("\n")
            self.stream.flush()


def _thin(t: np.ndarray, y: np.ndarray, limit: int = MAX_LINE_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) for drawing: broken (a NaN) where samples are missing, thinned to about ``limit`` points.

    A gap is a step longer than :data:`GAP_FACTOR` times the median step; each
    run between gaps is thinned on its own (:func:`_thin_run`).
    """
    if t.size < 3:
        return t, y
    steps = np.diff(t)
    breaks = np.flatnonzero(steps > GAP_FACTOR * max(float(np.median(steps)), 1e-12)) + 1
    if breaks.size == 0:
        return _thin_run(t, y, limit)
    ts, ys = [], []
    for a, b in zip(np.concatenate([[0], breaks]), np.concatenate([breaks, [t.size]])):
        u, v = _thin_run(t[a:b], y[a:b], max(2, limit * (b - a) // t.size))
        ts += [u, [np.nan]]
        ys += [v, [np.nan]]
    return np.concatenate(ts[:-1]), np.concatenate(ys[:-1])


def _thin_run(t: np.ndarray, y: np.ndarray, limit: int) -> tuple[np.ndarray, np.ndarray]:
    """At most about ``limit`` points of (t, y): each bucket's min and max, in time order."""
    if t.size <= limit:
        return t, y
    buckets = limit // 2
    edges = np.linspace(0, t.size, buckets + 1).astype(int)
    keep = []
    for a, b in zip(edges[:-1], edges[1:]):
        if b > a:
            seg = y[a:b]
            keep.extend(sorted({a + int(np.argmin(seg)), a + int(np.argmax(seg))}))
    index = np.asarray(keep)
    return t[index], y[index]


class _Estimates:
    """What the pictures show: stamps [ns], wrench (N, 6), chi, and rejections (stamp, reason)."""

    def __init__(self, stamp, wrench, chi, rejected_stamps, rejected_reasons, source):
        self.stamp, self.wrench, self.chi = stamp, wrench, chi
        self.rejected_stamps, self.rejected_reasons, self.source = rejected_stamps, rejected_reasons, source


def _recorded(data, jf_stamp) -> _Estimates:
    w = data.wrench
    chi = None
    if data.performance_index is not None and len(data.performance_index):
        pi = data.performance_index
        # Float64 has no stamp: the node publishes chi right after each wrench, so with
        # equal counts chi takes the wrench stamps, else the bag's log times
        chi = (w.stamp_ns if len(pi) == len(w) else pi.log_time_ns, pi.value)
    wrench = np.concatenate([w.force, w.torque], axis=1)
    missing = (np.zeros(0, np.int64) if jf_stamp is None
               else jf_stamp[~np.isin(jf_stamp, w.stamp_ns)])
    return _Estimates(w.stamp_ns, wrench, chi, missing,
                      np.array(["no /wrench for the joint-force sample"] * missing.size, dtype=object),
                      "recorded /wrench")


def _offline(args, robot, data, psi, found, tool) -> _Estimates:
    """Estimate every paired sample in one vectorized call, as ``contwrench process``."""
    from contwrench_ros.estimation.estimator import estimate_wrench
    from contwrench_ros.commands.process import bag_columns

    jf = data.joint_forces
    tau = bag_columns(jf, "effort", robot.joint_names, f"{args.bag}: /joint_forces")
    rows = np.flatnonzero(found)
    try:
        est = estimate_wrench(robot, psi[rows], tau[rows], prior=args.prior, tool_offset=tool)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    finite = np.isfinite(est.wrench).all(axis=1) & np.isfinite(est.chi)
    ok = est.valid & finite
    reasons = np.empty(len(jf), dtype=object)
    reasons[~found] = "no configuration within max_time_difference"
    reasons[rows[~est.valid]] = [f"estimate: {r}" for r in est.reason[~est.valid].tolist()]
    reasons[rows[est.valid & ~finite]] = "estimate: non-finite result"
    good = rows[ok]
    bad = np.setdiff1d(np.arange(len(jf)), good)
    return _Estimates(jf.stamp_ns[good], est.wrench[ok], (jf.stamp_ns[good], est.chi[ok]),
                      jf.stamp_ns[bad], reasons[bad], f"offline estimate (prior {args.prior})")


def _configurations(args, robot, data):
    """psi (N, 2n) for every joint-force sample and the mask of those that have one."""
    from contwrench_ros.models.constant_curvature.kinematics import configuration_from_joint_values
    from contwrench_ros.online.pairing import pair_nearest
    from contwrench_ros.commands.process import bag_columns

    jf = data.joint_forces
    if args.configuration_source == "joint_positions":
        from contwrench_ros.estimation.estimator import path_joint_values

        q = bag_columns(jf, "position", robot.joint_names, f"{args.bag}: /joint_forces (joint positions)")
        tau = bag_columns(jf, "effort", robot.joint_names, f"{args.bag}: /joint_forces")
        with np.errstate(all="ignore"):  # the backbone paths' q: actuation compliance taken off, as process does
            psi = configuration_from_joint_values(robot, path_joint_values(robot, q, tau))
        return psi, np.isfinite(psi).all(axis=1)
    cfg = data.configuration
    if cfg is None or len(cfg) == 0:
        return None, np.zeros(len(jf), bool)
    psi_cfg = bag_columns(cfg, "position", robot.configuration_names, f"{args.bag}: /configuration")
    index, found = pair_nearest(jf.stamp_ns, cfg.stamp_ns, int(round(args.max_time_difference * 1e9)))
    return psi_cfg[index], found


def _wrench_figure(est: _Estimates, truth, t0: int, title: str):
    from contwrench_ros.research.plots import _figure

    fig = _figure(9.0, 6.4)
    colors = ("tab:red", "tab:green", "tab:blue")
    for k, (what, unit, offset) in enumerate((("force", "N", 0), ("torque", "N m", 3))):
        ax = fig.add_subplot(2, 1, k + 1)
        t = (est.stamp - t0) / 1e9
        if truth is not None and len(truth):  # underneath, wide and light, so both stay visible
            tt = (truth.stamp_ns - t0) / 1e9
            values = truth.force if k == 0 else truth.torque
            for j in range(3):
                ax.plot(*_thin(tt, values[:, j]), color=colors[j], linewidth=3.0, alpha=0.3,
                        label=f"{'fm'[k]}{_AXES[j]} truth")
        for j in range(3):
            ax.plot(*_thin(t, est.wrench[:, offset + j]), color=colors[j], linewidth=0.8,
                    label=f"{'fm'[k]}{_AXES[j]} estimate")
        ax.set_xlabel("time since first joint-force sample [s]")
        ax.set_ylabel(f"{what} [{unit}]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.axes[0].set_title(title)
    return fig


def _quality_figure(est: _Estimates, t0: int, title: str):
    from contwrench_ros.research.plots import _figure

    fig = _figure(9.0, 6.0)
    ax = fig.add_subplot(2, 1, 1)
    if est.chi is not None:
        t = (np.asarray(est.chi[0]) - t0) / 1e9
        ax.plot(*_thin(t, np.asarray(est.chi[1], float)), color="tab:purple", linewidth=0.9, label="chi (23)")
    else:
        ax.text(0.5, 0.5, "no /performance_index recorded", ha="center", va="center",
                transform=ax.transAxes)
        ax.plot([], [], color="tab:purple", label="chi (23)")
    ax.set_xlabel("time since first joint-force sample [s]")
    ax.set_ylabel("chi [SI: N/N, N m/N]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax = fig.add_subplot(2, 1, 2, sharex=ax)
    order = np.argsort(est.rejected_stamps, kind="stable")
    stamps, reasons = est.rejected_stamps[order], est.rejected_reasons[order]
    span = [0.0, max((est.stamp.max() - t0) / 1e9 if est.stamp.size else 0.0, 0.0)]
    if stamps.size:
        span[1] = max(span[1], (stamps.max() - t0) / 1e9)
    for reason in sorted(set(reasons.tolist())):
        mine = (stamps[reasons == reason] - t0) / 1e9
        ax.step(np.concatenate([[0.0], mine, [span[1]]]),
                np.concatenate([[0], np.arange(1, mine.size + 1), [mine.size]]), where="post",
                label=f"{reason} ({mine.size})")
    if not stamps.size:
        ax.plot(span, [0, 0], color="tab:gray", label="none rejected")
    ax.set_xlabel("time since first joint-force sample [s]")
    ax.set_ylabel("rejected samples, cumulative [count]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return fig


def _shape_figure(robot, snapshots, tool, title: str):
    """Backbone, disks and force arrow at each snapshot, on three projections [mm]."""
    from contwrench_ros.research.plots import _figure
    from contwrench_ros.online.robot_markers import robot_markers

    fig = _figure(12.0, 4.6)
    axes = [fig.add_subplot(1, 3, k + 1) for k in range(3)]
    planes = ((0, 2), (1, 2), (0, 1))
    length = float(np.sum(robot.lengths))
    f_max = max(float(np.linalg.norm(w[:3])) for _, _, w in snapshots)
    # the largest force drawn at 30 % of the robot's length; below 1 uN nothing is drawn
    scale = 0.3 * length / max(f_max, 1e-6)
    cmap = __import__("matplotlib").colormaps["viridis"]
    for k, (t, psi, w) in enumerate(snapshots):
        g = robot_markers(robot, psi, w, force_scale=scale, tool_offset=tool)
        color = cmap(k / max(len(snapshots) - 1, 1))
        for ax, (a, b) in zip(axes, planes):
            ax.plot(1e3 * g.backbone[:, a], 1e3 * g.backbone[:, b], color=color, linewidth=1.6,
                    label=f"t = {t:.3g} s, |f| = {np.linalg.norm(w[:3]):.3g} N")
            ax.plot(1e3 * g.disk_positions[:, a], 1e3 * g.disk_positions[:, b], "o", color=color,
                    markersize=3)
            if g.force.visible:
                s, e = 1e3 * g.force.start, 1e3 * g.force.end
                ax.annotate("", xy=(e[a], e[b]), xytext=(s[a], s[b]),
                            arrowprops=dict(arrowstyle="->", color=color, linewidth=1.2))
    for ax, (a, b) in zip(axes, planes):
        ax.set_xlabel(f"{_AXES[a]} in b1 [mm]")
        ax.set_ylabel(f"{_AXES[b]} in b1 [mm]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=6, loc="best")
    axes[0].set_title("x-z (front)")
    axes[1].set_title(f"{title}\ny-z (arrows: force, longest = {f_max:.3g} N)")
    axes[2].set_title("x-y (from above)")
    return fig


def run(args: argparse.Namespace) -> int:
    """Draw the pictures; prints their paths; exit 0, or 1/2 with a one-line error."""
    from contwrench_ros.io.bags import BagError, read_bag
    from contwrench_ros.research.plots import _save_png

    robot = load_robot_argument(args)
    tool = None if args.tool_offset is None else parse_vector(args.tool_offset, 3, "--tool-offset")
    if not (math.isfinite(args.max_time_difference) and args.max_time_difference >= 0):
        raise CommandError(f"--max-time-difference: must be a finite number >= 0 s, "
                           f"got {args.max_time_difference}")
    if args.snapshots < 1:
        raise CommandError(f"--snapshots: must be >= 1, got {args.snapshots}")
    out = output_path(args.out)
    if out.exists() and not out.is_dir():
        raise CommandError(f"{out}: exists and is not a directory")
    paths = [out / name for name in OUTPUTS]
    for path in paths:
        if path.exists() and not args.overwrite:
            raise CommandError(f"{path}: exists already; not overwriting (pass --overwrite)")

    progress = Progress(6, enabled=not args.no_progress and sys.stderr.isatty())
    progress.step(f"reading {Path(args.bag).name}", 0)
    try:
        data = read_bag(args.bag, topics=["/joint_forces", "/configuration", "/wrench",
                                          "/wrench_truth", "/performance_index"])
    except BagError as exc:
        raise CommandError(str(exc)) from None
    progress.step("pairing")
    jf = data.joint_forces
    have_jf = jf is not None and len(jf) > 0
    recorded = data.wrench is not None and len(data.wrench) > 0
    if args.source == "recorded" and not recorded:
        raise CommandError(f"{args.bag}: --source recorded, but the bag has no /wrench")
    if args.source == "offline" or not recorded:
        if not have_jf:
            raise CommandError(f"{args.bag}: has neither /wrench nor usable /joint_forces")
    psi, found = _configurations(args, robot, data) if have_jf else (None, None)
    progress.step("estimating")
    if args.source == "offline" or not recorded:
        if args.configuration_source == "topic" and psi is None:
            raise CommandError(f"{args.bag}: offline estimation needs /configuration "
                               "(or --configuration-source joint_positions)")
        est = _offline(args, robot, data, psi, found, tool)
    else:
        est = _recorded(data, jf.stamp_ns if have_jf else None)
    rs = [item for item in data.rejected if item.topic == "/joint_forces"]
    if rs and have_jf:
        # unreadable joint-force messages have no usable stamp: counted at the start
        est.rejected_stamps = np.concatenate([est.rejected_stamps,
                                              np.full(len(rs), jf.stamp_ns[0], np.int64)])
        est.rejected_reasons = np.concatenate(
            [est.rejected_reasons,
             np.array([f"bag: {item.reason} (time unknown)" for item in rs], dtype=object)])
    if est.stamp.size == 0:
        raise CommandError(f"{args.bag}: no estimate to draw ({est.rejected_stamps.size} samples "
                           "rejected)", exit_code=1)
    t0 = int(jf.stamp_ns[0]) if have_jf else int(est.stamp[0])
    title = f"{Path(args.bag).name}: {est.source}, robot {robot.name}"
    truth = data.wrench_truth

    progress.step("wrench.png")
    _save_png(_wrench_figure(est, truth, t0, title), paths[0])
    progress.step("quality.png")
    _save_png(_quality_figure(est, t0, title), paths[1])
    progress.step("shape.png")
    snapshots = _snapshots(args, est, psi, found, jf if have_jf else None, t0)
    if snapshots:
        _save_png(_shape_figure(robot, snapshots, tool, title), paths[2])
    progress.step("done")
    print(f"contwrench plot: {args.bag}: {est.source}, {est.stamp.size} estimates, "
          f"{est.rejected_stamps.size} joint-force samples without one, "
          f"{len(snapshots)} shape snapshots")
    for path in paths[:2] + (paths[2:] if snapshots else []):
        print(path)
    if not snapshots:
        print(f"contwrench plot: {args.bag}: no configuration recorded, shape.png not drawn",
              file=sys.stderr)
    return 0


def _snapshots(args, est: _Estimates, psi, found, jf, t0: int) -> list:
    """(time [s], psi, wrench) at up to ``--snapshots`` instants, as different as possible.

    Candidates are spread evenly over the estimates; from the first one on,
    the candidate farthest from those already taken is added (distance of
    psi [rad] and of the force over the largest force), until
    ``--snapshots`` are taken or the rest repeat one (within 1e-3); the
    picks are drawn in time order.
    """
    if psi is None or jf is None:
        return []
    index = {int(s): i for i, s in enumerate(jf.stamp_ns.tolist())}
    rows = [(k, index.get(int(s))) for k, s in enumerate(est.stamp.tolist())]
    rows = [(k, i) for k, i in rows if i is not None and found[i]]
    if not rows:
        return []
    candidates = np.unique(np.linspace(0, len(rows) - 1, 16 * args.snapshots).round().astype(int))
    forces = np.array([est.wrench[rows[c][0], :3] for c in candidates])
    force_unit = max(float(np.linalg.norm(forces, axis=1).max()), 1e-6)
    shapes = np.array([np.concatenate([psi[rows[c][1]], forces[k] / force_unit])
                       for k, c in enumerate(candidates)])
    taken = [0]
    distance = np.linalg.norm(shapes - shapes[0], axis=1)
    while len(taken) < args.snapshots and distance.max() > 1e-3:
        best = int(np.argmax(distance))
        taken.append(best)
        distance = np.minimum(distance, np.linalg.norm(shapes - shapes[best], axis=1))
    picks = [rows[candidates[c]] for c in sorted(taken)]
    return [((est.stamp[k] - t0) / 1e9, psi[i], est.wrench[k]) for k, i in picks]
