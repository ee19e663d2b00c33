"""What every simulated scenario shares: the truth -> joint forces -> load-cell readings.

The truth is a configuration psi and the wrench the environment applies; the
robot's mechanics model (``robot.model``, :mod:`contwrench_ros.models`) gives
the noise-free joint forces ``tau_true`` that hold psi under it (forward
statics (13)) and the joint values q; a :class:`LoadCellModel` turns
``tau_true`` into measured joint forces.  Scenarios
(:mod:`~contwrench_ros.scenarios`) and the palpation phantom
(:mod:`~contwrench_ros.phantom`) build on this module.  No rclpy here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .models import get_model
from .robot import Robot

__all__ = ["ScenarioSamples", "LoadCellModel", "ScenarioError", "samples_from_truth", "probe_tip_wrench",
           "PROBE_OFFSET", "STANDARD_GRAVITY", "PAPER_RESOLUTION"]

STANDARD_GRAVITY = 9.80665  # m/s^2, converts the paper's grams to newtons
PROBE_OFFSET = np.array([0.0, 0.0, 0.025])  # the paper's 25 mm probe, end-disk frame
PAPER_RESOLUTION = 0.5e-3 * STANDARD_GRAVITY  # +-0.5 g load-cell resolution, N


class ScenarioError(ValueError):
    """A scenario name or setting that cannot be used; the message names it."""


@dataclass(eq=False)
class ScenarioSamples:
    """A precomputed scenario, one row per sample (see the module docstring)."""

    name: str
    time: np.ndarray         # (N,) s from the start
    psi: np.ndarray          # (N, 2n) configuration
    wrench: np.ndarray       # (N, 6) applied wrench (truth) in {b1}, about the end disk or the tool point
    tau_true: np.ndarray     # (N, 3n) noise-free joint forces incl. preload
    tau: np.ndarray          # (N, 3n) measured joint forces (load-cell model applied)
    q: np.ndarray            # (N, 3n) joint values
    tool_offset: np.ndarray  # (3,)

    def __len__(self) -> int:
        return int(self.time.shape[0])


@dataclass(frozen=True)
class LoadCellModel:
    """Load cells on the backbones: bias, friction, Gaussian noise, quantization.

    ``measure`` returns ``quantize(tau_true + bias + friction * s + noise)``,
    where ``s`` (per channel) is the sign of the backbone's last motion
    (``diff(q)`` along the samples; held while the backbone does not move, 0
    before it has ever moved).  ``resolution`` 0 means no quantization; the
    paper's +-0.5 g is :data:`PAPER_RESOLUTION` (0.0049 N).
    """

    noise_std: float = 0.0
    resolution: float = 0.0
    friction: float = 0.0
    bias: tuple | None = None

    def __post_init__(self) -> None:
        for key in ("noise_std", "resolution", "friction"):
            value = getattr(self, key)
            if not (isinstance(value, (int, float, np.floating, np.integer)) and math.isfinite(value) and value >= 0):
                raise ScenarioError(f"load cell {key}: must be a finite number >= 0, got {value!r}")
        if self.bias is not None:
            b = np.asarray(self.bias, dtype=float)
            if b.ndim != 1 or not np.all(np.isfinite(b)):
                raise ScenarioError(f"load cell bias: must be a list of finite numbers, got {self.bias!r}")
            object.__setattr__(self, "bias", tuple(float(x) for x in b))

    @property
    def is_ideal(self) -> bool:
        """True when ``measure`` returns its input unchanged."""
        return (self.noise_std == 0 and self.resolution == 0 and self.friction == 0
                and (self.bias is None or not any(self.bias)))

    def friction_sign(self, q: np.ndarray) -> np.ndarray:
        """Sign of each backbone's last motion, (N, m): held while still, 0 before any motion."""
        q = np.asarray(q, dtype=float)
        sign = np.zeros_like(q)
        if q.shape[0] > 1:
            sign[1:] = np.sign(np.diff(q, axis=0))
        # hold the last nonzero sign: index of the last moving sample at or before each row
        rows = np.arange(q.shape[0])[:, None]
        last = np.maximum.accumulate(np.where(sign != 0, rows, -1), axis=0)
        held = np.take_along_axis(sign, np.maximum(last, 0), axis=0)
        return np.where(last >= 0, held, 0.0)

    def measure(self, tau_true, q=None, rng: np.random.Generator | None = None) -> np.ndarray:
        """Measured joint forces (N, m) for noise-free ``tau_true`` (N, m) [N].

        ``q`` (N, m) is needed when ``friction`` > 0; ``rng`` when
        ``noise_std`` > 0 (a fresh unseeded generator otherwise).
        """
        tau_true = np.asarray(tau_true, dtype=float)
        if tau_true.ndim != 2:
            raise ScenarioError(f"tau_true: expected shape (N, channels), got {tau_true.shape}")
        out = tau_true.copy()
        if self.bias is not None:
            if len(self.bias) != tau_true.shape[1]:
                raise ScenarioError(
                    f"load cell bias: {len(self.bias)} values for {tau_true.shape[1]} channels")
            out += np.asarray(self.bias)
        if self.friction > 0:
            if q is None:
                raise ScenarioError("load cell friction: needs the joint values q")
            q = np.asarray(q, dtype=float)
            if q.shape != tau_true.shape:
                raise ScenarioError(f"q: shape {q.shape} does not match tau {tau_true.shape}")
            out += self.friction * self.friction_sign(q)
        if self.noise_std > 0:
            rng = np.random.default_rng() if rng is None else rng
            out += rng.normal(0.0, self.noise_std, size=out.shape)
        if self.resolution > 0:
            out = np.round(out / self.resolution) * self.resolution
        return out


def probe_tip_wrench(robot: Robot, psi: np.ndarray, force: np.ndarray,
                     probe_offset: Sequence[float] = PROBE_OFFSET,
                     tool_offset: Sequence[float] | None = None) -> np.ndarray:
    """Wrench (N, 6) in {b1} of forces ``force`` (N, 3) acting at the probe tip.

    The moment is taken about the end disk, or about ``tool_offset`` (a point in
    the end-disk frame) when given: ``m = (R_tip (probe - tool)) x f``.
    """
    force = np.asarray(force, dtype=float)
    _, R = get_model(robot.model).tip_pose(robot, psi)
    tool = np.zeros(3) if tool_offset is None else np.asarray(tool_offset, float).reshape(3)
    arm = np.einsum("nij,j->ni", R, np.asarray(probe_offset, float) - tool)
    return np.concatenate([force, np.cross(arm, force)], axis=1)


def samples_from_truth(name: str, robot: Robot, time: np.ndarray, psi: np.ndarray, wrench: np.ndarray, *,
                       load_cell: LoadCellModel | None = None, seed: int | None = 0,
                       preload=0.0, tool_offset: Sequence[float] | None = None) -> ScenarioSamples:
    """Complete a scenario from its truth: forward statics (13), joint values, load cells.

    ``wrench`` must already be expressed about ``tool_offset`` (end disk when
    None).  Reusable by other scenario modules (e.g. palpation).
    """
    time = np.asarray(time, dtype=float)
    psi = np.asarray(psi, dtype=float)
    wrench = np.asarray(wrench, dtype=float)
    n = time.shape[0]
    if psi.shape != (n, robot.n_config) or wrench.shape != (n, 6):
        raise ScenarioError(f"scenario {name!r}: psi {psi.shape} / wrench {wrench.shape} do not match "
                            f"{n} samples of a {robot.n_segments}-segment robot")
    offset = np.zeros(3) if tool_offset is None else np.asarray(tool_offset, float).reshape(3)
    mechanics = get_model(robot.model)
    tau_true = mechanics.joint_forces_for_wrench(robot, psi, wrench, preload=preload, tool_offset=offset)
    q = mechanics.joint_values(robot, psi)
    model = LoadCellModel() if load_cell is None else load_cell
    tau = model.measure(tau_true, q, rng=np.random.default_rng(seed))
    return ScenarioSamples(name, time, psi, wrench, tau_true, tau, q, offset)
