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
* force and moment error medians against ``wrench_truth`` of the same
  stamp, for the CC wrench, the corrected stream and the rod's own.

Which model made the data is printed first: with the rod as the data
(default), the rod and corrected figures are a consistency check of the
online path (the estimator's rod is the simulator's model), and the CC
figure is constant curvature's model error against this rod.

    ROS_DOMAIN_ID=63 python -P bench/bench_rod_stream.py --seconds 20 [--rod-rate 100]
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from contwrench_ros.core.processes import install_prefix

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_soak import cdr_stamp_ns, start_node, stop_node  # noqa: E402

TOPICS = ('joint_forces', 'wrench', 'wrench_corrected', 'wrench_rod', 'wrench_truth')


def record(seconds: float, warmup: float) -> dict[str, list[tuple[int, float, bytes]]]:
    """(stamp ns, arrival wall ns, raw) of every message on TOPICS after ``warmup`` s."""
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from contwrench_ros.nodes.polling import InputReader

    rclpy.init()
    node = rclpy.create_node('bench_rod_stream')
    reader = InputReader(node)
    qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.BEST_EFFORT)
    subs = {t: reader.subscribe(JointState if t == 'joint_forces' else WrenchStamped, t, qos, raw=True)
            for t in TOPICS}
    got: dict[str, list] = {t: [] for t in TOPICS}
    start = time.monotonic()
    try:
        while time.monotonic() - start < warmup + seconds:
            reader.wait(0.05)
            keep = time.monotonic() - start >= warmup
            for topic, sub in subs.items():
                for raw, received in InputReader.take_all_received(sub):
                    if keep:
                        got[topic].append((cdr_stamp_ns(raw), received, raw))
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--seconds', type=float, default=20.0)
    ap.add_argument('--warmup', type=float, default=8.0, help='unrecorded start (worker start-up) [s]')
    ap.add_argument('--rate', type=float, default=1000.0, help='simulator rate [Hz]')
    ap.add_argument('--rod-rate', type=float, default=100.0)
    ap.add_argument('--data-model', default='cosserat', help="the simulator's model (what makes the data)")
    ap.add_argument('--scenario', default='sweep')
    args = ap.parse_args(argv)
    prefix = install_prefix()
    print(f'data: load_cell_sim model {args.data_model}, scenario {args.scenario}, {args.rate:g} Hz, no noise; '
          f'estimator: constant_curvature at every sample + the rod at rod_rate {args.rod_rate:g} Hz')
    with tempfile.TemporaryDirectory(prefix='bench_rod_stream_') as tmp:
        logs = Path(tmp)
        sim = start_node(prefix, 'load_cell_sim', {'model': args.data_model, 'rate': args.rate,
                                                    'scenario': args.scenario}, logs)
        est = start_node(prefix, 'wrench_estimator', {'rod_rate': args.rod_rate}, logs)
        try:
            got = record(args.seconds, args.warmup)
        finally:
            codes = [stop_node(p, 10.0)[0] for p in (est, sim)]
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
        print(f'error {topic:18s} force median {np.median(f):8.3f} mN (p90 {np.percentile(f, 90):8.3f}), '
              f'moment median {np.median(m):7.4f} mN m, {len(common)} samples')
    return 0


if __name__ == '__main__':
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    sys.exit(main())
