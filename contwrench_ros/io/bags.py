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

The module is split by concern: :mod:`~contwrench_ros.io.bag_schema` (the
series, topic types and errors), :mod:`~contwrench_ros.io.bag_reader`
(reading and streaming) and :mod:`~contwrench_ros.io.bag_writer` (atomic
writing); every public name is importable from here.
"""
from __future__ import annotations

from contwrench_ros.io.bag_reader import BagData, iter_messages, read_bag, to_plain
from contwrench_ros.io.bag_schema import (BAG_VERSION, EXPECTED_TYPES, FLOAT64, JOINT_STATE, OFFERED_QOS, ROS_DISTRO,
                                         WRENCH_STAMPED, BagError, JointStateSeries, Rejection, ScalarSeries, Series,
                                         WrenchSeries, reorder)
from contwrench_ros.io.bag_writer import write_bag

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
