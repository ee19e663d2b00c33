"""Writing series as a rosbag2 bag (:func:`write_bag`): staged in a temporary directory, renamed when complete.

The storage classes below subclass rosbags' writers (their ``close`` and
``add_connection``) to write what rosbag2 on Jazzy writes (``ros_distro``,
the channel metadata); they are built on rosbags 0.11.9, which
requirements.txt and the README pin. See :mod:`contwrench_ros.io.bags` for
the formats and the errors.
"""

from __future__ import annotations

import os
import shutil
import struct
import tempfile
from io import BytesIO
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.rosbag2.storage_mcap import Channel, McapWriter, write_channel
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer

from contwrench_ros.core.units import NS_PER_S
from contwrench_ros.io.bag_schema import (_STORAGES, _TYPESTORE, EXPECTED_TYPES, OFFERED_QOS, ROS_DISTRO,
                                         BAG_VERSION, BagError, JointStateSeries, Series, WrenchSeries, _SERIES_TYPE,
                                         _absolute, _Float64, _Header, _JointState, _Time, _Vector3,
                                         _Wrench, _WrenchStamped)


_EMPTY = np.zeros(0, dtype=np.float64)


def _header(stamp_ns: int, frame_id: str) -> Any:
    sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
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
