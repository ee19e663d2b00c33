"""Conversions between ROS messages and the numpy arrays of the mechanics core.

* :class:`NameOrder` maps the ``name`` array of a sensor_msgs/JointState to
  the canonical order (backbones ``seg1_b1, seg1_b2, ...`` or configuration
  ``theta_1, delta_1, ...``, see design/interfaces.md). A message without
  names is taken in canonical order; one that cannot be matched raises
  :class:`MessageError` with a short ``reason`` (counted by the node) and a
  ``detail`` saying what was wrong.
* :func:`stamp_to_ns` / :func:`ns_to_stamp` convert header stamps.
* :func:`wrench_to_msg` / :func:`wrench_from_msg` convert
  geometry_msgs/WrenchStamped to and from ``[fx, fy, fz, mx, my, mz]``.

Only message classes are imported here (no DDS is needed).
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from builtin_interfaces.msg import Time as TimeMsg
from geometry_msgs.msg import WrenchStamped

__all__ = [
    "MessageError",
    "NameOrder",
    "stamp_to_ns",
    "ns_to_stamp",
    "wrench_to_msg",
    "fill_wrench",
    "wrench_from_msg",
]

NS_PER_S = 1_000_000_000
_CACHE_SIZE = 16


class MessageError(ValueError):
    """A message that cannot be used: ``reason`` (a short key) and ``detail``."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


class NameOrder:
    """Reorders named JointState arrays into ``canonical`` order.

    ``limit`` bounds the absolute value of every entry (larger values are
    rejected as ``out_of_range``); ``what`` names the data in messages.
    Permutations are cached per name list, so a steady stream costs one dict
    lookup per message.
    """

    def __init__(self, canonical: Sequence[str], what: str, limit: float) -> None:
        names = [str(n) for n in canonical]
        if not names:
            raise ValueError(f"{what}: the list of names is empty")
        if len(set(names)) != len(names):
            raise ValueError(f"{what}: duplicate names in {names}")
        self.canonical = tuple(names)
        self.what = what
        self.limit = float(limit)
        self._index = {n: i for i, n in enumerate(names)}
        self._cache: dict[tuple[str, ...], tuple[np.ndarray, tuple[int, ...]]] = {}

    @property
    def size(self) -> int:
        return len(self.canonical)

    def permutation(self, names: Sequence[str]) -> np.ndarray | None:
        """Index array p with ``canonical_values = values[p]``; None for no names."""
        found = self._lookup(names)
        return None if found is None else found[0]

    def _lookup(self, names: Sequence[str]) -> tuple[np.ndarray, tuple[int, ...]] | None:
        """The cached permutation of ``names`` as an array and as a tuple of ints."""
        if len(names) == 0:
            return None
        key = tuple(names)
        found = self._cache.get(key)
        if found is not None:
            return found
        seen: set[str] = set()
        duplicates = sorted({n for n in key if n in seen or seen.add(n)})
        if duplicates:
            raise MessageError("duplicate_name", f"{self.what}: duplicate names {duplicates}")
        unknown = [n for n in key if n not in self._index]
        if unknown:
            raise MessageError(
                "unknown_name", f"{self.what}: unknown names {unknown[:6]} "
                f"(expected {list(self.canonical)})")
        missing = [n for n in self.canonical if n not in seen]
        if missing:
            raise MessageError("missing_name", f"{self.what}: names {missing} missing")
        order = tuple(key.index(n) for n in self.canonical)
        if len(self._cache) >= _CACHE_SIZE:
            self._cache.clear()
        found = self._cache[key] = (np.array(order, dtype=np.intp), order)
        return found

    def values(self, names: Sequence[str], data, field: str) -> np.ndarray:
        """Canonical-order float array of ``data`` (a JointState field named ``field``).

        Works on the message's own sequence (``array.array`` in rclpy) with
        Python floats: at 1 kHz, a handful of numpy calls per field would cost
        more than the reordering itself.
        """
        size = len(data)
        if size == 0:
            raise MessageError("empty", f"{self.what}: '{field}' is empty "
                               f"(expected {self.size} values)")
        found = self._lookup(names)
        if found is None:
            if size != self.size:
                raise MessageError("wrong_length", f"{self.what}: '{field}' has {size} "
                                   f"values, expected {self.size} (no names given)")
            values = [float(v) for v in data]
        else:
            if size != len(names):
                raise MessageError("wrong_length", f"{self.what}: '{field}' has {size} "
                                   f"values for {len(names)} names")
            values = [float(data[i]) for i in found[1]]
        limit = self.limit
        if not all(-limit <= v <= limit for v in values):  # NaN fails every comparison
            if not all(math.isfinite(v) for v in values):
                raise MessageError("non_finite", f"{self.what}: '{field}' contains NaN or inf")
            raise MessageError("out_of_range", f"{self.what}: '{field}' has a value beyond "
                               f"{limit:g} (largest |value| {max(map(abs, values)):.3g})")
        return np.array(values)


def stamp_to_ns(stamp) -> int:
    """Integer nanoseconds of a builtin_interfaces/Time."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def ns_to_stamp(nanoseconds: int) -> TimeMsg:
    """builtin_interfaces/Time of integer nanoseconds (>= 0)."""
    return TimeMsg(sec=int(nanoseconds // NS_PER_S), nanosec=int(nanoseconds % NS_PER_S))


def wrench_to_msg(wrench, stamp_ns: int, frame_id: str) -> WrenchStamped:
    """WrenchStamped of ``wrench`` = [fx, fy, fz, mx, my, mz] (N, N m)."""
    w = [float(v) for v in wrench]
    if len(w) != 6:
        raise ValueError(f"wrench: expected 6 values, got {len(w)}")
    msg = WrenchStamped()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame_id
    f, t = msg.wrench.force, msg.wrench.torque
    f.x, f.y, f.z, t.x, t.y, t.z = w
    return msg


def fill_wrench(msg: WrenchStamped, wrench: Sequence[float], stamp_ns: int) -> WrenchStamped:
    """Overwrite stamp and wrench of an existing message (no allocation; frame_id kept).

    A node may reuse one message per publisher: ``publish`` serializes it at once.
    """
    stamp = msg.header.stamp
    stamp.sec, stamp.nanosec = divmod(int(stamp_ns), NS_PER_S)
    f, t = msg.wrench.force, msg.wrench.torque
    f.x, f.y, f.z, t.x, t.y, t.z = wrench
    return msg


def wrench_from_msg(msg: WrenchStamped) -> np.ndarray:
    """[fx, fy, fz, mx, my, mz] of a WrenchStamped."""
    f, t = msg.wrench.force, msg.wrench.torque
    return np.array([f.x, f.y, f.z, t.x, t.y, t.z], dtype=float)
