"""The series a bag topic is read into and written from, the topic types and the errors (contwrench_ros.io.bags)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)
from rosbags.rosbag2 import StoragePlugin
from rosbags.typesys import Stores, get_typestore

from contwrench_ros.core.units import NS_PER_S
from contwrench_ros.core.names import match_names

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

_MAX_STAMP_NS = (2**31) * NS_PER_S - 1  # builtin_interfaces/Time.sec is int32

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


def _absolute(topic: str) -> str:
    if not isinstance(topic, str) or not topic.strip('/'):
        raise BagError(f'invalid topic name {topic!r}')
    return topic if topic.startswith('/') else '/' + topic
