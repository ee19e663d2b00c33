#!/usr/bin/env python3
"""Does the rod's estimate land on the applied wrench's branch? (issue 27's check)

Data: ``--lines`` independent loaded poses of the Table II robot made by the
rod itself at twice the estimator's steps (``sim.rod_lab``, no lab effects:
exact measurements, true sections; poses up to 60 degrees, 0.05-0.45 N and
up to 3 mN m on the end disk, the joints held while the load is applied).
The estimator is fed what an ``estimate`` line carries, one line per sample:
psi (two angles per end disk, from the end-disks' orientations; their twist
is not in psi) and tau; second, q and tau (``--configuration-source
joint_positions``); third, q, psi and tau fused (``--configuration-source
fused``).  Each line is estimated cold (independent lines, as
``contwrench estimate`` without ``--stream``): by default from the cold
starts of ``models/cosserat/starts.py`` (the least-moment exact solution;
from q the least-squares minimum), for comparison from the unloaded rod
only (the single start before), and started from the constant-curvature
estimate.  A line is on the branch when its force is within 1 mN of the
applied one; "ambiguous" counts the lines where the estimate found two or
more wrenches that fit equally (both exact: psi cannot tell them apart).

    python -P bench/rod_branch_check.py [--lines 300] [--seed 27]
"""
from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from contwrench_ros.core.robot import load_preset
from contwrench_ros.estimation.estimator import estimate_wrench
from contwrench_ros.models.cosserat import MODEL, starts
from contwrench_ros.models.cosserat.inverse import tilt_weight
from contwrench_ros.sim.rod_lab import NO_EFFECTS, measure_poses, rod_lab_poses, rod_lab_truth

ON_BRANCH = 1e-3  # N


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lines", type=int, default=300)
    ap.add_argument("--seed", type=int, default=27)
    args = ap.parse_args(argv)
    started = time.perf_counter()
    nominal = load_preset()
    truth, cells, _ = rod_lab_truth(nominal, NO_EFFECTS, seed=args.seed)
    held = rod_lab_poses(truth, poses=args.lines, loaded=True, seed=args.seed)
    s = measure_poses(held, cells, effects=NO_EFFECTS, seed=args.seed)
    print(f"data: {args.lines} loaded poses made by the rod (no lab effects), seed {args.seed}, "
          f"{time.perf_counter() - started:.0f} s", flush=True)

    def report(name, est):
        error = np.linalg.norm((est.wrench - s.wrench)[:, :3], axis=1)
        right = est.valid & (error < ON_BRANCH)
        amb = np.zeros(args.lines, bool) if est.ambiguous is None else est.ambiguous
        print(f"{name}: on the applied branch {int(right.sum())} of {args.lines}, not valid "
              f"{int((~est.valid).sum())}, valid elsewhere {int((est.valid & ~right).sum())}; ambiguous "
              f"{int(amb.sum())} (of them elsewhere {int((amb & est.valid & ~right).sum())})  "
              f"[{time.perf_counter() - started:.0f} s]", flush=True)

    cold = dict(stream=False, parallel=False)
    report(f"psi, cold starts {', '.join(starts.COLD_STARTS)} (the default)",
           MODEL.estimate(truth, s.psi, s.tau, **cold))
    report(f"q, cold starts {', '.join(starts.COLD_STARTS)} (the default)",
           MODEL.estimate(truth, None, s.tau, joint_values=s.q, **cold))
    report("q and psi fused (--configuration-source fused, 5 um / 0.3 deg)",
           MODEL.estimate(truth, s.psi, s.tau, joint_values=s.q, tracker_weight=tilt_weight(5e-6, math.radians(0.3)),
                          **cold))
    chosen = starts.COLD_STARTS
    starts.COLD_STARTS = ("unloaded",)
    try:
        report("psi, the unloaded start only", MODEL.estimate(truth, s.psi, s.tau, **cold))
        report("q, the unloaded start only", MODEL.estimate(truth, None, s.tau, joint_values=s.q, **cold))
        cc = estimate_wrench(nominal, s.psi, s.tau).wrench
        start = MODEL.forward(truth, s.tau, cc)
        report("psi, from the CC estimate", MODEL.estimate(
            truth, s.psi, s.tau, warm_start=np.where(start.converged[:, None], start.base_wrench, 0.0), **cold))
    finally:
        starts.COLD_STARTS = chosen
    return 0


if __name__ == "__main__":
    sys.exit(main())
