"""Robot description types: segments, backbones, rod sections, the robot (no file handling).

The robot of Xu & Simaan 2010, Fig. 1, Table II: ``n`` segments, each with a
central primary backbone and three secondary backbones at pitch radius ``r``.
Loading, checking and saving descriptions is :mod:`contwrench_ros.core.robot`,
which also exports these names.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

__all__ = ["Backbone", "RodSection", "Segment", "SegmentConstants", "Robot", "RobotDescriptionError"]


class RobotDescriptionError(ValueError):
    """A robot description is malformed; the message names the key."""


#: Values of a description's ``configuration_source`` (None: not said; the tracker's topic).
CONFIGURATION_SOURCES = (None, "topic", "joint_positions")


@dataclass(frozen=True)
class Backbone:
    """One backbone tube or rod.

    ``bending_stiffness`` is E I in N m^2 (0 is valid: a tendon-like backbone).
    The tube geometry is kept, when known, so that a description round-trips.
    """

    bending_stiffness: float
    outer_diameter: float | None = None
    inner_diameter: float | None = None
    youngs_modulus: float | None = None

    @staticmethod
    def second_moment(outer_diameter: float, inner_diameter: float) -> float:
        """Area moment of a tube, ``I = pi (D^4 - d^4) / 64`` [m^4]."""
        return math.pi * (outer_diameter**4 - inner_diameter**4) / 64.0


@dataclass(frozen=True)
class RodSection:
    """Lumped Cosserat-rod section of one segment (everything that crosses it).

    ``bending_stiffness`` E I and ``torsional_stiffness`` G J in N m^2,
    ``axial_stiffness`` E A and ``shear_stiffness`` G A in N (the YAML key
    ``rod`` of a segment; used only by the Cosserat model).
    """

    bending_stiffness: float
    torsional_stiffness: float
    axial_stiffness: float
    shear_stiffness: float


@dataclass(frozen=True)
class Segment:
    """One bending segment (2 DoF: theta_tL, delta_t).

    ``pitch_radius`` is the radius r at which this segment's three secondary
    backbones run, in this segment and in every proximal one they pass through
    (coupling (10)).  ``kappa`` and ``theta_c`` are the corrections (25).
    """

    length: float
    pitch_radius: float
    primary: Backbone
    secondary: Backbone
    mass_per_length: float = 0.0
    kappa: float = 1.0
    theta_c: float = 0.0
    rod: RodSection | None = None


class SegmentConstants(NamedTuple):
    """One segment's model constants as Python floats (see :class:`Robot` arrays)."""

    lengths: float
    radii: float
    kappas: float
    theta_cs: float
    ei_primary: float
    ei_secondary: float
    gammas: float


@dataclass(frozen=True, eq=False)
class Robot:
    """An n-segment continuum robot, base frame {b1}.

    ``gravity`` is the gravity vector in {b1} [m/s^2] (zeros: ignored).
    ``load_cell_offsets`` (3n values, N) are subtracted from measured joint
    forces before estimation and ``load_cell_gains`` (3n values, default 1)
    then multiply them: ``tau = gains (tau_measured - offsets)``
    (:meth:`corrected_joint_forces`; calibration writes both).  ``nested_backbone_energy`` adds the bending
    energy of every distal backbone inside the proximal segments it crosses
    (secondaries at their pitch radius, primaries concentric: ``ei_primary``
    then holds the sum over the primaries crossing the segment), the
    stiffness the Cosserat rod derives from the same backbones (one physical
    stiffness); the paper's (14) counts each segment's own backbones only
    (default False).  ``model`` names the
    mechanics model that reads this description (``contwrench_ros.models.MODELS``).
    ``friction_coefficient`` (mu, unitless, default 0) is the Coulomb
    coefficient of the backbones in the spacer disks (capstan law, read by the
    models that model friction: the Cosserat rod). ``actuation_compliance``
    (3n values, m/N, default 0) is the stretch of each backbone's actuation
    line per newton: a measured joint position is the backbone path's length
    change plus ``actuation_compliance * tau`` (:meth:`path_joint_values`).
    ``configuration_source`` (None, ``"topic"`` or ``"joint_positions"``) is
    where the configuration comes from when the description was calibrated:
    ``contwrench calibrate --model cosserat`` fits the rod from the encoders'
    q and writes ``joint_positions``, and ``contwrench process`` then
    estimates from them unless told otherwise (None: the tracker's topic).
    """

    name: str
    segments: tuple[Segment, ...]
    gravity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    load_cell_offsets: np.ndarray | None = None
    nested_backbone_energy: bool = False
    model: str = "constant_curvature"
    poisson_ratio: float = 0.3
    load_cell_gains: np.ndarray | None = None
    friction_coefficient: float = 0.0
    actuation_compliance: np.ndarray | None = None
    configuration_source: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "segments", tuple(self.segments))
        object.__setattr__(self, "gravity", np.asarray(self.gravity, dtype=float).reshape(3))
        offsets = self.load_cell_offsets
        offsets = np.zeros(3 * len(self.segments)) if offsets is None else np.asarray(offsets, float)
        if offsets.shape != (3 * len(self.segments),):
            raise RobotDescriptionError(
                f"load_cell_offsets: expected {3 * len(self.segments)} values, got {offsets.size}"
            )
        offsets.setflags(write=False)
        object.__setattr__(self, "load_cell_offsets", offsets)
        gains = self.load_cell_gains
        gains = np.ones(3 * len(self.segments)) if gains is None else np.array(gains, float)
        if gains.size != 3 * len(self.segments) and np.all(gains == 1.0):  # the default, kept by replace()
            gains = np.ones(3 * len(self.segments))
        if gains.shape != (3 * len(self.segments),):
            raise RobotDescriptionError(
                f"load_cell_gains: expected {3 * len(self.segments)} values, got {gains.size}")
        if not (np.isfinite(gains).all() and (gains > 0.0).all()):
            raise RobotDescriptionError(f"load_cell_gains: must be finite and > 0, got {gains.tolist()}")
        gains.setflags(write=False)
        object.__setattr__(self, "load_cell_gains", gains)
        object.__setattr__(self, "_has_gains", bool(np.any(gains != 1.0)))
        object.__setattr__(self, "_has_offsets", bool(np.any(offsets != 0.0)) or self._has_gains)
        mu = float(self.friction_coefficient)
        if not (math.isfinite(mu) and mu >= 0.0):
            raise RobotDescriptionError(f"friction_coefficient: must be finite and >= 0, got {mu}")
        object.__setattr__(self, "friction_coefficient", mu)
        compliance = self.actuation_compliance
        n_joints = 3 * len(self.segments)
        compliance = np.zeros(n_joints) if compliance is None else np.array(compliance, float).reshape(-1)
        if compliance.size == 1 or (compliance.size != n_joints and np.all(compliance == compliance.flat[0])):
            compliance = np.full(n_joints, float(compliance.flat[0]) if compliance.size else 0.0)
        if compliance.shape != (n_joints,):
            raise RobotDescriptionError(
                f"actuation_compliance: expected one value or {n_joints}, got {compliance.size}")
        if not (np.isfinite(compliance).all() and (compliance >= 0.0).all()):
            raise RobotDescriptionError(
                f"actuation_compliance: must be finite and >= 0 (m/N), got {compliance.tolist()}")
        compliance.setflags(write=False)
        object.__setattr__(self, "actuation_compliance", compliance)
        if self.configuration_source not in CONFIGURATION_SOURCES:
            raise RobotDescriptionError(
                f"configuration_source: expected one of {', '.join(str(v) for v in CONFIGURATION_SOURCES[1:])}, "
                f"got {self.configuration_source!r}")
        self._cache_arrays()

    # Arrays used by the vectorized kinematics and statics (one entry per segment).
    def _cache_arrays(self) -> None:
        seg = self.segments
        arrays = {
            "lengths": np.array([s.length for s in seg], float),
            "radii": np.array([s.pitch_radius for s in seg], float),
            "kappas": np.array([s.kappa for s in seg], float),
            "theta_cs": np.array([s.theta_c for s in seg], float),
            "ei_primary": np.array([s.primary.bending_stiffness for s in seg], float),
            "ei_secondary": np.array([s.secondary.bending_stiffness for s in seg], float),
            "gammas": np.array([s.mass_per_length for s in seg], float),
        }
        if self.nested_backbone_energy:  # the primaries are concentric: distal ones bend inside proximal segments
            arrays["ei_primary"] = np.cumsum(arrays["ei_primary"][::-1])[::-1].copy()
        # weights of the coupled J_nq^T J_nq (10): rho[max(k, k')], rho_m = sum_{t >= m} r_t^2
        rho = np.cumsum((arrays["radii"] ** 2)[::-1])[::-1]
        seg_of = np.arange(2 * len(seg)) // 2
        arrays["coupling_weights"] = rho[np.maximum.outer(seg_of, seg_of)]
        # radii of the coupled J_nq^T (10): row (k, c), column block t holds r_t C_k[c] for t >= k
        arrays["coupling_radii"] = np.where(seg_of[:, None] <= np.arange(len(seg))[None, :],
                                            arrays["radii"][None, :], 0.0)[:, :, None]
        for key, value in arrays.items():
            value.setflags(write=False)
            object.__setattr__(self, key, value)
        object.__setattr__(self, "_has_gravity",
                           bool(np.any(self.gravity != 0.0) and np.any(arrays["gammas"] != 0.0)))
        # the same per segment as Python floats, for the one-sample (float) formulas
        object.__setattr__(self, "segment_constants", tuple(
            SegmentConstants(*(float(arrays[k][t]) for k in SegmentConstants._fields))
            for t in range(len(seg))))
        backbones = []  # (pitch radius, E I) of the secondary backbones that bend in each segment (14)
        for k in range(len(seg)):
            owners = range(k, len(seg)) if self.nested_backbone_energy else (k,)
            backbones.append(tuple((float(arrays["radii"][t]), float(arrays["ei_secondary"][t]))
                                   for t in owners if arrays["ei_secondary"][t] != 0.0))
        object.__setattr__(self, "bending_backbones", tuple(backbones))

    @property
    def n_segments(self) -> int:
        return len(self.segments)

    @property
    def n_config(self) -> int:
        """Length of psi: ``2 n``."""
        return 2 * len(self.segments)

    @property
    def n_joints(self) -> int:
        """Length of tau and q: ``3 n``."""
        return 3 * len(self.segments)

    @property
    def has_load_cell_offsets(self) -> bool:
        """True when the load cells need a correction (an offset nonzero or a gain not 1)."""
        return self._has_offsets

    def corrected_joint_forces(self, tau: np.ndarray) -> np.ndarray:
        """``gains (tau - offsets)`` of measured joint forces (.., 3n) [N]; tau itself when there is none."""
        if not self._has_offsets:
            return tau
        out = np.asarray(tau, float) - self.load_cell_offsets
        return out * self.load_cell_gains if self._has_gains else out

    @property
    def has_actuation_compliance(self) -> bool:
        """True when some actuation line stretches (a nonzero ``actuation_compliance``)."""
        return bool(np.any(self.actuation_compliance != 0.0))

    def path_joint_values(self, q_measured: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """The backbone paths' length changes from measured joint positions (.., 3n) [m].

        ``q_path = q_measured - actuation_compliance * tau`` with tau the
        corrected joint forces [N] (tension negative, so a pulled line that
        stretches reads a q below its path's). q_measured itself when there is
        no compliance. Example: compliance 1e-4 m/N, tau -30 N, q_measured
        -2.0 mm gives q_path = -2.0e-3 - 1e-4 * (-30) = +1.0 mm.
        """
        if not self.has_actuation_compliance:
            return q_measured
        return np.asarray(q_measured, float) - self.actuation_compliance * np.asarray(tau, float)

    def measured_joint_values(self, q_path: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`path_joint_values`: what an encoder reads (.., 3n) [m]."""
        if not self.has_actuation_compliance:
            return q_path
        return np.asarray(q_path, float) + self.actuation_compliance * np.asarray(tau, float)

    @property
    def has_gravity(self) -> bool:
        """True when gravity and some mass per length are both nonzero."""
        return self._has_gravity

    @property
    def joint_names(self) -> list[str]:
        """Default backbone names ``seg1_b1, seg1_b2, ...`` (canonical order)."""
        return [f"seg{t + 1}_b{i + 1}" for t in range(self.n_segments) for i in range(3)]

    @property
    def configuration_names(self) -> list[str]:
        """Default configuration names ``theta_1, delta_1, ...``."""
        names: list[str] = []
        for t in range(self.n_segments):
            names += [f"theta_{t + 1}", f"delta_{t + 1}"]
        return names

    def replace(self, **changes: Any) -> "Robot":
        """A copy with some fields changed (dataclasses.replace)."""
        return dataclasses.replace(self, **changes)

    def with_segment_changes(self, index: int, **changes: Any) -> "Robot":
        """A copy with fields of segment ``index`` changed."""
        segments = list(self.segments)
        segments[index] = dataclasses.replace(segments[index], **changes)
        return self.replace(segments=tuple(segments))
