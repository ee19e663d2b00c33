"""wrench_estimator under overload (issue 19): stay current, skip what is too old, count it.

The estimator runs as a process (``configuration_source: joint_positions``,
so one topic carries a whole sample); this test publishes joint forces
faster than it can answer, or with stamps already too old, and reads the
wrenches with their reception times (the middleware's, so that this
process's own scheduling does not enter) and the estimator's diagnostics.
"""
from __future__ import annotations

import os
import signal
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState

from contwrench_ros.models.constant_curvature.kinematics import joint_values
from contwrench_ros.nodes.polling import InputReader, sensor_data_qos
from contwrench_ros.core.robot import load_preset
from contwrench_ros.models.constant_curvature.statics import joint_forces_for_wrench

ROBOT = load_preset("xu_simaan_2010")
PSI = np.array([np.pi / 2 - 0.5, 0.3, np.pi / 2 - 0.4, 1.0, np.pi / 2 - 0.6, 2.0])
WRENCH = np.array([0.3, -0.2, 0.5, 0.002, 0.001, -0.003])
TAU = joint_forces_for_wrench(ROBOT, PSI, WRENCH)
Q = joint_values(ROBOT, PSI)
NS = 1_000_000_000


def _stamp(msg) -> int:
    return msg.header.stamp.sec * NS + msg.header.stamp.nanosec


class Harness:
    """A joint-force publisher and a polled wrench reader (with reception times) on the test node."""

    def __init__(self, ros_node) -> None:
        self.ros = ros_node
        node = ros_node.node
        self.pub = node.create_publisher(JointState, "joint_forces", qos_profile_sensor_data)
        self.reader = InputReader(node)
        self.wrench_sub = self.reader.subscribe(WrenchStamped, "wrench", sensor_data_qos(20000))
        self.wrenches: list[tuple[int, int, np.ndarray]] = []  # (stamp, received ns, wrench)
        self.diagnostics = ros_node.collect("diagnostics", DiagnosticArray, 10)
        self.msg = JointState(name=list(ROBOT.joint_names), effort=TAU.tolist(), position=Q.tolist())

    def start(self, launch_node, **parameters):
        proc = launch_node("wrench_estimator", parameters={"configuration_source": "joint_positions",
                                                           **parameters})
        node = self.ros.node
        assert self.ros.spin_until(lambda: node.count_publishers("wrench") > 0
                                   and node.count_subscribers("joint_forces") > 0,
                                   timeout=20.0), launch_node.read_log(proc)
        self.ros.spin_for(0.5)
        return proc

    def send(self, stamp_ns: int) -> None:
        self.msg.header.stamp.sec, self.msg.header.stamp.nanosec = divmod(stamp_ns, NS)
        self.pub.publish(self.msg)

    def read(self) -> None:
        for msg, received in InputReader.take_all_received(self.wrench_sub):
            w = msg.wrench
            self.wrenches.append((_stamp(msg), received, np.array(
                [w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z])))

    def settle(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ros.spin_for(0.05)
            self.read()

    def counts(self) -> dict[str, str]:
        """The values of a diagnostics report made after everything sent was handled."""
        n = len(self.diagnostics)
        assert self.ros.spin_until(lambda: len(self.diagnostics) >= n + 2, timeout=10.0)
        return {kv.key: kv.value for kv in self.diagnostics[-1].status[0].values}


def _wait_stopped(pid: int, timeout: float = 2.0) -> bool:
    """True once every thread of ``pid`` is in the stopped state (``T`` in /proc), within ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        states = []
        for task in os.listdir(f"/proc/{pid}/task"):
            try:
                with open(f"/proc/{pid}/task/{task}/stat") as f:
                    states.append(f.read().rsplit(")", 1)[1].split()[0])
            except FileNotFoundError:
                continue
        if states and all(state in ("T", "t") for state in states):
            return True
        time.sleep(0.001)
    return False


def test_burst_after_a_stall_answers_the_newest_and_counts_the_rest(launch_node, ros_node):
    """The estimator is stopped (SIGSTOP) while hundreds of samples are published, then resumed.

    Afterwards the first wrench it publishes is within max_output_age of the
    resumption, the newest sample is answered, nothing older than the bound
    is published, and the diagnostics count every sample received.
    """
    h = Harness(ros_node)
    max_age = 0.1
    proc = h.start(launch_node, max_output_age=max_age)
    for _ in range(20):  # steady input first: the node measures its cost per sample
        h.send(time.time_ns())
        h.settle(0.01)
    h.settle(0.3)
    before = len(h.wrenches)
    os.kill(proc.pid, signal.SIGSTOP)
    try:
        # SIGSTOP is delivered asynchronously: a sample sent before every thread has stopped can
        # still be answered at once (then it is no part of the burst), so wait for the stop
        assert _wait_stopped(proc.pid), "the estimator did not stop on SIGSTOP"
        stamps = []
        # 450 samples at about 3 kHz over 150 ms: while the process is stopped its middleware
        # threads are too, so the transport buffers (about 500 such messages here) hold them
        while len(stamps) < 450:
            stamp = time.time_ns()
            h.send(stamp)
            stamps.append(stamp)
            while time.time_ns() < stamp + 333_000:
                pass
        time.sleep(0.02)
        resumed = time.time_ns()
    finally:
        os.kill(proc.pid, signal.SIGCONT)
    h.settle(1.5)
    values = h.counts()
    assert proc.poll() is None, launch_node.read_log(proc)
    summary = " ".join(f"{k}={v}" for k, v in values.items() if k.startswith(("skipped", "published", "joint_forces_rec")))
    burst = set(stamps)
    after = [w for w in h.wrenches[before:] if w[0] in burst]  # a late warm-up wrench is not one
    assert after, summary
    got = [s for s, _, _ in after]
    # published in order, each at most once, the right wrench
    assert got == sorted(set(got)), summary
    for _, _, w in after:
        np.testing.assert_allclose(w, WRENCH, rtol=0, atol=1e-6)
    # nothing older than the bound at the resumption, and the newest sample is answered
    assert got[0] >= resumed - int(max_age * NS), ((resumed - got[0]) / 1e6, summary)
    assert got[-1] == stamps[-1], ((stamps[-1] - got[-1]) / 1e6, summary)
    ages = np.array([(r - s) / NS for s, r, _ in after])
    assert ages.max() <= max_age + 0.05, (np.percentile(ages, [50, 99, 100]), summary)
    # the rest is counted: every sample the estimator received is published, skipped or rejected
    skipped = int(values["skipped_total"])
    assert int(values["skipped/backlog"]) > 0, summary  # the part of the burst already too old
    assert sum(int(values[f"skipped/{r}"]) for r in ("backlog", "behind", "expired")) == skipped
    assert int(values["joint_forces_received"]) == (int(values["published"]) + skipped
                                                    + int(values["rejected_total"])), summary
    assert len(got) < len(stamps)


def test_samples_older_than_max_output_age_are_skipped_by_reason(launch_node, ros_node):
    """Interleaved: a fresh sample, and one stamped 0.3 s ago (on this clock): only the fresh answered."""
    h = Harness(ros_node)
    proc = h.start(launch_node, max_output_age=0.02)
    fresh, old = [], []
    for _ in range(100):
        now = time.time_ns()
        h.send(now - 300_000_000)
        old.append(now - 300_000_000)
        h.send(now)
        fresh.append(now)
        h.settle(0.01)
    h.settle(0.5)
    values = h.counts()
    got = {s for s, _, _ in h.wrenches}
    assert not got & set(old), "a sample older than max_output_age was published"
    assert len(got & set(fresh)) >= 80, (len(got), values, launch_node.read_log(proc))
    # the old ones (a fresh one too, when the machine stalls the node past 20 ms)
    assert 95 <= int(values["skipped/backlog"]) <= 110, values
    assert len(got) + int(values["skipped_total"]) == int(values["joint_forces_received"]), values
    assert int(values["rejected_total"]) == 0, values  # skipped, not rejected (its stamp is never checked)


def test_reception_reference_ignores_old_stamps(launch_node, ros_node):
    """output_age_reference 'reception': samples stamped 0.3 s ago but received now are answered."""
    h = Harness(ros_node)
    h.start(launch_node, max_output_age=0.02, output_age_reference="reception")
    sent = []
    for _ in range(50):
        stamp = time.time_ns() - 300_000_000
        h.send(stamp)
        sent.append(stamp)
        h.settle(0.01)
    h.settle(0.5)
    values = h.counts()
    got = {s for s, _, _ in h.wrenches}
    # with the stamp reference all would be skipped; on a loaded machine some wait longer
    # than 20 ms in the estimator: counted, not lost
    assert len(got & set(sent)) >= 25, (len(got), values)
    assert len(got) + int(values["skipped_total"]) == int(values["joint_forces_received"]), values
