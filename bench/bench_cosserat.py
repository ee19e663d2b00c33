"""Speed of the Cosserat-rod model (issues 13/14), against the CC estimator in the same run.

Measures, for the 3-segment Table II robot (RK4, 64 steps per segment):

* one cold forward solve (target of issue 13: <= 50 ms);
* forward solves warm-started along a stream, one sample at a time (<= 5 ms/sample);
* the rod estimator warm-started along a stream, one sample at a time and as
  a batch (vectorized blocks; issue 14: >= 100 samples/s per process);

each printed beside the constant-curvature estimator of one sample
(``estimation.estimate_wrench``) timed in the same run, as a ratio.  The
machine is shared: compare ratios, not lone times.

    python bench/bench_cosserat.py [--stream 20] [--batch 64]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from contwrench_ros.estimation import estimate_wrench
from contwrench_ros.models.cosserat import MODEL
from contwrench_ros.robot import load_preset


def best(fn, rounds=3):
    times = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def stream(robot, count, rng):
    """A smooth stream: tau and the wrench drift slowly (1 kHz-like steps)."""
    t = np.arange(count)[:, None] * 1e-3
    tau0 = np.array([-1.0, 0.5, 0.5, 0.3, -0.6, 0.3, -0.2, -0.2, 0.4])
    tau = tau0 + 0.05 * np.sin(2 * np.pi * 1.0 * t + np.arange(9))
    W = np.array([0.3, -0.2, 0.5, 0.002, -0.001, 0.003]) * (1 + 0.1 * np.sin(2 * np.pi * 2.0 * t))
    return tau, W


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stream", type=int, default=20, help="samples of the one-at-a-time streams")
    ap.add_argument("--batch", type=int, default=64, help="samples of the batch estimate")
    args = ap.parse_args(argv)
    robot = load_preset()
    rng = np.random.default_rng(0)
    tau, W = stream(robot, max(args.stream, args.batch), rng)
    ref = MODEL.forward(robot, tau, W)
    psi = ref.psi
    assert ref.converged.all()

    cc_one = best(lambda: [estimate_wrench(robot, psi[i], tau[i]) for i in range(50)]) / 50
    print(f"baseline: CC estimate of one sample {1e6 * cc_one:.1f} us")

    cold = best(lambda: MODEL.forward(robot, tau[0], W[0]), rounds=2)
    print(f"cold forward solve (3 segments): {1e3 * cold:.1f} ms = {cold / cc_one:.0f} x CC sample "
          f"(target 50 ms)")

    def forward_stream():
        prev = MODEL.forward(robot, tau[0], W[0])
        for i in range(1, args.stream):
            prev = MODEL.forward(robot, tau[i], W[i], warm_start=prev)
            assert prev.converged
    fw = best(forward_stream, rounds=1) / args.stream
    print(f"warm forward along a stream: {1e3 * fw:.1f} ms/sample = {fw / cc_one:.0f} x CC sample (target 5 ms)")

    def estimate_stream():
        prev = MODEL.estimate(robot, psi[0], tau[0])
        for i in range(1, args.stream):
            prev = MODEL.estimate(robot, psi[i], tau[i], warm_start=prev)
            assert prev.valid
    es = best(estimate_stream, rounds=1) / args.stream
    print(f"rod estimate along a stream, one at a time: {1e3 * es:.1f} ms/sample = {1 / es:.0f} samples/s "
          f"= {es / cc_one:.0f} x CC sample")

    n = args.batch
    batch = best(lambda: MODEL.estimate(robot, psi[:n], tau[:n]), rounds=1)
    est = MODEL.estimate(robot, psi[:n], tau[:n])
    err = np.abs(est.wrench - W[:n]).max()
    print(f"rod estimate of a {n}-sample stream as a batch: {n / batch:.0f} samples/s = {batch / n / cc_one:.0f} x CC "
          f"sample (target >= 100 samples/s); max |W - truth| {err:.1e}")


if __name__ == "__main__":
    main()
