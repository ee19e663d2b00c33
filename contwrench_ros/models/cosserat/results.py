"""Result types of the Cosserat model (field names shared with ``models.base``).

Defined here so that the rod model stands alone; they carry exactly the
fields of the model seam's ``WrenchEstimate`` and ``ForwardSolution`` and can
be replaced by those at a merge.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["WrenchEstimate", "ForwardSolution", "RodShape"]


@dataclass(eq=False)
class WrenchEstimate:
    """Estimated wrench per sample; arrays have the caller's batch shape.

    ``wrench`` [fx, fy, fz, mx, my, mz] in {b1} about the end-disk centre (or
    the tool point); ``rank`` the numerical rank of d psi / d W under the
    prior; ``cond`` the 2-norm condition of d psi / d W (1e16 when rank
    deficient); ``chi`` ``||dW/dtau||_F`` at fixed psi; ``residual`` the
    configuration mismatch [rad] left; ``valid`` False with a ``reason``
    (wrench zero) when the input was rejected or the solver did not converge.
    """

    wrench: np.ndarray
    chi: np.ndarray
    rank: np.ndarray
    cond: np.ndarray
    residual: np.ndarray
    valid: np.ndarray
    reason: np.ndarray
    prior: str

    @property
    def force(self) -> np.ndarray:
        return self.wrench[..., :3]

    @property
    def torque(self) -> np.ndarray:
        return self.wrench[..., 3:]


@dataclass(eq=False)
class RodShape:
    """Positions (..., M, 3) and frames (..., M, 3, 3) along the arc, arc length (M,)."""

    s: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray


@dataclass(eq=False)
class ForwardSolution:
    """Forward statics of the rod under tau and a tip wrench.

    ``psi`` (.., 2n) from the end-disk frames, ``twist`` gamma_t (.., n),
    ``q`` backbone path-length changes (.., 3n), the distal end disk
    ``tip_position`` (.., 3) and ``tip_rotation`` (.., 3, 3), the boundary
    ``residual`` (scaled, dimensionless), ``converged`` (.., ) and ``reason``
    (.., ) ('' when converged).  ``base_wrench`` (.., 6), the rod's internal
    wrench at s = 0, is what a warm start reuses; ``disk_rotations`` (.., n,
    3, 3) are the R_t of each segment relative to its base disk.
    """

    psi: np.ndarray
    twist: np.ndarray
    q: np.ndarray
    tip_position: np.ndarray
    tip_rotation: np.ndarray
    residual: np.ndarray
    converged: np.ndarray
    reason: np.ndarray | None = None
    base_wrench: np.ndarray | None = None
    disk_rotations: np.ndarray | None = None
    shape: RodShape | None = None
