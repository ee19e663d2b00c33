"""Speed of the Cosserat-rod model (issues 13/14): compiled fast path, numpy path and the CC estimator.

Measures, for the 3-segment Table II robot (RK4, 64 steps per segment):

* a cold forward solve, mean over a few samples (target of issue 13: <= 50 ms);
* forward solves warm-started along a stream, one sample at a time (<= 5 ms/sample);
* the rod estimator warm-started along a stream, one sample at a time and as
  a batch (a stream cut into chunks solved side by side; issue 14: >= 100
  samples/s per process);
* one compiled shooting pass of 7 trajectories, the minimum of 300 (the
  figure that compares two versions of the kernel, run alternately);

each with the compiled fast path (numba) and the numpy path
(``CONTWRENCH_NO_JIT=1``), measured alternately in the same run, on the same
short workloads (the numpy path is slow) and, for the fast path, also on the
longer ones the targets refer to.  Every figure is also given as a ratio to
the constant-curvature estimate of one sample (``estimation.estimate_wrench``)
timed in the same run.  The machine is shared: compare ratios, not lone times.
``--compile`` also measures the first-call cost of the kernels in fresh
processes: compiling into an empty numba cache, then loading from it.

    python bench/bench_cosserat.py [--stream 40] [--batch 128] [--rounds 2] [--compile]
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from contwrench_ros.estimation.estimator import estimate_wrench
from contwrench_ros.models.cosserat import MODEL, ode
from contwrench_ros.core.robot import load_preset

TARGETS = {"cold": ("<= 50 ms", lambda t: t <= 0.050), "forward": ("<= 5 ms/sample", lambda t: t <= 0.005),
           "estimate1": ("", None), "batch": (">= 100 samples/s", lambda t: t <= 0.010)}
LABELS = {"cold": "cold forward solve", "forward": "warm forward along a stream",
          "estimate1": "estimate along a stream, one call per sample",
          "batch": "estimate of a stream, one call (batch)"}


def stream(count):
    """A smooth stream: tau and the wrench drift slowly (1 kHz-like steps)."""
    t = np.arange(count)[:, None] * 1e-3
    tau0 = np.array([-1.0, 0.5, 0.5, 0.3, -0.6, 0.3, -0.2, -0.2, 0.4])
    tau = tau0 + 0.05 * np.sin(2 * np.pi * 1.0 * t + np.arange(9))
    W = np.array([0.3, -0.2, 0.5, 0.002, -0.001, 0.003]) * (1 + 0.1 * np.sin(2 * np.pi * 2.0 * t))
    return tau, W


def timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


class Workload:
    def __init__(self, robot, tau, W, psi):
        self.robot, self.tau, self.W, self.psi = robot, tau, W, psi

    def cold(self, count):
        return sum(timed(lambda: MODEL.forward(self.robot, self.tau[i], self.W[i])) for i in range(count)) / count

    def forward(self, count):
        r, tau, W = self.robot, self.tau, self.W
        prev = MODEL.forward(r, tau[0], W[0])

        def run():
            nonlocal prev
            for i in range(1, count + 1):
                prev = MODEL.forward(r, tau[i], W[i], warm_start=prev)
                assert prev.converged, prev.reason
        return timed(run) / count

    def estimate1(self, count):
        r, tau, psi = self.robot, self.tau, self.psi
        prev = MODEL.estimate(r, psi[0], tau[0])

        def run():
            nonlocal prev
            for i in range(1, count + 1):
                prev = MODEL.estimate(r, psi[i], tau[i], warm_start=prev)
                assert prev.valid, prev.reason
        return timed(run) / count

    def batch(self, count):
        est = None

        def run():
            nonlocal est
            est = MODEL.estimate(self.robot, self.psi[:count], self.tau[:count])
        t = timed(run) / count
        self.batch_error = float(np.abs(est.wrench - self.W[:count]).max())
        assert est.valid.all()
        return t


def one_pass(robot, tau, W, repeats: int = 300) -> float:
    """One compiled shooting pass of 7 trajectories (a Jacobian pass's size) [s], the minimum of ``repeats``.

    The minimum is the figure least moved by other load on the machine; it is
    what compares two versions of the kernel (e.g. before and after a change,
    run alternately).
    """
    from contwrench_ros.models.cosserat.section import rod_sections
    from contwrench_ros.models.cosserat.shooting import straight_guess
    sec = rod_sections(robot)
    T, Ws = np.repeat(tau[:1], 7, axis=0), np.repeat(W[:1], 7, axis=0)
    base = straight_guess(sec, T, Ws)
    ode.shoot(sec, T, base, ode.DEFAULT_STEPS)
    return min(timed(lambda: ode.shoot(sec, T, base, ode.DEFAULT_STEPS)) for _ in range(repeats))


def cc_sample(robot, psi, tau) -> float:
    """The CC estimate of one sample [s] (best of 3 runs over the stream)."""
    one_by_one = lambda: [estimate_wrench(robot, psi[i], tau[i]) for i in range(len(psi))]  # noqa: E731
    return min(timed(one_by_one) for _ in range(3)) / len(psi)


def compile_times() -> tuple[float, float]:
    """First forward solve in a fresh process: with an empty numba cache, then with the filled one [s]."""
    code = ("import time; t0 = time.perf_counter()\n"
            "from contwrench_ros.models.cosserat import MODEL, ode\n"
            "from contwrench_ros.core.robot import load_preset\n"
            "r = load_preset(); t1 = time.perf_counter()\n"
            "MODEL.forward(r, [-1.0, 0.5, 0.5, 0.3, -0.6, 0.3, -0.2, -0.2, 0.4])\n"
            "assert ode.jit_enabled()\n"
            "print(time.perf_counter() - t1)\n")
    out = []
    with tempfile.TemporaryDirectory(prefix="contwrench-numba-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        env.pop(ode.NO_JIT_ENV, None)
        for _ in range(2):
            res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
            out.append(float(res.stdout.strip().splitlines()[-1]))
    return out[0], out[1]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stream", type=int, default=40, help="samples of the fast path's one-at-a-time streams")
    ap.add_argument("--batch", type=int, default=128, help="samples of the fast path's batch estimate")
    ap.add_argument("--short", type=int, default=4, help="samples of the streams timed with both paths")
    ap.add_argument("--short-batch", type=int, default=16, help="samples of the batch timed with both paths")
    ap.add_argument("--rounds", type=int, default=2, help="alternating rounds (fast, numpy, ...); best kept")
    ap.add_argument("--compile", action="store_true", help="also time the first call in fresh processes")
    args = ap.parse_args(argv)
    if not ode.jit_enabled():
        sys.exit("the fast path is not available (numba missing or CONTWRENCH_NO_JIT set): nothing to compare")
    robot = load_preset()
    count = max(args.stream, args.batch, args.short, args.short_batch, 50) + 2
    tau, W = stream(count)
    ref = MODEL.forward(robot, tau, W, stream=True)
    assert ref.converged.all()
    work = Workload(robot, tau, W, ref.psi)
    MODEL.estimate(robot, ref.psi[:2], tau[:2])  # warm-up (the kernels are loaded)

    short = {"cold": 2, "forward": args.short, "estimate1": args.short, "batch": args.short_batch}
    long = {"cold": 5, "forward": args.stream, "estimate1": args.stream, "batch": args.batch}
    best = {}
    cc = [cc_sample(robot, ref.psi, tau)]
    for _ in range(args.rounds):
        for path in ("fast", "numpy"):
            if path == "numpy":
                os.environ[ode.NO_JIT_ENV] = "1"
            try:
                for key in short:
                    t = getattr(work, key)(short[key])
                    best[(path, key)] = min(t, best.get((path, key), np.inf))
                    if path == "fast":
                        t = getattr(work, key)(long[key])
                        best[("long", key)] = min(t, best.get(("long", key), np.inf))
            finally:
                os.environ.pop(ode.NO_JIT_ENV, None)
        cc.append(cc_sample(robot, ref.psi, tau))
    cc_one = min(cc)

    print(f"3-segment Table II robot, RK4 64 steps/segment; baseline: CC estimate of one sample "
          f"{1e6 * cc_one:.1f} us (best of {len(cc)} in this run); best of {args.rounds} alternating rounds")
    print(f"{'measure':46s} {'fast, long':>22s} {'fast, short':>12s} {'numpy, short':>13s} {'numpy/fast':>10s} "
          f"{'target':>17s}")
    for key, label in LABELS.items():
        lt, ft, nt = best[("long", key)], best[("fast", key)], best[("numpy", key)]
        unit = "ms" if key == "cold" else "ms/sample"
        target, test = TARGETS[key]
        met = "" if test is None else ("  met" if test(lt) else "  NOT met")
        rate = f" {1 / lt:5.0f}/s" if key in ("batch", "estimate1") else ""
        print(f"{label:46s} {1e3 * lt:7.2f} {unit:9s}{rate:8s}".ljust(70) +
              f"{1e3 * ft:10.2f} {1e3 * nt:13.1f} {nt / ft:10.0f} {target:>17s}{met}")
        print(f"{'':46s} = {lt / cc_one:6.0f} x CC sample (long), {ft / cc_one:.0f} x (short), "
              f"numpy {nt / cc_one:.0f} x")
    print(f"  (long workloads: {long}; short: {short}; batch max |W - truth| {work.batch_error:.1e})")
    print(f"one compiled shooting pass, 7 trajectories: {1e3 * one_pass(robot, tau, W):.3f} ms (min of 300)")
    if args.compile:
        first, cached = compile_times()
        print(f"first forward solve in a fresh process: {first:.1f} s with an empty numba cache (compile), "
              f"{cached:.2f} s with the cache filled")


if __name__ == "__main__":
    main()
