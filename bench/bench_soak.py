#!/usr/bin/env python3
"""Soak benchmark: simulator -> estimator -> haptic bridge at 1 kHz for minutes.

Starts the three installed executables (``load_cell_sim``, ``wrench_estimator``,
``haptic_bridge``) as separate processes, each in its own process group, and
measures from this process (an rclpy subscriber):

* joint-force samples published: every ``joint_forces`` stamp received here,
  and the sample grid (synthetic mode stamps sample k at ``start + k/rate``,
  so a gap in the received stamps counts samples this process missed);
* ``wrench`` messages received, matched to the joint-force samples by stamp:
  every sample must give exactly one wrench (``dropped`` = samples without a
  wrench, ``duplicated`` = samples with more than one);
* the estimator's and the simulator's own counters from ``diagnostics``
  (``published``, ``rejected_total``; sim ``schedule_restarts``);
* ``haptic/feedback`` messages received, their rate and largest gap;
* resident memory (VmRSS) and CPU time of each node, sampled every
  ``--memory-period`` s; growth = last sample - median of the samples in the
  first 30 s after warm-up.

QoS: the estimator subscribes ``joint_forces`` and publishes ``wrench`` with
``qos_profile_sensor_data`` (best effort, depth 5); this process subscribes
best effort too (a reliable reader cannot match a best-effort writer) but with
a depth of 5000, so what it measures is the loss between the nodes, not its
own queue. ``haptic/feedback`` is reliable and is read reliably. The header
stamp is read straight from the serialized message (raw subscriptions), so
this process keeps up with 3 kHz of messages on a loaded machine.

Targets (issue 6): no sample dropped in the steady state (after warm-up), RSS
growth under 10 MB per node. Prints a table; exit code 0 (a benchmark
reports) unless ``--check`` is given, then 1 when a target is missed.

Run (after ``make build``, with the venv active and ``install/setup.bash``
sourced, or with ``CONTWRENCH_INSTALL_PREFIX`` set)::

    ROS_DOMAIN_ID=61 python bench/bench_soak.py --seconds 600 [--check]
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from contwrench_ros.core.processes import InstallNotFound, executable, install_prefix, \
    stop_process_group

NODES = ('load_cell_sim', 'wrench_estimator', 'haptic_bridge')
NS_PER_S = 1_000_000_000
MEMORY_BASELINE_S = 30.0       # baseline = median RSS of this long after warm-up
MEMORY_GROWTH_TARGET_MB = 10.0
SUBSCRIBER_DEPTH = 5000
CLOCK_TICKS = os.sysconf('SC_CLK_TCK')


# ----------------------------------------------------------------- processes
def ros_value(value) -> str:
    """``-p name:=<text>`` text of a bool, number or plain string."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    return repr(value) if isinstance(value, float) else str(value)


def start_node(prefix: Path, name: str, parameters: dict, log_dir: Path
               ) -> subprocess.Popen:
    """Start node ``name`` with ``-p`` ``parameters``; its output goes to ``<log_dir>/<name>.log``."""
    command = [str(executable(name, prefix)), '--ros-args']
    for parameter, value in parameters.items():
        command += ['-p', f'{parameter}:={ros_value(value)}']
    log = open(log_dir / f'{name}.log', 'wb')
    proc = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, start_new_session=True,
                            env=dict(os.environ, PYTHONUNBUFFERED='1'))
    log.close()
    return proc


def stop_node(proc: subprocess.Popen, timeout: float) -> tuple[int, bool]:
    """SIGINT the process group; SIGKILL after ``timeout`` s (code -9). (exit code, clean)."""
    code = stop_process_group(proc, timeout)
    return code, code == 0


def _children(pid: int) -> list[int]:
    kids: list[int] = []
    for task in Path(f'/proc/{pid}/task').glob('*'):
        try:
            kids += [int(k) for k in (task / 'children').read_text().split()]
        except OSError:
            pass
    return kids


def real_python_pid(pid: int) -> int:
    """The process that runs the node: ``pid``, or the python child it started.

    The wheels' bootstrapper re-executes python once to set LD_LIBRARY_PATH;
    whether that replaces the process or starts a child, follow children that
    run python until there are none.
    """
    for _ in range(4):
        kids = [k for k in _children(pid) if 'python' in _comm(k)]
        if not kids:
            return pid
        pid = kids[0]
    return pid


def _comm(pid: int) -> str:
    try:
        return Path(f'/proc/{pid}/cmdline').read_bytes().split(b'\0')[0].decode(errors='replace')
    except OSError:
        return ''


def rss_kib(pid: int) -> int | None:
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def cpu_seconds(pid: int) -> float | None:
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS  # utime + stime


# ------------------------------------------------------------------ recorder
def cdr_stamp_ns(raw: bytes) -> int:
    """Header stamp of a serialized message that starts with std_msgs/Header.

    CDR: 4-byte encapsulation (byte 1 = 0x01 little endian), then
    builtin_interfaces/Time (int32 sec, uint32 nanosec).
    """
    order = 'little' if raw[1] & 1 else 'big'
    sec = int.from_bytes(raw[4:8], order, signed=True)
    return sec * NS_PER_S + int.from_bytes(raw[8:12], order)


@dataclass
class Recording:
    joint_force_stamps: list[int] = field(default_factory=list)
    wrench_stamps: list[int] = field(default_factory=list)
    truth_stamps: list[int] = field(default_factory=list)
    published: list[tuple[float, int]] = field(default_factory=list)  # estimator's counter
    feedback_arrivals: list[float] = field(default_factory=list)
    diagnostics: dict[str, dict[str, str]] = field(default_factory=dict)  # node -> values
    memory: dict[str, list[tuple[float, int]]] = field(default_factory=dict)
    cpu: dict[str, list[tuple[float, float]]] = field(default_factory=dict)


class Recorder:
    """rclpy node of this process: raw subscriptions that only keep stamps."""

    def __init__(self) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        rclpy.init()
        self.rclpy = rclpy
        self.node = rclpy.create_node('bench_soak_recorder')
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.data = Recording()
        best_effort = QoSProfile(depth=SUBSCRIBER_DEPTH, history=HistoryPolicy.KEEP_LAST,
                                 reliability=ReliabilityPolicy.BEST_EFFORT)
        reliable = QoSProfile(depth=SUBSCRIBER_DEPTH, history=HistoryPolicy.KEEP_LAST,
                              reliability=ReliabilityPolicy.RELIABLE)
        jf, wr, fb = (self.data.joint_force_stamps, self.data.wrench_stamps,
                      self.data.feedback_arrivals)
        self.jf_sub = self.node.create_subscription(
            JointState, 'joint_forces', lambda raw: jf.append(cdr_stamp_ns(raw)), best_effort,
            raw=True)
        self.wrench_sub = self.node.create_subscription(
            WrenchStamped, 'wrench', lambda raw: wr.append(cdr_stamp_ns(raw)), best_effort,
            raw=True)
        # a truth monitor beside the graph, as a user runs one (load_cell_sim's wait_for_subscribers
        # waits only for the estimator's inputs, joint_forces and configuration, not for this reader)
        truth = self.data.truth_stamps
        self.truth_sub = self.node.create_subscription(
            WrenchStamped, 'wrench_truth', lambda raw: truth.append(cdr_stamp_ns(raw)),
            best_effort, raw=True)
        self.feedback_sub = self.node.create_subscription(
            WrenchStamped, 'haptic/feedback', lambda raw: fb.append(time.monotonic()), reliable,
            raw=True)
        self.node.create_subscription(DiagnosticArray, 'diagnostics', self._on_diagnostics,
                                      QoSProfile(depth=50))

    def _on_diagnostics(self, msg) -> None:
        for status in msg.status:
            for name in NODES:
                if status.name.startswith(f'/{name}') or status.name.startswith(name):
                    values = {kv.key: kv.value for kv in status.values}
                    values['_level'] = str(int.from_bytes(status.level, 'little')
                                           if isinstance(status.level, bytes) else status.level)
                    self.data.diagnostics[name] = values

    def spin_for(self, seconds: float, sample=None, period: float = 2.0) -> None:
        deadline = time.monotonic() + seconds
        next_sample = time.monotonic()
        while (now := time.monotonic()) < deadline:
            if sample is not None and now >= next_sample:
                sample(now)
                next_sample = now + period
            self.executor.spin_once(timeout_sec=0.05)

    def spin_until(self, predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.05)
        return True

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown()


# ------------------------------------------------------------------ analysis
@dataclass
class SoakFigures:
    samples_received: int       # joint_forces stamps seen here in the window
    samples_missed_here: int    # grid gaps in those stamps (this process' own loss)
    wrenches: int               # wrench messages in the window
    dropped: int                # samples in the window without a wrench
    duplicated: int             # samples with more than one wrench
    off_grid_wrenches: int      # wrench stamps between sample times (grid of the first sample;
                                # a sim schedule restart moves the grid: see its diagnostics)
    startup_dropped: int        # samples before the window without a wrench


def match_stamps(joint_force_stamps, wrench_stamps, window_start_ns: int,
                 window_end_ns: int, period_ns: int) -> SoakFigures:
    """Match wrenches to joint-force samples by stamp within [start, end]."""
    jf = np.unique(np.asarray(joint_force_stamps, dtype=np.int64))
    wr_all = np.asarray(wrench_stamps, dtype=np.int64)
    wr, counts = np.unique(wr_all, return_counts=True)
    # Samples: every stamp seen on joint_forces, plus wrench stamps (a sample this
    # process missed but the estimator got is still a sample).
    samples = np.union1d(jf, wr)
    in_window = (samples >= window_start_ns) & (samples <= window_end_ns)
    before = samples < window_start_ns
    jf_window = jf[(jf >= window_start_ns) & (jf <= window_end_ns)]
    gaps = np.diff(jf_window)
    missed = int(np.sum(np.maximum(np.rint(gaps / period_ns).astype(np.int64) - 1, 0)))
    has_wrench = np.isin(samples, wr)
    wr_window = (wr >= window_start_ns) & (wr <= window_end_ns)
    return SoakFigures(
        samples_received=int(jf_window.size), samples_missed_here=missed,
        wrenches=int(np.sum(counts[wr_window])),
        dropped=int(np.sum(in_window & ~has_wrench)),
        duplicated=int(np.sum(counts[wr_window] > 1)),
        off_grid_wrenches=int(np.sum((wr - samples[0]) % period_ns != 0)) if samples.size else 0,
        startup_dropped=int(np.sum(before & ~has_wrench)))


def memory_growth_mb(samples: list[tuple[float, int]], warm_start: float) -> float | None:
    """Last RSS - median RSS of the first MEMORY_BASELINE_S after ``warm_start`` [MB]."""
    base = [kib for t, kib in samples if warm_start <= t <= warm_start + MEMORY_BASELINE_S]
    if not base or not samples:
        return None
    return (samples[-1][1] - statistics.median(base)) / 1024.0


def feedback_figures(arrivals: list[float], start: float, end: float) -> tuple[int, float, float]:
    """(count, rate [Hz], largest gap [ms]) of haptic/feedback in [start, end]."""
    t = np.asarray([a for a in arrivals if start <= a <= end])
    if t.size < 2:
        return int(t.size), 0.0, float('nan')
    return int(t.size), (t.size - 1) / (t[-1] - t[0]), float(np.max(np.diff(t)) * 1e3)


def estimator_cost_us(cpu: list[tuple[float, float]], published: list[tuple[float, int]],
                      warm_start: float) -> float:
    """CPU time of the estimator per wrench it published after warm-up [us].

    Both series are sampled together; start-up (imports) is left out.
    """
    cpu = [c for c in cpu if c[0] >= warm_start]
    pub = [p for p in published if p[0] >= warm_start]
    if len(cpu) < 2 or len(pub) < 2 or pub[-1][1] <= pub[0][1]:
        return float('nan')
    return (cpu[-1][1] - cpu[0][1]) / (pub[-1][1] - pub[0][1]) * 1e6


# ---------------------------------------------------------------------- main
def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=600.0,
                        help='soak length after warm-up [s] (default 600)')
    parser.add_argument('--warmup', type=float, default=5.0,
                        help='seconds after the first wrench before counting [s]')
    parser.add_argument('--rate', type=float, default=1000.0, help='sample rate [Hz]')
    parser.add_argument('--scenario', default='sweep', help='load_cell_sim scenario')
    parser.add_argument('--memory-period', type=float, default=2.0,
                        help='RSS sampling period [s]')
    parser.add_argument('--check', action='store_true',
                        help='exit 1 when a target (no drop, < 10 MB growth) is missed')
    parser.add_argument('--keep-logs', action='store_true', help='print where node logs are')
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    if not os.environ.get('ROS_DOMAIN_ID'):
        print('bench_soak: note: ROS_DOMAIN_ID is not set; using 0', file=sys.stderr)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    try:
        prefix = install_prefix()
        for name in NODES:
            executable(name, prefix)
    except InstallNotFound as exc:
        print(f'bench_soak: error: {exc}', file=sys.stderr)
        return 2
    log_dir = Path(tempfile.mkdtemp(prefix='bench_soak_'))
    period_ns = int(round(NS_PER_S / args.rate))
    load_start = os.getloadavg()[0]
    recorder = Recorder()
    procs: dict[str, subprocess.Popen] = {}
    exits: dict[str, tuple[int, bool]] = {}
    crashed: list[str] = []
    try:
        procs['wrench_estimator'] = start_node(prefix, 'wrench_estimator', {}, log_dir)
        procs['haptic_bridge'] = start_node(prefix, 'haptic_bridge',
                                            {'start_enabled': True}, log_dir)
        ready = recorder.spin_until(
            lambda: (recorder.wrench_sub.get_publisher_count() >= 1
                     and recorder.feedback_sub.get_publisher_count() >= 1
                     and 'wrench_estimator' in recorder.data.diagnostics), timeout=120.0)
        if not ready:
            raise RuntimeError(f'estimator or bridge did not come up (logs in {log_dir})')
        # The sim starts once joint_forces and configuration each have a subscriber (the estimator;
        # this process reads joint_forces too).
        procs['load_cell_sim'] = start_node(prefix, 'load_cell_sim', {
            'mode': 'synthetic', 'scenario': args.scenario, 'rate': args.rate, 'loop': True,
            'wait_for_subscribers': 1}, log_dir)
        if not recorder.spin_until(lambda: len(recorder.data.wrench_stamps) > 0, timeout=120.0):
            raise RuntimeError(f'no wrench within 120 s (logs in {log_dir})')
        pids = {name: real_python_pid(p.pid) for name, p in procs.items()}
        t0 = time.monotonic()
        window_start_ns = recorder.data.wrench_stamps[0] + int(args.warmup * NS_PER_S)
        memory, cpu = recorder.data.memory, recorder.data.cpu

        def sample(now: float) -> None:
            published = recorder.data.diagnostics.get('wrench_estimator', {}).get('published')
            if published is not None:
                recorder.data.published.append((now - t0, int(published)))
            for name, pid in pids.items():
                kib, seconds = rss_kib(pid), cpu_seconds(pid)
                if kib is not None:
                    memory.setdefault(name, []).append((now - t0, kib))
                if seconds is not None:
                    cpu.setdefault(name, []).append((now - t0, seconds))

        total = args.warmup + args.seconds
        print(f'bench_soak: {total:g} s at {args.rate:g} Hz (ROS_DOMAIN_ID='
              f"{os.environ.get('ROS_DOMAIN_ID', '0')}), node logs in {log_dir}", flush=True)
        recorder.spin_for(total, sample, args.memory_period)
        sample(time.monotonic())
        window_end_ns = max(recorder.data.joint_force_stamps[-1:] or [0]) - period_ns
        feedback_end = time.monotonic()
        crashed = [name for name, p in procs.items() if p.poll() is not None]
        # Stop the source first and let the pipeline drain, then the rest.
        exits['load_cell_sim'] = stop_node(procs['load_cell_sim'], 10.0)
        recorder.spin_for(2.0)
        for name in ('haptic_bridge', 'wrench_estimator'):
            exits[name] = stop_node(procs[name], 10.0)
    finally:
        for name, proc in procs.items():
            if name not in exits:
                exits[name] = stop_node(proc, 5.0)
        recorder.close()

    data = recorder.data
    figures = match_stamps(data.joint_force_stamps, data.wrench_stamps, window_start_ns,
                           window_end_ns, period_ns)
    fb_count, fb_rate, fb_gap = feedback_figures(data.feedback_arrivals, t0 + args.warmup,
                                                 feedback_end)
    est = data.diagnostics.get('wrench_estimator', {})
    sim = data.diagnostics.get('load_cell_sim', {})
    window_s = (window_end_ns - window_start_ns) / NS_PER_S
    rows = [
        ('counting window [s]', f'{window_s:.1f}'),
        ('joint-force samples received here', figures.samples_received),
        ('  of them missed by this process (grid gaps)', figures.samples_missed_here),
        ('wrench messages received (window)', figures.wrenches),
        ('samples without a wrench (dropped)', figures.dropped),
        ('samples with > 1 wrench (duplicated)', figures.duplicated),
        ('wrench stamps off the sample grid', figures.off_grid_wrenches),
        ('start-up samples without a wrench (before window)', figures.startup_dropped),
        ('estimator published / rejected (last diagnostics)',
         f"{est.get('published', '?')} / {est.get('rejected_total', '?')}"),
        ('sim published / schedule restarts (last diagnostics)',
         f"{sim.get('published', '?')} / {sim.get('schedule_restarts', '?')}"),
        ('haptic/feedback received', fb_count),
        ('haptic/feedback rate [Hz] / largest gap [ms]', f'{fb_rate:.1f} / {fb_gap:.1f}'),
    ]
    cost = estimator_cost_us(data.cpu.get('wrench_estimator', []), data.published,
                             args.warmup)
    rows.append(('estimator CPU per published wrench [us] (budget 1e6/rate)',
                 f'{cost:.0f} (budget {1e6 / args.rate:.0f})'))
    rows.append(('load average at start / end (1 min)',
                 f'{load_start:.2f} / {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs'))
    growth_ok = True
    for name in NODES:
        mem = data.memory.get(name, [])
        growth = memory_growth_mb(mem, args.warmup)
        c = data.cpu.get(name, [])
        cpu_share = ((c[-1][1] - c[0][1]) / (c[-1][0] - c[0][0]) * 100
                     if len(c) > 1 and c[-1][0] > c[0][0] else float('nan'))
        if growth is None or growth >= MEMORY_GROWTH_TARGET_MB:
            growth_ok = False
        rows.append((f'{name}: RSS last [MB] / growth [MB] / CPU [%]',
                     f"{(mem[-1][1] / 1024 if mem else float('nan')):.1f} / "
                     f"{(growth if growth is not None else float('nan')):+.2f} / {cpu_share:.0f}"))
    for name in NODES:
        code, clean = exits.get(name, (None, False))
        rows.append((f'{name}: alive at end / clean SIGINT exit (code)',
                     f"{'no' if name in crashed else 'yes'} / {'yes' if clean else 'no'} ({code})"))
    width = max(len(r[0]) for r in rows)
    for label, value in rows:
        print(f'{label:<{width}}  {value}')
    ok = (figures.dropped == 0 and figures.duplicated == 0 and figures.off_grid_wrenches == 0
          and growth_ok and not crashed)
    print(f"targets (none dropped, growth < {MEMORY_GROWTH_TARGET_MB:g} MB, no crash): "
          f"{'met' if ok else 'MISSED'}")
    return 1 if (args.check and not ok) else 0


if __name__ == '__main__':
    sys.exit(main())
