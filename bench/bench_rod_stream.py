#!/usr/bin/env python3
"""The rod beside the 1 kHz stream (issue 14), live: rate, latency, error, the 1 kHz stream kept.

Starts the installed ``load_cell_sim`` (``model`` cosserat by default: the
rod makes the data, solved at ``solve_rate`` and interpolated) and
``wrench_estimator`` (constant curvature, ``rod_rate``), and records here
``wrench`` (1 kHz), ``wrench_corrected``, ``wrench_rod``, ``wrench_truth``
and ``joint_forces``, every message with its arrival time. Prints:

* rates of each topic and the 1 kHz stream's loss (samples with no wrench);
* latency (arrival here minus the sample's stamp) of ``wrench``,
  ``wrench_corrected`` and ``wrench_rod``: median and p99;
* force and moment errors (median, p90, p99) against ``wrench_truth`` of
  the same stamp, for the CC wrench, the corrected stream and the rod's own;
* issue 25: ``wrench_corrected`` and ``wrench_rod`` against a full rod
  estimate of the same sample (the recorded psi and tau, estimated here
  afterwards at the rod's default steps, one warm chain along every 5th
  sample and every rod answer): median, p90, p99, max, and the
  rod's chi at the five worst samples; which continuation served
  (the estimator's last diagnostics: ``corrected_state`` / ``_extrapolated``
  / ``_time``, ``rod_flagged/*``, ``rod_behind``).

``--busy`` keeps one core busy with another process (``python -c 'while
True: pass'``) for the whole run: the slower machine of issue 25.

Which model made the data is printed first: with the rod as the data
(default), the rod and corrected figures are a consistency check of the
online path (the estimator's rod is the simulator's model), and the CC
figure is constant curvature's model error against this rod.

    ROS_DOMAIN_ID=63 python -P bench/bench_rod_stream.py --seconds 15 [--rod-rate 100] [--busy]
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

from contwrench_ros.core.processes import install_prefix

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_soak import cdr_stamp_ns, start_node, stop_node  # noqa: E402

TOPICS = ('joint_forces', 'configuration', 'wrench', 'wrench_corrected', 'wrench_rod', 'wrench_truth')


def record(seconds: float, warmup: float) -> dict[str, list[tuple[int, float, bytes]]]:
    """(stamp ns, arrival wall ns, raw) of every message on TOPICS after ``warmup`` s."""
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from contwrench_ros.nodes.polling import InputReader

    rclpy.init()
    node = rclpy.create_node('bench_rod_stream')
    reader = InputReader(node)
    qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.BEST_EFFORT)
    subs = {t: reader.subscribe(JointState if t in ('joint_forces', 'configuration') else WrenchStamped, t, qos,
                                raw=True) for t in TOPICS}
    subs['diagnostics'] = reader.subscribe(DiagnosticArray, 'diagnostics', QoSProfile(depth=50), raw=True)
    got: dict[str, list] = {t: [] for t in TOPICS + ('diagnostics',)}
    start = time.monotonic()
    try:
        while time.monotonic() - start < warmup + seconds:
            reader.wait(0.05)
            keep = time.monotonic() - start >= warmup
            for topic, sub in subs.items():
                for raw, received in InputReader.take_all_received(sub):
                    if keep:
                        got[topic].append((cdr_stamp_ns(raw) if topic != 'diagnostics' else 0, received, raw))
    finally:
        reader.destroy()
        node.destroy_node()
        rclpy.try_shutdown()
    return got


def wrenches(items) -> dict[int, np.ndarray]:
    from geometry_msgs.msg import WrenchStamped
    from rclpy.serialization import deserialize_message

    out = {}
    for stamp, _, raw in items:
        m = deserialize_message(raw, WrenchStamped).wrench
        out[stamp] = np.array([m.force.x, m.force.y, m.force.z, m.torque.x, m.torque.y, m.torque.z])
    return out


def joint_states(items) -> dict[int, np.ndarray]:
    """stamp -> effort (joint forces) or position (configuration) of JointState messages."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    out = {}
    for stamp, _, raw in items:
        m = deserialize_message(raw, JointState)
        out[stamp] = np.array(m.effort if len(m.effort) else m.position, float)
    return out


def estimator_diagnostics(items) -> dict[str, str]:
    """Key-values of the last wrench_estimator status on /diagnostics."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    for _, _, raw in reversed(items):
        for status in deserialize_message(raw, DiagnosticArray).status:
            if 'wrench_estimator' in status.name:
                return {kv.key: kv.value for kv in status.values}
    return {}


def spread(values: np.ndarray) -> str:
    return (f'median {np.median(values):9.4f} p90 {np.percentile(values, 90):9.4f} '
            f'p99 {np.percentile(values, 99):9.4f} max {values.max():9.3f}')


def against_full_rod(got: dict, every: int = 5) -> None:
    """wrench_corrected and wrench_rod against a full rod estimate of the same recorded sample.

    The full estimates (the rod's default steps) are one chain along every ``every``-th recorded sample
    in time order, each warm-started along the ones before (``bench_rod_continuation.reference_chain``,
    as the worker follows its branch): a batch estimate would start its helpers' shares cold, and a
    cold start can take the other branch where two exact solutions fit psi (issue 27).  The rod's own
    answers are compared at every recorded one.
    """
    from bench_rod_continuation import reference_chain

    tau_of, psi_of = joint_states(got['joint_forces']), joint_states(got['configuration'])
    outputs = {topic: wrenches(got[topic]) for topic in ('wrench_corrected', 'wrench_rod')}
    stamps = sorted(set(outputs['wrench_corrected']) & set(tau_of) & set(psi_of))
    if not stamps:
        print('against the full rod: no corrected sample with its joint forces and configuration recorded')
        return
    pick = set(stamps[::every]) | (set(outputs['wrench_rod']) & set(stamps))
    stamps = sorted(pick)
    started = time.perf_counter()
    psi, tau = np.array([psi_of[s] for s in stamps]), np.array([tau_of[s] for s in stamps])
    W, chi, valid, _, _ = reference_chain(psi, tau, np.arange(len(stamps)))
    print(f'full rod estimates of {len(stamps)} samples (default steps, one warm chain: every {every}th corrected '
          f'sample and every rod answer) in {time.perf_counter() - started:.1f} s, {int((~valid).sum())} not valid')
    row = {s: k for k, s in enumerate(stamps)}
    for topic, out in outputs.items():
        common = [s for s in out if s in row and valid[row[s]]]
        if not common:
            continue
        k = np.array([row[s] for s in common])
        d = np.array([out[s] for s in common]) - W[k]
        f = np.linalg.norm(d[:, :3], axis=1) * 1e3
        m = np.linalg.norm(d[:, 3:], axis=1) * 1e3
        worst = np.argsort(f)[-5:][::-1]
        print(f'vs full rod {topic:17s} force [mN] {spread(f)}  moment [mN m] median {np.median(m):.4f} '
              f'p99 {np.percentile(m, 99):.4f}, {len(common)} samples')
        print('   worst 5: force ' + ', '.join(f'{f[j]:.1f} mN at chi {chi[k[j]]:.1f}' for j in worst))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--seconds', type=float, default=20.0)
    ap.add_argument('--warmup', type=float, default=8.0, help='unrecorded start (worker start-up) [s]')
    ap.add_argument('--rate', type=float, default=1000.0, help='simulator rate [Hz]')
    ap.add_argument('--rod-rate', type=float, default=100.0)
    ap.add_argument('--data-model', default='cosserat', help="the simulator's model (what makes the data)")
    ap.add_argument('--scenario', default='sweep')
    ap.add_argument('--busy', action='store_true', help='keep one core busy with another process')
    ap.add_argument('--trust-force', type=float, default=None, help="the estimator's rod_trust_force [N]")
    args = ap.parse_args(argv)
    prefix = install_prefix()
    busy = subprocess.Popen([sys.executable, '-c', 'while True: pass']) if args.busy else None
    if busy is not None:
        print(f'one core kept busy by process {busy.pid}')
    print(f'data: load_cell_sim model {args.data_model}, scenario {args.scenario}, {args.rate:g} Hz, no noise; '
          f'estimator: constant_curvature at every sample + the rod at rod_rate {args.rod_rate:g} Hz')
    with tempfile.TemporaryDirectory(prefix='bench_rod_stream_') as tmp:
        logs = Path(tmp)
        sim = start_node(prefix, 'load_cell_sim', {'model': args.data_model, 'rate': args.rate,
                                                    'scenario': args.scenario}, logs)
        est = start_node(prefix, 'wrench_estimator', {'rod_rate': args.rod_rate, **(
            {} if args.trust_force is None else {'rod_trust_force': args.trust_force})}, logs)
        try:
            got = record(args.seconds, args.warmup)
        finally:
            codes = [stop_node(p, 10.0)[0] for p in (est, sim)]
            if busy is not None:
                busy.kill()
                busy.wait()
        log = (logs / 'wrench_estimator.log').read_text(errors='replace')
    errors = [line for line in log.splitlines() if 'ERROR' in line or 'Traceback' in line]
    print(f'exit codes on SIGINT: estimator {codes[0]}, simulator {codes[1]}; ERROR lines: {len(errors)}')
    for line in errors[:5]:
        print('  ', line)
    for topic in TOPICS:
        print(f'{topic:18s} {len(got[topic]) / args.seconds:8.1f} /s')
    samples = {s for s, _, _ in got['joint_forces']}
    answered = samples & {s for s, _, _ in got['wrench']}
    if samples:
        print(f'1 kHz stream: {len(samples)} samples, {len(samples) - len(answered)} without a wrench '
              f'({(len(samples) - len(answered)) / len(samples):.2%})')
    for topic in ('wrench', 'wrench_corrected', 'wrench_rod'):
        lat = np.array([(received - stamp) / 1e6 for stamp, received, _ in got[topic]])
        if lat.size:
            print(f'latency {topic:18s} median {np.median(lat):7.3f} ms  p99 {np.percentile(lat, 99):7.3f} ms')
    truth = wrenches(got['wrench_truth'])
    for topic in ('wrench', 'wrench_corrected', 'wrench_rod'):
        est_w = wrenches(got[topic])
        common = sorted(set(est_w) & set(truth))
        if not common:
            print(f'error {topic}: no stamps in common with wrench_truth')
            continue
        d = np.array([est_w[s] - truth[s] for s in common])
        f = np.linalg.norm(d[:, :3], axis=1) * 1e3
        m = np.linalg.norm(d[:, 3:], axis=1) * 1e3
        print(f'error {topic:18s} force [mN] {spread(f)}, moment median {np.median(m):7.4f} mN m, '
              f'{len(common)} samples')
    against_full_rod(got)
    diag = estimator_diagnostics(got['diagnostics'])
    keys = [k for k in diag if k.startswith(('corrected_', 'rod_flagged/', 'rod_failed/'))
            or k in ('rod_behind', 'rod_rate_hz', 'rod_solve_mean_us', 'rod_latency_mean_us', 'rod_offered',
                     'rod_offered_early', 'rod_trusted_radius_n', 'rod_continuation_error_max_mn')]
    print('estimator diagnostics: ' + ', '.join(f'{k} {diag[k]}' for k in keys))
    return 0


if __name__ == '__main__':
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    sys.exit(main())
