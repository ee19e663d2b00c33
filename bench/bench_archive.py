#!/usr/bin/env python3
"""Speed of ``contwrench process DIR`` (issue 26): the rod on 1 vs 2 workers, constant curvature in batches.

Measures, in one run:

* the rod (``--model cosserat``) over the sample sweep bag (``bags/sweep``,
  1000 samples, in the command's own chunks, ``chunks.rod_chunk_size``) with ``contwrench process BAG --out DIR
  --workers 1`` and ``--workers 2``,
  the two in turn ``--repeat`` times (so a slow spell of the machine hits
  both), each a whole command (start-up, reading, the children's start,
  writing); the speed-up is the median of the per-round ratios
  [target >= 1.7 on two cores];
* the constant-curvature batch throughput of ``estimate_wrench`` on N
  samples (default 100,000) with the helpers of
  :mod:`contwrench_ros.core.parallel` (now a ``concurrent.futures`` pool and
  shared memory) against one process (``CONTWRENCH_WORKERS=1``), in turn,
  best of five each; the ratio is compared with the one
  ``bench/bench_core.py`` reported for the hand-written helpers before
  (1.9x on two cores: docs/performance.md) [target: within 10 %].

Prints the figures; exit code 0 always (a benchmark reports, it does not
judge), unless --check is given.

Run: ``python -P bench/bench_archive.py [--repeat K] [--samples N] [--check]``.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SWEEP = REPO / "bags" / "sweep"
BEFORE_RATIO = 1.9  # two helper processes vs one, hand-written pool (docs/performance.md, bench_core.py)


def rod_run(workers: int, out: Path, chunk: int | None = None) -> float:
    """Seconds of one ``contwrench process bags/sweep --model cosserat --workers N``."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH")) if p)}
    started = time.perf_counter()
    subprocess.run([sys.executable, "-P", "-m", "contwrench_ros", "process", str(SWEEP), "--out", str(out),
                    "--model", "cosserat", "--workers", str(workers), "--quiet", "--overwrite",
                    *([] if chunk is None else ["--chunk", str(chunk)])],
                   check=True, capture_output=True, env=env)
    return time.perf_counter() - started


def batch_time(robot, psi, tau, processes: int | None) -> float:
    from contwrench_ros.estimation.estimator import estimate_wrench

    if processes is not None:
        os.environ["CONTWRENCH_WORKERS"] = str(processes)
    try:
        started = time.perf_counter()
        estimate_wrench(robot, psi, tau)
        return time.perf_counter() - started
    finally:
        os.environ.pop("CONTWRENCH_WORKERS", None)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3, help="rounds of the rod (default 3)")
    ap.add_argument("--samples", type=int, default=100_000, help="constant-curvature batch size")
    ap.add_argument("--check", action="store_true", help="exit 1 when a target is missed")
    ap.add_argument("--chunk", type=int, default=None,
                    help="rod samples per task (default: the command's own, chunks.rod_chunk_size)")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(REPO))
    from contwrench_ros.core import parallel
    from contwrench_ros.core.robot import load_preset
    from contwrench_ros.models.constant_curvature.kinematics import THETA_0

    with tempfile.TemporaryDirectory() as tmp:
        rod_run(2, Path(tmp) / "warm", args.chunk)  # numba's cache and the file cache, before anything is timed
        one, two = [], []
        for k in range(args.repeat):
            one.append(rod_run(1, Path(tmp) / "one", args.chunk))
            two.append(rod_run(2, Path(tmp) / "two", args.chunk))
        import json

        samples = json.loads((Path(tmp) / "two" / "sweep.summary.json").read_text())["inputs_read"]
    speedups = [a / b for a, b in zip(one, two)]

    robot = load_preset()
    rng = np.random.default_rng(5)
    N = args.samples
    psi = np.empty((N, 6))
    psi[:, 0::2] = THETA_0 - rng.uniform(0.3, 1.2, (N, 3))
    psi[:, 1::2] = rng.uniform(-np.pi, np.pi, (N, 3))
    tau = rng.normal(scale=0.5, size=(N, 9))
    ready = parallel.start_helpers(wait=60.0)
    pool_t, one_t = [], []
    for _ in range(5):
        pool_t.append(batch_time(robot, psi, tau, None))
        one_t.append(batch_time(robot, psi, tau, 1))
    parallel.stop_helpers()
    ratio = min(one_t) / min(pool_t)

    print("contwrench process over recordings (issue 26)")
    print(f"  rod over {SWEEP.relative_to(REPO)} ({samples} samples, chunks of {args.chunk or "the default"}), whole command: 1 worker "
          f"{statistics.median(one):.1f} s, 2 workers {statistics.median(two):.1f} s (medians of {args.repeat}); "
          f"speed-up per round {', '.join(f'{s:.2f}' for s in speedups)}, median "
          f"{statistics.median(speedups):.2f}x  [target >= 1.7]")
    print(f"  rod throughput: {samples / statistics.median(one):.0f} samples/s on 1 worker, "
          f"{samples / statistics.median(two):.0f} on 2")
    print(f"  constant curvature, batch N = {N}: pool ({parallel.process_count()} processes, {ready} ready) "
          f"{N / min(pool_t):,.0f} samples/s, one process {N / min(one_t):,.0f}; ratio {ratio:.2f}x "
          f"(hand-written helpers: {BEFORE_RATIO}x) -> {ratio / BEFORE_RATIO:.0%} of before  [target >= 90 %]")
    ok = statistics.median(speedups) >= 1.7 and ratio >= 0.9 * BEFORE_RATIO
    print(f"  targets {'met' if ok else 'NOT met'}  (load average {os.getloadavg()[0]:.1f} on "
          f"{len(os.sched_getaffinity(0))} CPUs)")
    return 0 if (ok or not args.check) else 1


if __name__ == "__main__":
    sys.exit(main())
