"""The rate of a sample stream by its stamps, and the header stamp of a serialized message.

The estimator pauses its markers while joint forces come faster than
``marker_max_input_rate``.  That rate is measured on the samples' header
stamps (the sensor's clock), not on their arrival: a sensor at 2 kHz reads
2 kHz however the node or DDS bunches the messages, and a test drives the
rate by the stamps it writes, whatever the machine's timing.
"""
from __future__ import annotations

import struct

__all__ = ["StampRate", "raw_header_stamp_ns"]


def raw_header_stamp_ns(raw: bytes) -> int | None:
    """``header.stamp`` [ns] of a CDR-serialized message whose first field is a std_msgs/Header, or None.

    Reads the encapsulation (byte 1: little-endian flag) and then ``sec``
    (int32) and ``nanosec`` (uint32) without deserializing the message.
    """
    if len(raw) < 12:
        return None
    sec, nanosec = struct.unpack_from('<iI' if raw[1] & 1 else '>iI', raw, 4)
    return sec * 1_000_000_000 + nanosec


class StampRate:
    """Samples per second of a stream, over windows of at least ``window_ns`` of stamp time.

    ``rate_hz`` is updated when a window closes: the number of stamp
    intervals in it over its span.  A stamp older than the window's start (a
    time jump back, or reordering) starts a new window; the rate is kept.
    """

    def __init__(self, window_ns: int) -> None:
        if not window_ns > 0:
            raise ValueError(f"window_ns: must be > 0, got {window_ns}")
        self.window_ns = int(window_ns)
        self.rate_hz = 0.0
        self._start: int | None = None
        self._count = 0

    def add(self, stamp_ns: int | None) -> float:
        """Count one sample stamped ``stamp_ns`` (None: ignored); returns ``rate_hz``."""
        if stamp_ns is None:
            return self.rate_hz
        if self._start is None or stamp_ns < self._start:
            self._start, self._count = stamp_ns, 0
            return self.rate_hz
        self._count += 1
        span = stamp_ns - self._start
        if span >= self.window_ns:
            self.rate_hz = self._count * 1e9 / span
            self._start, self._count = stamp_ns, 0
        return self.rate_hz
