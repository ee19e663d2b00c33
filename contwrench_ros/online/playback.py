"""The ``load_cell_sim`` node's schedule and sources without rclpy.

* :class:`SyntheticScenario` precomputes a scenario of
  :mod:`contwrench_ros.sim.scenarios` (forward statics (13) of Xu & Simaan
  2010 plus a load-cell model) and says when sample k is due.
* :class:`BagStream` streams ``/joint_forces``, ``/configuration`` and
  ``/wrench_truth`` of a bag, one pending message at a time, at the recorded
  timing divided by ``rate_factor``, looping.
* :class:`Playback` publishes by schedule: each tick publishes every item
  whose time has passed (at most :data:`MAX_BURST`); an item due longer ago
  than ``max_publish_lag`` is dropped and counted instead of sent in a burst;
  a stall longer than :data:`MAX_LAG_S` restarts the schedule; a clock that
  jumps back starts it again. Its counts are the node's diagnostics.

The node fills and publishes the ROS messages (its ``publish`` callbacks).
"""
from __future__ import annotations

import math
from typing import Any, Callable, Iterator, Mapping, Protocol

import numpy as np

from contwrench_ros.core.units import NS_PER_S

MAX_BURST = 2000  # items per tick at most, so the executor stays responsive
MAX_LAG_S = 1.0   # further behind schedule than this: restart the schedule (counted)


class ParameterError(ValueError):
    """A parameter value the node cannot start with; the message names it."""


class Source(Protocol):
    """What :class:`Playback` plays: the next item's schedule offset, or dropping it."""

    def peek(self, loop: bool) -> int | None:
        """Schedule offset [ns] of the next item from the start; None at the end (no loop)."""

    def drop(self) -> None:
        """Skip the next item (too late)."""


class SyntheticScenario:
    """Precomputed scenario arrays (tau, q, psi, wrench) and the time sample k is due."""

    def __init__(self, p: Mapping[str, Any], progress: Callable[[int, int], None] | None = None) -> None:
        from contwrench_ros.core.robot import RobotDescriptionError, load_preset, load_robot
        from contwrench_ros.models import get_model
        from contwrench_ros.sim.scenarios import LoadCellModel, ScenarioError

        try:
            robot = load_preset() if p["robot_file"] == "" else load_robot(p["robot_file"])
        except RobotDescriptionError as exc:
            raise ParameterError(f"robot_file: {exc}") from None
        if p["model"]:
            robot = robot.replace(model=get_model(p["model"]).name)  # unknown: ValueError listing the models
        tool = list(p["tool_offset"])
        if len(tool) != 3 or not all(math.isfinite(v) for v in tool):
            raise ParameterError(f"tool_offset: expected 3 finite numbers [m], got {tool}")
        from contwrench_ros.online.simulator_parameters import realism_from_parameters
        from contwrench_ros.sim.realism import realistic_scenario

        try:
            realism = realism_from_parameters(p)
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        try:
            samples = realistic_scenario(
                p["scenario"], robot, realism, rate=p["rate"], duration=p["duration"] or None,
                load_cell=LoadCellModel(noise_std=p["noise_std"], resolution=p["resolution"],
                                        friction=p["friction"]),
                seed=p["seed"], preload=p["preload"], tool_offset=tool, solve_rate=p["solve_rate"],
                progress=progress)
        except ScenarioError as exc:
            raise ParameterError(str(exc)) from None
        self.robot = robot
        self.count = len(samples)
        self.rate = float(p["rate"])
        self.tau = np.ascontiguousarray(samples.tau)
        self.q = np.ascontiguousarray(samples.q)
        self.psi = np.ascontiguousarray(samples.psi)
        self.wrench = samples.wrench.tolist()
        self.next_index = 0  # counts over loops
        self.description = (f"scenario {p['scenario']}: {self.count} samples at {self.rate:g} Hz "
                            f"({self.count / self.rate:g} s), robot {robot.name} ({robot.model} model makes the "
                            f"data), noise_std {p['noise_std']:g} N, seed {p['seed']}"
                            + (f", realism {realism}" if realism.active else ""))

    def offset_ns(self, k: int) -> int:
        """Schedule time of sample k from the start [ns] (k counts over loops)."""
        return (k * NS_PER_S) // int(self.rate) if self.rate.is_integer() else int(k * NS_PER_S / self.rate)

    def peek(self, loop: bool) -> int | None:
        if not loop and self.next_index >= self.count:
            return None
        return self.offset_ns(self.next_index)

    def drop(self) -> None:
        self.next_index += 1

    @property
    def loops(self) -> int:
        return self.next_index // self.count


class BagStream:
    """Streams a bag with ``bags.iter_messages``; one pending (topic, log ns, raw message) at a time."""

    TOPICS = ("joint_forces", "configuration", "wrench_truth")

    def __init__(self, p: Mapping[str, Any]) -> None:
        from contwrench_ros.io.bags import BagError, read_bag

        self.path = p["bag_path"]
        if not self.path:
            raise ParameterError("bag_path: must name a rosbag2 directory in bag mode")
        try:  # check the bag once and learn its topics and time span
            info = read_bag(self.path, topics=[])
        except BagError as exc:
            raise ParameterError(f"bag_path: {exc}") from None
        self.topics: dict[str, str] = {}
        for topic in info.topics:
            last = topic.rsplit("/", 1)[-1]
            if last in self.TOPICS and last not in self.topics.values():
                self.topics[topic] = last
        if "joint_forces" not in self.topics.values() or "configuration" not in self.topics.values():
            raise ParameterError(f"bag_path: {self.path}: needs /joint_forces and /configuration "
                                 f"(topics in the bag: {sorted(info.topics)})")
        self.rate_factor = float(p["rate_factor"])
        self.restamp = bool(p["restamp"])
        self.messages: Iterator | None = None
        self.pending: tuple[str, int, Any] | None = None
        self.first_log_ns: int | None = None
        self.last_log_ns = 0
        self.loop_base_ns = 0  # schedule offset of the current pass [ns]
        self.loops = 0
        self.count = sum(info.message_counts.get(t, 0) for t in self.topics)
        self.samples_per_pass = max(info.message_counts.get(t, 0) for t, kind in self.topics.items()
                                    if kind == "joint_forces")
        self.description = (f"bag {self.path}: {self.count} messages on {', '.join(sorted(self.topics))}, "
                            f"rate_factor {self.rate_factor:g}, restamp {str(self.restamp).lower()}")

    def _open(self) -> None:
        from contwrench_ros.io.bags import iter_messages

        self.messages = iter_messages(self.path, list(self.topics))

    def peek(self, loop: bool) -> int | None:
        """Schedule offset [ns] of the pending message, reading one if needed; None at the end."""
        while self.pending is None:
            if self.messages is None:
                self._open()
            try:
                item = next(self.messages)
            except StopIteration:
                self.messages = None
                if not loop or self.first_log_ns is None:
                    return None
                span = self.last_log_ns - self.first_log_ns
                samples = self.samples_per_pass
                period = span // (samples - 1) if samples > 1 else NS_PER_S
                self.loop_base_ns += int((span + max(period, 1)) / self.rate_factor)
                self.loops += 1
                self.first_log_ns = None
                continue
            _, log_ns, _ = item
            if self.first_log_ns is None:
                self.first_log_ns = log_ns
            self.last_log_ns = log_ns
            self.pending = item
        _, log_ns, _ = self.pending
        return self.loop_base_ns + int((log_ns - self.first_log_ns) / self.rate_factor)

    def drop(self) -> None:
        self.pending = None

    def take(self) -> tuple[str, Any]:
        """(kind, plain dict of :func:`contwrench_ros.io.bags.to_plain`) of the pending message."""
        from contwrench_ros.io.bags import to_plain

        topic, _log_ns, raw = self.pending
        self.pending = None
        return self.topics[topic], to_plain(raw)


class Playback:
    """The schedule of one source on the node clock, and its counts (see the module docstring)."""

    def __init__(self, source: Source, publish: Callable[[int], None], loop: bool, max_lag_ns: int) -> None:
        """``publish(due_ns)`` publishes the source's next item (and moves past it)."""
        self.source, self.publish, self.loop, self._max_lag_ns = source, publish, loop, max_lag_ns
        self.start_ns: int | None = None  # schedule origin on the node clock
        self.published = 0
        self.finished = False
        self.schedule_restarts = 0
        self.late_dropped = 0  # items due more than max_publish_lag ago: not sent (issue 19)
        self.clock_jumps = 0
        self.max_lag_ns = 0
        self._last_now_ns = 0

    def tick(self, now_ns: int, ready: Callable[[], bool] = lambda: True) -> bool:
        """Publish what is due at ``now_ns``; False when the schedule has not started (``ready()`` False)."""
        if now_ns <= 0:  # use_sim_time before the first /clock message
            return False
        if now_ns < self._last_now_ns:  # clock jumped back (a looped /clock): restart
            self.clock_jumps += 1
            self.start_ns = None
        self._last_now_ns = now_ns
        if self.finished:
            return True
        if self.start_ns is None:
            if not ready():
                return False
            offset = self.source.peek(self.loop)
            self.start_ns = now_ns - (0 if offset is None else offset)
        self._publish_due(now_ns)
        return True

    def _behind(self, now_ns: int, due_ns: int) -> bool:
        lag = now_ns - due_ns
        self.max_lag_ns = max(self.max_lag_ns, lag)
        if lag > MAX_LAG_S * NS_PER_S:  # stalled (e.g. suspended): do not flood; restart
            self.schedule_restarts += 1
            self.start_ns = now_ns - (due_ns - self.start_ns)
            return True
        return False

    def _publish_due(self, now_ns: int) -> None:
        src = self.source
        burst = 0
        while burst < MAX_BURST:
            offset = src.peek(self.loop)
            if offset is None:
                self.finished = True
                return
            due_ns = self.start_ns + offset
            if due_ns > now_ns:
                return
            if burst == 0 and self._behind(now_ns, due_ns):
                due_ns = self.start_ns + offset
            if self._max_lag_ns and now_ns - due_ns > self._max_lag_ns:  # late: drop, no burst
                src.drop()
                self.late_dropped += 1
                continue
            self.publish(due_ns)
            self.published += 1
            burst += 1

    def report(self, rate_hz: float) -> dict[str, str]:
        """The schedule's diagnostics values (strings); resets the largest lag."""
        values = {
            "published": str(self.published),
            "publish_rate_hz": f"{rate_hz:.1f}",
            "finished": str(self.finished).lower(),
            "max_lag_ms": f"{self.max_lag_ns / 1e6:.3f}",
            "schedule_restarts": str(self.schedule_restarts),
            "late_samples_dropped": str(self.late_dropped),
            "max_publish_lag_s": f"{self._max_lag_ns / NS_PER_S:g}",
            "clock_jumps": str(self.clock_jumps),
        }
        self.max_lag_ns = 0
        return values
