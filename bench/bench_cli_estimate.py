#!/usr/bin/env python3
"""Throughput of ``contwrench estimate`` (JSON Lines, file to file) against the core call, same run.

Writes N well-formed lines (Table II robot, poses with every segment bent 20
to 60 deg, joint forces from forward statics (13) of a random wrench), then
times ``estimation.estimate_wrench`` on the same arrays (best of 3) and
``python -P -m contwrench_ros estimate --input ... --output ...`` (best of
``--rounds``, start-up included), and prints both rates and their ratio.
The figures in docs/cli.md come from this script::

    python -P bench/bench_cli_estimate.py [--lines 100000] [--rounds 2]

Exit code 0 (a benchmark reports); 1 if the command fails or does not
answer every line.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _lines(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    from contwrench_ros.core.robot import load_preset
    from contwrench_ros.models.constant_curvature.statics import joint_forces_for_wrench

    robot = load_preset()
    rng = np.random.default_rng(seed)
    psi = np.empty((n, 2 * len(robot.segments)))
    psi[:, 0::2] = np.pi / 2 - np.radians(rng.uniform(20, 60, (n, len(robot.segments))))
    psi[:, 1::2] = rng.uniform(-np.pi, np.pi, (n, len(robot.segments)))
    wrench = np.concatenate([rng.normal(0, 0.2, (n, 3)), rng.normal(0, 0.005, (n, 3))], axis=1)
    return psi, joint_forces_for_wrench(robot, psi, wrench)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lines", type=int, default=100_000, help="JSON lines (default 100000)")
    parser.add_argument("--rounds", type=int, default=2, help="runs of the command, best kept (default 2)")
    args = parser.parse_args(argv)
    from contwrench_ros.estimation.estimator import estimate_wrench
    from contwrench_ros.core.robot import load_preset

    psi, tau = _lines(args.lines)
    robot = load_preset()
    core = []
    for _ in range(3):
        t0 = time.perf_counter()
        estimate_wrench(robot, psi, tau)
        core.append(time.perf_counter() - t0)
    with tempfile.TemporaryDirectory(prefix="bench_cli_estimate_") as tmp:
        src, dst = Path(tmp) / "in.jsonl", Path(tmp) / "out.jsonl"
        with open(src, "w") as fh:
            for p, t in zip(psi.tolist(), tau.tolist()):
                fh.write(json.dumps({"psi": p, "tau": t}) + "\n")
        cli = []
        for _ in range(max(args.rounds, 1)):
            t0 = time.perf_counter()
            done = subprocess.run([sys.executable, "-P", "-m", "contwrench_ros", "estimate", "--input", str(src),
                                   "--output", str(dst)], capture_output=True, text=True,
                                  env=dict(os.environ, CONTWRENCH_WORKERS=os.environ.get("CONTWRENCH_WORKERS", "1")))
            cli.append(time.perf_counter() - t0)
            if done.returncode != 0:
                print(done.stderr, file=sys.stderr)
                return 1
        with open(dst) as fh:
            answered = sum(1 for _ in fh)
    if answered != args.lines:
        print(f"estimate answered {answered} of {args.lines} lines", file=sys.stderr)
        return 1
    best_core, best_cli = min(core), min(cli)
    print(f"contwrench estimate throughput (Table II robot, {args.lines} lines, CONTWRENCH_WORKERS="
          f"{os.environ.get('CONTWRENCH_WORKERS', '1')})")
    print(f"  core estimate_wrench, one call: {best_core:6.2f} s -> {args.lines / best_core:10,.0f} samples/s")
    print(f"  contwrench estimate, file to file (start-up included): {best_cli:6.2f} s -> "
          f"{args.lines / best_cli:10,.0f} lines/s")
    print(f"  command / core time: {best_cli / best_core:.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
