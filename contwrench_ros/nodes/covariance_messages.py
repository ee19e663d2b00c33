"""``wrench_stddev`` and ``wrench_covariance``: the estimate's uncertainty as ROS messages.

geometry_msgs has no wrench-with-covariance message, so the estimator
publishes two companions of ``wrench`` (same stamp, published right after
it; see :mod:`contwrench_ros.estimation.covariance` for what is computed):

* ``wrench_stddev`` (geometry_msgs/WrenchStamped): the 1-sigma of each
  component, sqrt of the covariance's diagonal [N, N m], same stamp and
  frame_id as ``wrench``;
* ``wrench_covariance`` (std_msgs/Float64MultiArray): the 6x6 covariance of
  ``[fx, fy, fz, mx, my, mz]``, 36 values row-major, layout dims ``row``
  (size 6, stride 36) and ``col`` (size 6, stride 6), data_offset 0.  It has
  no header: it belongs to the ``wrench`` published just before it.

Only message classes are imported (no DDS is needed to build them).

How the estimator node uses it
------------------------------
Parameters (declared by :meth:`CovariancePublisher.declare` from the estimator's
schema, :mod:`contwrench_ros.online.estimator_parameters`; read only):
``joint_force_std`` (N; one value, or 3n values, one per load cell) and
``configuration_std`` (rad; one value or 2n); 0 (the default) means the
topics are not published.  Both topics use the output QoS of ``wrench``::

    # __init__, after self.robot and self.frame_id are set, output_qos made:
    self.covariance = CovariancePublisher.declare(self, self.robot, self.frame_id, output_qos)
    # _estimate: the estimate (and, when enabled, its covariance) in one call
    estimate, cov = self.covariance.estimate(psi, tau, prior=self.prior,
                                             tool_offset=self.tool_offset,
                                             direction=self.direction, rcond=self.rcond)
    # ... right after self.wrench_pub.publish(...):
    self.covariance.publish(cov, stamp)

Without noise parameters ``estimate`` is ``estimate_wrench`` and
``publish`` does nothing.  A sample whose covariance is undefined
(configuration noise at a straight segment) publishes nothing on the two
topics and is counted in ``skipped`` (its reason in ``last_skip_reason``).
The covariance is that of the unfiltered wrench; a tare offset (a constant)
does not change it.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
from geometry_msgs.msg import WrenchStamped
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from contwrench_ros.estimation.covariance import WrenchCovariance, estimate_with_covariance, noise_covariance
from contwrench_ros.estimation.estimator import estimate_wrench
from contwrench_ros.nodes.messages import fill_wrench, wrench_to_msg
from contwrench_ros.online.estimator_parameters import SCHEMA as ESTIMATOR_SCHEMA

__all__ = ["stddev_to_msg", "covariance_to_msg", "fill_covariance", "CovariancePublisher"]


def stddev_to_msg(stddev: Sequence[float], stamp_ns: int, frame_id: str) -> WrenchStamped:
    """WrenchStamped of the 1-sigma ``[sfx, sfy, sfz, smx, smy, smz]`` (all >= 0, finite)."""
    s = [float(v) for v in stddev]
    if len(s) != 6 or not all(0.0 <= v < float("inf") for v in s):
        raise ValueError(f"stddev: expected 6 finite values >= 0, got {s}")
    return wrench_to_msg(s, stamp_ns, frame_id)


def _layout_msg() -> Float64MultiArray:
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label="row", size=6, stride=36),
                      MultiArrayDimension(label="col", size=6, stride=6)]
    msg.layout.data_offset = 0
    return msg


def fill_covariance(msg: Float64MultiArray, covariance) -> Float64MultiArray:
    """Overwrite the data of a covariance message (its layout kept) with a finite 6x6 matrix."""
    P = np.asarray(covariance, dtype=float)
    if P.shape != (6, 6) or not np.isfinite(P).all():
        raise ValueError(f"covariance: expected a finite 6 x 6 matrix, got shape {P.shape}")
    msg.data = P.reshape(36).tolist()
    return msg


def covariance_to_msg(covariance) -> Float64MultiArray:
    """Float64MultiArray of a 6x6 covariance: 36 values row-major, dims ``row`` and ``col``."""
    return fill_covariance(_layout_msg(), covariance)


def _noise_parameter(value, size: int, name: str):
    """A std parameter: one value or ``size``; 0 (all zeros) means off (None). ValueError naming it."""
    values = [float(value)] if isinstance(value, (int, float)) else [float(v) for v in value]
    noise_covariance(values, size, name)  # the checks: count, finite, >= 0
    if not any(values):
        return None
    return values[0] if len(values) == 1 else values


class CovariancePublisher:
    """The estimator's ``wrench_stddev`` / ``wrench_covariance`` outputs (see the module docstring)."""

    PARAMETERS = ("joint_force_std", "configuration_std")  # in the estimator's schema

    def __init__(self, node, robot, frame_id: str, qos, joint_force_std, configuration_std) -> None:
        self.robot = robot
        self.joint_force_std = joint_force_std
        self.configuration_std = configuration_std
        self.enabled = joint_force_std is not None or configuration_std is not None
        self.skipped = 0
        self.last_skip_reason = ""
        self._stddev_msg = wrench_to_msg(np.zeros(6), 0, frame_id)
        self._covariance_msg = _layout_msg()
        self.stddev_pub = self.covariance_pub = None
        if self.enabled:
            self.stddev_pub = node.create_publisher(WrenchStamped, "wrench_stddev", qos)
            self.covariance_pub = node.create_publisher(Float64MultiArray, "wrench_covariance", qos)

    @classmethod
    def declare(cls, node, robot, frame_id: str, qos) -> "CovariancePublisher":
        """Declare ``joint_force_std`` and ``configuration_std`` on ``node`` from the estimator's schema;
        the publishers if either is set."""
        from contwrench_ros.nodes.runner import declare_schema

        p = declare_schema(node, ESTIMATOR_SCHEMA, cls.PARAMETERS)
        jf = _noise_parameter(p["joint_force_std"], robot.n_joints, "joint_force_std")
        cfg = _noise_parameter(p["configuration_std"], robot.n_config, "configuration_std")
        return cls(node, robot, frame_id, qos, jf, cfg)

    def estimate(self, psi, tau, **options):
        """``(estimate, covariance or None)``: :func:`estimate_with_covariance` when enabled, else
        :func:`estimate_wrench` alone."""
        if not self.enabled:
            return estimate_wrench(self.robot, psi, tau, **options), None
        return estimate_with_covariance(self.robot, psi, tau, self.joint_force_std, self.configuration_std,
                                        **options)

    def publish(self, covariance: WrenchCovariance | None, stamp_ns: int) -> bool:
        """Publish ``wrench_stddev`` then ``wrench_covariance`` of one sample; False if nothing was sent."""
        if covariance is None or self.stddev_pub is None:
            return False
        if not bool(covariance.valid):
            self.skipped += 1
            self.last_skip_reason = str(covariance.reason)
            return False
        P = covariance.covariance
        std = np.sqrt(np.maximum(np.diagonal(P), 0.0))
        if not (np.isfinite(P).all() and np.isfinite(std).all()):  # never for a valid sample: a guard
            self.skipped += 1
            self.last_skip_reason = "covariance is not finite"
            return False
        self.stddev_pub.publish(fill_wrench(self._stddev_msg, std.tolist(), stamp_ns))
        self.covariance_pub.publish(fill_covariance(self._covariance_msg, P))
        return True
