"""online/input_rate.py: the joint-force rate by stamps, and the header stamp read from CDR bytes."""
from __future__ import annotations

import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from contwrench_ros.online.input_rate import StampRate, raw_header_stamp_ns

MS = 1_000_000


def test_rate_of_evenly_stamped_samples_is_exact_whatever_the_arrival():
    rate = StampRate(250 * MS)
    for k in range(51):  # 5 ms apart: 200 Hz of stamps
        rate.add(10_000 * MS + 5 * MS * k)
    assert rate.rate_hz == pytest.approx(200.0, rel=1e-12)
    for k in range(1, 6):  # then 50 ms apart: the next window closes at 250 ms of stamps
        rate.add(10_250 * MS + 50 * MS * k)
    assert rate.rate_hz == pytest.approx(20.0, rel=1e-12)


def test_a_window_not_yet_closed_keeps_the_last_rate_and_a_jump_back_restarts():
    rate = StampRate(250 * MS)
    assert rate.add(0) == 0.0 and rate.add(100 * MS) == 0.0  # first window still open
    rate.add(250 * MS)
    assert rate.rate_hz == pytest.approx(8.0)  # 2 intervals over 250 ms
    rate.add(100 * MS)  # back in time: new window from there, the rate is kept
    assert rate.rate_hz == pytest.approx(8.0)
    for k in range(1, 101):
        rate.add(100 * MS + k * 2.5 * MS)
    assert rate.rate_hz == pytest.approx(400.0)
    assert rate.add(None) == pytest.approx(400.0)
    with pytest.raises(ValueError, match="window_ns"):
        StampRate(0)


def test_header_stamp_from_the_serialized_message():
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1_766_000_000, 123_456_789
    assert raw_header_stamp_ns(serialize_message(msg)) == 1_766_000_000_123_456_789
    assert raw_header_stamp_ns(b"\x00\x01") is None
