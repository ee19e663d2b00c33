"""Null-space priors of the estimator (16): what to assume where J_nx^T does not fix the wrench.

Each prior is a small function with typed options, registered by name in
:data:`REGISTRY` (:data:`PRIORS` lists the names).  A prior restricts the wrench to ``W = P y`` (P its basis,
6 x k) and solves ``(J_nx^T P) y = b`` for its k unknowns; it returns the
wrench, the solution operator ``Y`` (N, 6, 2n) with ``W = Y b`` (from which
chi (23) follows), and the condition of the system it actually solved,
``cond = ||J_nx^T||_F ||(J_nx^T P)^+||_F``.  Where the unknowns are not
observable the operator is zero (so is the wrench) and the estimator reports
chi as 1e16.  The prior's unknowns count as not observable at a pose (the
sample is rejected, with a reason naming the prior, the rule and the pose)
only where ``J_nx^T P`` is numerically rank-deficient, by the rule the
pseudo-inverse truncates with: a singular value at or below ``rcond`` times
the largest of ``J_nx^T P`` (for the one column of ``direction``: its norm at
or below ``rcond ||J_nx^T||_F``).  The condition number is reported, not
judged: its columns mix metres and radians, so its size depends on units.
Where the unknowns are observable but poorly (an axial force at a nearly
straight pose does almost no work) their chi (23) is large, and the
estimator rejects the sample by ``max_chi``, in newtons per newton.

* ``min_norm`` (no options): eta = 0, the minimum-norm solution of (16);
  solved by the estimator itself with the truncated pseudo-inverse.
* ``force`` (no options): a pure force at the reference point (end disk,
  or the tool point): 3 unknowns, least squares for n >= 2, minimum norm
  for n = 1.
* ``direction`` (:class:`DirectionOptions`): a force along a known unit
  direction in {b1}: 1 unknown.

Adding a prior: write its function, give it an options dataclass, add a
:class:`Prior` entry below.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from contwrench_ros.core.linalg import frobenius_inner, truncated_pinv, unit_direction
from contwrench_ros.models.base import LinearSystem

__all__ = ["REGISTRY", "PRIORS", "Prior", "PriorSolution", "NoOptions", "DirectionOptions", "get_prior"]


@dataclass(frozen=True)
class NoOptions:
    """A prior without options."""

    @classmethod
    def build(cls, **_: Any) -> "NoOptions":
        return cls()


@dataclass(frozen=True)
class DirectionOptions:
    """Options of the ``direction`` prior: the unit force direction in {b1}."""

    direction: tuple[float, float, float]

    @classmethod
    def build(cls, direction: Sequence[float] | None = None, **_: Any) -> "DirectionOptions":
        """Validated options; ``direction`` may have any nonzero length (it is normalised)."""
        return cls(tuple(float(v) for v in unit_direction(direction)))


@dataclass(eq=False)
class PriorSolution:
    """What a prior function returns for a batch (see the module docstring)."""

    wrench: np.ndarray                # (N, 6)
    operator: np.ndarray | None       # (N, 6, 2n) with W = Y b; None: the estimator's pseudo-inverse
    cond: np.ndarray | None = None    # (N,); None: that of J_nx^T
    observable: np.ndarray | None = None  # (N,) False where the prior's unknowns are not observable


def _force_solution(system: LinearSystem, basis_solve: np.ndarray, cond: np.ndarray,
                    observable: np.ndarray) -> PriorSolution:
    """W = [f; 0] from the (N, 3, 2n) operator that gives the force."""
    N, m = system.b.shape
    Y = np.zeros((N, 6, m))
    Y[:, :3] = basis_solve
    f = np.einsum("nij,nj->ni", basis_solve, system.b)
    return PriorSolution(np.concatenate([f, np.zeros_like(f)], axis=1), Y, cond, observable)


def min_norm(system: LinearSystem, X: np.ndarray, rcond: float, options: NoOptions) -> PriorSolution:
    """eta = 0: ``W = (J_nx^T)^+ b``."""
    return PriorSolution(np.einsum("nij,nj->ni", X, system.b), None)


def pure_force(system: LinearSystem, X: np.ndarray, rcond: float, options: NoOptions) -> PriorSolution:
    """A pure force at the reference point: ``P = [I; 0]``, 3 unknowns."""
    M = system.A[:, :, :3]
    Xf, rank = truncated_pinv(M, rcond)
    with np.errstate(over="ignore", invalid="ignore"):
        cond = _capped(np.sqrt(system.norm_a2 * frobenius_inner(Xf, Xf)))
    full = rank == min(M.shape[1], 3)
    cond = np.where(full, cond, 1e16)  # J_nx^T P loses rank: infinitely ill-conditioned
    observable = full  # rank by the truncation rule of the pseudo-inverse; chi judges the rest (max_chi)
    return _force_solution(system, np.where(observable[:, None, None], Xf, 0.0), cond, observable)


def along_direction(system: LinearSystem, X: np.ndarray, rcond: float,
                    options: DirectionOptions) -> PriorSolution:
    """A force along the unit direction u: ``P = [u; 0]``, 1 unknown (its magnitude)."""
    u = np.asarray(options.direction)
    col = system.A[:, :, :3] @ u  # (N, 2n)
    denom = np.sum(col * col, axis=1)
    observable = denom > rcond * rcond * system.norm_a2  # |A P| > rcond ||A||_F: rank 1 (the truncation rule)
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        cond = _capped(np.sqrt(system.norm_a2 / denom))
    safe = np.where(observable, denom, 1.0)
    row = np.where(observable[:, None], col / safe[:, None], 0.0)  # (A P)^+ (N, 2n)
    return _force_solution(system, u[None, :, None] * row[:, None, :], cond, observable)


def _capped(cond: np.ndarray) -> np.ndarray:
    """A condition number as reported: at most 1e16 (also where it overflowed or is undefined)."""
    return np.where(np.isfinite(cond), np.minimum(cond, 1e16), 1e16)


@dataclass(frozen=True)
class Prior:
    """A registered prior: its name, function, options type and one line on what it assumes."""

    name: str
    solve: Callable[[LinearSystem, np.ndarray, float, Any], PriorSolution]
    options: type
    summary: str

    def describe_rank_deficient(self, psi: Sequence[float], rcond: float) -> str:
        """Reason of a sample whose prior's system loses rank (a singular value at or below rcond x the largest)."""
        return (f"prior {self.name!r}: its unknowns are not observable at this pose (psi = [{_pose(psi)}]): "
                f"the system it solves is rank-deficient (a singular value at or below rcond {rcond:.3g} "
                f"times the largest)")

    def describe_amplified(self, psi: Sequence[float], chi: float, max_chi: float) -> str:
        """Reason of a sample whose amplification chi (23) exceeds max_chi [N per N]."""
        return (f"prior {self.name!r}: its unknowns are not observable at this pose (psi = [{_pose(psi)}]): "
                f"chi {chi:.3g} N per N exceeds max_chi {max_chi:.3g} (a load-cell error of 0.1 N could move "
                f"the wrench by up to {0.1 * chi:.3g} N)")


def _pose(psi: Sequence[float]) -> str:
    return ", ".join(f"{v:.8g}" for v in psi)


REGISTRY: Mapping[str, Prior] = {
    p.name: p for p in (
        Prior("min_norm", min_norm, NoOptions, "minimum-norm wrench (no assumption)"),
        Prior("force", pure_force, NoOptions, "a pure force at the reference point"),
        Prior("direction", along_direction, DirectionOptions, "a force along a known direction (--direction)"),
    )
}
PRIORS: tuple[str, ...] = tuple(REGISTRY)  # the names, in registry order


def get_prior(name: str) -> Prior:
    """The prior registered under ``name``; an unknown name is a ValueError listing the priors."""
    try:
        return REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(f"prior: unknown prior {name!r}; choose one of {', '.join(PRIORS)}") from None
