"""Live demo: simulated load cells -> wrench_estimator -> haptic_bridge, printed beside the truth.

``python -m contwrench_ros.demo [--seconds S] [--rate HZ] [--until-wrenches N]`` starts the three
installed nodes (``<prefix>/lib/contwrench_ros/<exe>``, each in its own
process group, with ``share/contwrench_ros/config/<node>.yaml``): the
simulator plays the Table III scenario (the paper's 15..45 g loads at the
25 mm probe tip, three poses), the estimator applies (16)/(17) of Xu & Simaan
(2010), the bridge turns the estimate into a limited force-feedback command.
Twice a second one line shows the estimated force [mN] and torque [mN m] beside
the truth, the error, chi (23) and the haptic output.  After S seconds (or
once N estimates were received and paired with their truth, with ``--until-wrenches``, or Ctrl-C) it
prints a summary, stops the children (SIGINT to the group, SIGKILL after a timeout) and exits 0 only if
wrenches were received.  The pairing counts, not the estimates alone: DDS matches each pair of
endpoints on its own, and on a slow machine the simulator's truth can reach the listener seconds
after the estimator's wrench does.

Which model made the data: by default the simulator uses the constant-curvature
model, the same model the estimator inverts, so the error it shows is only the
load-cell noise, not what the method does on a real robot; the demo says so.
``--model cosserat`` asks the simulator for Cosserat-rod data (the node's
``model`` parameter: the rod is precomputed at start, which takes a while
while the rod is slow); ``contwrench experiment1 --model cosserat`` gives the
constant-curvature estimator's error on rod data offline.
"""
from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from collections import OrderedDict
from pathlib import Path
from typing import Sequence

import numpy as np

from contwrench_ros.core.units import NS_PER_S
from contwrench_ros.core.processes import PACKAGE, InstallNotFound, install_prefix, stop_process_group

NODES = ("load_cell_sim", "wrench_estimator", "haptic_bridge")
_TRUTH_MEMORY = 20000  # truth samples kept for pairing by stamp


def _node_command(prefix: Path, name: str, extra: Sequence[str]) -> list[str]:
    exe = prefix / "lib" / PACKAGE / name
    config = prefix / "share" / PACKAGE / "config" / f"{name}.yaml"
    if not exe.exists():
        raise SystemExit(f"demo: error: {exe}: executable not found (build the package first)")
    cmd = [str(exe), "--ros-args"]
    if config.is_file():
        cmd += ["--params-file", str(config)]
    return cmd + list(extra)


def _tail(path: Path, lines: int = 8) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return ""


class _Monitor:
    """Reads the demo topics in a private rclpy context and keeps running statistics.

    The four topics arrive at about 1 kHz each. An executor that calls back
    once per message cannot keep up with that on a busy machine (its queues
    overflow and what it shows lags by seconds), so the monitor reads them the
    way the package's nodes read their inputs (:mod:`contwrench_ros.nodes.polling`):
    deep best-effort queues, emptied with ``take_all`` in one loop.
    """

    QUEUE_DEPTH = 2000  # 2 s at 1 kHz per topic

    def __init__(self) -> None:
        import rclpy
        from geometry_msgs.msg import WrenchStamped
        from std_msgs.msg import Float64

        from contwrench_ros.nodes.polling import InputReader, sensor_data_qos

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("contwrench_demo", context=self.context)
        self.reader = InputReader(self.node)  # polled subscriptions on the monitor node itself
        self.start = time.monotonic()
        self.truth: OrderedDict[int, np.ndarray] = OrderedDict()
        self._truths_from_first = 0  # truths received stamped at or after the first estimate (bounded count)
        # estimates whose truth has not arrived yet (two topics: DDS keeps no order between them, and on a
        # busy machine a truth may come after the estimate made from its sample); paired when it comes
        self.unpaired: OrderedDict[int, np.ndarray] = OrderedDict()
        self.latest_truth: np.ndarray | None = None
        self.latest_estimate: np.ndarray | None = None
        self.latest_error: np.ndarray | None = None
        self.chi: float | None = None
        self.haptic: np.ndarray | None = None
        self.counts = {"wrench": 0, "wrench_truth": 0, "performance_index": 0, "haptic/feedback": 0}
        self.first_seen: dict[str, float] = {}
        self.wrench_span: tuple[int, int] | None = None  # first and last stamp of /wrench [ns]
        self.paired = 0
        self.sq_force = 0.0
        self.sq_torque = 0.0
        qos = sensor_data_qos(self.QUEUE_DEPTH)
        # truth first: an estimate is paired with the truth of the same stamp. Every truth and estimate
        # is decoded (for the error statistics); of chi and the haptic output only the latest is, the
        # rest are counted as raw bytes, which keeps the monitor's share of the CPU small.
        self._float64, self._wrench_type = Float64, WrenchStamped
        self._topics = [(self.reader.subscribe(WrenchStamped, "wrench_truth", qos), self._on_truth, None),
                        (self.reader.subscribe(WrenchStamped, "wrench", qos), self._on_wrench, None),
                        (self.reader.subscribe(Float64, "performance_index", qos, raw=True), self._on_chi,
                         "performance_index"),
                        (self.reader.subscribe(WrenchStamped, "haptic/feedback", qos, raw=True), self._on_haptic,
                         "haptic/feedback")]

    @staticmethod
    def _vec(msg) -> tuple[int, np.ndarray]:
        f, t = msg.wrench.force, msg.wrench.torque
        stamp = msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec
        return stamp, np.array([f.x, f.y, f.z, t.x, t.y, t.z])

    def _seen(self, topic: str) -> None:
        self.counts[topic] += 1
        if topic not in self.first_seen:
            self.first_seen[topic] = time.monotonic() - self.start

    def _on_truth(self, msg) -> None:
        stamp, w = self._vec(msg)
        self._seen("wrench_truth")
        self.truth[stamp] = w
        if self.wrench_span is not None and stamp >= self.wrench_span[0]:
            self._truths_from_first += 1
        self.latest_truth = w
        while len(self.truth) > _TRUTH_MEMORY:
            self.truth.popitem(last=False)
        estimate = self.unpaired.pop(stamp, None)
        if estimate is not None:
            self._pair(estimate, w)

    def _on_wrench(self, msg) -> None:
        stamp, w = self._vec(msg)
        self._seen("wrench")
        if self.wrench_span is None:  # the truths already kept from this stamp on count too
            self._truths_from_first = sum(1 for t in self.truth if t >= stamp)
        self.wrench_span = (stamp if self.wrench_span is None else self.wrench_span[0], stamp)
        self.latest_estimate = w
        truth = self.truth.get(stamp)
        if truth is not None:
            self._pair(w, truth)
        else:
            self.unpaired[stamp] = w
            while len(self.unpaired) > _TRUTH_MEMORY:
                self.unpaired.popitem(last=False)

    def _pair(self, estimate: np.ndarray, truth: np.ndarray) -> None:
        err = estimate - truth
        self.latest_error = err
        self.paired += 1
        self.sq_force += float(err[:3] @ err[:3])
        self.sq_torque += float(err[3:] @ err[3:])

    def _on_chi(self, raw: bytes) -> None:
        from rclpy.serialization import deserialize_message

        self.chi = float(deserialize_message(raw, self._float64).data)

    def _on_haptic(self, raw: bytes) -> None:
        from rclpy.serialization import deserialize_message

        self.haptic = self._vec(deserialize_message(raw, self._wrench_type))[1]

    def reached(self, estimates: int) -> bool:
        """Whether ``estimates`` estimates were received and paired with their truth (``--until-wrenches``).

        Estimates alone are not enough: DDS matches the estimator's wrench and the simulator's truth
        with the listener separately, and on a slow machine the truth can come seconds later.
        """
        return self.paired >= estimates

    def lag(self) -> float | None:
        """How far the latest estimate's stamp is behind the latest truth's [s] (None before both)."""
        if self.wrench_span is None or not self.truth:
            return None
        return (next(reversed(self.truth)) - self.wrench_span[1]) / NS_PER_S

    def spin_for(self, seconds: float) -> None:
        """Take and handle every queued message until ``seconds`` have passed."""
        end = time.monotonic() + seconds
        while True:
            for sub, handle, counted in self._topics:
                messages = self.reader.take_all(sub)
                if counted is None:
                    for msg in messages:
                        handle(msg)
                elif messages:
                    self._seen(counted)
                    self.counts[counted] += len(messages) - 1
                    handle(messages[-1])
            left = end - time.monotonic()
            if left <= 0:
                return
            self.reader.wait(min(left, 0.02))

    def expected_wrenches(self) -> int | None:
        """Estimates stamped between the first and last one received, one per sample period.

        The period is the median spacing of the truth stamps (the simulator
        stamps one truth per joint-force sample); None before there is one.
        """
        stamps = np.fromiter(self.truth, dtype=np.int64)
        if self.wrench_span is None or stamps.size < 2:
            return None
        steps = np.diff(np.sort(stamps))
        period = float(np.median(steps[steps > 0])) if np.any(steps > 0) else 0.0
        if period <= 0:
            return None
        return int(round((self.wrench_span[1] - self.wrench_span[0]) / period)) + 1

    def truths_in_span(self) -> int | None:
        """Truths received with a stamp between the first and the last estimate received; None before one.

        A running count of the truths from the first estimate's stamp on, less those of the kept recent
        truths stamped after the last estimate (the estimate lags its truth by far less than the
        ``_TRUTH_MEMORY`` samples kept), so the memory stays bounded however long the demo runs.
        """
        if self.wrench_span is None:
            return None
        after_last = 0
        for t in reversed(self.truth):
            if t <= self.wrench_span[1]:
                break
            after_last += 1
        return self._truths_from_first - after_last

    def close(self) -> None:
        import rclpy

        self.reader.destroy()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _fmt(v: np.ndarray | None, width: int = 6) -> str:
    """Three values in milli-units (mN or mN m), or dashes."""
    if v is None:
        return " ".join(["-".rjust(width)] * 3)
    return " ".join(f"{1e3 * x:{width}.1f}" for x in v)


HEADER = ("  t[s] | force est [mN]     | force truth [mN]   | |df|mN |"
          " torque est [mN m]  | torque truth [mN m] | |dm|mNm |  chi  | haptic force [mN]")


def _line(t: float, m: _Monitor) -> str:
    est, tru, err = m.latest_estimate, m.latest_truth, m.latest_error
    df = "-" if err is None else f"{1e3 * math.sqrt(err[:3] @ err[:3]):6.2f}"
    dm = "-" if err is None else f"{1e3 * math.sqrt(err[3:] @ err[3:]):7.3f}"
    chi = "-" if m.chi is None else f"{m.chi:5.3f}"
    part = (lambda v, sl: None if v is None else v[sl])
    return (f"{t:6.1f} | {_fmt(part(est, slice(0, 3)))} | {_fmt(part(tru, slice(0, 3)))} | {df:>6} | "
            f"{_fmt(part(est, slice(3, 6)))} | {_fmt(part(tru, slice(3, 6)))}  | {dm:>7} | {chi:>5} | "
            f"{_fmt(part(m.haptic, slice(0, 3)))}")


def data_model_note(model: str) -> str:
    """What the demo's error means, given the model that made the simulator's data."""
    if model == "constant_curvature":
        return ("data: made by the constant_curvature model, the same model the estimator inverts: the error "
                "shown is only the load-cell noise, not the model error of a real robot (for that, see "
                "`contwrench experiment1 --model cosserat`: constant curvature on Cosserat-rod data)")
    return (f"data: made by the {model} model, estimated with constant_curvature: the error shown includes "
            f"the model error of constant curvature against the {model} model")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m contwrench_ros.demo",
        description="Simulated load cells (Table III scenario) -> wrench_estimator -> "
                    "haptic_bridge, printed live beside the truth.")
    parser.add_argument("--seconds", type=float, default=8.0, help="length of the demo [s] (default 8)")
    parser.add_argument("--until-wrenches", type=int, default=None, metavar="N",
                        help="end once N estimates were received and paired with their truth (--seconds "
                             "is then the limit); the nodes' start-up and DDS's matching of each topic, "
                             "which a busy machine lengthens, then do not count")
    parser.add_argument("--rate", type=float, default=None,
                        help="simulator rate [Hz] (default: the shipped load_cell_sim.yaml, 1000)")
    parser.add_argument("--noise-std", type=float, default=0.005,
                        help="load-cell noise [N] (default 0.005 N, about the paper's 0.5 g resolution)")
    parser.add_argument("--scenario", default="table3", help="scenario of load_cell_sim (default table3)")
    parser.add_argument("--model", choices=("constant_curvature", "cosserat"), default="constant_curvature",
                        help="model that makes the simulator's data (default constant_curvature, the "
                             "estimator's own model: the error is then only the load-cell noise)")
    args = parser.parse_args(argv)
    if not (math.isfinite(args.seconds) and args.seconds > 0):
        parser.error(f"--seconds: must be > 0, got {args.seconds}")
    if args.until_wrenches is not None and args.until_wrenches < 1:
        parser.error(f"--until-wrenches: must be >= 1, got {args.until_wrenches}")

    from rclpy.executors import ExternalShutdownException

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    try:
        prefix = install_prefix()
    except InstallNotFound as exc:
        print(f"demo: error: {exc}", file=sys.stderr)
        return 2
    sim_args = ["-p", "mode:=synthetic", "-p", f"scenario:={args.scenario}",
                "-p", f"noise_std:={float(args.noise_std)!r}"]
    if args.rate is not None:
        sim_args += ["-p", f"rate:={float(args.rate)!r}"]
    if args.model != "constant_curvature":
        sim_args += ["-p", f"model:={args.model}"]
    # The demo shows every estimate: no output-age bound (a display, not a force loop; under
    # overload its summary reports the lag instead of skipped samples)
    extra = {"load_cell_sim": sim_args, "wrench_estimator": ["-p", "max_output_age:=0.0"],
             "haptic_bridge": ["-p", "start_enabled:=true"]}
    logdir = Path(tempfile.mkdtemp(prefix="contwrench_demo_"))
    children: dict[str, tuple[subprocess.Popen, Path]] = {}
    monitor = None
    interrupted = False
    try:
        monitor = _Monitor()
        for name in NODES:
            log = logdir / f"{name}.log"
            with open(log, "wb") as out:
                proc = subprocess.Popen(_node_command(prefix, name, extra[name]), stdout=out,
                                        stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                        start_new_session=True)
            children[name] = (proc, log)
        print(f"contwrench demo: {', '.join(NODES)} from {prefix} "
              f"(ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}, logs in {logdir}); "
              f"{args.seconds:g} s, scenario {args.scenario}")
        print(data_model_note(args.model))
        print("'-': nothing received on that topic yet (the nodes need a few seconds to start, and the "
              "estimator publishes from its first paired joint-force and configuration sample); each line "
              "shows the latest message of each topic")
        print(HEADER)
        start = monitor.start = time.monotonic()
        while True:
            elapsed = time.monotonic() - start
            if elapsed >= args.seconds or (args.until_wrenches is not None
                                           and monitor.reached(args.until_wrenches)):
                break
            monitor.spin_for(min(0.5, args.seconds - elapsed))
            print(_line(time.monotonic() - start, monitor), flush=True)
            dead = [n for n, (p, _) in children.items() if p.poll() is not None]
            if dead:
                for name in dead:
                    proc, log = children[name]
                    print(f"demo: {name} exited early with code {proc.returncode}:\n{_tail(log)}",
                          file=sys.stderr)
                break
    except (KeyboardInterrupt, ExternalShutdownException):
        interrupted = True
        print("\ndemo: interrupted", file=sys.stderr)
    finally:
        codes = {name: stop_process_group(proc) for name, (proc, _) in children.items()}
        received = 0 if monitor is None else monitor.counts["wrench"]
        if monitor is not None:
            m = monitor
            print("summary: received " + ", ".join(f"{k} {v}" for k, v in m.counts.items())
                  + f"; paired with truth {m.paired}")
            print("summary: first message after " + ", ".join(
                f"{k} {m.first_seen[k]:.1f} s" if k in m.first_seen else f"{k} never" for k in m.counts))
            lag = m.lag()
            if lag is not None:
                print(f"summary: at the end the latest estimate was {lag:.3f} s behind the latest truth"
                      + (" (the estimator cannot keep up with this rate on this machine now; try a lower "
                         "--rate)" if lag > 0.1 else ""))
            expected = m.expected_wrenches()
            if expected:
                print(f"summary: wrench: received {m.counts['wrench']} of the {expected} estimates stamped "
                      f"between the first and the last one received ({m.counts['wrench'] / expected:.1%})")
            in_span = m.truths_in_span()
            if in_span:
                print(f"summary: wrench: an estimate of {m.paired} of the {in_span} samples whose truth was "
                      f"received between the first and the last estimate ({m.paired / in_span:.1%})")
            if m.paired:
                print(f"summary: RMS error |force| {1e3 * math.sqrt(m.sq_force / m.paired):.4f} mN, "
                      f"|torque| {1e3 * math.sqrt(m.sq_torque / m.paired):.4f} mN m")
                print("summary: " + data_model_note(args.model))
            try:
                m.close()
            except Exception:  # noqa: BLE001 - shutting down anyway
                pass
        print("summary: children stopped: " + ", ".join(f"{k} exit {v}" for k, v in codes.items()))
    if received == 0:
        print(f"demo: error: no wrench received (logs in {logdir})", file=sys.stderr)
        return 1
    return 130 if interrupted else 0


if __name__ == "__main__":
    sys.exit(main())
