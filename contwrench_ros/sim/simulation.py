"""What every simulated scenario shares: the truth -> joint forces -> load-cell readings.

The truth is a configuration psi and the wrench the environment applies; the
robot's mechanics model (``robot.model``, :mod:`contwrench_ros.models`) gives
the noise-free joint forces ``tau_true`` that hold psi under it (forward
statics (13)) and the joint values q; a :class:`LoadCellModel` turns
``tau_true`` into measured joint forces.  A robot whose model cannot do that
from psi alone (the Cosserat rod) is simulated by :func:`plant_samples`:
the constant-curvature targets become actuation forces and the rod is
solved under them (forward statics), so the data are not made by the
estimator's own model.  Scenarios
(:mod:`~contwrench_ros.sim.scenarios`) and the palpation phantom
(:mod:`~contwrench_ros.sim.phantom`) build on this module.  No rclpy here.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from contwrench_ros.models import get_model
from contwrench_ros.core.robot import Robot

__all__ = ["ScenarioSamples", "scenario_series", "LoadCellModel", "ScenarioError", "samples_from_truth",
           "probe_tip_wrench", "plant_samples", "solve_knots", "TARGET_MODEL", "DEFAULT_SOLVE_RATE",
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


def scenario_series(samples: ScenarioSamples, robot: Robot, start_time_ns: int, frame_id: str = "b1") -> dict:
    """Bag series ``{topic: series}`` of ``samples``: /joint_forces (q in position, tau in effort),
    /configuration (psi), /wrench_truth (in ``frame_id``), stamped ``start_time_ns`` plus the samples' time."""
    from contwrench_ros.io.bags import JointStateSeries, WrenchSeries

    stamp = start_time_ns + np.round(samples.time * 1e9).astype(np.int64)
    return {
        "/joint_forces": JointStateSeries(stamp_ns=stamp, names=tuple(robot.joint_names),
                                          position=samples.q, effort=samples.tau),
        "/configuration": JointStateSeries(stamp_ns=stamp, names=tuple(robot.configuration_names),
                                           position=samples.psi),
        "/wrench_truth": WrenchSeries(stamp_ns=stamp, force=samples.wrench[:, :3],
                                      torque=samples.wrench[:, 3:], frame_id=frame_id),
    }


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


# --------------------------------------------------------------------------- a plant other than the estimator's model

#: The model whose statics turn a scenario's target poses into actuation forces.
TARGET_MODEL = "constant_curvature"
#: Default rate [Hz] at which a slow plant (the rod) is solved along a scenario; interpolated in between.
DEFAULT_SOLVE_RATE = 50.0
SOLVE_BLOCK = 32  # knots solved together (the rod vectorizes a block)


def solve_knots(count: int, inputs: np.ndarray, every: int) -> np.ndarray:
    """Sorted sample indices at which the plant is solved; the rest is interpolated.

    Every ``every``-th sample, the first and the last, and both sides of every
    change that is not smooth: the first and last sample of each run of
    identical inputs (a held pose or load: solved once, copied) and the two
    samples of a jump (a step larger than 20 times the median step).
    """
    keep = np.zeros(count, bool)
    keep[::max(1, int(every))] = True
    keep[[0, -1]] = True
    if count > 1:
        step = np.abs(np.diff(inputs, axis=0)).max(axis=1)  # step[i]: from sample i to i + 1
        moving = step[step > 0]
        jump = step > 20.0 * np.median(moving) if moving.size else np.zeros(step.size, bool)
        mark = np.flatnonzero(jump | (step == 0))
        keep[mark] = True
        keep[mark + 1] = True
    return np.flatnonzero(keep)


def _interpolate(time: np.ndarray, knots: np.ndarray, values: np.ndarray, breaks: np.ndarray) -> np.ndarray:
    """Values at every sample from those at the knots: cubic splines between breaks, linear on short pieces."""
    from scipy.interpolate import CubicSpline

    out = np.empty((time.size, values.shape[1]))
    edges = np.unique(np.r_[0, breaks, knots.size - 1])
    for a, b in zip(edges[:-1], edges[1:]):
        k = knots[a:b + 1]
        rows = np.arange(k[0], k[-1] + 1)
        if k.size >= 4:
            out[rows] = CubicSpline(time[k], values[a:b + 1], axis=0)(time[rows])
        else:
            for j in range(values.shape[1]):
                out[rows, j] = np.interp(time[rows], time[k], values[a:b + 1, j])
    return out


def plant_samples(targets: ScenarioSamples, robot: Robot, *, load_cell: LoadCellModel | None = None,
                  seed: int | None = 0, preload=0.0, solve_rate: float = DEFAULT_SOLVE_RATE,
                  progress=None) -> ScenarioSamples:
    """A scenario simulated on the robot's own model (e.g. the rod) from its constant-curvature targets.

    The target poses ``targets.psi`` become actuation forces: the
    constant-curvature statics (15) at zero load for the target, plus the
    ``preload``.  The plant (``robot.model``) is solved under those forces and
    the scenario's wrench, block by block along the trajectory (a block
    warm-started from the previous block's last solution, or cold: the first
    block runs cold, the second warm, the rest the way that was faster per
    knot, which for a vectorized solver can be cold); the published configuration is psi
    read off the solved end-disk frames, q are the plant's joint values, the
    truth is the applied wrench (about ``targets.tool_offset``, with the arm
    of the plant's actual tip).  The plant is solved at the knots of
    :func:`solve_knots` (``solve_rate`` Hz, plus the edges of held and
    jumping stretches) and interpolated in between by cubic splines of the
    bending vectors phi [cos delta, -sin delta], the twist, q and the tip
    rotation's arm, piece by piece between the edges: the scenarios are
    smooth or held piecewise, so this is exact where they are held and
    O(h^4) where they are smooth.  ``progress(done, total)`` is called after
    each block.  A knot the plant cannot solve is a ScenarioError naming it.
    """
    plant = get_model(robot.model)
    target = get_model(TARGET_MODEL)
    n_rows, n = len(targets), robot.n_segments
    if not (math.isfinite(solve_rate) and solve_rate > 0):
        raise ScenarioError(f"solve_rate: must be a finite number > 0 Hz, got {solve_rate!r}")
    psi_t = targets.psi
    tau_true = target.joint_forces_for_wrench(robot, psi_t, np.zeros((n_rows, 6)), preload=preload)
    offset = targets.tool_offset
    _, R_target = target.tip_pose(robot, psi_t)
    arm = np.einsum("nij,j->ni", R_target, offset)
    W = targets.wrench.copy()
    W[:, 3:] += np.cross(arm, W[:, :3])  # the plant takes its wrench about the end disk
    dt = float(np.median(np.diff(targets.time))) if n_rows > 1 else 1.0
    every = max(1, int(round(1.0 / (solve_rate * dt))))
    # capstan friction (the robot's friction_coefficient): each backbone's sliding direction follows the
    # history of its target path length (sim.sliding_history); a turn is an edge of the pieces
    S = np.zeros_like(tau_true)
    extra = {}
    if robot.friction_coefficient > 0.0:
        from contwrench_ros.models.constant_curvature.kinematics import joint_values
        from contwrench_ros.sim.sliding_history import PLANT_SLIDING_THRESHOLD, sliding_from_history

        S = sliding_from_history(joint_values(robot, psi_t), PLANT_SLIDING_THRESHOLD)
    knots = solve_knots(n_rows, np.hstack([tau_true, W, S]), every)
    # identical inputs are solved once
    inputs = np.hstack([tau_true[knots], W[knots], S[knots]])
    same = np.r_[False, (inputs[1:] == inputs[:-1]).all(axis=1)]
    unique = np.flatnonzero(~same)
    owner = np.cumsum(~same) - 1
    m = unique.size
    psi_k, twist_k = np.empty((m, 2 * n)), np.empty((m, n))
    q_k, rot_k = np.empty((m, robot.n_joints)), np.empty((m, 3, 3))
    previous, pace = None, {}
    for b, start in enumerate(range(0, m, SOLVE_BLOCK)):
        rows = knots[unique[start:start + SOLVE_BLOCK]]
        warm = previous is not None and (b == 1 or pace.get(True, 0.0) <= pace.get(False, np.inf))
        began = time.perf_counter()
        if robot.friction_coefficient > 0.0:
            extra["sliding"] = S[rows]
        sol = plant.forward(robot, tau_true[rows], W[rows], warm_start=previous if warm else None, **extra)
        if b < 2:  # the first block runs cold, the second warm: the rest the faster way
            pace[warm] = (time.perf_counter() - began) / rows.size
        if not sol.converged.all():
            bad = int(np.flatnonzero(~sol.converged)[0])
            why = "" if sol.reason is None else f": {sol.reason[bad]}"
            raise ScenarioError(f"scenario {targets.name!r}: the {plant.name} model did not converge at "
                                f"t = {targets.time[rows[bad]]:.4g} s{why}")
        block = slice(start, start + rows.size)
        psi_k[block], twist_k[block], q_k[block], rot_k[block] = sol.psi, sol.twist, sol.q, sol.tip_rotation
        previous = _last(sol)
        if progress is not None:
            progress(min(start + SOLVE_BLOCK, m), m)
    psi_k, twist_k, q_k, rot_k = psi_k[owner], twist_k[owner], q_k[owner], rot_k[owner]
    phi = np.pi / 2 - psi_k[:, 0::2]
    tilt = np.empty_like(psi_k)
    tilt[:, 0::2], tilt[:, 1::2] = phi * np.cos(psi_k[:, 1::2]), -phi * np.sin(psi_k[:, 1::2])
    arm_k = np.einsum("nij,j->ni", rot_k, offset)
    # pieces end where the inputs jump or a held stretch begins or ends (no spline across them)
    adjacent = np.flatnonzero(np.diff(knots) == 1)  # nothing between them: a piece may end there
    breaks = np.unique(np.r_[adjacent, adjacent + 1])
    values = _interpolate(targets.time, knots, np.hstack([tilt, twist_k, q_k, arm_k]), breaks)
    tilt, q, arm_all = values[:, :2 * n], values[:, 3 * n:6 * n], values[:, 6 * n:]
    psi = np.empty_like(tilt)
    psi[:, 0::2] = np.pi / 2 - np.hypot(tilt[:, 0::2], tilt[:, 1::2])
    psi[:, 1::2] = np.arctan2(-tilt[:, 1::2], tilt[:, 0::2])
    truth = W.copy()
    truth[:, 3:] -= np.cross(arm_all, W[:, :3])  # the applied wrench about the plant's tool point
    model = LoadCellModel() if load_cell is None else load_cell
    tau = model.measure(tau_true, q, rng=np.random.default_rng(seed))
    return ScenarioSamples(targets.name, targets.time, psi, truth, tau_true, tau, q, offset)


def _last(sol):
    """The last sample of a forward solution, as a warm start for the next block."""
    from dataclasses import fields, replace

    picks = {}
    for f in fields(sol):
        v = getattr(sol, f.name)
        if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == sol.converged.shape[0]:
            picks[f.name] = v[-1:]
    return replace(sol, **picks)
