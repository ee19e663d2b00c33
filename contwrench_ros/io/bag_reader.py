"""Reading rosbag2 bags into series (:func:`read_bag`) and streaming their messages (:func:`iter_messages`).

See :mod:`contwrench_ros.io.bags` for the formats, the series and the errors.
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Collection, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from rosbags.rosbag2 import Reader

from contwrench_ros.core.units import NS_PER_S
from contwrench_ros.io.bag_schema import (_READ_ERRORS, _TYPESTORE, EXPECTED_TYPES, FLOAT64, JOINT_STATE,
                                         WRENCH_STAMPED, BagError, JointStateSeries, Rejection, ScalarSeries, Series,
                                         WrenchSeries, _absolute, reorder)


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * NS_PER_S + int(header.stamp.nanosec)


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
