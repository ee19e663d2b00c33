"""The interface every mechanics model offers, and the result types they share.

A model is an object (one per model, registered by name in
:data:`contwrench_ros.models.MODELS`) that answers questions about a robot
description (:class:`~contwrench_ros.core.robot.Robot`) at a configuration psi.
Arrays are flat batches: psi (N, 2n), tau and q (N, 3n), a wrench (N, 6);
frames, signs and orderings are those of ``docs/conventions.md``.

What a model answers (method names the estimator and the simulation call):

* ``check(robot, psi, tau=None) -> reasons (N,)``: per-sample input checks,
  '' for a usable sample, else a sentence saying what is wrong.
* ``linear_system(robot, psi, tau, tool_offset=None) -> LinearSystem``: the
  system (15) ``A W = b`` with ``A = J_nx^T`` (N, 2n, 6) and
  ``b = grad E - J_nq^T tau`` (N, 2n), plus the coupling Gram matrix
  ``J_nq^T J_nq`` (N, 2n, 2n) from which the index chi (23) follows.
* ``solve_one(robot, psi, tau, tool_offset, rcond, subtract_offsets)``:
  optional private fast path for one plain minimum-norm sample (Python
  lists in); returns ``(reason, (W, chi, cond, residual, Y, X, Y Y^T) or None)``
  or None when the model has none, with ``X = (J_nx^T)^-1`` and
  ``Y = X J_nq^T`` (the covariance's dW/dtau is ``-Y``).  It must equal the general path (a test holds it).
* ``estimate``: None for a model that is linear in W (then
  :func:`contwrench_ros.estimation.estimator.estimate_wrench` solves its
  ``linear_system``); a model that is not linear in W sets it to a callable
  ``estimate(robot, psi, tau, *, prior, prior_options, tool_offset, rcond,
  subtract_offsets) -> WrenchEstimate`` with the same meaning.
* ``forward(robot, tau, wrench=None, warm_start=None) -> ForwardSolution``:
  forward statics (13), joint forces (and an external wrench) to the
  configuration.
* ``joint_forces_for_wrench(robot, psi, wrench, preload=0.0, tool_offset=None)``:
  the reverse, joint forces that hold psi under a wrench (simulation).
* ``joint_values(robot, psi)`` and ``configuration_from_joint_values(robot, q)``:
  the map q <-> psi.
* ``tip_pose(robot, psi, tool_offset=None) -> (position (N, 3), rotation (N, 3, 3))``.
* ``shape(robot, psi, points_per_segment=20) -> (points, rotations)``: the
  backbone's points (N, n * points_per_segment + 1, 3) and the disk frames'
  rotations, for pictures.

Friction (issue 28): a model that models the backbones' friction in the
spacer disks (``robot.friction_coefficient``) has the capability
``friction``: its ``forward`` and ``estimate`` take ``sliding=`` (None or
(N, 3n) values in {-1, 0, +1}: +1 a backbone sliding toward the base, its q
decreasing; -1 away from it; 0 unknown, no friction on it).  A model gets
the capability by naming it in ``capabilities`` or, without that, when both
its ``forward`` and its ``estimate`` take a ``sliding`` keyword (checked once,
when the class is made).  The estimator passes ``sliding`` only to such a
model; any other ignores friction (:func:`friction_ignored` says so).
"""
from __future__ import annotations

import inspect
from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar, Protocol, Sequence, runtime_checkable

import numpy as np

__all__ = ["Model", "LinearSystem", "WrenchEstimate", "ForwardSolution", "CAPABILITIES", "ForwardStatics",
           "EstimatesWrench", "ShapeFromConfiguration", "ConfigurationFromJoints", "ModelsFriction",
           "friction_ignored"]


@dataclass(eq=False)
class WrenchEstimate:
    """Result of an estimate; arrays have the caller's batch shape.

    ``wrench`` is ``[fx, fy, fz, mx, my, mz]`` in {b1} about the reference
    point; ``rank`` the numerical rank of J_nx^T; ``cond`` the Frobenius
    condition number of the system that was actually solved: for
    ``min_norm`` ``||J_nx^T||_F ||(J_nx^T)^+||_F`` (an upper bound of the
    2-norm condition; 1e16 where J_nx^T is rank deficient), for a prior
    ``||J_nx^T||_F ||(J_nx^T P)^+||_F`` with P the prior's basis; ``chi`` the
    index (23) of that solve; ``residual`` the norm of the part of (15) the
    estimate does not explain; ``valid`` False where the input was rejected
    (``reason`` says why; the wrench is then zero).  ``model`` names the
    mechanics model that made the estimate.
    """

    wrench: np.ndarray
    chi: np.ndarray
    rank: np.ndarray
    cond: np.ndarray
    residual: np.ndarray
    valid: np.ndarray
    reason: np.ndarray
    prior: str
    model: str = "constant_curvature"

    @property
    def force(self) -> np.ndarray:
        return self.wrench[..., :3]

    @property
    def torque(self) -> np.ndarray:
        return self.wrench[..., 3:]


@dataclass(eq=False)
class ForwardSolution:
    """Result of forward statics; arrays have the caller's batch shape.

    ``psi`` (.., 2n) the configuration, ``twist`` (.., n) each segment's twist
    about its backbone (zero for models without torsion), ``q`` (.., 3n) the
    backbone displacements, ``tip_position`` (.., 3) and ``tip_rotation``
    (.., 3, 3) of the distal end disk in {b1}, ``residual`` (..,) of the
    equilibrium, ``converged`` (..,) False where the solver did not converge,
    ``reason`` (..,) then says why ('' where converged; None: not given).
    ``shape`` optionally holds backbone points for pictures.
    """

    psi: np.ndarray
    twist: np.ndarray
    q: np.ndarray
    tip_position: np.ndarray
    tip_rotation: np.ndarray
    residual: np.ndarray
    converged: np.ndarray
    shape: np.ndarray | None = None
    reason: np.ndarray | None = None


@dataclass(eq=False)
class LinearSystem:
    """The system (15) of a batch: ``A W = b`` and the coupling for chi (23).

    ``A = J_nx^T`` (N, 2n, 6); ``b = grad E - J_nq^T tau`` (N, 2n);
    ``coupling = J_nq^T J_nq`` (N, 2n, 2n), so that for any solution operator
    X (6, 2n) chi = sqrt(trace(X coupling X^T)); ``norm_a2 = ||A||_F^2`` (N,);
    ``singular`` (N,) True where the model knows A loses rank (e.g. a
    straight segment): such rows skip the LU fast path.
    """

    A: np.ndarray
    b: np.ndarray
    coupling: np.ndarray
    norm_a2: np.ndarray
    singular: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))


@runtime_checkable
class ForwardStatics(Protocol):
    """Capability ``forward``: forward statics (13), joint forces (and a wrench) to the configuration."""

    def forward(self, robot, tau, wrench=None, warm_start=None) -> "ForwardSolution": ...


@runtime_checkable
class EstimatesWrench(Protocol):
    """Capability ``estimate``: the wrench from psi and tau (its ``linear_system`` (15) or ``estimate``)."""

    def check(self, robot, psi: np.ndarray, tau: np.ndarray | None = None) -> np.ndarray: ...


@runtime_checkable
class ShapeFromConfiguration(Protocol):
    """Capability ``shape``: backbone points and disk frames from psi alone."""

    def shape(self, robot, psi, points_per_segment: int = 20) -> tuple[np.ndarray, np.ndarray]: ...


@runtime_checkable
class ConfigurationFromJoints(Protocol):
    """Capability ``configuration``: psi from the joint values q alone (``configuration_source: joint_positions``)."""

    def configuration_from_joint_values(self, robot, q) -> np.ndarray: ...


@runtime_checkable
class ModelsFriction(Protocol):
    """Capability ``friction``: ``forward`` and ``estimate`` take the backbones' sliding directions ``sliding=``."""

    def forward(self, robot, tau, wrench=None, warm_start=None, *, sliding=None) -> "ForwardSolution": ...

    def estimate(self, robot, psi, tau, *args, sliding=None, **kwargs) -> "WrenchEstimate": ...


#: What a model can do, by name: the protocol it then implements and what it means.
CAPABILITIES: dict[str, tuple[type, str]] = {
    "forward": (ForwardStatics, "forward statics"),
    "estimate": (EstimatesWrench, "the wrench estimate"),
    "shape": (ShapeFromConfiguration, "its shape from the configuration psi alone"),
    "configuration": (ConfigurationFromJoints, "the configuration psi from the joint values q alone "
                                               "(use the configuration topic)"),
    "friction": (ModelsFriction, "friction in the spacer disks (friction_coefficient; the sliding directions)"),
}


def _takes_sliding(function) -> bool:
    try:
        return "sliding" in inspect.signature(function).parameters
    except (TypeError, ValueError):  # not a Python function (None: linear in W)
        return False


class Model:
    """Base class of the mechanics models; see the module docstring for the methods.

    Subclasses set ``name``, list what they can do in ``capabilities`` (names of
    :data:`CAPABILITIES`; :func:`contwrench_ros.models.require_capability` checks
    them where a model is chosen) and implement the methods; those left out raise
    NotImplementedError naming the model and the method.
    """

    name: ClassVar[str] = ""
    capabilities: ClassVar[frozenset[str]] = frozenset()
    estimate: ClassVar[Callable[..., WrenchEstimate] | None] = None  # None: linear in W

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        if _takes_sliding(getattr(cls, "forward", None)) and _takes_sliding(getattr(cls, "estimate", None)):
            cls.capabilities = frozenset(cls.capabilities) | {"friction"}

    def _missing(self, what: str):
        return NotImplementedError(f"model {self.name!r} does not provide {what}")

    def check(self, robot, psi: np.ndarray, tau: np.ndarray | None = None) -> np.ndarray:
        raise self._missing("input checks")

    def linear_system(self, robot, psi: np.ndarray, tau: np.ndarray,
                      tool_offset: Sequence[float] | None = None) -> LinearSystem:
        raise self._missing("the linear system (15)")

    def solve_one(self, robot, psi: list, tau: list, tool_offset, rcond: float,
                  subtract_offsets: bool) -> Any:
        return None  # no fast path: the general path serves one sample too

    def forward(self, robot, tau, wrench=None, warm_start=None) -> ForwardSolution:
        raise self._missing("forward statics")

    def joint_forces_for_wrench(self, robot, psi, wrench, preload=0.0, tool_offset=None):
        raise self._missing("joint forces for a wrench")

    def joint_values(self, robot, psi) -> np.ndarray:
        raise self._missing("joint values q(psi)")

    def configuration_from_joint_values(self, robot, q) -> np.ndarray:
        raise self._missing("the configuration psi(q)")

    def tip_pose(self, robot, psi, tool_offset=None) -> tuple[np.ndarray, np.ndarray]:
        raise self._missing("the tip pose")

    def shape(self, robot, psi, points_per_segment: int = 20) -> tuple[np.ndarray, np.ndarray]:
        raise self._missing("its shape")

    def provides(self, capability: str) -> bool:
        """True when this model can do ``capability`` (a name of :data:`CAPABILITIES`)."""
        protocol, _ = CAPABILITIES[capability]
        return capability in self.capabilities and isinstance(self, protocol)

    def lacks(self, capability: str) -> str:
        """A sentence saying that this model does not provide ``capability``."""
        return f"model {self.name!r} does not provide {CAPABILITIES[capability][1]}"

    def __repr__(self) -> str:
        return f"<mechanics model {self.name}>"


def friction_ignored(robot, model: "Model") -> str:
    """'' or the sentence that ``model`` ignores the robot's friction (``friction_coefficient`` > 0).

    Say it once where a model is chosen (a note on standard error, the
    node's log and diagnostics), not per sample.
    """
    mu = float(getattr(robot, "friction_coefficient", 0.0))
    if mu > 0.0 and not model.provides("friction"):
        return (f"model {model.name!r} does not model friction: friction_coefficient {mu:g} of the robot "
                f"description is ignored")
    return ""
