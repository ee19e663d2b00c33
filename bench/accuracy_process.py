#!/usr/bin/env python3
"""Accuracy of the command line on lab-like bags with friction and actuation compliance (issue 28).

What a user runs, end to end, through the real CLI (each step a subprocess):

1. ``python -m contwrench_ros.sim.lab_recordings rod_trajectory --out DIR``
   writes the bags: the truth is the Cosserat rod (``models.cosserat`` at 128
   RK4 steps per segment; the estimators use 64) of the Table II robot with
   kappa = 1, theta_c = 0 and every effect of ``sim.rod_lab.LAB_EFFECTS``
   (secret per-segment modulus factors, the truth's Poisson ratio 0.33, load
   cells with bias 30 mN std, gain 1 % std and 3 mN noise, a tracker with
   0.3 deg, encoders with 5 um, capstan friction mu = 0.08, actuation
   compliance 4e-5 m/N +- 20 % per line); 100 Hz trajectories, moves of 0.1 s,
   holds of ``--hold`` s.  DIR/unloaded: ``--poses`` targets back and forth
   (each held from both sides); DIR/loaded: ``--loaded`` other poses held under
   a load (0.05-0.45 N, <= 3 mN m, the actuators holding the measured q),
   with /wrench_truth.
2. ``contwrench calibrate DIR/unloaded --wrench zero --robot DIR/nominal.yaml
   --model cosserat --fit-friction --fit-compliance --out CAL.yaml``.
3. ``contwrench process DIR/loaded --model cosserat --robot CAL.yaml
   --configuration-source joint_positions`` (the rod from q, each sample cold;
   and once more with ``--rod-start stream``), the same without
   ``--configuration-source`` (CAL.yaml's own ``joint_positions``: the
   command of issue 28) and with ``topic`` (the tracker's /configuration), and constant
   curvature beside (nominal description with nested stiffness, from the
   tracker and from q).

Judged: every held loaded sample of DIR/loaded (nonzero /wrench_truth),
paired by stamp with the output bag's /wrench; a sample the command rejected
counts against "answered".  Force and moment error median, p90, p99.

    python -P bench/accuracy_process.py [--poses 20 --loaded 20 --hold 0.1 --seed 1 --work DIR]
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from contwrench_ros.core.robot import load_robot, save_robot
from contwrench_ros.io.bags import read_bag
from contwrench_ros.research.rod_calibration import error_percentiles


def _run(argv: list[str], log: Path) -> float:
    """Run ``python -P -m ARGV`` with this checkout on the path; its output to ``log``; seconds taken."""
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    t = time.perf_counter()
    with open(log, "w", encoding="utf-8") as f:
        done = subprocess.run([sys.executable, "-P", "-m", *argv], stdout=f, stderr=subprocess.STDOUT, env=env)
    if done.returncode != 0:
        raise SystemExit(f"failed (exit {done.returncode}): {' '.join(argv)}; see {log}")
    return time.perf_counter() - t


def _wrench(bag: Path, topic: str) -> tuple[np.ndarray, np.ndarray]:
    s = getattr(read_bag(bag, topics=[topic]), topic.strip("/"))
    return s.stamp_ns, np.concatenate([s.force, s.torque], axis=1)


def errors_at_truth(out_bag: Path, truth_bag: Path) -> dict:
    """Force/moment error statistics of /wrench of ``out_bag`` at the nonzero /wrench_truth of ``truth_bag``."""
    t_stamp, truth = _wrench(truth_bag, "/wrench_truth")
    judged = np.abs(truth).max(axis=1) > 0.0
    e_stamp, est = _wrench(out_bag, "/wrench")
    index = np.searchsorted(e_stamp, t_stamp[judged])
    index = np.minimum(index, max(e_stamp.size - 1, 0))
    hit = e_stamp.size > 0
    hit = (e_stamp[index] == t_stamp[judged]) if hit else np.zeros(index.size, bool)
    err = est[index[hit]] - truth[judged][hit]
    f, m = np.linalg.norm(err[:, :3], axis=1), np.linalg.norm(err[:, 3:], axis=1)
    row = {"judged": int(judged.sum()), "answered": int(hit.sum()), **error_percentiles(f, m)}
    return row


def _table(rows: list[tuple[str, dict, float]]) -> str:
    lines = ["| estimator (command) | force median | p90 | p99 | moment median | p90 | p99 | answered | time [s] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, r, sec in rows:
        lines.append(f"| {name} | {1e3 * r['force_median']:.1f} | {1e3 * r['force_p90']:.0f} | "
                     f"{1e3 * r['force_p99']:.0f} | {1e3 * r['moment_median']:.2f} | {1e3 * r['moment_p90']:.2f} | "
                     f"{1e3 * r['moment_p99']:.2f} | {r['answered']}/{r['judged']} | {sec:.0f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--poses", type=int, default=20, help="targets of the unloaded calibration bag (back and forth)")
    p.add_argument("--loaded", type=int, default=20, help="loaded poses of the judged bag")
    p.add_argument("--hold", type=float, default=0.1, help="hold length [s] (100 Hz samples)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--work", default=None, help="directory for the bags and outputs (default: a temporary one)")
    args = p.parse_args(argv)
    work = Path(args.work or tempfile.mkdtemp(prefix="accuracy_process_"))
    work.mkdir(parents=True, exist_ok=True)
    data = work / "lab"
    t0 = time.perf_counter()
    sec = _run(["contwrench_ros.sim.lab_recordings", "rod_trajectory", "--out", str(data), "--poses",
                str(args.poses), "--loaded-poses", str(args.loaded), "--hold-time", str(args.hold), "--seed",
                str(args.seed)], work / "lab.log")
    print(f"data: rod (models.cosserat, 128 RK4 steps) with every effect of sim.rod_lab.LAB_EFFECTS (mu 0.08, "
          f"compliance 4e-5 m/N +- 20 %); {(work / 'lab.log').read_text().strip()}  [{sec:.0f} s]", flush=True)
    cal = work / "cal.yaml"
    sec = _run(["contwrench_ros", "calibrate", str(data / "unloaded"), "--wrench", "zero", "--robot",
                str(data / "nominal.yaml"), "--model", "cosserat", "--fit-friction", "--fit-compliance",
                "--out", str(cal)], work / "calibrate.log")
    fit = load_robot(cal)
    print(f"calibrate: mu {fit.friction_coefficient:.4f} (truth 0.08); compliance [um/N] "
          f"{np.round(1e6 * np.asarray(fit.actuation_compliance, float), 1).tolist()}  [{sec:.0f} s]", flush=True)
    nominal = load_robot(data / "nominal.yaml")
    cc = work / "cc_nested.yaml"
    save_robot(nominal.replace(model="constant_curvature", nested_backbone_energy=True), cc,
               header="bench/accuracy_process.py: the nominal description for constant curvature, nested stiffness")
    runs = [
        ("rod calibrated, from q (`--configuration-source joint_positions`, cold)",
         ["--model", "cosserat", "--robot", str(cal), "--configuration-source", "joint_positions"]),
        ("rod calibrated, from q, `--rod-start stream`",
         ["--model", "cosserat", "--robot", str(cal), "--configuration-source", "joint_positions",
          "--rod-start", "stream"]),
        ("rod calibrated, no `--configuration-source` (issue 28's command: CAL.yaml's joint_positions)",
         ["--model", "cosserat", "--robot", str(cal)]),
        ("rod calibrated, from the tracker's psi (`--configuration-source topic`)",
         ["--model", "cosserat", "--robot", str(cal), "--configuration-source", "topic"]),
        ("CC nominal (nested stiffness), from the tracker's psi", ["--robot", str(cc)]),
        ("CC nominal (nested stiffness), from q", ["--robot", str(cc), "--configuration-source", "joint_positions"]),
    ]
    rows = []
    for k, (name, extra) in enumerate(runs):
        out = work / f"out{k}"
        sec = _run(["contwrench_ros", "process", str(data / "loaded"), "--out", str(out), "--overwrite", *extra],
                   work / f"process{k}.log")
        rows.append((name, errors_at_truth(out, data / "loaded"), sec))
        r = rows[-1][1]
        print(f"  {name}: {1e3 * r['force_median']:.1f} mN, {r['answered']}/{r['judged']} answered  [{sec:.0f} s]",
              flush=True)
    print(f"work: {work}; total {time.perf_counter() - t0:.0f} s")
    print(_table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
