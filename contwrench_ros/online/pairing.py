"""Time pairing, tare and low-pass filtering for the online wrench estimator.

Pure logic (numpy only, no rclpy) behind the ``wrench_estimator`` node, so
that every rule about time can be tested without ROS:

* :class:`StampGate` checks the stamps of one input stream: zero stamps,
  duplicates and small steps backwards are rejected; a step backwards larger
  than ``jump_threshold`` is a *time jump* (a looped bag played with
  ``use_sim_time``), which restarts the stream instead of being rejected.
* :class:`ConfigurationBuffer` keeps the recent configurations psi and pairs
  a joint-force stamp with the configuration nearest in time, within
  ``max_time_difference``; a configuration that arrived more than
  ``configuration_timeout`` ago (node clock) is stale and pairs with nothing.
* :class:`TareAverager` averages the next N estimates into an offset that is
  subtracted afterwards (the sensed wrench W_s of (16)/(17) of Xu & Simaan
  2010 then reads zero in the tare pose).
* :class:`LowPassFilter` is a first-order low-pass on the sample stamps.
* :class:`ReasonCounter` counts rejected inputs by reason.

All times are integer nanoseconds (ROS stamps) so that nothing loses
resolution; durations given to constructors are seconds.
"""
from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass
from typing import Iterator, Sequence

import numpy as np

from contwrench_ros.core.filters import first_order_alpha
from contwrench_ros.core.units import NS_PER_S

__all__ = [
    "NS_PER_S",
    "ACCEPTED",
    "TIME_JUMP",
    "StampGate",
    "ConfigurationBuffer",
    "Pairing",
    "TareAverager",
    "LowPassFilter",
    "ReasonCounter",
    "wrench_is_plausible",
]

ACCEPTED = ""
TIME_JUMP = "time_jump"


def _seconds_to_ns(seconds: float, what: str, *, allow_zero: bool = False) -> int:
    value = float(seconds)
    if not math.isfinite(value) or value < 0.0 or (value == 0.0 and not allow_zero):
        raise ValueError(f"{what}: must be a finite number {'>=' if allow_zero else '>'} 0 s, "
                         f"got {seconds!r}")
    return int(round(value * NS_PER_S))


class StampGate:
    """Stamp checks of one input stream (header stamps in ns).

    :meth:`check` returns ``''`` for a usable stamp, :data:`TIME_JUMP` for a
    stamp more than ``jump_threshold`` older than the previous one (the stream
    restarts from it; the caller should reset what depends on time), or a
    rejection reason: ``zero_stamp``, ``duplicate_stamp``, ``backwards_stamp``.
    Rejected stamps do not change the state.
    """

    def __init__(self, jump_threshold: float = 1.0) -> None:
        self.jump_threshold_ns = _seconds_to_ns(jump_threshold, "jump_threshold")
        self.last_ns: int | None = None
        self.jumps = 0

    def check(self, stamp_ns: int) -> str:
        if stamp_ns <= 0:
            return "zero_stamp"
        last = self.last_ns
        if last is not None:
            if stamp_ns == last:
                return "duplicate_stamp"
            if stamp_ns < last:
                if last - stamp_ns > self.jump_threshold_ns:
                    self.last_ns = stamp_ns
                    self.jumps += 1
                    return TIME_JUMP
                return "backwards_stamp"
        self.last_ns = stamp_ns
        return ACCEPTED

    def reset(self) -> None:
        self.last_ns = None


@dataclass(frozen=True)
class PairResult:
    """Outcome of :meth:`Pairing.pair`: ``reason`` is '' when ``psi`` is usable."""

    reason: str
    psi: np.ndarray | None = None
    configuration_stamp_ns: int = 0

    @property
    def ok(self) -> bool:
        return self.reason == ACCEPTED


class ConfigurationBuffer:
    """Recent configurations psi in increasing stamp order (bounded)."""

    def __init__(self, capacity: int = 1000) -> None:
        if capacity < 1:
            raise ValueError(f"capacity: must be >= 1, got {capacity}")
        self._stamps: deque[int] = deque(maxlen=capacity)
        self._values: deque[np.ndarray] = deque(maxlen=capacity)

    def __len__(self) -> int:
        return len(self._stamps)

    def append(self, stamp_ns: int, psi: np.ndarray) -> None:
        """Add a sample; its stamp must be newer than every stored one."""
        if self._stamps and stamp_ns <= self._stamps[-1]:
            raise ValueError(f"stamp {stamp_ns} ns is not newer than {self._stamps[-1]} ns")
        self._stamps.append(stamp_ns)
        self._values.append(psi)

    def clear(self) -> None:
        self._stamps.clear()
        self._values.clear()

    def discard_newer_than(self, stamp_ns: int) -> int:
        """Drop samples stamped after ``stamp_ns``; returns how many."""
        dropped = 0
        while self._stamps and self._stamps[-1] > stamp_ns:
            self._stamps.pop()
            self._values.pop()
            dropped += 1
        return dropped

    @property
    def newest_stamp_ns(self) -> int | None:
        return self._stamps[-1] if self._stamps else None

    def nearest(self, stamp_ns: int) -> tuple[int, np.ndarray] | None:
        """(stamp, psi) nearest to ``stamp_ns``, searching back from the newest."""
        if not self._stamps:
            return None
        best = None
        best_dt = None
        # Stamps increase; the query is usually near the newest, so walk back
        # until the distance starts to grow.
        for i in range(len(self._stamps) - 1, -1, -1):
            dt = abs(self._stamps[i] - stamp_ns)
            if best_dt is not None and dt > best_dt:
                break
            best, best_dt = i, dt
        return self._stamps[best], self._values[best]


class Pairing:
    """Pairs joint-force samples with the configuration nearest in time.

    ``max_time_difference`` (s): largest |stamp difference| of a pair.
    ``configuration_timeout`` (s): a configuration received (node clock) longer
    ago than this is stale: no pair, reason ``stale_configuration``.
    ``jump_threshold`` (s): a stamp this much older than the previous one of
    the same stream is a time jump (see :class:`StampGate`).
    """

    def __init__(self, max_time_difference: float, configuration_timeout: float,
                 jump_threshold: float = 1.0, capacity: int = 1000) -> None:
        self.max_dt_ns = _seconds_to_ns(max_time_difference, "max_time_difference",
                                        allow_zero=True)
        self.timeout_ns = _seconds_to_ns(configuration_timeout, "configuration_timeout")
        self.buffer = ConfigurationBuffer(capacity)
        self.configuration_gate = StampGate(jump_threshold)
        self.joint_force_gate = StampGate(jump_threshold)
        self.last_arrival_ns: int | None = None

    @property
    def time_jumps(self) -> int:
        return self.configuration_gate.jumps + self.joint_force_gate.jumps

    def configuration_age(self, now_ns: int) -> float | None:
        """Seconds since the newest configuration arrived (None: never)."""
        if self.last_arrival_ns is None:
            return None
        return (now_ns - self.last_arrival_ns) / NS_PER_S

    def add_configuration(self, stamp_ns: int, psi: np.ndarray, now_ns: int) -> str:
        """Store a configuration; '' or TIME_JUMP when stored, else the rejection reason.

        On a time jump the buffer is emptied first, so no pair spans the jump.
        """
        verdict = self.configuration_gate.check(stamp_ns)
        if verdict == TIME_JUMP:
            self.buffer.clear()
        elif verdict != ACCEPTED:
            return verdict
        self.buffer.append(stamp_ns, psi)
        self.last_arrival_ns = now_ns
        return verdict

    def check_joint_forces(self, stamp_ns: int) -> str:
        """Stamp check of a joint-force sample ('' , TIME_JUMP or a rejection reason).

        On a time jump, configurations stamped after the new stamp plus the
        jump threshold (they belong to the time before the jump) are dropped.
        """
        verdict = self.joint_force_gate.check(stamp_ns)
        if verdict == TIME_JUMP:
            self.buffer.discard_newer_than(stamp_ns + self.configuration_gate.jump_threshold_ns)
        return verdict

    def should_wait(self, stamp_ns: int) -> bool:
        """True if a configuration nearer to ``stamp_ns`` may still arrive.

        That is the case while every stored configuration is older than the
        joint-force sample (a publisher that sends joint forces first and the
        configuration of the same instant right after). The caller holds the
        sample until the next configuration or joint-force message.
        """
        newest = self.buffer.newest_stamp_ns
        return newest is not None and newest < stamp_ns

    def hold_remaining_ns(self, held_since_ns: int, now_ns: int) -> int:
        """How much longer [ns] a joint-force sample held since ``held_since_ns`` may wait for a configuration.

        At most ``configuration_timeout`` from when it was held, and no longer
        than the newest configuration stays fresh: past either, a nearer
        configuration can only come too late, and the sample is paired (or
        reported ``stale_configuration``) at once.  0: release it now.
        """
        if self.last_arrival_ns is None:
            return 0
        deadline = min(held_since_ns, self.last_arrival_ns) + self.timeout_ns
        return max(0, deadline - now_ns)

    def pair(self, stamp_ns: int, now_ns: int) -> PairResult:
        """The configuration for a joint-force sample stamped ``stamp_ns``."""
        if self.last_arrival_ns is None or not len(self.buffer):
            return PairResult("no_configuration")
        if now_ns - self.last_arrival_ns > self.timeout_ns:
            return PairResult("stale_configuration")
        found = self.buffer.nearest(stamp_ns)
        assert found is not None
        config_stamp, psi = found
        if abs(config_stamp - stamp_ns) > self.max_dt_ns:
            return PairResult("no_matching_configuration")
        return PairResult(ACCEPTED, psi, config_stamp)

    def reset(self) -> None:
        self.buffer.clear()
        self.configuration_gate.reset()
        self.joint_force_gate.reset()
        self.last_arrival_ns = None


class TareAverager:
    """Averages the next ``samples`` wrenches into an offset (6,) subtracted afterwards."""

    def __init__(self) -> None:
        self.offset = np.zeros(6)
        self.zero = True  # the offset is zeros (no tare yet, or cleared): apply changes nothing
        self._sum = np.zeros(6)
        self._needed = 0
        self._count = 0

    @property
    def active(self) -> bool:
        """True while a tare is collecting samples."""
        return self._needed > 0

    @property
    def progress(self) -> tuple[int, int]:
        return self._count, self._needed

    def start(self, samples: int) -> None:
        if int(samples) < 1:
            raise ValueError(f"tare_samples: must be >= 1, got {samples}")
        self._needed = int(samples)
        self._count = 0
        self._sum = np.zeros(6)

    def add(self, wrench: Sequence[float]) -> bool:
        """Feed one raw (un-tared) estimate; True when this sample completed the tare."""
        if not self.active:
            return False
        self._sum += np.asarray(wrench, float)
        self._count += 1
        if self._count >= self._needed:
            self.offset = self._sum / self._count
            self.zero = not self.offset.any()
            self._needed = 0
            return True
        return False

    def clear(self) -> None:
        """Forget the offset (and any tare in progress)."""
        self.offset = np.zeros(6)
        self.zero = True
        self._needed = 0
        self._count = 0

    def apply(self, wrench: np.ndarray) -> np.ndarray:
        """``wrench`` minus the offset (``wrench`` itself while the offset is zeros: x - 0.0 is x)."""
        return wrench if self.zero else wrench - self.offset


class LowPassFilter:
    """First-order low-pass y += a (x - y), ``a = 1 - exp(-2 pi fc dt)`` on sample stamps.

    ``cutoff`` 0 Hz disables the filter (output = input). The first sample,
    and the first after :meth:`reset`, initialise the state; a sample whose
    stamp is not newer than the previous one leaves the state unchanged.
    """

    def __init__(self, cutoff: float) -> None:
        self.cutoff = cutoff
        self.state: np.ndarray | None = None
        self._last_ns: int | None = None

    @property
    def cutoff(self) -> float:
        return self._cutoff

    @cutoff.setter
    def cutoff(self, value: float) -> None:
        value = float(value)
        if not math.isfinite(value) or value < 0.0:
            raise ValueError(f"filter_cutoff: must be a finite number >= 0 Hz, got {value!r}")
        self._cutoff = value

    def reset(self) -> None:
        self.state = None
        self._last_ns = None

    def update(self, stamp_ns: int, value: np.ndarray) -> np.ndarray:
        x = np.asarray(value, float)
        if self._cutoff == 0.0 or self.state is None or self._last_ns is None:
            self.state = x.copy()
            self._last_ns = stamp_ns
            return self.state.copy()
        dt = (stamp_ns - self._last_ns) / NS_PER_S
        if dt > 0.0:
            a = first_order_alpha(self._cutoff, dt)
            self.state = self.state + a * (x - self.state)
            self._last_ns = stamp_ns
        return self.state.copy()


class ReasonCounter:
    """Counts of rejected inputs by reason (stable order of first occurrence)."""

    def __init__(self) -> None:
        self._counts: Counter[str] = Counter()

    def count(self, reason: str, n: int = 1) -> int:
        """Add ``n`` to ``reason``; its new count."""
        self._counts[reason] += n
        return self._counts[reason]

    def __getitem__(self, reason: str) -> int:
        return self._counts.get(reason, 0)

    def __iter__(self) -> Iterator[str]:
        return iter(self._counts)

    def items(self) -> list[tuple[str, int]]:
        return list(self._counts.items())

    @property
    def total(self) -> int:
        return sum(self._counts.values())


def wrench_is_plausible(wrench, max_force: float, max_torque: float) -> bool:
    """True if ``wrench`` (6,) is finite with |force| <= max_force and |torque| <= max_torque."""
    # an array's own floats (tolist) cost a fraction of a float() per element (once per published sample)
    fx, fy, fz, mx, my, mz = wrench.tolist() if isinstance(wrench, np.ndarray) else (float(v) for v in wrench)
    # hypot does not overflow for finite input; NaN compares False, inf exceeds any limit
    return math.hypot(fx, fy, fz) <= max_force and math.hypot(mx, my, mz) <= max_torque


def pair_nearest(query_ns: np.ndarray, ref_ns: np.ndarray, max_dt_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """Index of the nearest ``ref_ns`` stamp for every ``query_ns`` stamp, and a found mask.

    ``ref_ns`` need not be sorted.  A query without a reference within
    ``max_dt_ns`` gets ``found = False`` (its index is meaningless).  Ties
    take the earlier reference.  Vectorized: O((N + M) log M).
    """
    query = np.asarray(query_ns, dtype=np.int64)
    ref = np.asarray(ref_ns, dtype=np.int64)
    if ref.size == 0:
        return np.zeros(query.shape, np.intp), np.zeros(query.shape, bool)
    order = np.argsort(ref, kind="stable")
    sorted_ref = ref[order]
    right = np.clip(np.searchsorted(sorted_ref, query, side="left"), 0, ref.size - 1)
    left = np.clip(right - 1, 0, ref.size - 1)
    d_left = np.abs(query - sorted_ref[left])
    d_right = np.abs(sorted_ref[right] - query)
    pick = np.where(d_left <= d_right, left, right)
    found = np.minimum(d_left, d_right) <= max_dt_ns
    return order[pick], found
