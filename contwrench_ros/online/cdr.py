"""The two messages of the estimator's 1 kHz path in CDR, read and written without rclpy (issue 24).

At 1 kHz rclpy's ``deserialize_message`` of a sensor_msgs/JointState (a
Python message built field by field) and the conversion of a
geometry_msgs/WrenchStamped inside ``Publisher.publish`` were a large share
of what the estimator spends per sample (docs/performance.md, *The
estimator node's own cost*). Both messages are simple enough to handle as
bytes:

* :class:`JointStateReader` reads ``header.stamp``, ``name``, ``position``
  and ``effort`` of a serialized JointState (little-endian CDR, what Fast
  DDS sends from a little-endian host) into a
  :class:`JointSample`; the ``name`` block is compared as bytes with the
  previous message's, so a steady stream decodes its names once. Anything
  it does not recognise (another encapsulation, a truncated buffer) gives
  None, and the caller deserializes the message the usual way.
* :class:`WrenchStampedWriter` packs ``header`` (stamp, frame_id) and the six
  float64 of a WrenchStamped with CDR's alignment (each primitive aligned to
  its size, counted from the end of the 4-byte encapsulation header), the
  bytes ``Publisher.publish`` sends as they are.

Both are checked against rclpy's own serialization in test/online/test_cdr.py.
"""
from __future__ import annotations

import struct
from typing import Any, Sequence

from contwrench_ros.core.units import NS_PER_S

__all__ = ["JointSample", "JointStateReader", "WrenchStampedWriter", "CDR_LE"]

#: The encapsulation header of little-endian plain CDR (representation id 0x0001, options 0).
CDR_LE = b"\x00\x01\x00\x00"
_LITTLE_ENDIAN = CDR_LE[:2]  # the options (bytes 2, 3) do not change the layout
_HEADER = struct.Struct("<iII")  # header.stamp.sec, header.stamp.nanosec, the frame_id's length
_U32 = struct.Struct("<I")
_ORIGIN = 4  # CDR aligns relative to the end of the encapsulation header
_DOUBLE_SEQUENCES: dict[int, struct.Struct] = {}


class JointSample:
    """What the estimator reads of a sensor_msgs/JointState: stamp [ns], names and two of its arrays."""

    __slots__ = ("stamp_ns", "name", "position", "effort")

    def __init__(self, stamp_ns: int, name: Sequence[str], position: Sequence[float],
                 effort: Sequence[float]) -> None:
        self.stamp_ns = stamp_ns
        self.name = name
        self.position = position
        self.effort = effort

    @classmethod
    def of(cls, msg: Any) -> "JointSample":
        """The sample of a deserialized JointState message."""
        stamp = msg.header.stamp
        return cls(int(stamp.sec) * NS_PER_S + int(stamp.nanosec), msg.name, msg.position, msg.effort)


def _doubles(raw: bytes, at: int) -> tuple[tuple[float, ...], int]:
    """A sequence<float64> starting at ``at`` (before its length's alignment): (values, end offset)."""
    at = (at + 3) & ~3
    (n,) = _U32.unpack_from(raw, at)
    at += 4
    if not n:
        return (), at
    at = _ORIGIN + ((at - _ORIGIN + 7) & ~7)
    if 8 * n > len(raw) - at:
        raise ValueError("truncated")
    layout = _DOUBLE_SEQUENCES.get(n)
    if layout is None:
        layout = struct.Struct(f"<{n}d")
        if len(_DOUBLE_SEQUENCES) < 64:
            _DOUBLE_SEQUENCES[n] = layout
    return layout.unpack_from(raw, at), at + 8 * n


class JointStateReader:
    """Reads serialized sensor_msgs/JointState messages of one stream (see the module docstring)."""

    def __init__(self) -> None:
        self._names_block = b""   # the previous message's name sequence as sent (count and strings)
        self._names: tuple[str, ...] = ()

    def read(self, raw: bytes) -> JointSample | None:
        """The :class:`JointSample` of ``raw``; None when ``raw`` is not little-endian CDR of a JointState."""
        try:
            if not raw.startswith(_LITTLE_ENDIAN):
                return None
            sec, nanosec, frame_length = _HEADER.unpack_from(raw, 4)
            at = (16 + frame_length + 3) & ~3  # the name sequence's length
            block = self._names_block
            if block and raw.startswith(block, at):
                names, at = self._names, at + len(block)
            else:
                start = at
                names, at = self._read_names(raw, at)
                self._names_block, self._names = raw[start:at], names
            position, at = _doubles(raw, at)
            _, at = _doubles(raw, at)  # velocity: not used
            effort, _ = _doubles(raw, at)
        except (struct.error, ValueError):  # UnicodeDecodeError is a ValueError
            return None
        return JointSample(sec * NS_PER_S + nanosec, names, position, effort)

    @staticmethod
    def _read_names(raw: bytes, at: int) -> tuple[tuple[str, ...], int]:
        (count,) = _U32.unpack_from(raw, at)
        at += 4
        if 5 * count > len(raw) - at:  # each string takes 4 bytes of length and at least its NUL
            raise ValueError("truncated")
        names = []
        for _ in range(count):
            at = (at + 3) & ~3
            (length,) = _U32.unpack_from(raw, at)  # with the terminating NUL
            at += 4
            if not 1 <= length <= len(raw) - at or raw[at + length - 1]:
                raise ValueError("not a string")
            names.append(raw[at:at + length - 1].decode())
            at += length
        return tuple(names), at


class WrenchStampedWriter:
    """Serialized geometry_msgs/WrenchStamped of one frame_id: :meth:`pack` (stamp, six values) -> bytes."""

    def __init__(self, frame_id: str) -> None:
        frame = frame_id.encode() + b"\x00"
        if b"\x00" in frame[:-1]:
            raise ValueError(f"frame_id: must not contain NUL, got {frame_id!r}")
        pad = -(_HEADER.size + len(frame)) % 8  # the float64 start 8-aligned (payload offsets)
        self._layout = struct.Struct(f"<4siII{len(frame)}s{pad}x6d")
        self._frame = frame
        self.frame_id = frame_id

    def pack(self, stamp_ns: int, wrench: Sequence[float]) -> bytes:
        """CDR bytes of the message stamped ``stamp_ns`` (>= 0) with ``[fx, fy, fz, mx, my, mz]``."""
        sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
        return self._layout.pack(CDR_LE, sec, nanosec, len(self._frame), self._frame, *wrench)
