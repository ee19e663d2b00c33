"""Accuracy of the constant-curvature (CC) and rod estimators on rod-simulated data (issue 14).

Data: the Table II robot (config/xu_simaan_2010.yaml) as a Cosserat rod,
solved by ``models.cosserat`` with 128 RK4 steps per segment (the estimator
below uses the default 64, so the data are not the estimator's own
discretization).  Target poses become joint forces through the CC statics at
zero load (``statics.joint_forces_for_wrench``) plus a preload; the rod is
solved under those forces and a random wrench (force up to ``--force`` N,
moment up to ``--moment`` N m; the 2-segment case gets a pure force); the
rod's psi and the joint forces are the estimators' input and the applied
wrench is the truth.  Two robots: torsionally stiff (GJ scaled by 1e3) and
realistic (only the backbones resist twist).

Estimators: CC ``estimation.estimate_wrench`` with the preset as given
(kappa, theta_c corrections of Table II) and with the ideal model
(kappa = 1, theta_c = 0); the rod estimator ``MODEL.estimate``.

    python bench/accuracy_cosserat.py --samples 48
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np

from contwrench_ros.estimation.estimator import estimate_wrench
from contwrench_ros.models.cosserat import MODEL, section_table
from contwrench_ros.core.robot import RodSection, load_preset, robot_from_dict, robot_to_dict
from contwrench_ros.models.constant_curvature.statics import joint_forces_for_wrench


def first_segments(robot, n):
    d = robot_to_dict(robot)
    d["segments"] = d["segments"][:n]
    return robot_from_dict(d)


def ideal(robot):
    d = robot_to_dict(robot)
    for seg in d["segments"]:
        seg["kappa"], seg["theta_c"] = 1.0, 0.0
    return robot_from_dict(d)


def torsion_stiff(robot, factor=1e3):
    table = section_table(robot)
    for t in range(robot.n_segments):
        ei, gj, ea, ga = table[t]
        robot = robot.with_segment_changes(t, rod=RodSection(ei, gj * factor, ea, ga))
    return robot


def cc_matched(robot, factor=1e3):
    """Torsion-stiff rod whose EI_t is the CC energy's with nested backbones (primary t + secondaries t..n)."""
    table = section_table(robot)
    for t in range(robot.n_segments):
        _, gj, ea, ga = table[t]
        ei = robot.segments[t].primary.bending_stiffness + 3 * sum(
            s.secondary.bending_stiffness for s in robot.segments[t:])
        robot = robot.with_segment_changes(t, rod=RodSection(ei, gj * factor, ea, ga))
    return robot


def make_data(robot, n_samples, rng, force, moment, pure_force, preload):
    n = robot.n_segments
    psi = np.empty((n_samples, 2 * n))
    psi[:, 0::2] = math.pi / 2 - rng.uniform(0.1, 0.7, (n_samples, n))
    psi[:, 1::2] = rng.uniform(-math.pi, math.pi, (n_samples, n))
    tau = joint_forces_for_wrench(ideal(robot), psi, np.zeros(6), preload=preload)

    def ball(radius, count):
        v = rng.normal(size=(count, 3))
        return v / np.linalg.norm(v, axis=1, keepdims=True) * radius * rng.uniform(0, 1, (count, 1)) ** (1 / 3)

    W = np.concatenate([ball(force, n_samples), np.zeros((n_samples, 3)) if pure_force else ball(moment, n_samples)],
                       axis=1)
    sol = MODEL.forward(robot, tau, W, steps=128)
    ok = sol.converged
    return sol.psi[ok], tau[ok], W[ok], sol.twist[ok], int((~ok).sum())


def errors(est, W):
    good = est.valid
    fe = np.linalg.norm(est.wrench[:, :3] - W[:, :3], axis=1)
    me = np.linalg.norm(est.wrench[:, 3:] - W[:, 3:], axis=1)
    return fe[good], me[good], int((~good).sum())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=48)
    ap.add_argument("--cases", default="3,2", help="segment counts to run, e.g. 3 or 3,2")
    ap.add_argument("--matched", action="store_true",
                    help="also a torsion-stiff rod with the bending stiffness of the CC energy (nested)")
    ap.add_argument("--force", type=float, default=1.0)
    ap.add_argument("--moment", type=float, default=0.005)
    ap.add_argument("--preload", type=float, default=0.5)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    preset = load_preset()
    rng = np.random.default_rng(args.seed)
    print("data: Cosserat rod (models.cosserat, RK4 128 steps/segment) of the Table II robot; "
          f"|f| <= {args.force} N, |m| <= {args.moment} N m, preload {args.preload} N; {args.samples} samples/case")
    print(f"{'case':34s} {'estimator':22s} {'force med [mN]':>15s} {'p90':>8s} {'moment med [mN m]':>18s} "
          f"{'p90':>8s} {'rejected':>8s}")
    for n, prior in ((3, "min_norm"), (2, "force")):
        if str(n) not in args.cases.split(","):
            continue
        base = first_segments(preset, n)
        cases = [("torsion-stiff", torsion_stiff(base)), ("realistic", base)]
        if args.matched:
            cases.append(("stiff, EI = CC nested", cc_matched(base)))
        for label, robot in cases:
            t0 = time.perf_counter()
            psi, tau, W, twist, lost = make_data(robot, args.samples, rng, args.force, args.moment,
                                                 prior == "force", args.preload)
            case = f"{n} seg {label} (twist med {np.degrees(np.median(np.abs(twist))):.2f} deg)"
            rows = [("CC (preset, corrections)", estimate_wrench(base, psi, tau, prior=prior)),
                    ("CC (ideal, kappa=1)", estimate_wrench(ideal(base), psi, tau, prior=prior)),
                    ("CC (ideal, nested E)", estimate_wrench(ideal(base).replace(nested_backbone_energy=True),
                                                             psi, tau, prior=prior)),
                    ("rod (models.cosserat)", MODEL.estimate(robot, psi, tau, prior=prior, stream=False))]
            for name, est in rows:
                fe, me, rej = errors(est, W)
                if name.startswith("rod"):
                    ill = est.valid & (est.cond > 1e4)
                    chi = np.median(est.chi[est.valid])
                    far = int((fe > 0.005).sum())
                    extra = (f"; rod: {far} valid samples off by > 5 mN, {int(ill.sum())} with cond > 1e4, "
                             f"chi median {chi:.2f}")
                med = lambda a, q=50: np.percentile(a, q) if a.size else float("nan")
                print(f"{case:34s} {name:22s} {1e3 * med(fe):15.3f} {1e3 * med(fe, 90):8.3f} "
                      f"{1e3 * med(me):18.4f} {1e3 * med(me, 90):8.4f} {rej:8d}")
            print(f"{'':34s} ({len(W)} samples, {lost} forward solves failed{extra}, {time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
