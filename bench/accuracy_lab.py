"""Accuracy on lab-like recordings made by the Cosserat rod (issue 27).

Data (``contwrench_ros.sim.rod_lab``): the Table II robot (kappa = 1,
theta_c = 0) as a Cosserat rod solved at 128 RK4 steps per segment (the
estimators use 64), with secret per-segment modulus factors (uniform in
+-6 %), the truth's Poisson ratio 0.33 (the description: 0.3; torsion), load
cells with bias (30 mN std) and gain (1 % std) errors and 3 mN noise, a
tracker with 0.3 deg of rotation noise on each end disk, encoders with 5 um
noise.  No friction.  The calibration sweep is unloaded (``--poses`` poses,
``--hold`` samples each, averaged per hold); the held-out poses are loaded
(0.05-0.45 N in a random direction, <= 3 mN m) with the joints held, one
sample per pose, each estimated cold.

Estimators: constant curvature (CC) nominal and after ``calibrate``
(kappa, theta_c, bias on the unloaded sweep, from the tracker's psi; a fit
that runs against a bound is reported as stopped); the rod nominal and
after ``calibrate_rod`` (bending scales, offsets, gains from q), from q and
from the tracker's psi; the rod with the true sections and load cells (an
exact model of the data's physics).  Then each effect alone (the others
off), estimated by the rod with the nominal description from q (from psi for
the tracker).

With ``--loaded-hold K`` each loaded pose is held for K samples (fresh
noise each, the load and the joints constant): the rows are then estimated
per sample and, marked "hold mean", once per pose on the mean of its K
samples (the paper's 9.2 mN is an average of a hold, Table III; issue 27's
goal beyond a single sample).

    python -P bench/accuracy_lab.py [--poses 100 --hold 5 --loaded 150 --seed 1] [--effect-poses 0]
                                    [--single-start] [--loaded-hold K]
"""
from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from contwrench_ros.core.robot import load_preset
from contwrench_ros.estimation.estimator import estimate_from_joint_values, estimate_wrench
from contwrench_ros.models.cosserat import starts
from contwrench_ros.research.calibration import calibrate
from contwrench_ros.research.rod_calibration import (RodCalibrationError, calibrate_rod, summaries, summary,
                                                     wrench_errors)
from contwrench_ros.models.cosserat.inverse import tilt_weight
from contwrench_ros.sim.rod_lab import (EFFECT_NAMES, NO_EFFECTS, RodLabEffects, effects_used, hold_means,
                                        measure_poses, rod_lab_poses, rod_lab_truth)


def _cc_errors(robot, samples, from_q: bool) -> dict:
    if from_q:
        est = estimate_from_joint_values(robot, samples.q, samples.tau, model="constant_curvature")
    else:
        est = estimate_wrench(robot, samples.psi, samples.tau, model="constant_curvature")
    f = np.linalg.norm(est.wrench[:, :3] - samples.wrench[:, :3], axis=1)
    m = np.linalg.norm(est.wrench[:, 3:] - samples.wrench[:, 3:], axis=1)
    return {"force": np.where(est.valid, f, np.nan), "moment": np.where(est.valid, m, np.nan), "valid": est.valid}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--poses", type=int, default=100, help="unloaded calibration poses (default 100)")
    p.add_argument("--hold", type=int, default=5, help="samples per unloaded hold (default 5)")
    p.add_argument("--loaded", type=int, default=150, help="held-out loaded poses (default 150)")
    p.add_argument("--effect-poses", type=int, default=60, help="loaded poses of the each-effect rows (0: skip them)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--physics", choices=("rod", "discrete"), default="rod",
                   help="what makes the data: the package rod at 128 steps (default) or the independent discrete "
                        "rod of sim/discrete_rod (docs/simulation.md; no friction)")
    p.add_argument("--loaded-hold", type=int, default=1, metavar="K",
                   help="samples per held-out loaded pose (default 1); above 1 the calibrated rod and the exact "
                        "model are also judged on the mean of each hold")
    p.add_argument("--single-start", action="store_true",
                   help="cold rod estimates from the unloaded rod only (models/cosserat/starts.py before issue "
                        "27's branch rule), for a before/after comparison")
    args = p.parse_args()
    if args.single_start:
        starts.COLD_STARTS = ("unloaded",)
    t0 = time.perf_counter()
    nominal = load_preset()
    nominal = nominal.replace(segments=tuple(dataclasses.replace(s, kappa=1.0, theta_c=0.0)
                                             for s in nominal.segments))
    effects = RodLabEffects(physics=args.physics)
    truth, cells, factor = rod_lab_truth(nominal, effects, args.seed)
    made = {"physics": args.physics, "elements": effects.discrete_elements}
    sweep_poses = rod_lab_poses(truth, poses=args.poses, steps=effects.truth_steps, seed=args.seed + 1, **made)
    sweep = measure_poses(sweep_poses, cells, samples_per_pose=args.hold, effects=effects, seed=args.seed + 2)
    held = rod_lab_poses(truth, poses=args.loaded, loaded=True, steps=effects.truth_steps, seed=args.seed + 3,
                         **made)
    test = measure_poses(held, cells, samples_per_pose=args.loaded_hold, effects=effects, seed=args.seed + 4)
    held_means = hold_means(test, args.loaded_hold) if args.loaded_hold > 1 else None
    means = hold_means(sweep, args.hold)
    maker = ("the discrete rod (sim.discrete_rod, an independent physics, "
             f"{effects.discrete_elements} elements a segment)" if args.physics == "discrete"
             else "rod (models.cosserat, 128 RK4 steps)")
    print(f"data: {maker}, modulus factors {np.round(factor, 4).tolist()}, "
          f"nu 0.33, effects {', '.join(effects_used(effects))}; {args.poses} unloaded poses x {args.hold}, "
          f"{args.loaded} held-out loaded poses ({args.loaded_hold} sample(s) each, held joints)  [{time.perf_counter() - t0:.0f} s]")

    rows, names = [], []

    def add(name, errors):
        names.append(name)
        rows.append(summary(errors))

    add("CC nominal, from tracker psi", _cc_errors(nominal, test, False))
    add("CC nominal, from q", _cc_errors(nominal, test, True))
    nested = nominal.replace(nested_backbone_energy=True)
    add("CC nested stiffness (one physical stiffness), from psi", _cc_errors(nested, test, False))
    for fit in (("kappa", "theta_c", "bias"), ("kappa", "bias")):
        try:
            cc = calibrate(nested, means.psi, means.tau, None, fit=fit).robot
        except ValueError as exc:
            print(f"CC calibration ({', '.join(fit)}) stopped: {exc}")
            continue
        add(f"CC nested, calibrated ({', '.join(fit)}), from psi", _cc_errors(cc, test, False))
        add(f"CC nested, calibrated ({', '.join(fit)}), from q", _cc_errors(cc, test, True))
        break
    rod = nominal.replace(model="cosserat")
    rho = tilt_weight(effects.encoder_std, effects.tracker_std)  # the fused fit's weight: the sensors' data sheets
    add("rod nominal, from q", wrench_errors(rod, test.tau, test.wrench, q=test.q))
    add("rod nominal, from tracker psi", wrench_errors(rod, test.tau, test.wrench, psi=test.psi))
    try:
        fit = calibrate_rod(rod, means.q, means.tau, q_sigma=effects.encoder_std / np.sqrt(args.hold))
        for note in fit.notes:
            print(f"rod calibration: {note}")
        add("rod calibrated, from q", wrench_errors(fit.robot, test.tau, test.wrench, q=test.q))
        add("rod calibrated, from tracker psi", wrench_errors(fit.robot, test.tau, test.wrench, psi=test.psi))
        add("rod calibrated, q and tracker psi fused", wrench_errors(fit.robot, test.tau, test.wrench, q=test.q,
                                                                      psi=test.psi, tracker_weight=rho))
        if held_means is not None:
            add(f"rod calibrated, from q, hold mean of {args.loaded_hold}",
                wrench_errors(fit.robot, held_means.tau, held_means.wrench, q=held_means.q))
            add(f"rod calibrated, from tracker psi, hold mean of {args.loaded_hold}",
                wrench_errors(fit.robot, held_means.tau, held_means.wrench, psi=held_means.psi))
            add(f"rod calibrated, fused, hold mean of {args.loaded_hold}",
                wrench_errors(fit.robot, held_means.tau, held_means.wrench, q=held_means.q, psi=held_means.psi,
                              tracker_weight=rho))
    except RodCalibrationError as exc:
        print(f"rod calibration stopped: {exc}")
    exact = truth.replace(load_cell_offsets=cells.bias, load_cell_gains=cells.gain)
    add("exact model (true sections and cells), from q", wrench_errors(exact, test.tau, test.wrench, q=test.q))
    if held_means is not None:
        add(f"exact model, from q, hold mean of {args.loaded_hold}",
            wrench_errors(exact, held_means.tau, held_means.wrench, q=held_means.q))
    print(summaries(names, rows))
    print(f"[{time.perf_counter() - t0:.0f} s]")

    if args.effect_poses < 1:
        return 0
    # each effect alone: the rod with the nominal description on data with only that effect
    plain, _, _ = rod_lab_truth(nominal, NO_EFFECTS, args.seed)
    plain_held = rod_lab_poses(plain, poses=args.effect_poses, loaded=True, seed=args.seed + 5)
    names, rows = [], []
    for effect in EFFECT_NAMES:
        only = effects.only(effect)
        held_e = plain_held
        if effect in ("modulus", "torsion"):  # another truth robot
            held_e = rod_lab_poses(rod_lab_truth(nominal, only, args.seed)[0], poses=args.effect_poses,
                                   loaded=True, seed=args.seed + 5)
        cells_e = dataclasses.replace(cells, gain=cells.gain if effect == "gain" else np.ones_like(cells.gain),
                                      bias=cells.bias if effect == "bias" else np.zeros_like(cells.bias))
        data = measure_poses(held_e, cells_e, effects=only, seed=args.seed + 6)
        source = "psi" if effect == "tracker" else "q"
        err = wrench_errors(rod, data.tau, data.wrench, **({"psi": data.psi} if source == "psi" else {"q": data.q}))
        names.append(f"{effect} alone, rod nominal from {source}")
        rows.append(summary(err))
    print(f"each effect alone ({args.effect_poses} loaded poses, held joints):")
    print(summaries(names, rows))
    print(f"[{time.perf_counter() - t0:.0f} s]")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
