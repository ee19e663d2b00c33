"""Conversions between ROS messages and the numpy arrays of the mechanics core.

* :class:`NameOrder` maps the ``name`` array of a sensor_msgs/JointState to
  the canonical order (backbones ``seg1_b1, seg1_b2, ...`` or configuration
  ``theta_1, delta_1, ...``, see docs/conventions.md; the class lives in
  :mod:`contwrench_ros.core.names`, shared with the bag reader). A message without
  names is taken in canonical order; one that cannot be matched raises
  :class:`MessageError` with a short ``reason`` (counted by the node) and a
  ``detail`` saying what was wrong.
* :func:`stamp_to_ns` / :func:`ns_to_stamp` convert header stamps.
* :func:`wrench_to_msg` / :func:`wrench_from_msg` convert
  geometry_msgs/WrenchStamped to and from ``[fx, fy, fz, mx, my, mz]``.

Only message classes are imported here (no DDS is needed).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
from builtin_interfaces.msg import Time as TimeMsg
from geometry_msgs.msg import WrenchStamped

from contwrench_ros.core.units import NS_PER_S
from contwrench_ros.core.names import MessageError, NameOrder

__all__ = [
    "MessageError",
    "NameOrder",
    "stamp_to_ns",
    "ns_to_stamp",
    "wrench_to_msg",
    "fill_wrench",
    "wrench_from_msg",
]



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
