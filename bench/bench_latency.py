#!/usr/bin/env python3
"""End-to-end latency of wrench_estimator against a bare rclpy relay, same run.

A publisher process (a script this bench writes) sends sensor_msgs/JointState
on ``joint_forces`` at ``--rate`` Hz (1 kHz default) for ``--seconds`` (30 s
default), stamped with the publish time, to two processes in turn:

1. a relay (a small rclpy script this bench writes and starts: subscribe
   JointState, copy it, publish it), the baseline;
2. the installed ``wrench_estimator`` with ``configuration_source:
   joint_positions`` (q in ``position``, tau in ``effort``; one topic).

Latency = arrival time at this process minus the sample's stamp (same host
clock). Prints sent / received / dropped, median, p99 and max latency of
both, the ratio of the medians, and the estimator's VmRSS at start and end.
Targets (issue 3, up to 2 kHz): no drops, median <= 1.5x relay, p99 <= 2 ms,
RSS <= 200 MB.  Above 2 kHz (issue 19, overload): median <= 5 ms and p99 <= 20 ms
for what is published, at least a quarter of the samples answered; the
estimator's own counts (received, published, skipped by reason, rejected),
read from its last ``diagnostics`` of each block, show that the rest is
counted.  ``CONTWRENCH_INSTALL_PREFIX`` selects another installed estimator
(e.g. an older checkout's, for before/after in the same session).

Warm-up: each block publishes ``--warmup`` seconds (default 5) before it
records.  About 3 s after the publisher's participant joins the graph, Fast
DDS on this machine holds delivery for 100-350 ms once (every waiting sample
then arrives in one burst), in roughly a third of the blocks, with the bare
relay as with the estimator, over shared memory and UDP alike; with the old
2 s warm-up that burst fell into the recorded window and alone decided the
99th percentile.  A warm-up past it measures the steady state.

Run after ``make build`` with install/setup.bash sourced, e.g.::

    ROS_DOMAIN_ID=32 python bench/bench_latency.py --seconds 30
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
from pathlib import Path

import numpy as np

from contwrench_ros.nodes.polling import InputReader, sensor_data_qos
from contwrench_ros.core.processes import stop_process_group

REPO = Path(__file__).resolve().parents[1]

RELAY_SOURCE = textwrap.dedent('''
    """Bare relay: joint_forces -> relay_out, same message (bench baseline)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState


    def main():
        rclpy.init()
        node = rclpy.create_node('latency_relay')
        pub = node.create_publisher(JointState, 'relay_out', qos_profile_sensor_data)

        def on_message(msg):
            out = JointState()
            out.header = msg.header
            out.name = msg.name
            out.position = msg.position
            out.effort = msg.effort
            pub.publish(out)

        node.create_subscription(JointState, 'joint_forces', on_message,
                                 qos_profile_sensor_data)
        try:
            rclpy.spin(node)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            node.destroy_node()
            rclpy.try_shutdown()


    main()
''')


PUBLISHER_SOURCE = textwrap.dedent('''
    """Publishes JointState on joint_forces at a fixed rate, stamped with the publish time.

    argv: rate seconds warmup out.npy ; tau and q as comma lists in env BENCH_TAU, BENCH_Q.
    Waits for a subscriber, publishes ``warmup`` s unrecorded, then ``seconds`` s
    recorded; the recorded stamps go to out.npy.
    """
    import os
    import sys
    import time

    import numpy as np
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState

    rate, seconds, warmup = (float(v) for v in sys.argv[1:4])
    rclpy.init()
    node = rclpy.create_node('latency_publisher')
    pub = node.create_publisher(JointState, 'joint_forces', qos_profile_sensor_data)
    msg = JointState(name=os.environ['BENCH_NAMES'].split(','),
                     effort=[float(v) for v in os.environ['BENCH_TAU'].split(',')],
                     position=[float(v) for v in os.environ['BENCH_Q'].split(',')])
    deadline = time.monotonic() + 30.0
    while not pub.get_subscription_count() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)
    stamps = []
    period_ns = int(1e9 / rate)
    start = time.monotonic_ns()
    t_next = start
    record_from = start + int(warmup * 1e9)
    end = record_from + int(seconds * 1e9)
    while t_next < end:
        delay = (t_next - time.monotonic_ns()) / 1e9
        if delay > 0:
            time.sleep(delay)
        stamp = time.time_ns()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        pub.publish(msg)
        if t_next >= record_from:
            stamps.append(stamp)
        t_next += period_ns
    np.save(sys.argv[4], np.array(stamps, dtype=np.int64))
    time.sleep(0.5)
    node.destroy_node()
    rclpy.try_shutdown()
''')


def estimator_command() -> list[str]:
    prefix = Path(os.environ.get('CONTWRENCH_INSTALL_PREFIX', REPO / 'install' / 'contwrench_ros'))
    exe = prefix / 'lib' / 'contwrench_ros' / 'wrench_estimator'
    if exe.is_file():
        return [str(exe)]
    return [sys.executable, '-m', 'contwrench_ros.nodes.wrench_estimator']


def rss_mb(pid: int) -> float:
    """VmRSS of ``pid`` and its children [MB] (the venv may re-execute Python)."""
    total = 0.0
    pids = [pid]
    try:
        for task in Path(f'/proc/{pid}/task').iterdir():
            children = (task / 'children').read_text().split()
            pids += [int(c) for c in children]
    except OSError:
        pass
    for p in pids:
        try:
            for line in Path(f'/proc/{p}/status').read_text().splitlines():
                if line.startswith('VmRSS:'):
                    total += int(line.split()[1]) / 1024.0
        except OSError:
            pass
    return total


def stop(proc: subprocess.Popen) -> None:
    stop_process_group(proc)


def measure(command: list[str], out_topic: str, out_type, seconds: float, rate: float,
            warmup: float, label: str, workdir: Path) -> dict:
    """Start ``command``, drive it from a publisher process, time its ``out_topic``."""
    import rclpy

    from contwrench_ros.models.constant_curvature.kinematics import joint_values
    from contwrench_ros.core.robot import load_preset
    from contwrench_ros.models.constant_curvature.statics import joint_forces_for_wrench

    robot = load_preset('xu_simaan_2010')
    psi = np.array([np.pi / 2 - 0.5, 0.3, np.pi / 2 - 0.4, 1.0, np.pi / 2 - 0.6, 2.0])
    tau = joint_forces_for_wrench(robot, psi, np.array([0.3, -0.2, 0.5, 0.002, 0.001, -0.003]))
    q = joint_values(robot, psi)
    env = dict(os.environ, BENCH_NAMES=','.join(robot.joint_names),
               BENCH_TAU=','.join(repr(float(v)) for v in tau),
               BENCH_Q=','.join(repr(float(v)) for v in q))
    stamps_file = workdir / f'{label}_sent.npy'
    publisher_script = workdir / 'publisher.py'
    publisher_script.write_text(PUBLISHER_SOURCE)

    log = open(workdir / f'{label}.log', 'wb')
    proc = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, start_new_session=True)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node(f'bench_latency_{label}', context=context)
    arrivals: dict[int, int] = {}
    # The bench's own receiver must not be the bottleneck: a deep best-effort reader,
    # read by a thread that blocks in a wait set and takes everything queued.
    reader = InputReader(node)
    sub = reader.subscribe(out_type, out_topic, sensor_data_qos(5000))
    from diagnostic_msgs.msg import DiagnosticArray
    diagnostics_sub = reader.subscribe(DiagnosticArray, 'diagnostics', sensor_data_qos(10))
    last_diagnostics: list = []
    done = threading.Event()

    def receive() -> None:
        while not done.is_set():
            last_diagnostics.extend(InputReader.take_all(diagnostics_sub))
            messages = InputReader.take_all(sub)
            if not messages:
                reader.wait(0.05)
                continue
            now = time.time_ns()
            for msg in messages:
                stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                arrivals.setdefault(stamp, now)

    spinner = threading.Thread(target=receive, daemon=True)
    result = {'label': label}
    publisher = None
    try:
        deadline = time.monotonic() + 30.0
        while not node.count_publishers(out_topic):
            time.sleep(0.05)
            if time.monotonic() > deadline or proc.poll() is not None:
                raise RuntimeError(f'{label} did not start: '
                                   f'{(workdir / (label + ".log")).read_text()[-2000:]}')
        spinner.start()
        publisher = subprocess.Popen(
            [sys.executable, str(publisher_script), str(rate), str(seconds), str(warmup),
             str(stamps_file)], env=env, start_new_session=True)
        time.sleep(1.0 + warmup)
        result['rss_start_mb'] = rss_mb(proc.pid)
        publisher.wait(timeout=seconds + 60.0)
        time.sleep(0.5)   # late arrivals
        result['rss_end_mb'] = rss_mb(proc.pid)
        sent = np.load(stamps_file)
        latencies = np.array([(arrivals[s] - s) / 1e6 for s in sent.tolist() if s in arrivals])
        result.update(sent=int(sent.size), latencies=latencies)
        time.sleep(1.2)  # one more diagnostics message: the node's own counts
        result['counts'] = diagnostics_counts(last_diagnostics)
        result['state'] = diagnostics_values(last_diagnostics, STATE_KEYS)
    finally:
        if publisher is not None:
            stop(publisher)
        stop(proc)
        done.set()
        if spinner.is_alive():
            spinner.join(timeout=2.0)
        reader.destroy()
        node.destroy_node()
        context.try_shutdown()
        log.close()
    return result


COUNT_KEYS = ('joint_forces_received', 'published', 'skipped_total', 'skipped/backlog', 'skipped/behind',
              'skipped/expired', 'rejected_total')


# how the node works, from the last diagnostics of each block (not summed)
STATE_KEYS = ('sample_cost_us', 'batched_sample_cost_us', 'output_age_mean_us', 'overloads', 'batched_estimates',
              'largest_batch')


def diagnostics_values(messages: list, keys: tuple[str, ...]) -> dict[str, str]:
    """``keys`` of the estimator's diagnostics (as sent), each from the last message that has a value for it
    (the per-period means are 'none' in the last message, sent after the publisher stopped)."""
    found: dict[str, str] = {}
    for msg in reversed(messages):
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if 'joint_forces_received' in values:
                found.update({k: values[k] for k in keys
                              if k not in found and values.get(k, 'none') != 'none'})
    return {k: found[k] for k in keys if k in found}


def diagnostics_counts(messages: list) -> dict[str, int]:
    """The estimator's cumulative counts (COUNT_KEYS) from its last diagnostics message."""
    return {k: int(v) for k, v in diagnostics_values(messages, COUNT_KEYS).items()}


def summarize(label: str, runs: list[dict]) -> dict:
    """Pool the blocks of one process: counts, latency percentiles, RSS first/last."""
    latencies = np.concatenate([r['latencies'] for r in runs])
    sent = sum(r['sent'] for r in runs)
    result = {'label': label, 'sent': sent, 'received': int(latencies.size),
              'dropped': sent - int(latencies.size),
              'rss_start_mb': runs[0]['rss_start_mb'], 'rss_end_mb': runs[-1]['rss_end_mb'],
              'block_medians_ms': [float(np.median(r['latencies'])) if r['latencies'].size
                                   else float('nan') for r in runs]}
    counts: dict[str, int] = {}
    for r in runs:
        for key, value in r.get('counts', {}).items():
            counts[key] = counts.get(key, 0) + value
    result['counts'] = counts
    result['runs'] = runs
    if latencies.size:
        result.update(median_ms=float(np.median(latencies)),
                      p99_ms=float(np.percentile(latencies, 99)),
                      max_ms=float(latencies.max()))
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=30.0, help='measured time per process')
    parser.add_argument('--rate', type=float, default=1000.0, help='joint-force rate [Hz]')
    parser.add_argument('--max-output-age', type=float, default=None,
                        help="the estimator's max_output_age [s] (default: the node's)")
    parser.add_argument('--no-markers', dest='markers', action='store_false',
                        help='run the estimator with publish_markers false (robot_markers '
                             'cost about 2.5 ms of CPU each, 30 a second)')
    parser.add_argument('--warmup', type=float, default=5.0,
                        help='unmeasured start [s]; longer than the DDS transient about 3 s after the '
                             'publisher joins (see the module docstring)')
    parser.add_argument('--rounds', type=int, default=3,
                        help='alternate relay and estimator in this many blocks')
    args = parser.parse_args(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if not os.environ.get('ROS_DOMAIN_ID'):
        os.environ['ROS_DOMAIN_ID'] = str(1 + os.getpid() % 100)

    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState

    rounds = max(1, args.rounds)
    block = args.seconds / rounds
    runs: dict[str, list[dict]] = {'relay': [], 'estimator': []}
    with tempfile.TemporaryDirectory(prefix='bench_latency_') as tmp:
        workdir = Path(tmp)
        relay = workdir / 'relay.py'
        relay.write_text(RELAY_SOURCE)
        # Alternate the two in blocks so that load from elsewhere on the
        # machine affects both alike.
        for _ in range(rounds):
            runs['relay'].append(measure(
                [sys.executable, str(relay)], 'relay_out', JointState,
                block, args.rate, args.warmup, 'relay', workdir))
            runs['estimator'].append(measure(estimator_command() + [
                '--ros-args', '-p', 'configuration_source:=joint_positions',
                '-p', 'max_wrench_force:=1000.0', '-p', 'max_wrench_torque:=100.0',
                *([] if args.max_output_age is None else ['-p', f'max_output_age:={args.max_output_age!r}']),
                *([] if args.markers else ['-p', 'publish_markers:=false'])],
                'wrench', WrenchStamped, block, args.rate, args.warmup, 'estimator', workdir))
    base, est = (summarize(label, runs[label]) for label in ('relay', 'estimator'))
    print(f'bench_latency: {args.rate:g} Hz joint forces, {args.seconds:g} s per process '
          f'in {rounds} alternating blocks, '
          f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}')
    print(f'{"":10s} {"sent":>7s} {"received":>9s} {"dropped":>8s} {"median_ms":>10s} '
          f'{"p99_ms":>8s} {"max_ms":>8s}')
    for r in (base, est):
        print(f'{r["label"]:10s} {r["sent"]:7d} {r["received"]:9d} {r["dropped"]:8d} '
              f'{r.get("median_ms", float("nan")):10.3f} {r.get("p99_ms", float("nan")):8.3f} '
              f'{r.get("max_ms", float("nan")):8.3f}')
    for r in (base, est):
        print(f'{r["label"]} block medians [ms]: '
              + ', '.join(f'{m:.3f}' for m in r['block_medians_ms']))
    ratio = est.get('median_ms', float('nan')) / base.get('median_ms', float('nan'))
    print(f'ratio median estimator/relay: {ratio:.2f} (target <= 1.5)')
    print(f'estimator VmRSS: start (after warm-up) {est["rss_start_mb"]:.1f} MB, end {est["rss_end_mb"]:.1f} MB '
          '(target <= 200 MB)')
    counts = est['counts']
    if counts:
        unaccounted = (counts.get('joint_forces_received', 0) - counts.get('published', 0)
                       - counts.get('skipped_total', 0) - counts.get('rejected_total', 0))
        print('estimator diagnostics (whole blocks, warm-up included): '
              + ', '.join(f'{k} {v}' for k, v in counts.items())
              + f'; received but neither published nor counted: {unaccounted}')
    for k, run in enumerate(est.get('runs', [])):
        if run.get('state'):
            print(f'estimator block {k + 1}: ' + ', '.join(f'{key} {v}' for key, v in run['state'].items()))
    answered = est['received'] / est['sent'] if est['sent'] else 0.0
    print(f'answered: {answered:.1%} of the recorded samples')
    if args.rate <= 2000.0:
        targets = {
            'no dropped samples': est['dropped'] == 0,
            'median <= 1.5x relay': ratio <= 1.5,
            'p99 <= 2 ms': est.get('p99_ms', float('inf')) <= 2.0,
            'RSS <= 200 MB': est['rss_end_mb'] <= 200.0,
        }
    else:  # overload (issue 19): what is published stays current, the rest is counted
        targets = {
            'median <= 5 ms': est.get('median_ms', float('inf')) <= 5.0,
            'p99 <= 20 ms': est.get('p99_ms', float('inf')) <= 20.0,
            'at least a quarter answered': answered >= 0.25,
            'RSS <= 200 MB': est['rss_end_mb'] <= 200.0,
        }
    for name, ok in targets.items():
        print(f'target {name}: {"met" if ok else "NOT met"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
