"""``contwrench palpation BAG --depth D --out DIR``: Experiment II, a surface-stiffness map.

From a recording of joint forces and configurations made while the probe
presses a surface by ``D`` at a series of points (``contwrench synth
--scenario palpation`` makes one), the wrench is estimated at every sample
(17), each contact is found, and ``stiffness = resistance force / D`` (Xu &
Simaan 2010, Section V-B).  Writes ``DIR/stiffness.csv`` (x, y, z of the
probe tip in {b1} [m], stiffness [N/m]) and ``DIR/stiffness.png``.
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

from contwrench_ros.cli import CommandError, add_robot_argument, load_robot_argument, output_path, parse_vector
from contwrench_ros.commands.recordings import BagSamples, load_bag_samples  # noqa: F401 (moved there; calibrate uses it too)

NAME = "palpation"


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``contwrench palpation``."""
    from contwrench_ros.research.palpation import DEFAULT_DEPTH
    from contwrench_ros.sim.scenarios import PROBE_OFFSET

    p = subparsers.add_parser(
        NAME,
        help="stiffness map from a palpation bag (Experiment II): stiffness = resistance force / depth",
        description="Experiment II of Xu & Simaan 2010: from a bag of /joint_forces and /configuration "
                    "recorded while the probe pressed a surface by DEPTH at a series of points (with approach "
                    "and release, pressed samples only, or sliding), estimate the wrench (17) at every sample, "
                    "find the contact samples (resistance force above --min-force), group them into probed "
                    "points by time and tip position (--radius), average each point's deepest samples and "
                    "write the stiffness (resistance force "
                    "over DEPTH) per probed point to DIR/stiffness.csv (x, y, z of the probe tip in {b1} "
                    "[m], stiffness [N/m]) and DIR/stiffness.png.",
    )
    p.add_argument("bag", metavar="BAG", help="rosbag2 directory (e.g. from contwrench synth --scenario palpation)")
    add_robot_argument(p)
    p.add_argument("--depth", type=float, default=DEFAULT_DEPTH, metavar="D",
                   help=f"probing depth [m] (default {DEFAULT_DEPTH:g}, the paper's 0.5 mm)")
    p.add_argument("--out", metavar="DIR", required=True, help="output directory")
    p.add_argument("--probe-offset", metavar="X,Y,Z", default=",".join(f"{v:g}" for v in PROBE_OFFSET),
                   help="probe tip in the distal end-disk frame [m] (default 0,0,0.025: the paper's 25 mm probe)")
    p.add_argument("--min-force", type=float, default=0.03, metavar="N",
                   help="resistance force [N] above which a sample is in contact (default 0.03)")
    p.add_argument("--hold-fraction", type=float, default=0.1,
                   help="samples within this fraction of D of a contact's deepest tip position are "
                        "averaged (default 0.1)")
    p.add_argument("--radius", type=float, default=1e-3, metavar="M",
                   help="a probed point is the contact samples within this distance [m] of its first one, "
                        "across the probe axis (default 0.001); separates points pressed back to back and "
                        "cuts sliding scans")
    p.add_argument("--max-chi", type=float, default=10.0, metavar="CHI",
                   help="leave out samples whose performance index chi at the probe tip exceeds this, or 30 x "
                        "the recording's median chi if larger (near-singular poses amplify the joint-force "
                        "noise; default 10)")
    p.add_argument("--min-samples", type=int, default=None, metavar="K",
                   help="hold samples a point needs (default: half the median count, at least 1)")
    p.add_argument("--max-time-difference", type=float, default=0.005, metavar="S",
                   help="largest joint-force/configuration stamp difference when pairing [s] (default 0.005)")
    p.set_defaults(run=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Compute and write the stiffness map."""
    from contwrench_ros.research.palpation import locate_nodule, stiffness_map
    from contwrench_ros.research.plots import save_point_map

    for key in ("depth", "min_force", "hold_fraction", "radius", "max_chi", "max_time_difference"):
        value = getattr(args, key)
        if not (math.isfinite(value) and value > 0):
            raise CommandError(f"--{key.replace('_', '-')}: must be a finite number > 0, got {value}")
    if args.min_samples is not None and args.min_samples < 1:
        raise CommandError(f"--min-samples: must be >= 1, got {args.min_samples}")
    probe = parse_vector(args.probe_offset, 3, "--probe-offset")
    out = output_path(args.out)
    if out.exists() and not out.is_dir():
        raise CommandError(f"--out: {out} exists and is not a directory")
    robot = load_robot_argument(args)
    samples = load_bag_samples(args.bag, robot, max_time_difference=args.max_time_difference)
    result = stiffness_map(robot, samples.psi, samples.tau, args.depth, probe_offset=probe,
                           min_force=args.min_force, hold_fraction=args.hold_fraction,
                           min_samples=args.min_samples, radius=args.radius, max_chi=args.max_chi)
    if result.stiffness.size == 0:
        raise CommandError(f"{args.bag}: no contact found (no resistance force above --min-force "
                           f"{args.min_force} N)", 1)
    pos = result.position
    columns = {"x": pos[:, 0], "y": pos[:, 1], "z": pos[:, 2], "stiffness": result.stiffness}
    nodule = locate_nodule(pos, result.stiffness)
    save_point_map(out / "stiffness", columns, x="x", y="y", value="stiffness", scale=1e3,
                   xlabel="x in {b1} [mm]", ylabel="y in {b1} [mm]", zlabel="stiffness [N/m]",
                   title=f"Surface stiffness (resistance force / {args.depth * 1e3:g} mm)")
    used = samples.psi.shape[0]
    rejected = sum(samples.rejected.values())
    print(f"{args.bag}: {samples.read} joint-force samples read = {used} used + {rejected} rejected"
          + "".join(f"; {n} {why}" for why, n in samples.rejected.items() if n))
    per = result.points_per_contact
    form = ("each contact is one probed point (approach and release)" if per <= 1.5 else
            "contacts hold several probed points (pressed back to back or sliding)")
    print(f"assumed: {result.contact_samples} contact samples (resistance > {args.min_force:g} N) in "
          f"{result.contacts} contacts -> {result.stiffness.size} probed points ({per:.3g} per contact: {form}); "
          f"a point = contact samples within {args.radius * 1e3:g} mm, at least {result.min_samples} hold "
          f"samples ({result.contacts_dropped} shorter ones ignored); estimator rejected {result.rejected} samples; "
          f"{result.near_singular} near-singular samples (chi > {result.chi_limit:.3g}) left out")
    noise = "not estimated" if not np.isfinite(result.noise) else f"{result.noise * 1e3:.3g} mN"
    print(f"assumed: resistance-force noise {noise} per sample ({result.noise_source}); probing depth "
          f"{args.depth * 1e3:g} mm")
    print(f"stiffness [N/m]: min {result.stiffness.min():.1f}, median {np.median(result.stiffness):.1f}, "
          f"max {result.stiffness.max():.1f}; stiff region centred at x, y = "
          f"{nodule[0] * 1e3:.1f}, {nodule[1] * 1e3:.1f} mm")
    print(f"wrote {out / 'stiffness.csv'} and {out / 'stiffness.png'}")
    return 0
