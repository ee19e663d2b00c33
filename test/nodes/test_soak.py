"""Soak test: simulator -> estimator -> haptic bridge at 1 kHz (issue 6).

CI runs 30 s at 1 kHz (``CONTWRENCH_SOAK_SECONDS`` and ``CONTWRENCH_SOAK_RATE``
change them); ``bench/bench_soak.py`` is the long version with memory figures
and the delivery figure (how many samples DDS delivered to the estimator:
a property of the machine, measured there, not asserted here). Asserted,
whatever the machine's speed:

* the simulator plays a bounded scenario (``loop: false``) and publishes
  every sample of it, none dropped as late (``max_publish_lag: 0``);
* nothing is lost inside the estimator: every joint-force sample it received
  (its ``joint_forces_received``) is accounted for as ``published``,
  ``rejected_total`` or ``skipped_total`` (with ``max_output_age: 0``: none
  skipped); the only rejections are the pairing ones (``no_configuration``,
  ``no_matching_configuration``: a configuration sample that DDS did not
  deliver leaves its joint forces unpaired), and where DDS delivered every
  sample, at most ``STARTUP_REJECTIONS_ALLOWED`` of them (the first joint
  forces can arrive before the first configuration);
* every wrench seen here carries the stamp of a sample, none twice;
* no crash: the three processes are alive at the end and exit with code 0 on
  SIGINT (``launch_node.stop`` SIGKILLs after the timeout, giving -9).

The samples DDS did not deliver and the wrench counts seen by this process
are printed, not asserted: best-effort delivery at 1 kHz depends on what else
the machine runs (issue 23).
"""
from __future__ import annotations

import os
import time

import numpy as np

NS = 1_000_000_000
RATE = float(os.environ.get("CONTWRENCH_SOAK_RATE", "1000"))  # Hz; issue 6: 1 kHz
STARTUP_REJECTIONS_ALLOWED = 20  # samples before the first configuration (20 ms at 1 kHz)
SOAK_SECONDS = float(os.environ.get("CONTWRENCH_SOAK_SECONDS", "30"))


def _level(status) -> int:
    level = status.level
    return level[0] if isinstance(level, (bytes, bytearray)) else int(level)


def _cdr_stamp_ns(raw: bytes) -> int:
    """Header stamp of a serialized message starting with std_msgs/Header (CDR)."""
    order = "little" if raw[1] & 1 else "big"
    return (int.from_bytes(raw[4:8], order, signed=True) * NS
            + int.from_bytes(raw[8:12], order))


def test_soak_no_drop_no_crash(launch_node, ros_node):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    from contwrench_ros.nodes.polling import InputReader

    node = ros_node.node
    deep_best_effort = QoSProfile(depth=5000, history=HistoryPolicy.KEEP_LAST,
                                  reliability=ReliabilityPolicy.BEST_EFFORT)
    wrench_stamps: list[int] = []
    feedback: list[float] = []
    latest: dict[str, dict] = {}

    def on_diagnostics(msg) -> None:
        for status in msg.status:
            for name in ("wrench_estimator", "load_cell_sim"):
                if name in status.name:
                    latest[name] = dict({kv.key: kv.value for kv in status.values},
                                        _level=_level(status), _arrival=time.monotonic())

    # The 1 kHz topics are read raw (only the stamp) and polled outside the executor,
    # which would otherwise wake per message, so this process stays light at 1 kHz.
    reader = InputReader(node)
    wrench_sub = reader.subscribe(WrenchStamped, "wrench", deep_best_effort, raw=True)
    feedback_sub = reader.subscribe(WrenchStamped, "haptic/feedback", QoSProfile(depth=5000),
                                    raw=True)

    def drain() -> None:
        wrench_stamps.extend(_cdr_stamp_ns(raw) for raw in InputReader.take_all(wrench_sub))
        now = time.monotonic()
        feedback.extend(now for _ in InputReader.take_all(feedback_sub))

    node.create_subscription(DiagnosticArray, "diagnostics", on_diagnostics,
                             QoSProfile(depth=50))
    node.create_timer(0.05, drain)

    estimator = launch_node("wrench_estimator", parameters={"max_output_age": 0.0})
    bridge = launch_node("haptic_bridge", parameters={"start_enabled": True})
    # start the source only once the estimator runs (its first diagnostics)
    assert ros_node.spin_until(lambda: "wrench_estimator" in latest, timeout=120.0), \
        "estimator published no diagnostics"
    samples = int(round(SOAK_SECONDS * RATE))
    sim = launch_node("load_cell_sim", parameters={
        "mode": "synthetic", "scenario": "sweep", "rate": RATE, "duration": SOAK_SECONDS,
        "loop": False, "wait_for_subscribers": 1, "max_publish_lag": 0.0})

    def sim_finished() -> bool:
        values = latest.get("load_cell_sim", {})
        return values.get("finished") == "true"

    assert ros_node.spin_until(sim_finished, timeout=SOAK_SECONDS * 4 + 120.0), \
        f"simulator did not finish its {SOAK_SECONDS:g} s scenario: {latest.get('load_cell_sim')}"
    t_done = time.monotonic()
    # let the estimator report after the last sample (it goes STALE: no more input)
    assert ros_node.spin_until(
        lambda: latest["wrench_estimator"]["_arrival"] > t_done + 0.5
        and latest["wrench_estimator"]["_level"] == 3, timeout=60.0), latest["wrench_estimator"]
    alive = {p.label: p.poll() is None for p in (sim, estimator, bridge)}
    drain()
    reader.destroy()
    sim_values, est_values = latest["load_cell_sim"], latest["wrench_estimator"]

    published_by_sim = int(sim_values["published"])
    published = int(est_values["published"])
    rejected = int(est_values["rejected_total"])
    received = int(est_values["joint_forces_received"])
    rejections = {k: v for k, v in est_values.items() if k.startswith("rejected/")}
    # without their overload bounds neither may skip or drop anything (issue 19)
    skipped = int(est_values.get("skipped_total", 0))
    dropped_by_sim = int(sim_values.get("late_samples_dropped", 0))
    undelivered = published_by_sim - received       # DDS (best effort): the machine's, printed
    unaccounted = received - published - rejected - skipped   # the estimator's own: must be 0
    stamps = np.asarray(wrench_stamps, dtype=np.int64)
    first = stamps.min() if stamps.size else 0
    fb = np.asarray(feedback)
    print(f"\nsoak {SOAK_SECONDS:g} s at {RATE:g} Hz: sim published {published_by_sim}, "
          f"estimator published {published}, rejected {rejected} {rejections}, "
          f"skipped (older than max_output_age) {skipped}, dropped late by the simulator "
          f"{dropped_by_sim}, "
          f"not delivered by DDS {undelivered}; received by the estimator: joint forces "
          f"{est_values.get('joint_forces_received')}, configurations "
          f"{est_values.get('configurations_received')}; wrenches seen here {stamps.size} "
          f"({np.unique(stamps).size} distinct); haptic/feedback seen here {fb.size}"
          + (f" ({(fb.size - 1) / (fb[-1] - fb[0]):.0f} Hz)" if fb.size > 1 else ""))

    # stop first, so that a failed count below still reports how they exit
    exit_codes = {proc.label: launch_node.stop(proc, timeout=20.0)
                  for proc in (sim, estimator, bridge)}
    period = int(NS / RATE)
    problems = []
    if not all(alive.values()):
        problems.append(f"not alive at the end: {alive}")
    if any(code != 0 for code in exit_codes.values()):
        problems.append(f"exit codes on SIGINT (-9: killed after 20 s): {exit_codes}")
    if published_by_sim != samples or dropped_by_sim:
        problems.append(f"simulator published {published_by_sim} and dropped {dropped_by_sim} "
                        f"of {samples}: {sim_values}")
    if skipped:
        problems.append(f"estimator skipped {skipped} samples with max_output_age 0")
    if unaccounted != 0:
        problems.append(f"{unaccounted} of the {received} joint-force samples the estimator received are "
                        f"neither published, rejected nor skipped: {est_values}")
    if undelivered < 0:
        problems.append(f"the estimator received {received} samples, more than the {published_by_sim} "
                        "published")
    # Pairing rejections only; where DDS delivered everything, only the very first samples
    # (before any configuration arrived: discovery completes topic by topic).
    pairing = {"rejected/no_configuration", "rejected/no_matching_configuration"}
    if not set(rejections) <= pairing:
        problems.append(f"rejected by the estimator for other reasons than pairing: {rejections}")
    configurations_complete = int(est_values.get("configurations_received", -1)) >= published_by_sim
    if undelivered == 0 and configurations_complete and rejected > STARTUP_REJECTIONS_ALLOWED:
        problems.append(f"every sample delivered, yet {rejected} rejected: {rejections}")
    if published == 0:
        problems.append("the estimator published nothing")
    if np.unique(stamps).size != stamps.size:
        problems.append("a sample gave more than one wrench")
    if not np.all((stamps - first) % period == 0):
        problems.append("a wrench stamp that is no sample's")
    if fb.size == 0:
        problems.append("no haptic/feedback")
    assert not problems, "; ".join(problems)
