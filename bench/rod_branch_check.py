#!/usr/bin/env python3
"""Does the rod's estimate from psi land on the applied wrench's branch? (issue 27's check)

Data: ``--lines`` independent loaded poses of the Table II robot made by the
rod itself at twice the estimator's steps (``sim.rod_lab``, no lab effects:
exact measurements, true sections; poses up to 60 degrees, 0.05-0.45 N and
up to 3 mN m on the end disk, the joints held while the load is applied).
Each line is estimated cold (independent lines, as ``contwrench estimate``
without ``--stream``), and, for comparison, once more started from the
constant-curvature estimate.  A line is on the branch when its force is
within 1 mN of the applied one.  A consistency check of the rod with itself:
both solutions fit the data exactly where the rod has more than one.

    python -P bench/rod_branch_check.py [--lines 300] [--seed 27]
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from contwrench_ros.core.robot import load_preset
from contwrench_ros.estimation.estimator import estimate_wrench
from contwrench_ros.models.cosserat import MODEL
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
    print(f"data: {args.lines} loaded poses made by the rod (no lab effects), {time.perf_counter() - started:.0f} s")
    cold = MODEL.estimate(truth, s.psi, s.tau, stream=False, parallel=False)
    cc = estimate_wrench(nominal, s.psi, s.tau).wrench
    start = MODEL.forward(truth, s.tau, cc)
    from_cc = MODEL.estimate(truth, s.psi, s.tau, stream=False, parallel=False,
                             warm_start=np.where(start.converged[:, None], start.base_wrench, 0.0))
    for name, est in (("cold (the default)", cold), ("from the CC estimate", from_cc)):
        error = np.linalg.norm((est.wrench - s.wrench)[:, :3], axis=1)
        right = est.valid & (error < ON_BRANCH)
        print(f"{name}: on the applied branch {int(right.sum())} of {args.lines}, not valid "
              f"{int((~est.valid).sum())}, valid elsewhere {int((est.valid & ~right).sum())}")
    print(f"({time.perf_counter() - started:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
