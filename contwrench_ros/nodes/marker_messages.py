"""visualization_msgs/MarkerArray of the robot's shape and wrench, for RViz and Foxglove.

:func:`markers_to_msg` converts the plain geometry of
:func:`contwrench_ros.online.robot_markers.robot_markers` into a MarkerArray;
:class:`MarkerThrottle` limits the rate; :class:`RobotMarkerPublisher`
puts both behind one call for a node.  Only message classes are imported
(no DDS is needed to build messages).

Markers (namespace, ids; all in ``frame_id``, stamp = the joint-force
sample's stamp, the same as ``wrench``; lifetime 0 = until replaced):

=========================  ======  ===========  =====================================
namespace                  ids     type         what
=========================  ======  ===========  =====================================
``backbone``               0       LINE_STRIP   primary backbone, base to distal end-disk centre
``secondary_backbones``    0..3n-1 LINE_STRIP   3 t + i: backbone i of segment t, to its end disk
``disks``                  0..n    CYLINDER     base disk, then each segment's end disk
``force``                  0       ARROW        force at the reference point, ``force_scale`` m/N
``torque``                 0       ARROW        torque at the reference point, ``torque_scale`` m/(N m)
=========================  ======  ===========  =====================================

An arrow too short to draw (zero force or torque, see
:data:`~contwrench_ros.online.robot_markers.MIN_ARROW_LENGTH`) is sent as a DELETE
of its namespace and id, so the previous arrow disappears.  The ``truth``
palette (the simulator's ``robot_markers_truth``) draws the same markers in
green, half transparent.

How the estimator node uses it
------------------------------
Parameters (declared by :meth:`RobotMarkerPublisher.declare` from the node's
schema, :mod:`contwrench_ros.online.estimator_parameters`):
``publish_markers`` (bool, default true), ``marker_force_scale`` (m/N,
default 0.01), ``marker_torque_scale`` (m/(N m), default 0.1),
``marker_rate`` (Hz, default 10, at most :data:`MAX_MARKER_RATE`).  Topic
``robot_markers`` (relative; reliable, depth 1)::

    # __init__, after self.robot, self.frame_id and self.tool_offset are set:
    self.markers = RobotMarkerPublisher.declare(
        self, self.robot, self.frame_id, topic='robot_markers',
        tool_offset=self.tool_offset)   # shape=get_model(name).shape once models exist
    # _estimate, after the wrench and the secondary outputs are published:
    self.markers.offer(stamp, psi, wrench, now)

``offer`` costs one comparison unless a marker message is due (at most
``marker_rate`` times a second, node clock); then it builds and publishes
the MarkerArray (about a millisecond for three segments).  Geometry it
cannot build (non-finite input) is counted in ``self.markers.errors`` and
not published.  The simulator does the same with ``topic=
'robot_markers_truth'``, ``palette='truth'`` and the applied wrench.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from geometry_msgs.msg import Point, Pose
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from contwrench_ros.core.units import NS_PER_S
from contwrench_ros.core.robot import Robot
from contwrench_ros.online.parameters import Schema
from contwrench_ros.online.robot_markers import (DEFAULT_MARKER_RATE, MAX_MARKER_RATE, Arrow, RobotMarkers,
                                                 ShapeFunction, constant_curvature_shape, robot_markers,
                                                 rotation_to_quaternion)

__all__ = [
    "DEFAULT_MARKER_RATE",
    "MAX_MARKER_RATE",
    "NAMESPACES",
    "PALETTES",
    "MarkerThrottle",
    "RobotMarkerPublisher",
    "markers_to_msg",
]

#: The node parameters of a marker publisher (in each node's schema).
PARAMETERS = ('publish_markers', 'marker_force_scale', 'marker_torque_scale', 'marker_rate')
NAMESPACES = ("backbone", "secondary_backbones", "disks", "force", "torque")
BACKBONE_WIDTH = 0.0012   # m, line width of the primary backbone
SECONDARY_WIDTH = 0.0004  # m

# rgba per part; 'estimate' for robot_markers, 'truth' for robot_markers_truth
PALETTES: dict[str, dict[str, tuple[float, float, float, float]]] = {
    "estimate": {"backbone": (0.85, 0.85, 0.85, 1.0), "secondary_backbones": (0.55, 0.6, 0.7, 1.0),
                 "disks": (0.3, 0.45, 0.8, 0.8), "force": (0.9, 0.15, 0.1, 1.0),
                 "torque": (0.95, 0.75, 0.1, 1.0)},
    "truth": {"backbone": (0.2, 0.8, 0.3, 0.5), "secondary_backbones": (0.2, 0.7, 0.3, 0.4),
              "disks": (0.2, 0.8, 0.3, 0.35), "force": (0.1, 0.7, 0.2, 0.6),
              "torque": (0.4, 0.8, 0.2, 0.6)},
}


def _color(rgba: tuple[float, float, float, float]) -> ColorRGBA:
    return ColorRGBA(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))


def _points(array: np.ndarray) -> list[Point]:
    return [Point(x=x, y=y, z=z) for x, y, z in np.asarray(array, dtype=float).tolist()]


def _marker(ns: str, marker_id: int, kind: int, stamp_ns: int, frame_id: str,
            rgba: tuple[float, float, float, float]) -> Marker:
    m = Marker()
    m.header.frame_id = frame_id
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(stamp_ns), NS_PER_S)
    m.ns = ns
    m.id = marker_id
    m.type = kind
    m.action = Marker.ADD
    m.pose.orientation.w = 1.0
    m.color = _color(rgba)
    return m


def _arrow_marker(ns: str, arrow: Arrow, stamp_ns: int, frame_id: str,
                  rgba: tuple[float, float, float, float], shaft: float) -> Marker:
    m = _marker(ns, 0, Marker.ARROW, stamp_ns, frame_id, rgba)
    if not arrow.visible:
        m.action = Marker.DELETE
        return m
    m.points = _points(np.stack([arrow.start, arrow.end]))
    # shaft and head diameters; head length a third of the arrow, at most 4 shaft diameters
    m.scale.x = shaft
    m.scale.y = 2.0 * shaft
    m.scale.z = min(arrow.length / 3.0, 4.0 * shaft)
    return m


def markers_to_msg(geometry: RobotMarkers, stamp_ns: int, palette: str = "estimate") -> MarkerArray:
    """The MarkerArray of ``geometry`` (namespaces and ids as in the module docstring)."""
    colors = PALETTES[palette]
    frame = geometry.frame_id
    out = MarkerArray()
    line = _marker("backbone", 0, Marker.LINE_STRIP, stamp_ns, frame, colors["backbone"])
    line.scale.x = BACKBONE_WIDTH
    line.points = _points(geometry.backbone)
    out.markers.append(line)
    for t, lines in enumerate(geometry.secondary):
        for i in range(lines.shape[0]):
            m = _marker("secondary_backbones", 3 * t + i, Marker.LINE_STRIP, stamp_ns, frame,
                        colors["secondary_backbones"])
            m.scale.x = SECONDARY_WIDTH
            m.points = _points(lines[i])
            out.markers.append(m)
    for k, (p, R, d) in enumerate(zip(geometry.disk_positions, geometry.disk_rotations,
                                      geometry.disk_diameters)):
        m = _marker("disks", k, Marker.CYLINDER, stamp_ns, frame, colors["disks"])
        x, y, z, w = rotation_to_quaternion(R).tolist()
        m.pose = Pose()
        m.pose.position = Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
        m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w = x, y, z, w
        m.scale.x = m.scale.y = float(d)
        m.scale.z = float(geometry.disk_thickness)
        out.markers.append(m)
    shaft = 0.4 * float(geometry.disk_thickness) + 0.0006
    out.markers.append(_arrow_marker("force", geometry.force, stamp_ns, frame, colors["force"], shaft))
    out.markers.append(_arrow_marker("torque", geometry.torque, stamp_ns, frame, colors["torque"], shaft))
    return out


class MarkerThrottle:
    """``due(now_ns)`` is True at most ``rate`` times a second (0 < rate <= MAX_MARKER_RATE).

    The first call is due; a clock that jumps backwards (a looped bag with
    simulated time) makes the next call due again.
    """

    def __init__(self, rate: float) -> None:
        if not (isinstance(rate, (int, float)) and math.isfinite(rate) and 0.0 < rate <= MAX_MARKER_RATE):
            raise ValueError(f"marker_rate: must be in (0, {MAX_MARKER_RATE:g}] Hz, got {rate}")
        self.period_ns = int(round(NS_PER_S / float(rate)))
        self._last: int | None = None

    def due(self, now_ns: int) -> bool:
        if self._last is None or now_ns < self._last or now_ns - self._last >= self.period_ns:
            self._last = int(now_ns)
            return True
        return False


class RobotMarkerPublisher:
    """Throttled ``robot_markers`` publisher of a node; see the module docstring."""

    def __init__(self, node, robot: Robot, frame_id: str, *, topic: str = "robot_markers",
                 enabled: bool = True, force_scale: float = 0.01, torque_scale: float = 0.1,
                 rate: float = MAX_MARKER_RATE, tool_offset: Sequence[float] | None = None,
                 shape: ShapeFunction = constant_curvature_shape, palette: str = "estimate") -> None:
        for name, value in (("marker_force_scale", force_scale), ("marker_torque_scale", torque_scale)):
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name}: must be a finite number >= 0, got {value}")
        if palette not in PALETTES:
            raise ValueError(f"palette: {palette!r}; choose one of {', '.join(PALETTES)}")
        self.throttle = MarkerThrottle(rate)
        self.robot, self.frame_id, self.shape, self.palette = robot, frame_id, shape, palette
        self.force_scale, self.torque_scale = float(force_scale), float(torque_scale)
        self.tool_offset = tool_offset
        self.enabled = bool(enabled)
        self.published = 0
        self.errors = 0
        self.publisher = node.create_publisher(MarkerArray, topic, 1) if self.enabled else None

    @classmethod
    def declare(cls, node, robot: Robot, frame_id: str, *, schema: Schema | None = None,
                **kwargs) -> "RobotMarkerPublisher":
        """Declare :data:`PARAMETERS` on ``node`` from its ``schema`` (default: the estimator's) and
        build the publisher from their values."""
        from contwrench_ros.nodes.runner import declare_schema

        if schema is None:  # imported here: the simulator does not load the estimator's modules
            from contwrench_ros.online.estimator_parameters import SCHEMA as schema
        p = declare_schema(node, schema, PARAMETERS)
        return cls(node, robot, frame_id, enabled=bool(p['publish_markers']),
                   force_scale=p['marker_force_scale'], torque_scale=p['marker_torque_scale'],
                   rate=p['marker_rate'], **kwargs)

    def build(self, stamp_ns: int, psi: Sequence[float], wrench: Sequence[float] | None) -> MarkerArray:
        """The MarkerArray of one configuration and wrench (ValueError on non-finite input)."""
        geometry = robot_markers(self.robot, psi, wrench, shape=self.shape,
                                 force_scale=self.force_scale, torque_scale=self.torque_scale,
                                 tool_offset=self.tool_offset, frame_id=self.frame_id)
        return markers_to_msg(geometry, stamp_ns, self.palette)

    def due(self, now_ns: int) -> bool:
        """True when a marker message is due now (then the caller should :meth:`publish` one)."""
        return self.publisher is not None and self.throttle.due(now_ns)

    def offer(self, stamp_ns: int, psi: Sequence[float], wrench: Sequence[float] | None,
              now_ns: int) -> bool:
        """Publish the markers of this sample if one is due; True when published."""
        if not self.due(now_ns):
            return False
        return self.publish(stamp_ns, psi, wrench)

    def publish(self, stamp_ns: int, psi: Sequence[float], wrench: Sequence[float] | None) -> bool:
        """Build and publish the markers of one sample now (no throttle); False on an error (counted)."""
        if self.publisher is None:
            return False
        try:
            msg = self.build(stamp_ns, psi, wrench)
        except ValueError:
            self.errors += 1
            return False
        self.publisher.publish(msg)
        self.published += 1
        return True
