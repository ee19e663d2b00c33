"""Throughput of contwrench_ros.io.bags for a 100,000-message JointState bag.

Run:  python bench/bench_bags.py [--messages N] [--storage mcap|sqlite3|both]

Writes N ``/joint_forces`` messages (9 efforts + 9 positions, names) with
:func:`contwrench_ros.io.bags.write_bag`, reads them back with
:func:`contwrench_ros.io.bags.read_bag`, and prints messages per second. As a
baseline measured in the same run, the same bag is also written and read
with bare rosbags calls (serialize/deserialize per message, no arrays, no
checks); the ratio shows what this module's bookkeeping costs.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from contwrench_ros.io.bags import JOINT_STATE, JointStateSeries, read_bag, write_bag  # noqa: E402

NAMES = tuple(f'seg{s}_b{b}' for s in (1, 2, 3) for b in (1, 2, 3))
TS = get_typestore(Stores.ROS2_JAZZY)


def baseline_write(path: Path, series: JointStateSeries, plugin: StoragePlugin) -> None:
    """Bare rosbags: build, serialize and write each message."""
    JointState = TS.types[JOINT_STATE]
    Header = TS.types['std_msgs/msg/Header']
    Time = TS.types['builtin_interfaces/msg/Time']
    empty = np.zeros(0)
    names = list(series.names)
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conn = writer.add_connection('/joint_forces', JOINT_STATE, typestore=TS)
        for i, stamp in enumerate(series.stamp_ns.tolist()):
            sec, nsec = divmod(stamp, 1_000_000_000)
            msg = JointState(header=Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=''),
                             name=names, position=series.position[i], velocity=empty,
                             effort=series.effort[i])
            writer.write(conn, stamp, TS.serialize_cdr(msg, JOINT_STATE))


def baseline_read(path: Path) -> int:
    """Bare rosbags: deserialize every message, keep nothing."""
    count = 0
    with Reader(path) as reader:
        for conn, _, raw in reader.messages():
            TS.deserialize_cdr(raw, conn.msgtype)
            count += 1
    return count


def timed(func, *args) -> float:
    start = time.perf_counter()
    func(*args)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--messages', type=int, default=100_000)
    parser.add_argument('--storage', choices=['mcap', 'sqlite3', 'both'], default='both')
    args = parser.parse_args()
    n = args.messages
    rng = np.random.default_rng(0)
    series = JointStateSeries(stamp_ns=np.arange(n, dtype=np.int64) * 1_000_000 + 10**18,
                              names=NAMES, effort=rng.normal(size=(n, 9)),
                              position=rng.normal(size=(n, 9)) * 1e-3)
    storages = ['mcap', 'sqlite3'] if args.storage == 'both' else [args.storage]
    plugins = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
    print(f'{n} JointState messages (9 efforts + 9 positions + names)')
    print(f'{"storage":8s} {"op":6s} {"bags [msg/s]":>13s} {"rosbags [msg/s]":>16s} {"ratio":>6s}')
    tmp = Path(tempfile.mkdtemp(prefix='bench_bags_'))
    try:
        for storage in storages:
            ours, base = tmp / f'ours_{storage}', tmp / f'base_{storage}'
            t_write = timed(write_bag, ours, {'/joint_forces': series}, storage)
            t_write_base = timed(baseline_write, base, series, plugins[storage])
            t_read = timed(read_bag, ours)
            t_read_base = timed(baseline_read, base)
            for op, t, tb in (('write', t_write, t_write_base), ('read', t_read, t_read_base)):
                print(f'{storage:8s} {op:6s} {n / t:13.0f} {n / tb:16.0f} {tb / t:6.2f}')
            got = read_bag(ours).joint_forces
            assert got is not None and np.array_equal(got.effort, series.effort)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == '__main__':
    main()
