"""Tests of contwrench_ros.io.bags: rosbag2 round trips, rejection, errors, streaming."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from contwrench_ros.io import bags
from contwrench_ros.io.bags import (
    BagError,
    JointStateSeries,
    ScalarSeries,
    WrenchSeries,
    iter_messages,
    read_bag,
    reorder,
    to_plain,
    write_bag,
)

TS = get_typestore(Stores.ROS2_JAZZY)
BACKBONES = tuple(f'seg{s}_b{b}' for s in (1, 2, 3) for b in (1, 2, 3))
CONFIG_NAMES = ('theta_1', 'delta_1', 'theta_2', 'delta_2', 'theta_3', 'delta_3')
T0 = 1_700_000_000 * 1_000_000_000 + 123  # a realistic epoch stamp with odd nanoseconds


def make_series(n: int = 50, seed: int = 1) -> dict[str, bags.Series]:
    """One series of every kind, with interleaved (not identical) log times."""
    rng = np.random.default_rng(seed)
    stamp = T0 + np.arange(n, dtype=np.int64) * 10_000_000
    return {
        '/joint_forces': JointStateSeries(
            stamp_ns=stamp, log_time_ns=stamp + 1_000, names=BACKBONES,
            effort=rng.normal(size=(n, 9)), position=rng.normal(size=(n, 9)) * 1e-3,
            frame_id='b1'),
        '/configuration': JointStateSeries(
            stamp_ns=stamp + 3, names=CONFIG_NAMES, position=rng.uniform(-1, 1, size=(n, 6))),
        '/wrench_truth': WrenchSeries(
            stamp_ns=stamp, log_time_ns=stamp + 2_000, force=rng.normal(size=(n, 3)),
            torque=rng.normal(size=(n, 3)) * 1e-2, frame_id='b1'),
        '/performance_index': ScalarSeries(stamp_ns=stamp + 5_000, value=rng.uniform(0, 1, n)),
    }


def assert_series_equal(a: bags.Series, b: bags.Series) -> None:
    assert type(a) is type(b)
    for key, value in vars(a).items():
        other = getattr(b, key)
        if isinstance(value, np.ndarray):
            assert other is not None, key
            assert value.dtype == other.dtype, key
            np.testing.assert_array_equal(value, other, err_msg=key)
        else:
            assert value == other, key


def raw_joint_state(stamp_ns: int, names, effort, position=(), frame_id='') -> memoryview:
    JointState = TS.types['sensor_msgs/msg/JointState']
    Header = TS.types['std_msgs/msg/Header']
    Time = TS.types['builtin_interfaces/msg/Time']
    msg = JointState(
        header=Header(stamp=Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9), frame_id=frame_id),
        name=list(names), position=np.asarray(position, float),
        velocity=np.zeros(0), effort=np.asarray(effort, float))
    return TS.serialize_cdr(msg, 'sensor_msgs/msg/JointState')


def storage_file(bag: Path) -> Path:
    (found,) = [p for p in bag.iterdir() if p.suffix in ('.mcap', '.db3')]
    return found


def mcap_records(path: Path) -> list[tuple[int, bytes]]:
    """(opcode, body) of the top-level records of an MCAP file (chunks are not opened)."""
    data = path.read_bytes()
    assert data[:8] == b'\x89MCAP0\r\n'
    records, at = [], 8
    while at + 9 <= len(data) - 8:
        opcode, length = data[at], int.from_bytes(data[at + 1:at + 9], 'little')
        records.append((opcode, data[at + 9:at + 9 + length]))
        at += 9 + length
    return records


def _mcap_string(body: bytes, at: int) -> tuple[str, int]:
    n = int.from_bytes(body[at:at + 4], 'little')
    return body[at + 4:at + 4 + n].decode(), at + 4 + n


def mcap_channels(path: Path) -> dict[str, dict[str, str]]:
    """Topic -> channel metadata map, from the channel records of the summary section."""
    channels = {}
    for opcode, body in mcap_records(path):
        if opcode != 0x04:
            continue
        topic, at = _mcap_string(body, 4)  # after channel id and schema id (uint16 each)
        _encoding, at = _mcap_string(body, at)
        end = at + 4 + int.from_bytes(body[at:at + 4], 'little')
        at += 4
        metadata = {}
        while at < end:
            key, at = _mcap_string(body, at)
            metadata[key], at = _mcap_string(body, at)
        channels[topic] = metadata
    return channels


ROSBAG2_QOS_KEYS = {'history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
                    'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions'}


# ---------------------------------------------------------------- round trip


@pytest.mark.parametrize('storage, suffix', [('mcap', '.mcap'), ('sqlite3', '.db3')])
def test_round_trip_is_exact(tmp_path: Path, storage: str, suffix: str) -> None:
    series = make_series()
    path = write_bag(tmp_path / 'run', series, storage=storage)
    assert storage_file(path).suffix == suffix

    meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9
    assert meta['storage_identifier'] == storage
    assert meta['message_count'] == 4 * 50
    listed = {t['topic_metadata']['name']: t['topic_metadata']['type']
              for t in meta['topics_with_message_count']}
    assert listed == {'/joint_forces': 'sensor_msgs/msg/JointState',
                      '/configuration': 'sensor_msgs/msg/JointState',
                      '/wrench_truth': 'geometry_msgs/msg/WrenchStamped',
                      '/performance_index': 'std_msgs/msg/Float64'}

    data = read_bag(path)
    assert data.storage == storage
    assert data.rejected == []
    assert data.topics == listed
    assert set(data.series) == set(series)
    for topic, written in series.items():
        assert_series_equal(written, data[topic])
    # velocity was never given: absent, not an empty array
    assert data.joint_forces.velocity is None
    assert data.configuration.effort is None
    assert data.joint_forces.frame_id == 'b1'
    assert data.performance_index is data['performance_index']


def test_read_selected_topics_only(tmp_path: Path) -> None:
    path = write_bag(tmp_path / 'run', make_series())
    data = read_bag(path, topics=['joint_forces', '/not_there'])
    assert list(data.series) == ['/joint_forces']
    assert '/wrench_truth' in data.topics  # listed although not read
    with pytest.raises(BagError, match=r"'/wrench_truth' was not read"):
        data['/wrench_truth']


def test_empty_series_round_trip(tmp_path: Path) -> None:
    empty = JointStateSeries(stamp_ns=np.zeros(0, np.int64), names=BACKBONES,
                             effort=np.zeros((0, 9)))
    path = write_bag(tmp_path / 'empty', {'/joint_forces': empty})
    data = read_bag(path, require=['/joint_forces'])
    assert len(data.joint_forces) == 0
    assert data.message_counts == {'/joint_forces': 0}


def test_messages_interleaved_by_log_time(tmp_path: Path) -> None:
    series = make_series(n=20)
    path = write_bag(tmp_path / 'run', series)
    items = list(iter_messages(path))
    assert len(items) == 80
    times = [t for _, t, _ in items]
    assert times == sorted(times)
    expected = sorted((int(t), topic) for topic, s in series.items() for t in s.log_time_ns)
    assert [(t, topic) for topic, t, _ in items] == expected
    # the four topics really alternate, not one block after another
    # (log time offsets: configuration +3 ns, joint_forces +1 us, wrench_truth +2 us, chi +5 us)
    assert [topic for topic, _, _ in items[:8]] == [
        '/configuration', '/joint_forces', '/wrench_truth', '/performance_index'] * 2


def test_iter_messages_to_plain(tmp_path: Path) -> None:
    series = make_series(n=10)
    path = write_bag(tmp_path / 'run', series, storage='sqlite3')
    seen = {topic: [] for topic in series}
    for topic, log_time, msg in iter_messages(path, topics=['/joint_forces', 'wrench_truth',
                                                            '/performance_index']):
        seen[topic].append((log_time, to_plain(msg)))
    assert seen['/configuration'] == []
    jf = series['/joint_forces']
    plain = [p for _, p in seen['/joint_forces']]
    assert [p['stamp_ns'] for p in plain] == jf.stamp_ns.tolist()
    assert plain[3]['names'] == BACKBONES
    assert plain[3]['frame_id'] == 'b1'
    np.testing.assert_array_equal(plain[3]['effort'], jf.effort[3])
    np.testing.assert_array_equal(plain[3]['position'], jf.position[3])
    assert plain[3]['velocity'].shape == (0,)
    wt = series['/wrench_truth']
    log_time, w = seen['/wrench_truth'][7]
    assert log_time == wt.log_time_ns[7]
    np.testing.assert_array_equal(w['force'], wt.force[7])
    np.testing.assert_array_equal(w['torque'], wt.torque[7])
    assert seen['/performance_index'][2][1] == {'value': series['/performance_index'].value[2]}
    with pytest.raises(TypeError, match='unsupported message'):
        to_plain(object())


def test_read_100k_messages(tmp_path: Path) -> None:
    n = 100_000
    stamp = np.arange(n, dtype=np.int64) * 1_000_000
    effort = np.arange(n * 9, dtype=np.float64).reshape(n, 9)
    jf = JointStateSeries(stamp_ns=stamp, names=BACKBONES, effort=effort, position=-effort)
    path = write_bag(tmp_path / 'big', {'/joint_forces': jf})
    data = read_bag(path)
    got = data.joint_forces
    assert len(got) == n
    np.testing.assert_array_equal(got.stamp_ns, stamp)
    np.testing.assert_array_equal(got.effort, effort)
    np.testing.assert_array_equal(got.position, -effort)


# ---------------------------------------------------------------- writing


def test_refuses_to_overwrite(tmp_path: Path) -> None:
    path = write_bag(tmp_path / 'run', make_series(n=5))
    before = (path / 'metadata.yaml').read_bytes()
    with pytest.raises(BagError, match=r'run: exists already'):
        write_bag(path, make_series(n=7))
    assert (path / 'metadata.yaml').read_bytes() == before

    write_bag(path, make_series(n=7, seed=2), overwrite=True)
    data = read_bag(path)
    assert len(data.joint_forces) == 7
    assert_series_equal(data['/wrench_truth'], make_series(n=7, seed=2)['/wrench_truth'])
    assert sorted(p.name for p in tmp_path.iterdir()) == ['run']  # no leftovers


def test_overwrite_refuses_non_bag(tmp_path: Path) -> None:
    precious = tmp_path / 'precious'
    precious.mkdir()
    (precious / 'notes.txt').write_text('keep me')
    with pytest.raises(BagError, match=r'precious: exists and is not a rosbag2 bag'):
        write_bag(precious, make_series(n=3), overwrite=True)
    assert (precious / 'notes.txt').read_text() == 'keep me'


def test_failure_mid_write_leaves_nothing(tmp_path: Path) -> None:
    good = make_series(n=30)['/joint_forces']
    # a lone surrogate cannot be encoded as UTF-8: fails while serializing,
    # after messages of the good series have already been written
    bad = WrenchSeries(stamp_ns=good.stamp_ns + 5, force=np.zeros((30, 3)),
                       torque=np.zeros((30, 3)), frame_id='tool\udcff')
    target = tmp_path / 'out'
    with pytest.raises(BagError, match=r'out: writing failed'):
        write_bag(target, {'/joint_forces': good, '/wrench_truth': bad})
    assert list(tmp_path.iterdir()) == []

    # the same failure while overwriting keeps the old bag intact
    write_bag(target, {'/joint_forces': good})
    with pytest.raises(BagError, match='writing failed'):
        write_bag(target, {'/joint_forces': good, '/wrench_truth': bad}, overwrite=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ['out']
    assert_series_equal(read_bag(target).joint_forces, good)


def test_bad_series_is_refused_before_writing(tmp_path: Path) -> None:
    good = make_series(n=4)['/joint_forces']
    with pytest.raises(BagError, match=r"'/wrench' is a dict"):
        write_bag(tmp_path / 'out', {'/joint_forces': good, '/wrench': {'force': [1, 2, 3]}})
    with pytest.raises(BagError, match=r"'/performance_index' needs std_msgs/msg/Float64"):
        write_bag(tmp_path / 'out', {'/joint_forces': good, '/performance_index': good})
    with pytest.raises(BagError, match='unknown storage'):
        write_bag(tmp_path / 'out', {'/joint_forces': good}, storage='rosbag1')
    assert list(tmp_path.iterdir()) == []


def test_series_shapes_are_checked() -> None:
    stamp = np.arange(4, dtype=np.int64)
    with pytest.raises(ValueError, match=r'JointStateSeries.effort must have shape \(4, 9\)'):
        JointStateSeries(stamp_ns=stamp, names=BACKBONES, effort=np.zeros((4, 8)))
    with pytest.raises(ValueError, match=r'WrenchSeries.force must have shape \(4, 3\)'):
        WrenchSeries(stamp_ns=stamp, force=np.zeros((3, 3)), torque=np.zeros((4, 3)))
    with pytest.raises(ValueError, match='log_time_ns has 3 samples'):
        WrenchSeries(stamp_ns=stamp, log_time_ns=stamp[:3], force=np.zeros((4, 3)),
                     torque=np.zeros((4, 3)))
    with pytest.raises(ValueError, match='must hold integers'):
        ScalarSeries(stamp_ns=stamp * 1.0, value=np.zeros(4))
    with pytest.raises(ValueError, match='must lie in'):
        ScalarSeries(stamp_ns=stamp - 1, value=np.zeros(4))
    with pytest.raises(ValueError, match='not one string'):
        JointStateSeries(stamp_ns=stamp, names='seg1_b1')


# ---------------------------------------------------------------- names


def test_reorder() -> None:
    idx = reorder(['c', 'a', 'b'], ['a', 'b', 'c'])
    np.testing.assert_array_equal(np.array([30.0, 10.0, 20.0])[idx], [10.0, 20.0, 30.0])
    np.testing.assert_array_equal(reorder(BACKBONES, BACKBONES), np.arange(9))
    with pytest.raises(ValueError, match=r"unknown names \['x'\]"):
        reorder(['a', 'x'], ['a', 'b'])
    with pytest.raises(ValueError, match=r"missing names \['b'\]"):
        reorder(['a', 'x'], ['a', 'b'])
    with pytest.raises(ValueError, match=r"duplicate given names \['a'\]"):
        reorder(['a', 'a', 'b'], ['a', 'b'])
    with pytest.raises(ValueError, match=r"duplicate wanted names \['b'\]"):
        reorder(['a', 'b'], ['a', 'b', 'b'])


def write_raw_joint_forces(path: Path, messages: list[memoryview],
                           storage: StoragePlugin = StoragePlugin.MCAP) -> None:
    with Writer(path, version=9, storage_plugin=storage) as writer:
        conn = writer.add_connection('/joint_forces', 'sensor_msgs/msg/JointState', typestore=TS)
        for i, raw in enumerate(messages):
            writer.write(conn, T0 + i * 1_000_000, raw)


def test_mismatching_messages_are_rejected_with_reasons(tmp_path: Path) -> None:
    names = list(BACKBONES)
    perm = [2, 0, 1, 5, 3, 4, 8, 6, 7]
    rows = [np.arange(9.0) + 10 * i for i in range(7)]
    messages = [
        raw_joint_state(T0, names, rows[0]),
        raw_joint_state(T0 + 1, names, rows[1][:8]),                              # 8 efforts
        raw_joint_state(T0 + 2, [names[j] for j in perm], rows[2][perm]),         # reordered
        raw_joint_state(T0 + 3, names[:8] + ['seg3_bX'], rows[3]),                # unknown name
        raw_joint_state(T0 + 4, names, rows[4], position=np.ones(9)),             # extra field
        raw_joint_state(T0 + 5, names, rows[5], frame_id='elsewhere'),            # other frame
        raw_joint_state(T0 + 6, names, rows[6]),
    ]
    path = tmp_path / 'mixed'
    write_raw_joint_forces(path, messages)

    data = read_bag(path)
    jf = data.joint_forces
    assert jf.names == BACKBONES
    np.testing.assert_array_equal(jf.effort, np.stack([rows[0], rows[2], rows[6]]))
    np.testing.assert_array_equal(jf.stamp_ns, [T0, T0 + 2, T0 + 6])
    assert jf.position is None
    assert [(r.topic, r.index) for r in data.rejected] == [
        ('/joint_forces', 1), ('/joint_forces', 3), ('/joint_forces', 4), ('/joint_forces', 5)]
    reasons = [r.reason for r in data.rejected]
    assert 'effort has 8 values, the first message had 9' in reasons[0]
    assert "unknown names ['seg3_bX']" in reasons[1] and "missing names ['seg3_b3']" in reasons[1]
    assert 'position has 9 values, the first message had 0' in reasons[2]
    assert "frame_id 'elsewhere'" in reasons[3]
    assert data.rejected_counts() == {'/joint_forces': 4}
    assert data.message_counts == {'/joint_forces': 7}


def test_first_message_with_inconsistent_lengths_is_rejected(tmp_path: Path) -> None:
    names = list(BACKBONES)
    path = tmp_path / 'bad_first'
    write_raw_joint_forces(path, [
        raw_joint_state(T0, names, np.zeros(8)),
        raw_joint_state(T0 + 1, names, np.ones(9)),
    ], storage=StoragePlugin.SQLITE3)
    data = read_bag(path)
    assert [(r.index, r.reason) for r in data.rejected] == [(0, 'effort has 8 values for 9 names')]
    np.testing.assert_array_equal(data.joint_forces.effort, np.ones((1, 9)))


def test_messages_without_names(tmp_path: Path) -> None:
    path = tmp_path / 'nameless'
    write_raw_joint_forces(path, [
        raw_joint_state(T0, [], np.zeros(9)),
        raw_joint_state(T0 + 1, [], np.ones(9)),
        raw_joint_state(T0 + 2, BACKBONES, np.ones(9)),
    ])
    data = read_bag(path)
    assert data.joint_forces.names == ()
    assert data.joint_forces.effort.shape == (2, 9)
    assert [r.index for r in data.rejected] == [2]
    assert 'differ from the first message names []' in data.rejected[0].reason


# ---------------------------------------------------------------- errors


def test_missing_path(tmp_path: Path) -> None:
    missing = tmp_path / 'nope'
    with pytest.raises(BagError, match=rf'{missing}: no such bag'):
        read_bag(missing)
    with pytest.raises(BagError, match=rf'{missing}: no such bag'):
        next(iter_messages(missing))


def test_not_a_bag(tmp_path: Path) -> None:
    folder = tmp_path / 'folder'
    folder.mkdir()
    with pytest.raises(BagError, match=rf'{folder}: not a rosbag2 bag \(no metadata.yaml '
                                      r'and no single .mcap file\)'):
        read_bag(folder)
    afile = tmp_path / 'file.txt'
    afile.write_bytes(b'hello')
    with pytest.raises(BagError, match=rf'{afile}: not a rosbag2 bag'):
        read_bag(afile)
    fake = tmp_path / 'file.mcap'
    fake.write_bytes(b'hello')
    with pytest.raises(BagError, match=rf'{fake}: cannot open bag'):
        read_bag(fake)


def test_bad_metadata(tmp_path: Path) -> None:
    path = write_bag(tmp_path / 'run', make_series(n=3))
    (path / 'metadata.yaml').write_text('rosbag2_bagfile_information: {version: 9}\n')
    with pytest.raises(BagError, match=rf'{path}: cannot open bag'):
        read_bag(path)


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_truncated_storage(tmp_path: Path, storage: str) -> None:
    path = write_bag(tmp_path / 'run', make_series(n=500), storage=storage)
    file = storage_file(path)
    os.truncate(file, file.stat().st_size // 2)
    with pytest.raises(BagError, match=rf'{path}: .*(corrupt|truncated)'):
        read_bag(path)
    with pytest.raises(BagError, match=rf'{path}: .*(corrupt|truncated)'):
        list(iter_messages(path))


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_corrupt_bytes_in_the_middle(tmp_path: Path, storage: str) -> None:
    path = write_bag(tmp_path / 'run', make_series(n=500), storage=storage)
    file = storage_file(path)
    size = file.stat().st_size
    with file.open('r+b') as f:
        f.seek(size // 2)
        f.write(b'\xff' * 256)
    with pytest.raises(BagError, match=rf'{path}: .*corrupt'):
        read_bag(path)


def test_storage_with_fewer_messages_than_metadata(tmp_path: Path) -> None:
    path = write_bag(tmp_path / 'run', make_series(n=5))
    meta_file = path / 'metadata.yaml'
    meta = yaml.safe_load(meta_file.read_text())
    for topic in meta['rosbag2_bagfile_information']['topics_with_message_count']:
        topic['message_count'] += 1
    meta_file.write_text(yaml.safe_dump(meta))
    with pytest.raises(BagError, match=r'different number of messages than metadata.yaml'):
        read_bag(path)


def test_required_topic_missing(tmp_path: Path) -> None:
    series = make_series(n=3)
    path = write_bag(tmp_path / 'run', {'/joint_forces': series['/joint_forces']})
    with pytest.raises(BagError, match=rf"{path}: required topic\(s\) \['/configuration'\] missing"):
        read_bag(path, require=['/joint_forces', '/configuration'])
    with pytest.raises(BagError, match=r"\['/configuration'\] missing"):
        next(iter_messages(path, require=['configuration']))


def write_string_bag(path: Path, topic: str) -> Path:
    """A bag with one std_msgs/String message on ``topic``."""
    String = TS.types['std_msgs/msg/String']
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection(topic, 'std_msgs/msg/String', typestore=TS)
        writer.write(conn, T0, TS.serialize_cdr(String(data='1,2,3'), 'std_msgs/msg/String'))
    return path


def test_known_topic_with_wrong_type(tmp_path: Path) -> None:
    path = write_string_bag(tmp_path / 'wrongtype', '/joint_forces')
    pattern = (rf"{path}: topic '/joint_forces' has type std_msgs/msg/String, "
               r'expected sensor_msgs/msg/JointState')
    with pytest.raises(BagError, match=pattern):
        read_bag(path)
    with pytest.raises(BagError, match=pattern):
        next(iter_messages(path, topics=['/joint_forces']))
    # not asked for: listed, not read, no error
    assert read_bag(path, topics=['/configuration']).topics == {'/joint_forces': 'std_msgs/msg/String'}


def test_unsupported_type_is_listed_not_read(tmp_path: Path) -> None:
    path = write_string_bag(tmp_path / 'other', '/chatter')
    data = read_bag(path)
    assert data.series == {}
    assert data.topics == {'/chatter': 'std_msgs/msg/String'}
    with pytest.raises(BagError, match=r"'/chatter' has type std_msgs/msg/String, which"):
        read_bag(path, topics=['/chatter'])


# ------------------------------------------------- as rosbag2 on Jazzy writes them


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_metadata_as_rosbag2_on_jazzy_writes_it(tmp_path: Path, storage: str) -> None:
    path = write_bag(tmp_path / 'run', make_series(n=5), storage=storage)
    meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['ros_distro'] == 'jazzy'
    for entry in meta['topics_with_message_count']:
        topic = entry['topic_metadata']
        (qos,) = topic['offered_qos_profiles']  # one publisher, in rosbag2's v9 YAML form
        assert set(qos) == ROSBAG2_QOS_KEYS
        assert qos['reliability'] == 'best_effort' and qos['durability'] == 'volatile'
        assert qos['deadline'] == {'sec': 9223372036, 'nsec': 854775807}
        assert topic['type_description_hash'].startswith('RIHS01_')


def test_mcap_channels_carry_rosbag2s_metadata(tmp_path: Path) -> None:
    path = write_bag(tmp_path / 'run', make_series(n=5))
    meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    hashes = {t['topic_metadata']['name']: t['topic_metadata']['type_description_hash']
              for t in meta['topics_with_message_count']}
    channels = mcap_channels(storage_file(path))
    assert set(channels) == set(hashes)
    for topic, metadata in channels.items():
        assert set(metadata) == {'offered_qos_profiles', 'topic_type_hash'}
        assert metadata['topic_type_hash'] == hashes[topic]
        (qos,) = yaml.safe_load(metadata['offered_qos_profiles'])
        assert set(qos) == ROSBAG2_QOS_KEYS and qos['reliability'] == 'best_effort'
    embedded = [body for opcode, body in mcap_records(storage_file(path)) if opcode == 0x0C]
    assert embedded and b'ros_distro: jazzy' in embedded[0] and b'rosbags' not in embedded[0]


def test_bag_without_metadata_yaml_is_read_from_its_mcap_file(tmp_path: Path) -> None:
    series = make_series(n=20)
    path = write_bag(tmp_path / 'run', series)
    (path / 'metadata.yaml').unlink()
    for target in (path, storage_file(path)):
        data = read_bag(target)
        assert data.storage == 'mcap' and data.rejected == []
        for topic, written in series.items():
            assert_series_equal(written, data[topic])
        assert sum(1 for _ in iter_messages(target)) == 4 * 20
