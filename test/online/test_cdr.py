"""online/cdr.py against rclpy's own (de)serialization: JointState read, WrenchStamped written."""
from __future__ import annotations

import random

import pytest
from geometry_msgs.msg import WrenchStamped
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from contwrench_ros.online.cdr import JointSample, JointStateReader, WrenchStampedWriter
from contwrench_ros.online.estimator_core import EstimatorCore

from test_estimator_core import CC, ROBOT, T0, Recorder, _parameters  # the same directory
from contwrench_ros.online.estimator_settings import estimator_settings


def _joint_state(rng: random.Random) -> JointState:
    n = rng.randrange(0, 12)
    letters = 'ab_1é'  # a two-byte UTF-8 letter too
    m = JointState(
        name=[''.join(rng.choice(letters) for _ in range(rng.randrange(0, 9))) for _ in range(n)],
        position=[rng.uniform(-1.0, 1.0) for _ in range(rng.choice([0, n, 3]))],
        velocity=[rng.uniform(-1.0, 1.0) for _ in range(rng.choice([0, n, 5]))],
        effort=[rng.uniform(-1e4, 1e4) for _ in range(rng.choice([0, n, 1, 7]))])
    m.header.stamp.sec, m.header.stamp.nanosec = rng.randrange(0, 2 ** 31), rng.randrange(0, 10 ** 9)
    m.header.frame_id = 'f' * rng.randrange(0, 11)  # every alignment of what follows
    return m


def _same(sample: JointSample, msg: JointState) -> bool:
    stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
    return (sample.stamp_ns == stamp and list(sample.name) == list(msg.name)
            and list(sample.position) == list(msg.position) and list(sample.effort) == list(msg.effort))


def test_reader_matches_rclpy_on_random_messages():
    rng, reader = random.Random(24), JointStateReader()
    for _ in range(2000):  # one reader: its name cache sees the names change from message to message
        raw = serialize_message(_joint_state(rng))
        sample = reader.read(raw)
        assert sample is not None
        assert _same(sample, deserialize_message(raw, JointState))


def test_reader_name_cache_follows_a_change_of_names():
    reader = JointStateReader()
    first = JointState(name=['a', 'b'], position=[1.0, 2.0], effort=[3.0, 4.0])
    second = JointState(name=['b', 'a'], position=[1.0, 2.0], effort=[3.0, 4.0])
    longer = JointState(name=['a', 'b', 'c'], position=[1.0, 2.0, 5.0], effort=[3.0, 4.0, 6.0])
    for msg in (first, first, second, first, longer, first):
        assert _same(reader.read(serialize_message(msg)), msg)


def test_reader_refuses_truncated_and_foreign_buffers():
    msg = JointState(name=['a', 'b'], position=[1.0, 2.0], effort=[3.0, 4.0])
    raw = serialize_message(msg)
    # the CDR layout (byte offsets): encapsulation 0-4, stamp 4-12, frame_id 12-17 (length, NUL), names
    # 20-38 (count; 'a' 24-30: length, 'a', NUL; 'b' 32-38), position 40-60 (count, values from 44: 8-aligned
    # counted from byte 4), velocity 60-64 (count 0), effort 64-84
    end = 84
    assert _same(JointStateReader().read(raw[:end]), msg)
    assert all(JointStateReader().read(raw[:k]) is None for k in range(end))
    assert JointStateReader().read(b'\x00\x00\x00\x00' + raw[4:]) is None  # big-endian CDR: not read here
    assert JointStateReader().read(raw[:29] + b'x' + raw[30:]) is None  # a name without its NUL
    assert JointStateReader().read(raw[:24] + b'\xff' + raw[25:]) is None  # a name longer than the buffer


def test_core_deserializes_what_the_reader_refuses():
    """A message the reader does not recognise goes to the node's deserializer: the same estimate."""
    names = ROBOT.joint_names
    msg = JointState(name=list(names), position=[0.001 * k for k in range(len(names))],
                     effort=[1.0 + 0.1 * k for k in range(len(names))])
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(T0, 1_000_000_000)
    raw = serialize_message(msg)
    foreign = b'\x00\x00' + raw[2:]  # marked big-endian: the reader gives None
    results = []
    for data in (raw, foreign):
        out = Recorder()
        core = EstimatorCore(ROBOT, CC, estimator_settings(_parameters(configuration_source='joint_positions',
                                                                       max_output_age=0.0), ROBOT),
                             out, lambda _raw: deserialize_message(raw, JointState), T0)
        assert core.answer([], [(data, T0)], T0, T0) == 1
        results.append(out.wrenches)
    assert len(results[0]) == len(results[1]) == 1
    assert results[0][0][0] == results[1][0][0] == T0
    assert (results[0][0][1] == results[1][0][1]).all()  # one input, one deterministic computation


@pytest.mark.parametrize('frame_id', ['', 'b', 'base', 'base_link', 'abcdefgh', 'tool_0/ä'])
def test_writer_matches_rclpy(frame_id):
    wrench = [0.25, -1.5, 3e-7, 12.0, -0.0, 1e300]
    stamp = 1_734_567_890_123_456_789
    packed = WrenchStampedWriter(frame_id).pack(stamp, wrench)
    msg = WrenchStamped()
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
    f, t = msg.wrench.force, msg.wrench.torque
    f.x, f.y, f.z, t.x, t.y, t.z = wrench
    reference = serialize_message(msg)
    assert deserialize_message(packed, WrenchStamped) == msg
    # byte for byte, but for the alignment padding between frame_id and the first float64 (rclpy's
    # serializer leaves it unwritten, whatever the buffer held; ours is zeros)
    frame_end = 16 + len(frame_id.encode()) + 1
    values = len(packed) - 48
    assert values % 8 == 4 and 0 <= values - frame_end < 8  # 8-aligned after the 4-byte encapsulation
    assert packed[:frame_end] == reference[:frame_end]
    assert packed[values:] == reference[values:values + 48]
    assert packed[frame_end:values] == bytes(values - frame_end)


def test_writer_refuses_a_frame_id_with_nul():
    with pytest.raises(ValueError, match='frame_id'):
        WrenchStampedWriter('base\x00link')
