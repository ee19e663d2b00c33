#!/usr/bin/env python3
"""The rod's answer at every 1 kHz sample (issue 25): the state continuation replayed without DDS.

Data: the ``sweep`` scenario (its own 10 s, looped to ``--seconds`` as
``load_cell_sim`` plays it) sampled at 1 kHz, made by the rod (Cosserat
model, 128 RK4 steps a segment, solved at ``--solve-rate`` Hz and
interpolated in between by the simulator, no load-cell noise).  For each
``--rod-rate`` the online path is replayed sample by sample: the worker
takes a sample every ``1 / rod_rate`` s when idle (and at once after a
sample served past half the trusted radius: the node's
:class:`~contwrench_ros.online.rod_offers.OfferSchedule`), estimates it with the
rod at the worker's steps and tolerance (``ONLINE_STEPS``, ``ONLINE_STEP_TOL``,
warm-started along its previous answers,
:class:`contwrench_ros.online.rod_worker.WarmChain`), and its answer reaches the
stream ``ceil(solve time / 1 ms) + 1`` samples later (the solve time
measured here, so a busy machine makes it later; ``--latency-ms`` fixes it
instead, for figures that do not depend on the machine's load); every sample in between
gets ``wrench_corrected`` from
:class:`~contwrench_ros.online.rod_continuation.StateContinuation`.  It is
judged against a full rod estimate of the same sample (the rod's default
64 steps, cold-started streams) at every ``--every``-th sample: a
consistency check of the continuation, not of the rod against the world.
The continuation in time of issue 14 is replayed beside it (``time``).

Prints per rod rate: force error [mN] median, p90, p99, max and the rod's
chi at the five worst samples; which continuation served; flags; the
worker's solve time (median, p99) and the answers it managed per second.

    python -P bench/bench_rod_continuation.py --seconds 15 --rod-rate 100 50 [--busy]
"""
from __future__ import annotations

import argparse
import functools
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from contwrench_ros.core.robot import load_preset
from contwrench_ros.estimation.estimator import estimate_wrench
from contwrench_ros.models.cosserat import MODEL, CosseratModel
from contwrench_ros.online.rod_continuation import TRUST_FORCE, StateContinuation, anchor_state, state_of
from contwrench_ros.online.rod_offers import OfferSchedule
from contwrench_ros.online.rod_worker import ONLINE_STEP_TOL, ONLINE_STEPS, WarmChain
from contwrench_ros.sim.scenarios import build_scenario

DATA_STEPS = 128


def rod_made_sweep(seconds: float, solve_rate: float, cache: Path | None):
    """(psi, tau, truth) at 1 kHz of the sweep (its own 10 s, as load_cell_sim plays it), looped to ``seconds``."""
    data = np.load(cache) if cache is not None and cache.is_file() else None
    if data is None:
        data = _make_sweep(solve_rate, cache)
    count = int(round(seconds * 1000))
    pick = np.arange(count) % data["psi"].shape[0]
    return data["psi"][pick], data["tau"][pick], data["truth"][pick]


def _make_sweep(solve_rate: float, cache: Path | None) -> dict:
    robot = load_preset().replace(model="cosserat")
    forward = MODEL.forward
    MODEL.forward = functools.partial(CosseratModel.forward, MODEL, steps=DATA_STEPS)  # the plant's steps
    try:
        s = build_scenario("sweep", robot, rate=1000.0, solve_rate=solve_rate)
    finally:
        MODEL.forward = forward
    data = {"psi": s.psi, "tau": s.tau, "truth": s.wrench}
    if cache is not None:
        np.savez(cache, **data)
    return data


def reference_chain(psi, tau, rows):
    """Full rod estimates (default steps) of ``rows``, each warm-started along the ones before.

    The rod's inverse has more than one solution in parts of the sweep (with
    twist, other wrenches give the same end-disk tilts): a cold estimate can
    land on another branch than a stream.  A chain follows the stream's branch,
    as the worker does; ``cold_differs`` counts the rows where a cold estimate
    of the first rows of each second disagrees by more than 10 mN.
    """
    robot = load_preset().replace(model="cosserat")
    W, chi, valid = np.zeros((rows.size, 6)), np.zeros(rows.size), np.zeros(rows.size, bool)
    chain = WarmChain()  # along the branch, as the worker
    for i, r in enumerate(rows):
        est = MODEL.estimate(robot, psi[r], tau[r], warm_start=chain.start(tau[r], psi[r]))
        chain.record(tau[r], psi[r], est if est.valid else None)
        W[i], chi[i], valid[i] = est.wrench, est.chi, est.valid
    probe = rows[::200]
    cold = MODEL.estimate(robot, psi[probe], tau[probe], stream=False, parallel=False)
    differs = int((np.linalg.norm((cold.wrench - W[::200])[:, :3], axis=1) > 1e-2).sum())
    return W, chi, valid, differs, probe.size


def replay(psi, tau, W_cc, rod_rate: float, latency_ms: float | None = None, trust_force: float = TRUST_FORCE):
    """wrench_corrected of every sample (state and time continuations), counts, solve times."""
    robot = load_preset().replace(model="cosserat")
    N = psi.shape[0]
    period = int(round(1000.0 / rod_rate))
    state = StateContinuation(trust_force=trust_force)
    timed = StateContinuation(max_gap_ns=2 * period)
    out_state, out_time = np.full((N, 6), np.nan), np.full((N, 6), np.nan)
    served, flagged, solve = {}, {}, []
    pending = []  # (sample at which the answer arrives, the answer)
    busy_until, chain = -1, WarmChain()
    offers = OfferSchedule(period)  # the node's offer rule, on the sample clock (ms)
    for k in range(N):
        while pending and pending[0][0] <= k:
            _, (j, W, G, chi) = pending.pop(0)
            x_j, G_x = anchor_state(psi[j], tau[j], G)
            flag = state.add(j, x_j, W, W_cc[j], G_x, chi)
            if flag:
                flagged[flag] = flagged.get(flag, 0) + 1
            timed.add(j, None, W, W_cc[j])
        if offers.due(k) and k > busy_until:
            started = time.perf_counter()
            est = MODEL.estimate(robot, psi[k], tau[k], steps=ONLINE_STEPS, step_tol=ONLINE_STEP_TOL,
                                 warm_start=chain.start(tau[k], psi[k]))
            took = time.perf_counter() - started
            solve.append(took)
            lag = math.ceil((took * 1000.0 if latency_ms is None else latency_ms) - 1e-9) + 1
            busy_until = k + lag - 1
            offers.taken(k)
            chain.record(tau[k], psi[k], est if est.valid else None)
            if est.valid:
                pending.append((k + lag, (k, est.wrench, est.wrench_sensitivity, float(est.chi))))
        x = state_of(psi[k], tau[k])
        for cont, out, count in ((state, out_state, True), (timed, out_time, False)):
            dW, how = cont.correct(k, x if count else None, W_cc[k])
            if dW is not None:
                out[k] = W_cc[k] + dW
            if count:
                served[how] = served.get(how, 0) + 1
                offers.served(cont.reach)
    served["offered early"] = offers.offered_early
    return out_state, out_time, served, flagged, np.array(solve)


def spread(f: np.ndarray) -> str:
    return (f"median {np.median(f):9.4f} p90 {np.percentile(f, 90):9.4f} p99 {np.percentile(f, 99):9.4f} "
            f"max {f.max():9.3f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--rod-rate", type=float, nargs="+", default=[100.0, 50.0])
    ap.add_argument("--solve-rate", type=float, default=100.0, help="the simulator's rod solves [Hz]")
    ap.add_argument("--every", type=int, default=5, help="full rod estimate of every this-th sample")
    ap.add_argument("--cache", type=Path, default=None, help="npz of the data (made once, then read)")
    ap.add_argument("--busy", action="store_true", help="keep one core busy with another process")
    ap.add_argument("--trust-force", type=float, default=TRUST_FORCE, help="rod_trust_force [N]")
    ap.add_argument("--latency-ms", type=float, default=None,
                    help="a fixed worker latency instead of the solve time measured here [ms]")
    args = ap.parse_args(argv)
    robot = load_preset()
    started = time.perf_counter()
    psi, tau, truth = rod_made_sweep(args.seconds, args.solve_rate, args.cache)
    print(f"data: sweep, {psi.shape[0]} samples at 1 kHz made by the rod at {DATA_STEPS} steps (solved at "
          f"{args.solve_rate:g} Hz, interpolated), no noise ({time.perf_counter() - started:.0f} s)")
    W_cc = estimate_wrench(robot, psi, tau).wrench
    rows = np.arange(0, psi.shape[0], args.every)
    started = time.perf_counter()
    ref_W, ref_chi, ref_valid, differs, probes = reference_chain(psi, tau, rows)
    print(f"reference: full rod estimates (64 steps, a warm chain) of {rows.size} samples (every {args.every}th), "
          f"{int((~ref_valid).sum())} not valid ({time.perf_counter() - started:.0f} s); a cold estimate is on "
          f"another branch at {differs} of {probes} probes; the chain vs the truth: force "
          f"{spread(np.linalg.norm((ref_W - truth[rows])[ref_valid][:, :3], axis=1) * 1e3)} mN")
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if args.busy else None
    try:
        for rate in args.rod_rate:
            out_state, out_time, served, flagged, solve = replay(psi, tau, W_cc, rate, args.latency_ms, args.trust_force)
            lat = "measured" if args.latency_ms is None else f"fixed {args.latency_ms:g} ms"
            print(f"rod_rate {rate:g} Hz{' (one core busy)' if busy else ''}, latency {lat}: worker solve median "
                  f"{np.median(solve) * 1e3:.2f} ms p99 {np.percentile(solve, 99) * 1e3:.2f} ms, "
                  f"{solve.size / args.seconds:.0f} answers/s; served {served}; flagged {flagged or 'none'}")
            for name, out in (("state", out_state), ("time", out_time), ("cc", W_cc)):
                have = ref_valid & np.isfinite(out[rows]).all(axis=1)
                f = np.linalg.norm((out[rows][have] - ref_W[have])[:, :3], axis=1) * 1e3
                worst = np.argsort(f)[-5:][::-1]
                chi = ref_chi[have][worst]
                print(f"  {name:5s} vs full rod force [mN] {spread(f)}  ({have.sum()} samples; worst at chi "
                      + ", ".join(f"{c:.1f}" for c in chi) + ")")
    finally:
        if busy is not None:
            busy.kill()
            busy.wait()
    return 0


if __name__ == "__main__":
    sys.exit(main())
