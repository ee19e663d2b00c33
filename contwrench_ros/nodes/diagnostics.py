"""Small diagnostics helpers on rclpy messages (diagnostic_updater is not used).

* :class:`RateMeter`, :class:`DurationStats`, :class:`WarnThrottle` and
  :func:`estimator_level` live in :mod:`contwrench_ros.online.meters` and
  :mod:`contwrench_ros.online.estimator_report` (rclpy-free), imported here.
* :func:`make_status` builds a diagnostic_msgs/DiagnosticStatus from a dict.
* :func:`make_array` wraps statuses in a stamped DiagnosticArray.
"""
from __future__ import annotations

from typing import Mapping, Sequence

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from contwrench_ros.nodes.messages import ns_to_stamp
from contwrench_ros.online.estimator_report import estimator_level
from contwrench_ros.online.meters import DurationStats, RateMeter, WarnThrottle

__all__ = ["RateMeter", "DurationStats", "WarnThrottle", "make_status", "make_array", "estimator_level", "LEVEL_NAMES"]

LEVEL_NAMES = {DiagnosticStatus.OK: "OK", DiagnosticStatus.WARN: "WARN",
               DiagnosticStatus.ERROR: "ERROR", DiagnosticStatus.STALE: "STALE"}


def make_status(name: str, level: int, message: str, values: Mapping[str, object],
                hardware_id: str = "") -> DiagnosticStatus:
    """DiagnosticStatus with ``values`` as KeyValue strings (floats with 6 significant digits)."""
    pairs = []
    for key, value in values.items():
        if value is None:
            text = "none"
        elif isinstance(value, bool):
            text = str(value).lower()
        elif isinstance(value, float):
            text = f"{value:.6g}"
        else:
            text = str(value)
        pairs.append(KeyValue(key=str(key), value=text))
    return DiagnosticStatus(level=level, name=name, message=message,
                            hardware_id=hardware_id, values=pairs)


def make_array(statuses: Sequence[DiagnosticStatus], stamp_ns: int) -> DiagnosticArray:
    array = DiagnosticArray(status=list(statuses))
    array.header.stamp = ns_to_stamp(stamp_ns)
    return array
