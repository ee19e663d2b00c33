#!/usr/bin/env python3
"""What numpy and CPython cost on this machine: the floor under bench_core's targets.

``bench/bench_core.py`` measures the package against issue 2's targets
(single sample <= 50 us and >= 10x the literal baseline, batch >= 1e6
samples/s).  This bench measures, in one run, the primitive costs that bound
any plain numpy/scipy implementation of the method, and the package's own
parts, so that a reader can see how far each target is from the floor:

* one sample: the cost of a numpy call on a tiny array, a LAPACK ``dgesv``
  call through scipy, turning 96 Python floats into an array, one Python
  float multiply-add; then the package's system (15) on floats
  (``models.constant_curvature._one_sample.system_one``) and the whole estimate;
* a batch: ns per element of an elementwise multiply and of ``np.sin`` on
  8192-sample blocks, ns per matrix of ``np.linalg.inv`` on an (8192, 6, 6)
  stack; then the package's batch estimate on one thread;
* the two cores: the package's batch estimate (one process each, no
  helpers) run in two processes at once, the best any split of a batch can
  do (no data moves), against one process alone over the same 4 s, and the
  ratio; ``bench_core.py`` measures the real split through helper processes.

Prints the figures; exit code 0 always (it reports, it does not judge).

Run: ``python bench/bench_floor.py [--samples N]``.
"""
from __future__ import annotations

import argparse
import math
import statistics
import subprocess
import sys
import time
import timeit
from pathlib import Path

import numpy as np
from scipy.linalg.lapack import dgesv

sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench_core, also under python -P
from bench_core import best_batch_time, random_poses  # noqa: E402

from contwrench_ros.estimation.estimator import estimate_wrench  # noqa: E402
from contwrench_ros.core.robot import load_preset  # noqa: E402
from contwrench_ros.models.constant_curvature._one_sample import system_one  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def per_call(stmt: str, namespace: dict, number: int) -> float:
    """Best of five timings of ``stmt``, seconds per execution."""
    return min(timeit.repeat(stmt, globals=namespace, number=number, repeat=5)) / number


def batch_rate(samples: int, seconds: float = 0.0) -> float:
    """Samples/s of batch estimates of the Table II robot in this process alone (best of 3, or of ``seconds``)."""
    robot = load_preset()
    rng = np.random.default_rng(7)
    psi = random_poses(robot, samples, rng)
    tau = rng.normal(scale=0.5, size=(samples, robot.n_joints))
    return samples / best_batch_time(robot, psi, tau, 3, processes=1, seconds=seconds)


def two_processes(samples: int) -> list[float]:
    """Each process's one-thread batch rate with two processes running at once."""
    code = ("import sys; sys.path.insert(0, 'bench'); import bench_floor; "
            f"print(bench_floor.batch_rate({samples}, seconds=4.0))")
    procs = [subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE, text=True)
             for _ in range(2)]
    return [float(p.communicate()[0].split()[-1]) for p in procs]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--samples", type=int, default=100_000, help="batch size N")
    args = parser.parse_args(argv)

    robot = load_preset()
    rng = np.random.default_rng(2010)
    psi = random_poses(robot, 50, rng)
    tau = rng.normal(scale=0.5, size=(50, robot.n_joints))
    ns = {"np": np, "dgesv": dgesv, "math": math, "x3": np.ones(3), "y3": np.ones(3),
          "A": np.eye(6) * 2.0, "B": np.ones((7, 6)).T, "floats": [1.5] * 96, "a": 1.1, "b": 2.2, "c": 0.5,
          "v": np.linspace(0.1, 1.0, 8192), "w": np.linspace(1.0, 2.0, 8192),
          "stack": np.eye(6) * 2.0 + rng.normal(scale=0.1, size=(8192, 6, 6))}
    call = per_call("x3 * y3", ns, 200_000)
    lapack = per_call("dgesv(A, B)", ns, 50_000)
    to_array = per_call("np.array(floats)", ns, 50_000)
    fma = per_call("a * b + c", ns, 1_000_000)
    mul = per_call("v * w", ns, 2_000) / 8192
    sin = per_call("np.sin(v)", ns, 500) / 8192
    inv = per_call("np.linalg.inv(stack)", ns, 20) / 8192

    lists = [(p.tolist(), t.tolist()) for p, t in zip(psi, tau)]
    system = statistics.median(
        per_call("system_one(robot, p, t)", {"system_one": system_one, "robot": robot, "p": p, "t": t}, 2_000)
        for p, t in lists)
    whole = statistics.median(
        per_call("estimate_wrench(robot, p, t)", {"estimate_wrench": estimate_wrench, "robot": robot,
                                                  "p": p, "t": t}, 1_000)
        for p, t in zip(psi, tau))
    one = batch_rate(args.samples, seconds=4.0)
    both = two_processes(args.samples)

    print("numpy / CPython floor on this machine (the targets: bench/bench_core.py)")
    print("  one sample:")
    print(f"    numpy call on a 3-vector      {call * 1e6:6.2f} us")
    print(f"    scipy dgesv, 6x6, 7 RHS       {lapack * 1e6:6.2f} us")
    print(f"    np.array of 96 floats         {to_array * 1e6:6.2f} us")
    print(f"    Python float a * b + c        {fma * 1e9:6.1f} ns")
    print(f"    package system (15) on floats {system * 1e6:6.2f} us  (system_one)")
    print(f"    package whole estimate        {whole * 1e6:6.2f} us  (estimate_wrench, wrench + chi)")
    print("  batch, 8192-sample blocks:")
    print(f"    elementwise multiply          {mul * 1e9:6.3f} ns/sample")
    print(f"    np.sin                        {sin * 1e9:6.3f} ns/sample")
    print(f"    np.linalg.inv of 6x6          {inv * 1e9:6.1f} ns/sample")
    print(f"    package batch, one thread     {one:,.0f} samples/s ({1e9 / one:.0f} ns/sample)")
    print(f"  two cores: two processes at once {both[0]:,.0f} + {both[1]:,.0f} = {sum(both):,.0f} samples/s "
          f"({sum(both) / one:.2f}x one process alone)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
