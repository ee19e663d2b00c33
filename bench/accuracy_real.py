"""Accuracy on lab-like trajectories with friction and actuation compliance (issue 28).

Data (``contwrench_ros.sim.rod_trajectory``, the truth is the Cosserat rod of
``models.cosserat`` at 128 RK4 steps per segment, the estimators use 64):
the Table II robot (kappa = 1, theta_c = 0) with every effect of
``sim.rod_lab.LAB_EFFECTS``: secret per-segment modulus factors (+-6 %),
the truth's Poisson ratio 0.33, load cells with bias (30 mN std), gain
(1 % std) and 3 mN noise, a tracker with 0.3 deg on each end disk, encoders
with 5 um, capstan friction mu = 0.08 in the spacer disks (sliding
directions from each backbone's history) and actuation compliance
4e-5 m/N +- 20 % per line.  Trajectories at 100 Hz: moves of 0.1 s between
poses, holds of ``--hold`` s.  Calibration: an unloaded recording with
back-and-forth moves (each target held from both sides) through
``--poses`` targets; ``research.rod_friction.calibrate_from_recording`` fits
the rod's bending scales, load-cell offsets and gains, mu and the compliance
per line, the sliding directions from the history of q and tau
(``estimation.sliding``, two channels: the encoder through a dead band of
30 um with a creep allowance of 10 um, less the lines' stretch k tau from the
load cells; the sign of that path's last change above 10 um).  Judged: a loaded recording through
``--loaded`` other poses (0.05-0.45 N in a random direction, <= 3 mN m, the
actuators holding the measured joint values), every held loaded sample,
one cold estimate each, the sliding directions from the same path history.

Rows: the constant-curvature estimate (the nested-stiffness description,
from q and from the tracker's psi); the rod nominal; the rod calibrated
without friction and compliance (issue 27's fit); calibrated with them
(friction compensated, and the same with sliding 0); the exact model (true
sections, cells, mu, compliance) with the true and the estimated
directions (and, an oracle, the estimated ones with the truth's zeros: the
backbones stuck in the band); the calibrated rod and the exact model with
the one-channel rule of before (the compensated path q - k tau through one
hysteresis of 30 um); then the calibrated rod with each effect switched off
in turn beside the constant-curvature estimate from the tracker's psi
(smaller recordings: ``--effect-poses``).

    python -P bench/accuracy_real.py [--poses 20 --loaded 20 --effect-poses 8 --seed 1]
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))   # python -P: bench/accuracy_lab.py beside this one
from accuracy_lab import _cc_errors as cc_errors  # noqa: E402

from contwrench_ros.core.robot import load_preset  # noqa: E402
from contwrench_ros.research.rod_calibration import RodCalibrationError, summaries, summary, wrench_errors
from contwrench_ros.estimation.sliding import sliding_series
from contwrench_ros.research.rod_friction import (RECORDING_THRESHOLD, calibrate_from_recording, path_sliding,
                                                  recording_errors)
from contwrench_ros.sim.rod_lab import EFFECT_NAMES, LAB_EFFECTS, rod_lab_truth
from contwrench_ros.sim.rod_trajectory import rod_lab_trajectory


def _cc_errors(robot, samples, index, from_q: bool) -> dict:
    """The constant-curvature estimate's errors at the samples ``index`` (bench/accuracy_lab.py's rule)."""
    return cc_errors(robot, dataclasses.replace(samples, psi=samples.psi[index], tau=samples.tau[index],
                                                q=samples.q[index], wrench=samples.wrench[index]), from_q)


class _Table:
    """Rows of the table, each printed as it comes."""

    def __init__(self, t0: float) -> None:
        self.t0, self.names, self.rows = t0, [], []

    def add(self, name: str, errors: dict) -> None:
        self.names.append(name)
        self.rows.append(summary(errors))
        print(f"  {name}: {1e3 * self.rows[-1]['force_median']:.1f} mN  [{time.perf_counter() - self.t0:.0f} s]",
              flush=True)

    def __str__(self) -> str:
        return summaries(self.names, self.rows)


def _recordings(nominal, effects, seed, poses, loaded, hold):
    truth, cells, _ = rod_lab_truth(nominal, effects, seed)
    cal = rod_lab_trajectory(truth, cells, effects=effects, poses=poses, hold_time=hold, seed=seed + 1)
    test = rod_lab_trajectory(truth, cells, effects=effects, poses=loaded, loaded=True, back_and_forth=False,
                              hold_time=hold, seed=seed + 2)
    return truth, cells, cal, test


def _one_channel(robot, s, index) -> np.ndarray:
    """The directions (len(index), 3n) of the one-channel rule of before: the compensated path q - k tau
    through one hysteresis of RECORDING_THRESHOLD (no dead band, no creep allowance)."""
    path = robot.path_joint_values(s.q, robot.corrected_joint_forces(s.tau))
    return sliding_series(path, 0.0, path_threshold=RECORDING_THRESHOLD, creep=0.0)[0][index]


def path_sliding_at(robot, s, index) -> np.ndarray:
    """The two-channel directions (``research.rod_friction.path_sliding``) at the samples ``index``."""
    return path_sliding(robot, s.q, s.tau)[index]


def _calibrated(nominal, cal, friction: bool, effects):
    s = cal.samples
    fit = calibrate_from_recording(nominal, s.q, s.tau, fit_friction=friction, fit_compliance=friction,
                                   q_sigma=max(effects.encoder_std, 1e-7))
    return fit


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--poses", type=int, default=20, help="targets of the unloaded calibration recording")
    p.add_argument("--loaded", type=int, default=20, help="poses of the loaded recording that is judged")
    p.add_argument("--effect-poses", type=int, default=12, help="targets / poses of the each-effect-off rows")
    p.add_argument("--hold", type=float, default=0.1, help="hold length [s] (100 Hz samples)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--skip-effects", action="store_true", help="only the main table")
    p.add_argument("--only-effects", action="store_true", help="only the each-effect-off rows")
    p.add_argument("--effects", default=",".join(("none",) + EFFECT_NAMES),
                   help="comma-separated effects of the each-effect-off rows, 'none' for the reference with every "
                        "effect on (default: none and all effects)")
    args = p.parse_args()
    t0 = time.perf_counter()
    nominal = load_preset()
    nominal = nominal.replace(segments=tuple(dataclasses.replace(s, kappa=1.0, theta_c=0.0)
                                             for s in nominal.segments))
    effects = LAB_EFFECTS
    if args.only_effects:
        return _each_effect_off(args, nominal, effects, t0)
    truth, cells, cal, test = _recordings(nominal, effects, args.seed, args.poses, args.loaded, args.hold)
    s = test.samples
    print(f"data: rod (models.cosserat, 128 RK4 steps) with {', '.join(EFFECT_NAMES)} (mu 0.08, compliance "
          f"4e-5 m/N +- 20 %); calibration: {len(cal)} unloaded samples, {args.poses} targets back and forth; "
          f"judged: {int((test.holding & (np.abs(s.wrench).max(1) > 0)).sum())} held loaded samples of "
          f"{args.loaded} poses  [{time.perf_counter() - t0:.0f} s]")
    table = _Table(t0)
    add = table.add

    loaded = np.flatnonzero(test.holding & (np.abs(s.wrench).max(1) > 0))
    nested = nominal.replace(nested_backbone_energy=True)
    add("CC (nested stiffness), from q", _cc_errors(nested, s, loaded, True))
    add("CC (nested stiffness), from tracker psi", _cc_errors(nested, s, loaded, False))
    rod = nominal.replace(model="cosserat")
    add("rod nominal, from q", wrench_errors(rod, s.tau[loaded], s.wrench[loaded], q=s.q[loaded]))
    try:
        plain = _calibrated(nominal, cal, False, effects)
        add("rod calibrated without mu, compliance", recording_errors(plain.result.robot, s.q, s.tau, s.wrench))
    except RodCalibrationError as exc:
        print(f"rod calibration (no friction) stopped: {exc}")
    fit = None
    try:
        fit = _calibrated(nominal, cal, True, effects)
        r = fit.result
        n = nominal.n_segments
        print(f"calibrated: mu {r.values[8 * n]:.4f} +- {r.uncertainty[8 * n]:.4f} (truth "
              f"{truth.friction_coefficient}); compliance [um/N] {np.round(1e6 * r.values[8 * n + 1:], 1).tolist()} "
              f"(truth {np.round(1e6 * truth.actuation_compliance, 1).tolist()}); {fit.holds} holds, "
              f"{fit.passes} passes; q residual {1e6 * r.rms_after:.2f} um")
        errors = recording_errors(r.robot, s.q, s.tau, s.wrench)
        add("rod calibrated with mu, compliance (sliding from q)", errors)
        held = errors["index"]
        add("  the same, one-channel rule (30 um)", wrench_errors(r.robot, s.tau[held], s.wrench[held], q=s.q[held],
                                                              sliding=_one_channel(r.robot, s, held)))
        add("  the same, sliding 0 (friction ignored)",
            recording_errors(r.robot, s.q, s.tau, s.wrench, use_sliding=False))
    except RodCalibrationError as exc:
        print(f"rod calibration stopped: {exc}")
    exact = truth.replace(load_cell_offsets=cells.bias, load_cell_gains=cells.gain)
    add("exact model (truth's sections, cells, mu, c), true sliding",
        wrench_errors(exact, s.tau[loaded], s.wrench[loaded], q=s.q[loaded], sliding=test.sliding[loaded]))
    errors = recording_errors(exact, s.q, s.tau, s.wrench)
    add("exact model, sliding from q", errors)
    held = errors["index"]
    add("exact model, one-channel rule (30 um)", wrench_errors(exact, s.tau[held], s.wrench[held], q=s.q[held],
                                                               sliding=_one_channel(exact, s, held)))
    S = np.asarray(_one_channel(exact, s, held)), path_sliding_at(exact, s, held)
    truth_zero = test.sliding[held] == 0
    add("exact model, sliding from q, the truth's zeros (an oracle)",
        wrench_errors(exact, s.tau[held], s.wrench[held], q=s.q[held], sliding=np.where(truth_zero, 0, S[1])))
    for name, got in (("one-channel", S[0]), ("two-channel", S[1])):
        print(f"  directions at the judged samples, {name}: {100 * np.mean(got == test.sliding[held]):.1f} % as the "
              f"truth's, {100 * np.mean(got * test.sliding[held] < 0):.1f} % opposite, truth 0: "
              f"{100 * np.mean(test.sliding[held] == 0):.1f} %")
    print(table)
    if args.skip_effects:
        return 0
    return _each_effect_off(args, nominal, effects, t0)


def _each_effect_off(args, nominal, effects, t0) -> int:
    table = _Table(t0)
    add = table.add

    for effect in [e for e in args.effects.split(",") if e]:
        off = effects if effect == "none" else effects.without(effect)   # none: every effect on (the reference)
        _, _, cal_e, test_e = _recordings(nominal, off, args.seed, args.effect_poses, args.effect_poses, args.hold)
        name = "every effect on" if effect == "none" else f"without {effect}"
        se = test_e.samples
        loaded = np.flatnonzero(test_e.holding & (np.abs(se.wrench).max(1) > 0))
        add(f"{name}: CC (nested stiffness), from tracker psi",
            _cc_errors(nominal.replace(nested_backbone_energy=True), se, loaded, False))
        try:
            fit_e = _calibrated(nominal, cal_e, True, off)
            add(f"{name}: rod calibrated, sliding from q",
                recording_errors(fit_e.result.robot, se.q, se.tau, se.wrench))
        except RodCalibrationError as exc:
            print(f"without {effect}: calibration stopped: {exc}")
    print(f"each effect off in turn ({args.effect_poses} targets / poses):")
    print(table)
    print(f"[{time.perf_counter() - t0:.0f} s]")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
