"""rosbag2 input and output for the package's topics.

Every tool that touches a bag goes through this module: the bag mode of the
load-cell simulator (streaming with :func:`iter_messages`), ``contwrench
synth`` (:func:`write_bag`), ``contwrench process`` (:func:`read_bag` into
arrays with a leading sample axis, so the estimator of Xu & Simaan (2010),
eqs. (29)-(31), can run vectorized over a whole recording), and the palpation
and calibration tools.

Bags are rosbag2 directories as ROS 2 Jazzy writes them (``metadata.yaml``
version 9, MCAP storage); sqlite3 bags are read and can be written as well.
Messages are CDR-serialized with the ``rosbags`` Jazzy type store. This module
is plain Python + numpy and never imports rclpy.

Sample arrays
-------------
A topic is read into one *series*: a frozen dataclass holding arrays whose
first axis is the message index. Arrays are always rectangular: the first
message of a topic fixes the names, the frame id and the length of each array
field; a later message that disagrees is *rejected* (listed in
:attr:`BagData.rejected` with its index and the reason), never merged. A
message whose names are a permutation of the first message's names is
reordered into the first message's order (see :func:`reorder`).

Units are SI (REP 103): joint forces in N, joint values in m, angles in rad,
wrench in N and N m, times in integer nanoseconds.
"""

from __future__ import annotations

import os
import shutil
import struct
import tempfile
from io import BytesIO
from collections import Counter
from collections.abc import Collection, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)
from rosbags.rosbag2 import Reader, StoragePlugin, Writer, WriterError
from rosbags.rosbag2.storage_mcap import Channel, McapWriter, write_channel
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer
from rosbags.typesys import Stores, get_typestore

from contwrench_ros.core.names import match_names

__all__ = [
    'BAG_VERSION',
    'OFFERED_QOS',
    'ROS_DISTRO',
    'EXPECTED_TYPES',
    'JOINT_STATE',
    'WRENCH_STAMPED',
    'FLOAT64',
    'BagData',
    'BagError',
    'JointStateSeries',
    'Rejection',
    'ScalarSeries',
    'Series',
    'WrenchSeries',
    'iter_messages',
    'read_bag',
    'reorder',
    'to_plain',
    'write_bag',
]

#: rosbag2 metadata version written (the one ROS 2 Jazzy writes).
BAG_VERSION = 9
#: ``ros_distro`` written into metadata.yaml and the storage's own metadata.
ROS_DISTRO = 'jazzy'

_INFINITE = QosTime(sec=9223372036, nsec=854775807)  # RMW_DURATION_INFINITE, as the graph reports it
#: The offered QoS recorded for every topic: what ``ros2 bag record`` on Jazzy stores for a
#: publisher with the simulator's sensor-data profile (best effort, volatile). The graph does
#: not carry a writer's history, so rosbag2 records it as ``unknown`` with depth 0.
OFFERED_QOS = Qos(history=QosHistory.UNKNOWN, depth=0, reliability=QosReliability.BEST_EFFORT,
                  durability=QosDurability.VOLATILE, deadline=_INFINITE, lifespan=_INFINITE,
                  liveliness=QosLiveliness.AUTOMATIC, liveliness_lease_duration=_INFINITE,
                  avoid_ros_namespace_conventions=False)

JOINT_STATE = 'sensor_msgs/msg/JointState'
WRENCH_STAMPED = 'geometry_msgs/msg/WrenchStamped'
FLOAT64 = 'std_msgs/msg/Float64'

#: Message type each known topic must have (matched on the last name
#: component, so a namespaced ``/arm/joint_forces`` is checked as well).
EXPECTED_TYPES: Mapping[str, str] = {
    'joint_forces': JOINT_STATE,
    'configuration': JOINT_STATE,
    'wrench': WRENCH_STAMPED,
    'wrench_truth': WRENCH_STAMPED,
    'performance_index': FLOAT64,
}

_STORAGES: Mapping[str, StoragePlugin] = {
    'mcap': StoragePlugin.MCAP,
    'sqlite3': StoragePlugin.SQLITE3,
}

_NS_PER_S = 1_000_000_000
_MAX_STAMP_NS = (2**31) * _NS_PER_S - 1  # builtin_interfaces/Time.sec is int32

_TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
_Time = _TYPESTORE.types['builtin_interfaces/msg/Time']
_Header = _TYPESTORE.types['std_msgs/msg/Header']
_JointState = _TYPESTORE.types[JOINT_STATE]
_WrenchStamped = _TYPESTORE.types[WRENCH_STAMPED]
_Wrench = _TYPESTORE.types['geometry_msgs/msg/Wrench']
_Vector3 = _TYPESTORE.types['geometry_msgs/msg/Vector3']
_Float64 = _TYPESTORE.types[FLOAT64]

# rosbags, apsw, struct, zstd and the file system raise many unrelated
# exception types on unreadable input (ReaderError, SerdeError, KeyError,
# struct.error, OverflowError, apsw.CorruptError, ...). Everything below the
# storage layer is therefore caught as Exception and re-raised as BagError.
_READ_ERRORS: tuple[type[Exception], ...] = (Exception,)


class BagError(ValueError):
    """A bag cannot be read or written; the message names the file and the problem."""


class Rejection(NamedTuple):
    """A message left out of a series: topic, index within the topic, reason."""

    topic: str
    index: int
    reason: str


# --------------------------------------------------------------------------
# Series
# --------------------------------------------------------------------------


def _as_int_ns(values: Any, what: str) -> npt.NDArray[np.int64]:
    arr = np.asarray(values)
    if arr.ndim != 1:
        raise ValueError(f'{what} must be a 1-D array of nanoseconds, got shape {arr.shape}')
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f'{what} must hold integers (nanoseconds), got dtype {arr.dtype}')
    arr = arr.astype(np.int64, copy=False)
    if arr.size and (arr.min() < 0 or arr.max() > _MAX_STAMP_NS):
        raise ValueError(f'{what} must lie in [0, {_MAX_STAMP_NS}] ns')
    return arr


def _as_samples(values: Any, n: int, what: str, width: int | None = None) -> npt.NDArray[np.float64]:
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[0] != n or (width is not None and arr.shape[1] != width):
        want = f'({n}, {width if width is not None else "k"})'
        raise ValueError(f'{what} must have shape {want}, got {arr.shape}')
    return arr


def _check_names(names: Any, what: str) -> tuple[str, ...]:
    if isinstance(names, str):
        raise ValueError(f'{what} must be a sequence of strings, not one string')
    out = tuple(names)
    bad = [x for x in out if not isinstance(x, str)]
    if bad:
        raise ValueError(f'{what} must hold strings, got {bad[:3]!r}')
    return out


@dataclass(frozen=True, kw_only=True)
class JointStateSeries:
    """``sensor_msgs/JointState`` samples (``/joint_forces``, ``/configuration``).

    Attributes:
        stamp_ns: Header stamps [ns], shape (N,).
        names: Joint names of the first message (the column order of every
            array); empty when the messages carry no names (canonical order).
        position: (N, k) positions (q [m] or psi [rad]) or None if absent.
        velocity: (N, k) velocities or None if absent.
        effort: (N, m) efforts (tau [N], push > 0) or None if absent.
        log_time_ns: Bag receive times [ns], shape (N,); defaults to stamp_ns.
        frame_id: Header frame id written to and read from every message.
    """

    stamp_ns: npt.NDArray[np.int64]
    names: tuple[str, ...] = ()
    position: npt.NDArray[np.float64] | None = None
    velocity: npt.NDArray[np.float64] | None = None
    effort: npt.NDArray[np.float64] | None = None
    log_time_ns: npt.NDArray[np.int64] | None = None
    frame_id: str = ''

    def __post_init__(self) -> None:
        stamp = _as_int_ns(self.stamp_ns, 'JointStateSeries.stamp_ns')
        n = stamp.shape[0]
        log = stamp.copy() if self.log_time_ns is None else _as_int_ns(
            self.log_time_ns, 'JointStateSeries.log_time_ns')
        if log.shape != stamp.shape:
            raise ValueError(
                f'JointStateSeries.log_time_ns has {log.shape[0]} samples, stamp_ns has {n}')
        names = _check_names(self.names, 'JointStateSeries.names')
        object.__setattr__(self, 'stamp_ns', stamp)
        object.__setattr__(self, 'log_time_ns', log)
        object.__setattr__(self, 'names', names)
        if not isinstance(self.frame_id, str):
            raise ValueError('JointStateSeries.frame_id must be a string')
        for key in ('position', 'velocity', 'effort'):
            value = getattr(self, key)
            if value is None:
                continue
            width = len(names) if names else None
            arr = _as_samples(value, n, f'JointStateSeries.{key}', width)
            if arr.shape[1] == 0:
                arr = None  # an empty field is the same as an absent one
            object.__setattr__(self, key, arr)

    def __len__(self) -> int:
        return int(self.stamp_ns.shape[0])


@dataclass(frozen=True, kw_only=True)
class WrenchSeries:
    """``geometry_msgs/WrenchStamped`` samples (``/wrench``, ``/wrench_truth``).

    Attributes:
        stamp_ns: Header stamps [ns], shape (N,).
        force: (N, 3) force [N].
        torque: (N, 3) torque [N m].
        log_time_ns: Bag receive times [ns], shape (N,); defaults to stamp_ns.
        frame_id: Header frame id of every message.
    """

    stamp_ns: npt.NDArray[np.int64]
    force: npt.NDArray[np.float64]
    torque: npt.NDArray[np.float64]
    log_time_ns: npt.NDArray[np.int64] | None = None
    frame_id: str = ''

    def __post_init__(self) -> None:
        stamp = _as_int_ns(self.stamp_ns, 'WrenchSeries.stamp_ns')
        n = stamp.shape[0]
        log = stamp.copy() if self.log_time_ns is None else _as_int_ns(
            self.log_time_ns, 'WrenchSeries.log_time_ns')
        if log.shape != stamp.shape:
            raise ValueError(f'WrenchSeries.log_time_ns has {log.shape[0]} samples, stamp_ns has {n}')
        if not isinstance(self.frame_id, str):
            raise ValueError('WrenchSeries.frame_id must be a string')
        object.__setattr__(self, 'stamp_ns', stamp)
        object.__setattr__(self, 'log_time_ns', log)
        object.__setattr__(self, 'force', _as_samples(self.force, n, 'WrenchSeries.force', 3))
        object.__setattr__(self, 'torque', _as_samples(self.torque, n, 'WrenchSeries.torque', 3))

    def __len__(self) -> int:
        return int(self.stamp_ns.shape[0])


@dataclass(frozen=True, kw_only=True)
class ScalarSeries:
    """``std_msgs/Float64`` samples (``/performance_index``).

    Float64 has no header, so the only time is the bag log time.

    Attributes:
        stamp_ns: Bag log times [ns], shape (N,).
        value: Values, shape (N,).
    """

    stamp_ns: npt.NDArray[np.int64]
    value: npt.NDArray[np.float64]

    def __post_init__(self) -> None:
        stamp = _as_int_ns(self.stamp_ns, 'ScalarSeries.stamp_ns')
        value = np.asarray(self.value, dtype=np.float64)
        if value.shape != stamp.shape:
            raise ValueError(f'ScalarSeries.value must have shape {stamp.shape}, got {value.shape}')
        object.__setattr__(self, 'stamp_ns', stamp)
        object.__setattr__(self, 'value', value)

    @property
    def log_time_ns(self) -> npt.NDArray[np.int64]:
        """Bag log times [ns] (the same array as :attr:`stamp_ns`)."""
        return self.stamp_ns

    def __len__(self) -> int:
        return int(self.stamp_ns.shape[0])


Series = JointStateSeries | WrenchSeries | ScalarSeries

_SERIES_TYPE: Mapping[type, str] = {
    JointStateSeries: JOINT_STATE,
    WrenchSeries: WRENCH_STAMPED,
    ScalarSeries: FLOAT64,
}


# --------------------------------------------------------------------------
# Name matching
# --------------------------------------------------------------------------


def reorder(names_in: Sequence[str], names_wanted: Sequence[str]) -> npt.NDArray[np.intp]:
    """Indices that put values given in ``names_in`` order into ``names_wanted`` order.

    ``values_in[reorder(names_in, names_wanted)]`` lists the values in the
    wanted order; the rule is :func:`contwrench_ros.core.names.match_names`, the
    one the nodes use.

    Raises:
        ValueError: naming duplicate names (in either list), names of
            ``names_in`` that are not wanted, and wanted names that are missing.
    """
    return np.array(match_names(names_in, names_wanted, 'cannot match joint names'), dtype=np.intp)


# --------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * _NS_PER_S + int(header.stamp.nanosec)


class _Rows:
    """Growable float64 row buffer: preallocated from the expected count, doubled if needed."""

    def __init__(self, capacity: int, width: int) -> None:
        self.data = np.empty((max(capacity, 16), width), dtype=np.float64)
        self.n = 0

    def append(self, row: Any) -> None:
        if self.n == self.data.shape[0]:
            grown = np.empty((2 * self.n, self.data.shape[1]), dtype=np.float64)
            grown[: self.n] = self.data
            self.data = grown
        self.data[self.n] = row
        self.n += 1

    def array(self) -> npt.NDArray[np.float64]:
        return self.data[: self.n].copy()


class _JointStateCollector:
    """Builds a :class:`JointStateSeries`, rejecting messages that do not match the first."""

    fields = ('position', 'velocity', 'effort')

    def __init__(self, topic: str, expected: int) -> None:
        self.topic = topic
        self.expected = expected
        self.stamps: list[int] = []
        self.logs: list[int] = []
        self.names: tuple[str, ...] | None = None
        self.frame_id = ''
        self.widths: dict[str, int] = {}
        self.rows: dict[str, _Rows] = {}
        self.perm_cache: dict[tuple[str, ...], npt.NDArray[np.intp] | None] = {}

    def _first(self, msg: Any) -> str | None:
        names = tuple(msg.name)
        dup = sorted(name for name, count in Counter(names).items() if count > 1)
        if dup:
            return f'duplicate joint names {dup}'
        for key in self.fields:
            width = len(getattr(msg, key))
            if names and width not in (0, len(names)):
                return f'{key} has {width} values for {len(names)} names'
        self.names = names
        self.frame_id = msg.header.frame_id
        for key in self.fields:
            width = len(getattr(msg, key))
            self.widths[key] = width
            if width:
                self.rows[key] = _Rows(self.expected, width)
        self.perm_cache[names] = None
        return None

    def add(self, index: int, log_time: int, msg: Any) -> Rejection | None:
        if self.names is None:
            reason = self._first(msg)
            if reason is not None:
                return Rejection(self.topic, index, reason)
            perm = None
        else:
            names = tuple(msg.name)
            if names in self.perm_cache:
                perm = self.perm_cache[names]
            else:
                try:
                    perm = reorder(names, self.names)
                except ValueError as exc:
                    if not self.names or not names:
                        return Rejection(
                            self.topic, index,
                            f'names {list(names)} differ from the first message names {list(self.names)}')
                    return Rejection(self.topic, index, str(exc))
                self.perm_cache[names] = perm
            if msg.header.frame_id != self.frame_id:
                return Rejection(
                    self.topic, index,
                    f'frame_id {msg.header.frame_id!r} differs from the first message {self.frame_id!r}')
            for key in self.fields:
                width = len(getattr(msg, key))
                if width != self.widths[key]:
                    return Rejection(
                        self.topic, index,
                        f'{key} has {width} values, the first message had {self.widths[key]}')
        for key, rows in self.rows.items():
            values = getattr(msg, key)
            rows.append(values if perm is None else values[perm])
        self.stamps.append(_stamp_ns(msg.header))
        self.logs.append(log_time)
        return None

    def series(self) -> JointStateSeries:
        arrays = {key: rows.array() for key, rows in self.rows.items()}
        return JointStateSeries(
            stamp_ns=np.array(self.stamps, dtype=np.int64),
            log_time_ns=np.array(self.logs, dtype=np.int64),
            names=self.names or (),
            frame_id=self.frame_id,
            **arrays,
        )


class _WrenchCollector:
    def __init__(self, topic: str, expected: int) -> None:
        self.topic = topic
        self.stamps: list[int] = []
        self.logs: list[int] = []
        self.frame_id: str | None = None
        self.rows = _Rows(expected, 6)

    def add(self, index: int, log_time: int, msg: Any) -> Rejection | None:
        frame_id = msg.header.frame_id
        if self.frame_id is None:
            self.frame_id = frame_id
        elif frame_id != self.frame_id:
            return Rejection(
                self.topic, index,
                f'frame_id {frame_id!r} differs from the first message {self.frame_id!r}')
        f, t = msg.wrench.force, msg.wrench.torque
        self.rows.append((f.x, f.y, f.z, t.x, t.y, t.z))
        self.stamps.append(_stamp_ns(msg.header))
        self.logs.append(log_time)
        return None

    def series(self) -> WrenchSeries:
        rows = self.rows.array()
        return WrenchSeries(
            stamp_ns=np.array(self.stamps, dtype=np.int64),
            log_time_ns=np.array(self.logs, dtype=np.int64),
            force=rows[:, :3],
            torque=rows[:, 3:],
            frame_id=self.frame_id or '',
        )


class _ScalarCollector:
    def __init__(self, topic: str, expected: int) -> None:
        self.topic = topic
        self.logs: list[int] = []
        self.values: list[float] = []

    def add(self, index: int, log_time: int, msg: Any) -> Rejection | None:
        self.values.append(msg.data)
        self.logs.append(log_time)
        return None

    def series(self) -> ScalarSeries:
        return ScalarSeries(stamp_ns=np.array(self.logs, dtype=np.int64),
                            value=np.array(self.values, dtype=np.float64))


_COLLECTORS: Mapping[str, type] = {
    JOINT_STATE: _JointStateCollector,
    WRENCH_STAMPED: _WrenchCollector,
    FLOAT64: _ScalarCollector,
}


@dataclass
class BagData:
    """Everything :func:`read_bag` found in a bag.

    Attributes:
        path: The bag directory.
        storage: ``'mcap'`` or ``'sqlite3'``.
        topics: Every topic in the bag and its message type (also the ones not read).
        message_counts: Messages per topic as stored (before rejection).
        series: The series read, by topic name.
        rejected: Messages left out of a series, with topic, index and reason.
    """

    path: Path
    storage: str
    topics: dict[str, str]
    message_counts: dict[str, int]
    series: dict[str, Series] = field(default_factory=dict)
    rejected: list[Rejection] = field(default_factory=list)

    def __getitem__(self, topic: str) -> Series:
        """The series of ``topic`` (a leading ``/`` may be left out)."""
        name = _absolute(topic)
        if name not in self.series:
            raise BagError(f'{self.path}: topic {name!r} was not read '
                           f'(topics in the bag: {sorted(self.topics)})')
        return self.series[name]

    def __contains__(self, topic: object) -> bool:
        return isinstance(topic, str) and _absolute(topic) in self.series

    def rejected_counts(self) -> dict[str, int]:
        """Number of rejected messages per topic."""
        counts: dict[str, int] = {}
        for item in self.rejected:
            counts[item.topic] = counts.get(item.topic, 0) + 1
        return counts

    @property
    def joint_forces(self) -> JointStateSeries | None:
        """``/joint_forces`` if read."""
        return self.series.get('/joint_forces')  # type: ignore[return-value]

    @property
    def configuration(self) -> JointStateSeries | None:
        """``/configuration`` if read."""
        return self.series.get('/configuration')  # type: ignore[return-value]

    @property
    def wrench(self) -> WrenchSeries | None:
        """``/wrench`` if read."""
        return self.series.get('/wrench')  # type: ignore[return-value]

    @property
    def wrench_truth(self) -> WrenchSeries | None:
        """``/wrench_truth`` if read."""
        return self.series.get('/wrench_truth')  # type: ignore[return-value]

    @property
    def performance_index(self) -> ScalarSeries | None:
        """``/performance_index`` if read."""
        return self.series.get('/performance_index')  # type: ignore[return-value]


def _absolute(topic: str) -> str:
    if not isinstance(topic, str) or not topic.strip('/'):
        raise BagError(f'invalid topic name {topic!r}')
    return topic if topic.startswith('/') else '/' + topic


def _storage_file(path: Path) -> Path | None:
    """The single storage file of a bag directory that has no ``metadata.yaml``, if any."""
    files = sorted(p for p in path.iterdir() if p.suffix in ('.mcap', '.db3') and p.is_file())
    return files[0] if len(files) == 1 and files[0].suffix == '.mcap' else None


def _reader_target(path: Path) -> Path:
    """What rosbags opens: the bag directory, or its MCAP file when ``metadata.yaml`` is missing.

    rosbag2 can play an MCAP file on its own (the file holds the topics, their
    types and QoS, and a summary with the message counts), so a bag directory
    whose ``metadata.yaml`` was lost, or a bare ``.mcap`` file, is read as well.
    """
    if not path.exists():
        raise BagError(f'{path}: no such bag (path does not exist)')
    if path.is_file():
        if path.suffix == '.mcap':
            return path
        raise BagError(f'{path}: not a rosbag2 bag (expected a directory with metadata.yaml '
                       'or an .mcap file)')
    if (path / 'metadata.yaml').is_file():
        return path
    storage = _storage_file(path)
    if storage is None:
        raise BagError(f'{path}: not a rosbag2 bag (no metadata.yaml and no single .mcap file)')
    return storage


def _open_reader(path: Path) -> Reader:
    reader = Reader(_reader_target(path))
    try:
        reader.open()
    except _READ_ERRORS as exc:
        raise BagError(f'{path}: cannot open bag (corrupt, truncated or unsupported '
                       f'storage): {exc}') from exc
    return reader


def _topic_types(path: Path, reader: Reader) -> dict[str, str]:
    types: dict[str, str] = {}
    for conn in reader.connections:
        known = types.setdefault(conn.topic, conn.msgtype)
        if known != conn.msgtype:
            raise BagError(f'{path}: topic {conn.topic!r} has several message types '
                           f'({known}, {conn.msgtype})')
    return types


def _select(path: Path, types: Mapping[str, str], topics: Iterable[str] | None,
            require: Iterable[str]) -> list[str]:
    """Topics to read: checks required topics and the types of known topics."""
    required = [_absolute(t) for t in require]
    missing = [t for t in required if t not in types]
    if missing:
        raise BagError(f'{path}: required topic(s) {missing} missing '
                       f'(topics in the bag: {sorted(types)})')
    if topics is None:
        wanted = [t for t in types if types[t] in _COLLECTORS or t.rsplit('/', 1)[-1] in EXPECTED_TYPES]
    else:
        wanted = [t for t in dict.fromkeys(_absolute(t) for t in topics) if t in types]
    for topic in dict.fromkeys([*wanted, *required]):
        expected = EXPECTED_TYPES.get(topic.rsplit('/', 1)[-1])
        if expected is not None and types[topic] != expected:
            raise BagError(f'{path}: topic {topic!r} has type {types[topic]}, expected {expected}')
        if types[topic] not in _COLLECTORS:
            raise BagError(f'{path}: topic {topic!r} has type {types[topic]}, which this module '
                           f'does not read (supported: {sorted(_COLLECTORS)})')
    return list(dict.fromkeys([*wanted, *required]))


def _raw_messages(path: Path, reader: Reader, wanted: Collection[str]
                  ) -> Iterator[tuple[str, str, int, Any]]:
    """(topic, msgtype, log time, message) in log-time order; decoding errors become BagError."""
    conns = [c for c in reader.connections if c.topic in wanted]
    if not conns:
        return
    counts = dict.fromkeys(wanted, 0)
    stored = {t: 0 for t in wanted}
    for c in conns:
        stored[c.topic] += c.msgcount
    try:
        for conn, log_time, raw in reader.messages(connections=conns):
            topic = conn.topic
            try:
                msg = _TYPESTORE.deserialize_cdr(raw, conn.msgtype)
            except _READ_ERRORS as exc:
                raise BagError(f'{path}: message {counts[topic]} of topic {topic!r} is corrupt: '
                               f'{exc}') from exc
            counts[topic] += 1
            yield topic, conn.msgtype, int(log_time), msg
    except _READ_ERRORS as exc:
        if isinstance(exc, BagError):
            raise
        raise BagError(f'{path}: corrupt or truncated storage file: {exc}') from exc
    short = {t: (counts[t], stored[t]) for t in wanted if counts[t] != stored[t]}
    if short:
        detail = ', '.join(f'{t}: {got} of {want}' for t, (got, want) in short.items())
        raise BagError(f'{path}: storage holds a different number of messages than '
                       f'metadata.yaml lists ({detail}); truncated or corrupt bag')


def read_bag(path: str | os.PathLike[str], topics: Iterable[str] | None = None,
             require: Iterable[str] = ()) -> BagData:
    """Read whole topics of a bag into series with a leading sample axis.

    Args:
        path: rosbag2 bag directory (MCAP or sqlite3 storage); an MCAP bag
            without its ``metadata.yaml``, or its ``.mcap`` file, is read too.
        topics: Topics to read (a leading ``/`` may be left out); topics not
            in the bag are skipped. None reads every topic of a supported type
            (JointState, WrenchStamped, Float64).
        require: Topics that must be present; a missing one is an error.

    Returns:
        A :class:`BagData`; messages that do not match their topic's first
        message are listed in ``rejected`` and left out of the arrays.

    Raises:
        BagError: naming the file: missing path, not a bag, corrupt or
            truncated storage, missing required topic, wrong message type.
    """
    bag = Path(path)
    reader = _open_reader(bag)
    try:
        types = _topic_types(bag, reader)
        storage = ('sqlite3' if bag.is_dir() and any(p.suffix == '.db3' for p in bag.iterdir())
                   else 'mcap')
        counts: dict[str, int] = {}
        for conn in reader.connections:
            counts[conn.topic] = counts.get(conn.topic, 0) + conn.msgcount
        wanted = _select(bag, types, topics, require)
        collectors = {t: _COLLECTORS[types[t]](t, counts[t]) for t in wanted}
        indices = dict.fromkeys(wanted, 0)
        rejected: list[Rejection] = []
        for topic, _msgtype, log_time, msg in _raw_messages(bag, reader, wanted):
            index = indices[topic]
            indices[topic] = index + 1
            rejection = collectors[topic].add(index, log_time, msg)
            if rejection is not None:
                rejected.append(rejection)
        series = {t: c.series() for t, c in collectors.items()}
    finally:
        try:
            reader.close()
        except _READ_ERRORS:
            pass
    return BagData(path=bag, storage=storage, topics=types, message_counts=counts,
                   series=series, rejected=rejected)


def iter_messages(path: str | os.PathLike[str], topics: Iterable[str] | None = None,
                  require: Iterable[str] = ()) -> Iterator[tuple[str, int, Any]]:
    """Stream ``(topic, log_time_ns, message)`` in log-time order (the simulator's bag mode).

    Messages are the deserialized rosbags objects; :func:`to_plain` turns
    them into plain data. Nothing is rejected here: messages come as stored.
    The bag is opened (and checked) when the first item is requested and
    closed when the iterator is exhausted or closed.

    Raises:
        BagError: as :func:`read_bag`, also for corruption met while streaming.
    """
    bag = Path(path)
    reader = _open_reader(bag)
    try:
        types = _topic_types(bag, reader)
        wanted = _select(bag, types, topics, require)
        for topic, _msgtype, log_time, msg in _raw_messages(bag, reader, wanted):
            yield topic, log_time, msg
    finally:
        try:
            reader.close()
        except _READ_ERRORS:
            pass


def to_plain(msg: Any) -> dict[str, Any]:
    """Plain python/numpy data of a rosbags JointState, WrenchStamped or Float64 message.

    Returns:
        JointState: ``stamp_ns, frame_id, names, position, velocity, effort``
        (float64 arrays, possibly empty); WrenchStamped: ``stamp_ns,
        frame_id, force, torque`` ((3,) arrays); Float64: ``value``.

    Raises:
        TypeError: for any other message type.
    """
    typename = getattr(msg, '__msgtype__', None)
    if typename == JOINT_STATE:
        return {
            'stamp_ns': _stamp_ns(msg.header),
            'frame_id': str(msg.header.frame_id),
            'names': tuple(msg.name),
            'position': np.array(msg.position, dtype=np.float64),
            'velocity': np.array(msg.velocity, dtype=np.float64),
            'effort': np.array(msg.effort, dtype=np.float64),
        }
    if typename == WRENCH_STAMPED:
        f, t = msg.wrench.force, msg.wrench.torque
        return {
            'stamp_ns': _stamp_ns(msg.header),
            'frame_id': str(msg.header.frame_id),
            'force': np.array([f.x, f.y, f.z], dtype=np.float64),
            'torque': np.array([t.x, t.y, t.z], dtype=np.float64),
        }
    if typename == FLOAT64:
        return {'value': float(msg.data)}
    raise TypeError(f'to_plain: unsupported message {typename or type(msg).__name__!r} '
                    f'(supported: {JOINT_STATE}, {WRENCH_STAMPED}, {FLOAT64})')


# --------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------

_EMPTY = np.zeros(0, dtype=np.float64)


def _header(stamp_ns: int, frame_id: str) -> Any:
    sec, nanosec = divmod(int(stamp_ns), _NS_PER_S)
    return _Header(stamp=_Time(sec=sec, nanosec=nanosec), frame_id=frame_id)


def _messages_of(series: Series) -> Iterator[Any]:
    """rosbags message objects of a series, in sample order."""
    if isinstance(series, JointStateSeries):
        names = list(series.names)
        cols = [series.position, series.velocity, series.effort]
        for i, stamp in enumerate(series.stamp_ns):
            p, v, e = (_EMPTY if c is None else c[i] for c in cols)
            yield _JointState(header=_header(stamp, series.frame_id), name=names,
                              position=p, velocity=v, effort=e)
    elif isinstance(series, WrenchSeries):
        for stamp, f, t in zip(series.stamp_ns, series.force, series.torque):
            yield _WrenchStamped(
                header=_header(stamp, series.frame_id),
                wrench=_Wrench(force=_Vector3(x=f[0], y=f[1], z=f[2]),
                               torque=_Vector3(x=t[0], y=t[1], z=t[2])))
    else:
        for value in series.value:
            yield _Float64(data=float(value))


def write_bag(path: str | os.PathLike[str], series_by_topic: Mapping[str, Series],
              storage: str = 'mcap', overwrite: bool = False) -> Path:
    """Write series to a new rosbag2 bag (metadata version 9), messages interleaved by log time.

    The bag is written into a hidden temporary sibling directory and renamed
    into place at the end, so an interrupted or failed write never leaves
    something that looks like a complete bag at ``path``.

    Args:
        path: Bag directory to create.
        series_by_topic: Series per topic name (a leading ``/`` may be left
            out); the message type follows from the series class.
        storage: ``'mcap'`` (what Jazzy writes by default) or ``'sqlite3'``.
        overwrite: Replace an existing bag at ``path`` (only a directory
            holding ``metadata.yaml`` is replaced; anything else is refused).

    Returns:
        The bag path.

    Raises:
        BagError: naming the file, for an existing target, a bad storage
            name, a value that is not a series, or a failure while writing.
    """
    bag = Path(path)
    if storage not in _STORAGES:
        raise BagError(f'{bag}: unknown storage {storage!r} (use one of {sorted(_STORAGES)})')
    if bag.exists() or bag.is_symlink():
        if not overwrite:
            raise BagError(f'{bag}: exists already; not overwriting (pass overwrite=True)')
        if not (bag.is_dir() and (bag / 'metadata.yaml').is_file()):
            raise BagError(f'{bag}: exists and is not a rosbag2 bag; refusing to replace it')
    topics: dict[str, Series] = {}
    for topic, series in series_by_topic.items():
        name = _absolute(topic)
        if type(series) not in _SERIES_TYPE:
            raise BagError(f'{bag}: value for topic {name!r} is a {type(series).__name__}, '
                           f'expected JointStateSeries, WrenchSeries or ScalarSeries')
        expected = EXPECTED_TYPES.get(name.rsplit('/', 1)[-1])
        if expected is not None and expected != _SERIES_TYPE[type(series)]:
            raise BagError(f'{bag}: topic {name!r} needs {expected}, got a {type(series).__name__}')
        if name in topics:
            raise BagError(f'{bag}: topic {name!r} given twice')
        topics[name] = series

    parent = bag.parent if str(bag.parent) else Path('.')
    if not parent.is_dir():
        raise BagError(f'{bag}: parent directory {parent} does not exist')
    workdir = Path(tempfile.mkdtemp(prefix=f'.{bag.name}.', suffix='.partial', dir=parent))
    staged = workdir / bag.name
    try:
        _write_staged(staged, topics, storage)
        if bag.exists():
            old = workdir / (bag.name + '.old')
            bag.rename(old)
            staged.rename(bag)
        else:
            staged.rename(bag)
    except BagError:
        raise
    except (WriterError, OSError, ValueError, TypeError, OverflowError, struct.error) as exc:
        raise BagError(f'{bag}: writing failed: {type(exc).__name__}: {exc}') from exc
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    return bag


def _jazzy_metadata(metadata: str) -> str:
    """The storage's copy of the bag metadata with ``ros_distro`` set as rosbag2 on Jazzy sets it."""
    return metadata.replace('ros_distro: rosbags', f'ros_distro: {ROS_DISTRO}')


class _McapStorage(McapWriter):
    """rosbags' MCAP storage with the channel metadata of rosbag2's MCAP plugin.

    rosbag2 (Jazzy) gives each channel two metadata entries:
    ``offered_qos_profiles`` (the profiles as a YAML text) and
    ``topic_type_hash`` (the type's RIHS01 hash); rosbags writes only the first.
    """

    def add_connection(self, connection, offered_qos_profiles: str) -> None:
        # as McapWriter.add_connection, with the second metadata entry
        entries = BytesIO()
        for key, value in (('offered_qos_profiles', offered_qos_profiles),
                           ('topic_type_hash', connection.digest)):
            for text in (key, value):
                data = text.encode()
                entries.write(struct.pack('<I', len(data)))
                entries.write(data)
        self.channels.append(Channel(connection.id, connection.msgtype, connection.topic,
                                     connection.ext.serialization_format, entries.getvalue()))
        self.channel_stats[connection.id] = 0
        write_channel(self.chunk.bio, self.channels[-1], self.schemas)

    def close(self, version: int, metadata: str) -> None:
        super().close(version, _jazzy_metadata(metadata))


class _Sqlite3Storage(Sqlite3Writer):
    """rosbags' sqlite3 storage with ``ros_distro`` as rosbag2 on Jazzy writes it."""

    def close(self, version: int, metadata: str) -> None:
        super().close(version, _jazzy_metadata(metadata))


class _JazzyWriter(Writer):
    """rosbags' Writer producing what rosbag2 on Jazzy writes (distro, channel metadata)."""

    STORAGE_PLUGINS = {StoragePlugin.SQLITE3: _Sqlite3Storage, StoragePlugin.MCAP: _McapStorage}

    def close(self) -> None:
        super().close()
        text = self.metapath.read_text('utf8')
        self.metapath.write_text(_jazzy_metadata(text), 'utf8')


def _write_staged(staged: Path, topics: Mapping[str, Series], storage: str) -> None:
    """Write the bag at ``staged`` (which must not exist)."""
    with _JazzyWriter(staged, version=BAG_VERSION, storage_plugin=_STORAGES[storage]) as writer:
        conns = [writer.add_connection(t, _SERIES_TYPE[type(s)], typestore=_TYPESTORE,
                                       offered_qos_profiles=[OFFERED_QOS])
                 for t, s in topics.items()]
        series = list(topics.values())
        if not series:
            return
        log = np.concatenate([s.log_time_ns for s in series])
        which = np.concatenate([np.full(len(s), k, dtype=np.intp) for k, s in enumerate(series)])
        order = np.argsort(log, kind='stable')
        iters = [_messages_of(s) for s in series]
        typenames = [_SERIES_TYPE[type(s)] for s in series]
        serialize = _TYPESTORE.serialize_cdr
        for k, t in zip(which[order].tolist(), log[order].tolist()):
            raw = serialize(next(iters[k]), typenames[k])
            writer.write(conns[k], t, raw)
