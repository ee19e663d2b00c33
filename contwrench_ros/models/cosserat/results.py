"""Result types of the Cosserat model: the model seam's types with the rod's extra fields.

:class:`WrenchEstimate` and :class:`ForwardSolution` are subclasses of
those of :mod:`contwrench_ros.models.base` (so everything that reads a
model's result reads the rod's), with defaults for what only the rod has:
``base_wrench`` (the rod's internal wrench at s = 0, what a warm start
reuses), ``reason`` and ``disk_rotations``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from contwrench_ros.models import base

__all__ = ["WrenchEstimate", "ForwardSolution", "RodShape"]


@dataclass(eq=False)
class WrenchEstimate(base.WrenchEstimate):
    """Estimated wrench per sample (:class:`contwrench_ros.models.base.WrenchEstimate`), by the rod.

    ``wrench`` [fx, fy, fz, mx, my, mz] in {b1} about the end-disk centre (or
    the tool point); ``rank`` the numerical rank of d psi / d W under the
    prior; ``cond`` the 2-norm condition of d psi / d W (1e16 when rank
    deficient); ``chi`` ``||dW/dtau||_F`` at fixed psi; ``residual`` the
    configuration mismatch [rad] left; ``valid`` False with a ``reason``
    (wrench zero) when the input was rejected or the solver did not converge.
    ``base_wrench`` (.., 6) seeds the next warm start.  ``ambiguous`` (..,):
    a cold estimate found two or more wrenches that fit the data equally
    (:mod:`.starts`); ``wrench`` is the least-moment one, ``alternative_wrench``
    (.., 6) the runner-up (zero where not ambiguous; None for batches split
    between helper processes).
    """

    model: str = "cosserat"
    base_wrench: np.ndarray | None = None
    ambiguous: np.ndarray | None = None
    alternative_wrench: np.ndarray | None = None


@dataclass(eq=False)
class RodShape:
    """Positions (..., M, 3) and frames (..., M, 3, 3) along the arc, arc length (M,)."""

    s: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray

    def __iter__(self):
        """``points, rotations = shape`` as :meth:`contwrench_ros.models.base.Model.shape` returns them."""
        return iter((self.positions, self.rotations))


@dataclass(eq=False)
class ForwardSolution(base.ForwardSolution):
    """Forward statics of the rod under tau and a tip wrench (:class:`~contwrench_ros.models.base.ForwardSolution`).

    ``psi`` (.., 2n) from the end-disk frames, ``twist`` gamma_t (.., n),
    ``q`` backbone path-length changes (.., 3n), the distal end disk
    ``tip_position`` (.., 3) and ``tip_rotation`` (.., 3, 3), the boundary
    ``residual`` (scaled, dimensionless), ``converged`` (.., ) and ``reason``
    (.., ) ('' when converged).  ``base_wrench`` (.., 6), the rod's internal
    wrench at s = 0, is what a warm start reuses; ``disk_rotations`` (.., n,
    3, 3) are the R_t of each segment relative to its base disk; ``shape``
    a :class:`RodShape` when asked for.
    """

    reason: np.ndarray | None = None
    base_wrench: np.ndarray | None = None
    disk_rotations: np.ndarray | None = None
    shape: RodShape | None = None
