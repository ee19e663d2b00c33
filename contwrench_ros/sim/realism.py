"""The simulator's ``realism`` block: what a real robot adds to a simulated recording (issue 28; sim floor).

Every effect is off by default (zeros) and seeded (``seed``); the live
``load_cell_sim`` node (parameters ``realism.*``) and ``contwrench synth``
(``--realism-*`` options) take the same names and give the same numbers.

Physics (the robot that makes the data, :meth:`Realism.plant`):

* ``modulus_factors``: each segment's backbone moduli (bending stiffness
  and Young's modulus; explicit ``rod:`` sections) times its factor (one
  value for all segments, or n);
* ``friction_coefficient``: capstan friction mu in the spacer disks
  (cosserat.md, "What real robots add"), the rod model only; each
  backbone's sliding direction follows the history of its target path
  length (:func:`contwrench_ros.sim.sliding_history.sliding_from_history`,
  threshold :data:`~contwrench_ros.sim.sliding_history.PLANT_SLIDING_THRESHOLD`);
* ``actuation_compliance`` [m/N per line]: the encoders read
  ``q = q_path + c tau`` (tau what the backbone carries).

Measurement (:meth:`Realism.measure`, after the scenario's own load-cell
model of ``noise_std``/``resolution``/``friction``/``bias``):

* load cells: ``tau_measured = tau / gain + bias + N(0, load_cell_noise)``,
  gain ``1 + N(0, load_cell_gain_std)`` and bias ``N(0, load_cell_bias_std)``
  per cell, drawn once (:meth:`Realism.load_cells`); the description that
  undoes them has ``load_cell_offsets = bias`` and ``load_cell_gains = gain``;
* ``tracker_noise`` [rad per axis]: each end disk's frame rotated by a
  Gaussian rotation vector, psi read off the noisy frames;
* ``encoder_noise`` [m]: Gaussian on each q.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import numpy as np

from contwrench_ros.core.robot import Robot, RodSection
from contwrench_ros.sim.frames import absolute_disk_rotations, psi_rotations, small_rotations
from contwrench_ros.sim.simulation import ScenarioSamples

__all__ = ["Realism", "REALISM_FIELDS", "scale_moduli", "realistic_scenario"]

REALISM_FIELDS = ("friction_coefficient", "actuation_compliance", "modulus_factors", "load_cell_bias_std",
                  "load_cell_gain_std", "load_cell_noise", "tracker_noise", "encoder_noise", "seed")


def scale_moduli(robot: Robot, factor: Sequence[float]) -> Robot:
    """``robot`` with segment t's backbone moduli (bending stiffness, Young's modulus, an explicit ``rod:``
    section) times ``factor[t]``."""
    segments = []
    for seg, f in zip(robot.segments, factor):
        scaled = {}
        for key in ("primary", "secondary"):
            bb = getattr(seg, key)
            scaled[key] = dataclasses.replace(
                bb, bending_stiffness=bb.bending_stiffness * f,
                youngs_modulus=None if bb.youngs_modulus is None else bb.youngs_modulus * f)
        if seg.rod is not None:
            scaled["rod"] = RodSection(*(float(v) * f for v in dataclasses.astuple(seg.rod)))
        segments.append(dataclasses.replace(seg, **scaled))
    return robot.replace(segments=tuple(segments))


@dataclasses.dataclass(frozen=True)
class Realism:
    """Sizes of the realism block (the module docstring; zeros: that effect off)."""

    friction_coefficient: float = 0.0
    actuation_compliance: float = 0.0                 # m/N per actuation line
    modulus_factors: tuple[float, ...] = (1.0,)       # one for all segments, or one per segment
    load_cell_bias_std: float = 0.0                   # N
    load_cell_gain_std: float = 0.0                   # relative
    load_cell_noise: float = 0.0                      # N per sample
    tracker_noise: float = 0.0                        # rad per axis of each end disk's frame
    encoder_noise: float = 0.0                        # m
    seed: int = 0

    def __post_init__(self) -> None:
        for name in REALISM_FIELDS[:-1]:
            if name == "modulus_factors":
                continue
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                raise ValueError(f"realism.{name}: must be a finite number >= 0, got {value!r}")
        factors = tuple(float(f) for f in np.atleast_1d(np.asarray(self.modulus_factors, float)))
        if not factors or not all(math.isfinite(f) and f > 0.0 for f in factors):
            raise ValueError(f"realism.modulus_factors: must be finite numbers > 0, got {list(factors)}")
        object.__setattr__(self, "modulus_factors", factors)
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ValueError(f"realism.seed: must be an integer >= 0, got {self.seed!r}")

    def __str__(self) -> str:
        on = [f"{name} {getattr(self, name):g}" for name in REALISM_FIELDS[:-1]
              if name != "modulus_factors" and getattr(self, name)]
        if any(f != 1.0 for f in self.modulus_factors):
            on.append("modulus_factors " + ",".join(f"{f:g}" for f in self.modulus_factors))
        return (", ".join(on) or "off") + f" (seed {self.seed})"

    @property
    def active(self) -> bool:
        """True when some effect is on."""
        return any(getattr(self, f) for f in REALISM_FIELDS[:-1] if f != "modulus_factors") or any(
            f != 1.0 for f in self.modulus_factors)

    def factors(self, n: int) -> np.ndarray:
        """The modulus factor of each of n segments."""
        f = np.asarray(self.modulus_factors, float)
        if f.size == 1:
            return np.full(n, f[0])
        if f.size != n:
            raise ValueError(f"realism.modulus_factors: expected 1 or {n} values, got {f.size}")
        return f

    def plant(self, robot: Robot) -> Robot:
        """The robot that makes the data: moduli scaled, friction and actuation compliance of this block."""
        if self.friction_coefficient > 0.0 and robot.model != "cosserat":
            raise ValueError(f"realism.friction_coefficient: friction is simulated by the rod only (model "
                             f"cosserat), the robot's model is {robot.model}")
        out = robot
        if np.any(self.factors(robot.n_segments) != 1.0):
            out = scale_moduli(robot, self.factors(robot.n_segments))
        return out.replace(friction_coefficient=float(self.friction_coefficient),
                           actuation_compliance=np.full(robot.n_joints, float(self.actuation_compliance)))

    def load_cells(self, n_joints: int) -> tuple[np.ndarray, np.ndarray]:
        """(bias [N], gain) of each load cell, drawn from ``seed`` (the same for every recording)."""
        rng = np.random.default_rng(self.seed)
        bias = rng.normal(0.0, self.load_cell_bias_std, n_joints) if self.load_cell_bias_std else np.zeros(n_joints)
        gain = 1.0 + (rng.normal(0.0, self.load_cell_gain_std, n_joints) if self.load_cell_gain_std
                      else np.zeros(n_joints))
        return bias, gain

    def measure(self, samples: ScenarioSamples, plant: Robot) -> ScenarioSamples:
        """``samples`` (of the ``plant``; q its path lengths) as the realism block's instruments read them."""
        if not self.active:
            return samples
        rng = np.random.default_rng([self.seed, 1])
        N, m = samples.tau.shape
        n = plant.n_segments
        bias, gain = self.load_cells(m)
        tau = samples.tau / gain + bias
        if self.load_cell_noise:
            tau = tau + rng.normal(0.0, self.load_cell_noise, (N, m))
        q = plant.measured_joint_values(samples.q, samples.tau_true)
        if self.encoder_noise:
            q = q + rng.normal(0.0, self.encoder_noise, (N, m))
        psi = samples.psi
        if self.tracker_noise:
            from contwrench_ros.models.cosserat.outputs import psi_from_rotations, relative_rotations

            seen = absolute_disk_rotations(psi_rotations(psi)) @ small_rotations(rng, (N, n), self.tracker_noise)
            psi = psi_from_rotations(relative_rotations(seen))
        return dataclasses.replace(samples, tau=tau, q=q, psi=psi)


def realistic_scenario(name: str, robot: Robot, realism: Realism, **options) -> ScenarioSamples:
    """Scenario ``name`` (:func:`contwrench_ros.sim.scenarios.build_scenario` with ``options``) made by
    ``realism.plant(robot)`` and read by ``realism``'s instruments; a ScenarioError names a bad setting."""
    from contwrench_ros.sim.scenarios import ScenarioError, build_scenario

    try:
        plant = realism.plant(robot)
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    return realism.measure(build_scenario(name, plant, **options), plant)
