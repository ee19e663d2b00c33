#!/usr/bin/env python3
"""Speed of the mechanics core: single-sample estimate and batch throughput.

Measures, in one run, on the Table II three-segment robot:

* the single-sample estimate (wrench + chi, ``estimate_wrench``) over a set
  of random well-conditioned poses: median and 90th percentile;
* two baselines that follow the paper literally on the same inputs: the
  gradient of E (14) by central differences (4n energy evaluations, the
  paper's "obtained numerically"), a generic pseudo-inverse
  (``np.linalg.pinv``, SVD) of J_nx^T, and chi from the product with the
  explicit J_nq^T.  The first ("component-literal") evaluates E through the
  package's float component formulas, so its ratio measures the method; the
  second ("numpy-literal", ``bench/paper_literal.py``) is the paper written
  as small numpy matrices without the package.  The target is judged
  against the faster of the two.  The three are timed in turn on each pose
  (best of several calls each), so a slow spell of the machine hits all of
  them, not one;
* the single-sample estimate with its covariance (``estimate_with_covariance``)
  on the same poses in the same interleaved loop: joint-force noise only
  (target: at most 1.30x the estimate), and with configuration noise (4n
  extra estimates by finite differences; reported, no target);
* batch throughput for N samples (default 100,000) in one call, best of a
  few repetitions, with the helper processes of :mod:`contwrench_ros.core.parallel`
  (started and ready first; their start-up time is printed apart), and the
  same in one process (``CONTWRENCH_WORKERS=1``).

Targets (issue 2): single median <= 50 us and >= 10x faster than the
baseline; batch >= 1,000,000 samples/s.  Prints the figures; exit code 0
always (a benchmark reports, it does not judge), unless --check is given.

Run: ``python bench/bench_core.py [--samples N] [--repeat K] [--check]``.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # paper_literal, also under python -P
import paper_literal  # noqa: E402

from contwrench_ros.core import parallel  # noqa: E402
from contwrench_ros.estimation.covariance import estimate_with_covariance  # noqa: E402
from contwrench_ros.estimation.estimator import estimate_wrench  # noqa: E402
from contwrench_ros.models.constant_curvature.kinematics import THETA_0, pose_components  # noqa: E402
from contwrench_ros.core.robot import load_preset  # noqa: E402
from contwrench_ros.models.constant_curvature.statics import joint_forces_for_wrench, pose_energy  # noqa: E402


def random_poses(robot, count: int, rng: np.random.Generator) -> np.ndarray:
    n = robot.n_segments
    psi = np.empty((count, 2 * n))
    psi[:, 0::2] = THETA_0 - rng.uniform(0.3, 1.2, size=(count, n))  # bent, away from singular poses
    psi[:, 1::2] = rng.uniform(-np.pi, np.pi, size=(count, n))
    return psi


def literal_baseline(robot, psi: np.ndarray, tau: np.ndarray, step: float = 1e-7):
    """Paper-literal estimate: numerical grad E, generic pinv of J_nx^T, explicit J_nq^T."""
    cols = psi.tolist()
    pose = pose_components(robot, cols, vector=False)
    Jx_T = np.array(pose.jx)  # rows: columns of J_nx
    n = robot.n_segments
    JqT = np.zeros((2 * n, 3 * n))
    for k, seg in enumerate(pose.segments):
        for t in range(k, n):
            r = robot.radii[t]
            JqT[2 * k, 3 * t:3 * t + 3] = [r * robot.kappas[k] * c for c in seg.cos_i]
            JqT[2 * k + 1, 3 * t:3 * t + 3] = [r * seg.a * s for s in seg.sin_i]
    grad = np.empty(2 * n)
    for i in range(2 * n):
        up, down = list(cols), list(cols)
        up[i] += step
        down[i] -= step
        grad[i] = (pose_energy(pose_components(robot, up, vector=False))
                   - pose_energy(pose_components(robot, down, vector=False))) / (2 * step)
    A = np.linalg.pinv(Jx_T)
    wrench = A @ (grad - JqT @ tau)
    chi = np.linalg.norm(A @ JqT)
    return wrench, chi


def best_batch_time(robot, psi, tau, repeat: int, processes: int | None = None, seconds: float = 0.0) -> float:
    """Best time (s) of at least ``repeat`` batch estimates, repeated for ``seconds`` if given;
    ``processes`` sets CONTWRENCH_WORKERS for them."""
    saved = os.environ.get("CONTWRENCH_WORKERS")
    if processes is not None:
        os.environ["CONTWRENCH_WORKERS"] = str(processes)
    try:
        best, runs, t_end = float("inf"), 0, time.perf_counter() + seconds
        while runs < repeat or time.perf_counter() < t_end:
            t0 = time.perf_counter()
            estimate_wrench(robot, psi, tau)
            best = min(best, time.perf_counter() - t0)
            runs += 1
        return best
    finally:
        if processes is not None:
            if saved is None:
                del os.environ["CONTWRENCH_WORKERS"]
            else:
                os.environ["CONTWRENCH_WORKERS"] = saved


def time_interleaved(fns_repeats, inputs) -> list[list[float]]:
    """Per-call times (s) of each (fn, repeat): for every input all fns in turn, each called ``repeat``
    times in a row, the best kept; interleaved so that the machine's slow spells hit every fn alike."""
    times = [[] for _ in fns_repeats]
    for args in inputs:
        for out, (fn, repeat) in zip(times, fns_repeats):
            best = float("inf")
            for _ in range(repeat):
                t0 = time.perf_counter()
                fn(*args)
                best = min(best, time.perf_counter() - t0)
            out.append(best)
    return times


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--samples", type=int, default=100_000, help="batch size N")
    parser.add_argument("--poses", type=int, default=200, help="poses for the single-sample timing")
    parser.add_argument("--repeat", type=int, default=20, help="repetitions per pose (best kept)")
    parser.add_argument("--check", action="store_true", help="exit 1 if a target is missed")
    args = parser.parse_args(argv)

    robot = load_preset()
    rng = np.random.default_rng(2010)
    psi = random_poses(robot, args.poses, rng)
    wrench = rng.normal(size=(args.poses, 6)) * [0.2, 0.2, 0.2, 0.005, 0.005, 0.005]
    tau = joint_forces_for_wrench(robot, psi, wrench, preload=1.0)

    # agreement first: the fast path and the literal baseline give the same numbers
    worst = worst_np = 0.0
    for p, t in zip(psi[:20], tau[:20]):
        est = estimate_wrench(robot, p, t)
        w_lit, chi_lit = literal_baseline(robot, p, t)
        worst = max(worst, float(np.max(np.abs(est.wrench - w_lit)) / np.max(np.abs(w_lit))),
                    abs(float(est.chi) - chi_lit) / chi_lit)

        w_np, chi_np = paper_literal.estimate(robot, p, t)
        worst_np = max(worst_np, float(np.max(np.abs(est.wrench - w_np)) / np.max(np.abs(w_np))),
                       abs(float(est.chi) - chi_np) / chi_np)

    inputs = list(zip(psi, tau))
    base_rep = max(3, args.repeat // 4)
    fast, base_c, base_np, with_cov, with_cfg = time_interleaved([
        (lambda p, t: estimate_wrench(robot, p, t), args.repeat),
        (lambda p, t: literal_baseline(robot, p, t), base_rep),
        (lambda p, t: paper_literal.estimate(robot, p, t), base_rep),
        (lambda p, t: estimate_with_covariance(robot, p, t, joint_force_std=0.05), args.repeat),
        (lambda p, t: estimate_with_covariance(robot, p, t, joint_force_std=0.05, configuration_std=1e-3),
         base_rep)], inputs)
    med_fast, med_c, med_np = statistics.median(fast), statistics.median(base_c), statistics.median(base_np)
    cov_ratio = statistics.median([c / f for c, f in zip(with_cov, fast)])
    cfg_ratio = statistics.median([c / f for c, f in zip(with_cfg, fast)])
    med_base = min(med_c, med_np)
    p90_fast = float(np.percentile(fast, 90))

    N = args.samples
    big_psi = random_poses(robot, N, rng)
    big_tau = rng.normal(scale=0.5, size=(N, robot.n_joints))
    one_best = best_batch_time(robot, big_psi, big_tau, 3, processes=1)
    t0 = time.perf_counter()
    ready = parallel.start_helpers(wait=30.0)  # the helper's start-up, measured apart
    start_up = time.perf_counter() - t0
    batch_best = best_batch_time(robot, big_psi, big_tau, 5)
    # batch == single on a sample of rows
    est_b = estimate_wrench(robot, big_psi[:500], big_tau[:500])
    est_s = np.array([estimate_wrench(robot, p, t).wrench for p, t in zip(big_psi[:500], big_tau[:500])])
    batch_single = float(np.max(np.abs(est_b.wrench - est_s)))

    rate = N / batch_best
    ratio = med_base / med_fast
    print("contwrench core benchmark (Table II robot, n = 3)")
    print(f"  agreement fast vs literal baselines (max rel. diff, 20 poses): component {worst:.2e}, "
          f"numpy {worst_np:.2e} (numerical-gradient error)")
    print(f"  single-sample estimate (wrench + chi): median {med_fast * 1e6:8.1f} us, "
          f"p90 {p90_fast * 1e6:8.1f} us  [target <= 50 us]")
    print(f"  literal baselines (numerical grad E, pinv): component-literal median {med_c * 1e6:8.1f} us "
          f"({med_c / med_fast:.1f}x), numpy-literal median {med_np * 1e6:8.1f} us ({med_np / med_fast:.1f}x)")
    print(f"  with covariance, same poses, same run (median per-pose ratio to the estimate): joint-force "
          f"noise {cov_ratio:.2f}x (median {statistics.median(with_cov) * 1e6:.1f} us) [target <= 1.30x]; "
          f"+ configuration noise {cfg_ratio:.1f}x ({statistics.median(with_cfg) * 1e6:.0f} us: 4n = 12 "
          f"extra systems by finite differences)")
    print(f"  speed-up over the faster literal baseline: {ratio:6.1f}x  [target >= 10x]")
    print(f"  batch N = {N}: {batch_best * 1e3:7.1f} ms -> {rate:,.0f} samples/s  [target >= 1,000,000/s]"
          f"  ({parallel.process_count()} processes; one process: {N / one_best:,.0f} samples/s; "
          f"{ready} helper(s) started in {start_up:.2f} s)")
    print(f"  batch vs single-sample max abs. wrench difference (500 rows): {batch_single:.2e}")
    ok = med_fast <= 50e-6 and ratio >= 10.0 and rate >= 1e6 and cov_ratio <= 1.30
    print(f"  targets {'met' if ok else 'NOT met'}")
    return 0 if (ok or not args.check) else 1


if __name__ == "__main__":
    sys.exit(main())
