"""What the robot and its wrench look like: marker geometry as plain arrays (no rclpy).

:func:`robot_markers` turns a robot, the configuration psi an estimate used
and the wrench into a :class:`RobotMarkers`: the primary backbone as a
polyline (last point exactly at the distal end-disk centre), the three
secondary backbones of every segment, the disks (base disk of segment 1 and
the end disk of every segment, position and rotation), and two arrows at
the wrench's reference point: the force (``force_scale`` m/N) and the
torque (``torque_scale`` m/(N m)).  Everything is in the robot's base frame
{b1}, named ``frame_id``.  :mod:`contwrench_ros.nodes.marker_messages`
turns it into a visualization_msgs/MarkerArray; ``contwrench plot`` draws
the same polylines with matplotlib.

The shape is a callable ``shape(robot, psi, points_per_segment) ->
(points, rotations)``: ``points`` (n * points_per_segment + 1, 3) along the
primary backbone from the base-disk centre, ``rotations`` (same count, 3,
3) the frame at each point (columns x, y, z of the local frame in {b1}, z
the backbone tangent), point ``t * points_per_segment`` being disk t
(base = 0, distal end disk = n).  This is the method ``shape`` of a
mechanics model; :func:`constant_curvature_shape` is the paper's model
(arcs, eqs. (1)-(5) of Xu & Simaan 2010) built on
:func:`contwrench_ros.models.constant_curvature.kinematics.backbone_points` and
:func:`~contwrench_ros.models.constant_curvature.kinematics.disk_frames`.

Degenerate inputs: an arrow shorter than :data:`MIN_ARROW_LENGTH` (a zero
or tiny force or torque, or a zero scale) is kept with ``visible = False``
(start = end = the reference point); the message layer sends it as a DELETE
of its id, so RViz removes a stale arrow instead of drawing a degenerate
one.  A non-finite psi or wrench, or a shape that returns non-finite
values, is a ``ValueError``: no NaN reaches a marker.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from contwrench_ros.core.arcs import arc_frames
from contwrench_ros.core.robot import Robot

__all__ = [
    "MIN_ARROW_LENGTH",
    "MIN_POINTS_PER_SEGMENT",
    "Arrow",
    "RobotMarkers",
    "ShapeFunction",
    "constant_curvature_shape",
    "robot_markers",
    "rotation_to_quaternion",
]

#: Arrows shorter than this [m] are not drawn (``Arrow.visible`` False).
MIN_ARROW_LENGTH = 1.0e-6
#: Highest marker rate a node accepts [Hz].
MAX_MARKER_RATE = 30.0
#: Default marker rate [Hz]: a marker message costs milliseconds of GIL-holding CPU
#: (docs/performance.md), so 10 a second, smooth enough to watch, take little from a 1-2 kHz input loop.
DEFAULT_MARKER_RATE = 10.0
#: The backbone polyline has at least this many points per segment.
MIN_POINTS_PER_SEGMENT = 10
#: Disk diameter as a multiple of the pitch radius (the disk reaches past its secondary backbones).
DISK_DIAMETER_FACTOR = 2.8
DISK_THICKNESS = 0.001  # m

ShapeFunction = Callable[[Robot, np.ndarray, int], tuple[np.ndarray, np.ndarray]]

# secondary backbone i sits at angle (i-1) beta from x of every disk frame (model conventions)
_BACKBONE_ANGLES = np.array([0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0])


@dataclass(frozen=True)
class Arrow:
    """An arrow from ``start`` to ``end`` [m, in frame_id]; ``value`` is the vector it shows (N or N m)."""

    start: np.ndarray
    end: np.ndarray
    value: np.ndarray
    visible: bool

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.end - self.start))


@dataclass(frozen=True)
class RobotMarkers:
    """Marker geometry of one configuration and wrench, all in ``frame_id`` [m].

    ``backbone`` (n * points_per_segment + 1, 3): primary backbone, base to
    distal end-disk centre.  ``secondary[t]`` (3, t_points, 3): the three
    secondary backbones of segment t, from the base disk to segment t's end
    disk (they run through every proximal segment, coupling (10)).
    ``disk_positions`` (n+1, 3), ``disk_rotations`` (n+1, 3, 3): base disk
    first; ``disk_diameters`` (n+1,) [m], ``disk_thickness`` [m].
    ``reference_point`` (3,): where the wrench acts (end disk, or the tool
    point).
    """

    frame_id: str
    backbone: np.ndarray
    secondary: tuple[np.ndarray, ...]
    disk_positions: np.ndarray
    disk_rotations: np.ndarray
    disk_diameters: np.ndarray
    disk_thickness: float
    reference_point: np.ndarray
    force: Arrow
    torque: Arrow
    points_per_segment: int


def constant_curvature_shape(robot: Robot, psi: Sequence[float], points_per_segment: int = 20
                             ) -> tuple[np.ndarray, np.ndarray]:
    """Shape of the paper's constant-curvature model: backbone points and their frames.

    Points from :func:`~contwrench_ros.models.constant_curvature.kinematics.backbone_points`; the disk
    frames from :func:`~contwrench_ros.models.constant_curvature.kinematics.disk_frames`.  Inside
    segment t the frame at arc fraction s is ``R_bt Rz(-delta) Ry(s phi)
    Rz(delta)`` (eq. (4) with phi scaled by s), i.e. a rotation by ``s phi``
    about ``[sin delta, cos delta, 0]`` of {b_t}; at s = 1 it is the end
    disk's rotation.
    """
    from contwrench_ros.models.constant_curvature.kinematics import THETA_0, backbone_points, disk_frames

    psi = np.asarray(psi, dtype=float).reshape(robot.n_config)
    m = int(points_per_segment)
    points = backbone_points(robot, psi, m)
    _, R_disks = disk_frames(robot, psi)
    s = np.linspace(0.0, 1.0, m + 1)[1:]
    _, local = arc_frames(THETA_0 - psi[0::2], psi[1::2], robot.lengths, s)  # (n, m, 3, 3)
    rotations = [R_disks[0][None]]
    for t in range(robot.n_segments):
        rotations.append(R_disks[t] @ local[t])
    return points, np.concatenate(rotations, axis=0)


def _arrow(start: np.ndarray, value: np.ndarray, scale: float) -> Arrow:
    offset = value * scale
    length = float(np.linalg.norm(offset))
    visible = bool(math.isfinite(length) and length >= MIN_ARROW_LENGTH)
    end = start + offset if visible else start.copy()
    return Arrow(start=start.copy(), end=end, value=value.copy(), visible=visible)


def _finite(values: np.ndarray, what: str) -> np.ndarray:
    if not np.isfinite(values).all():
        shown = values.tolist() if values.size <= 6 else f"{int((~np.isfinite(values)).sum())} non-finite values"
        raise ValueError(f"{what}: must be finite, got {shown}")
    return values


def robot_markers(robot: Robot, psi: Sequence[float], wrench: Sequence[float] | None = None, *,
                  shape: ShapeFunction = constant_curvature_shape, points_per_segment: int = 20,
                  force_scale: float = 0.01, torque_scale: float = 0.1,
                  tool_offset: Sequence[float] | None = None, frame_id: str = "b1") -> RobotMarkers:
    """Marker geometry of configuration ``psi`` (2n, rad) and ``wrench`` ([f; m], N and N m, {b1}).

    ``force_scale`` [m/N] and ``torque_scale`` [m/(N m)] set the arrow
    lengths (0.01 m/N: 1 N is drawn 10 mm long); both arrows start at the
    reference point, the end-disk centre moved by ``tool_offset`` (in the
    end-disk frame, as the estimator's parameter).  ``wrench`` None draws
    no arrows.  ``points_per_segment`` below :data:`MIN_POINTS_PER_SEGMENT`
    is raised to it.
    """
    n = robot.n_segments
    psi = _finite(np.asarray(psi, dtype=float).reshape(-1), "psi")
    if psi.size != robot.n_config:
        raise ValueError(f"psi: expected {robot.n_config} values for {n} segments, got {psi.size}")
    w = np.zeros(6) if wrench is None else _finite(np.asarray(wrench, dtype=float).reshape(-1), "wrench")
    if w.size != 6:
        raise ValueError(f"wrench: expected 6 values [fx, fy, fz, mx, my, mz], got {w.size}")
    for name, value in (("force_scale", force_scale), ("torque_scale", torque_scale)):
        if not (math.isfinite(value) and value >= 0.0):
            raise ValueError(f"{name}: must be a finite number >= 0, got {value}")
    m = max(int(points_per_segment), MIN_POINTS_PER_SEGMENT)

    points, rotations = shape(robot, psi, m)
    points = _finite(np.asarray(points, dtype=float), "shape points")
    rotations = _finite(np.asarray(rotations, dtype=float), "shape rotations")
    if points.shape != (n * m + 1, 3) or rotations.shape != (n * m + 1, 3, 3):
        raise ValueError(f"shape: expected points ({n * m + 1}, 3) and rotations "
                         f"({n * m + 1}, 3, 3), got {points.shape} and {rotations.shape}")
    disk_index = np.arange(n + 1) * m
    disk_positions = points[disk_index]
    disk_rotations = rotations[disk_index]

    radii = np.asarray(robot.radii, dtype=float)
    secondary = []
    for t in range(n):
        ring = radii[t] * np.stack([np.cos(_BACKBONE_ANGLES), np.sin(_BACKBONE_ANGLES),
                                    np.zeros(3)], axis=-1)  # (3 backbones, 3) in each local frame
        span = slice(0, (t + 1) * m + 1)
        secondary.append(points[span][None] + np.einsum("kij,bj->bki", rotations[span], ring))
    # a disk carries the backbones of its own segment and of the distal ones: its diameter
    # follows the largest pitch radius it carries
    carried = np.array([radii[min(k, n - 1):].max() for k in range(n + 1)])

    reference = disk_positions[-1].copy()
    if tool_offset is not None:
        offset = _finite(np.asarray(tool_offset, dtype=float).reshape(3), "tool_offset")
        reference = reference + disk_rotations[-1] @ offset
    if wrench is None:
        force = _arrow(reference, np.zeros(3), 0.0)
        torque = _arrow(reference, np.zeros(3), 0.0)
    else:
        force = _arrow(reference, w[:3], force_scale)
        torque = _arrow(reference, w[3:], torque_scale)
    return RobotMarkers(frame_id=frame_id, backbone=points, secondary=tuple(secondary),
                        disk_positions=disk_positions, disk_rotations=disk_rotations,
                        disk_diameters=DISK_DIAMETER_FACTOR * carried, disk_thickness=DISK_THICKNESS,
                        reference_point=reference, force=force, torque=torque, points_per_segment=m)


def rotation_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``[x, y, z, w]`` (w >= 0) of a rotation matrix (Shepperd's branch choice)."""
    R = np.asarray(R, dtype=float).reshape(3, 3)
    trace = R[0, 0] + R[1, 1] + R[2, 2]
    candidates = (trace, R[0, 0], R[1, 1], R[2, 2])
    k = int(np.argmax(candidates))
    if k == 0:
        w = 0.5 * math.sqrt(max(1.0 + trace, 0.0))
        q = np.array([(R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w),
                      (R[1, 0] - R[0, 1]) / (4 * w), w])
    else:
        i = k - 1
        j, l = (i + 1) % 3, (i + 2) % 3
        v = 0.5 * math.sqrt(max(1.0 + R[i, i] - R[j, j] - R[l, l], 0.0))
        q = np.empty(4)
        q[i] = v
        q[j] = (R[j, i] + R[i, j]) / (4 * v)
        q[l] = (R[l, i] + R[i, l]) / (4 * v)
        q[3] = (R[l, j] - R[j, l]) / (4 * v)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def marker_parameters(enabled: bool, topic: str, about: str = "") -> tuple:
    """The four marker parameters of a node's schema (:mod:`contwrench_ros.online.parameters`)."""
    from contwrench_ros.online.parameters import Parameter

    return (
        Parameter("publish_markers", "bool", enabled, f"publish {topic}{about} (visualization_msgs/MarkerArray; "
                  "docs/visualization.md)"),
        Parameter("marker_force_scale", "double", 0.01, "length of the force arrow per newton [m/N]", (0.0, 1.0e3)),
        Parameter("marker_torque_scale", "double", 0.1, "length of the torque arrow per N m [m/(N m)]",
                  (0.0, 1.0e3)),
        Parameter("marker_rate", "double", DEFAULT_MARKER_RATE, f"largest rate of {topic} [Hz]",
                  (0.0, MAX_MARKER_RATE)),
    )
