"""Simulated experiments: configurations, applied wrenches and load-cell readings.

A scenario is a precomputed time series of a robot configuration psi and of a
wrench applied by the environment (the truth), from which forward statics (13)
gives the noise-free joint forces ``tau_true`` (the robot's model's
``joint_forces_for_wrench``, one vectorized call, in :mod:`~contwrench_ros.sim.simulation`) and a :class:`LoadCellModel` the measured ``tau``.  The
live simulator node and ``contwrench synth`` both call :func:`build_scenario`,
so the same name, settings and seed give the same numbers in both.

Reference data (Section V-A and Table III of Xu & Simaan 2010):

- Poses (deg) ``(theta_1L, delta_1, theta_2L, delta_2, theta_3L, delta_3)``:
  (60, -45, 30, 0, 10, 150), (50, 90, 75, 30, 10, 60), (60, -150, 60, 45, 10, 60).
- Loads: weights of 15, 25, 35 and 45 g, i.e. 0.147 ... 0.441 N, hung from the
  tip of a 25 mm probe fixed to the distal end disk.
- Load direction: the paper gives one measured direction per row; only the
  first one is legible here, (14.19, -0.61, 4.51) g for pose 1.  Every load of
  these scenarios uses that unit direction, ``LOAD_DIRECTION``, in {b1}.

The truth wrench of a force ``f`` at the probe tip is ``[f, d x f]`` with
``d = R_tip (probe - tool_offset)`` in {b1}: about the end disk when the
scenario's ``tool_offset`` is zero (the estimator's default), about the tool
point otherwise (a pure force when the tool point is the probe tip).

No rclpy here: plain numpy.
"""
from __future__ import annotations

import math
from typing import Callable, Mapping, Sequence

import numpy as np

from contwrench_ros.sim.phantom import palpation_scenario
from contwrench_ros.core.robot import Robot
from contwrench_ros.models import get_model
from contwrench_ros.sim.simulation import (DEFAULT_SOLVE_RATE, PAPER_RESOLUTION, PROBE_OFFSET, STANDARD_GRAVITY, TARGET_MODEL,
                         LoadCellModel, ScenarioError, ScenarioSamples, plant_samples, probe_tip_wrench,
                         samples_from_truth)

__all__ = [
    "ScenarioSamples",
    "LoadCellModel",
    "ScenarioError",
    "SCENARIOS",
    "build_scenario",
    "samples_from_truth",
    "probe_tip_wrench",
    "table3_pose",
    "TABLE3_POSES_DEG",
    "PAPER_LOADS_G",
    "PAPER_LOADS_N",
    "PROBE_OFFSET",
    "LOAD_DIRECTION",
    "STANDARD_GRAVITY",
    "PAPER_RESOLUTION",
]

TABLE3_POSES_DEG = (
    (60.0, -45.0, 30.0, 0.0, 10.0, 150.0),
    (50.0, 90.0, 75.0, 30.0, 10.0, 60.0),
    (60.0, -150.0, 60.0, 45.0, 10.0, 60.0),
)
PAPER_LOADS_G = (15.0, 25.0, 35.0, 45.0)
PAPER_LOADS_N = tuple(g * 1e-3 * STANDARD_GRAVITY for g in PAPER_LOADS_G)
_DIRECTION_G = np.array([14.19, -0.61, 4.51])  # Table III, pose 1, first row (grams)
LOAD_DIRECTION = _DIRECTION_G / np.linalg.norm(_DIRECTION_G)


def table3_pose(index: int, n_segments: int = 3) -> np.ndarray:
    """Table III pose ``index`` (0, 1, 2) as psi [rad] for an n-segment robot.

    Robots with fewer segments take the first n pairs; with more, the last
    pair is repeated.
    """
    deg = np.asarray(TABLE3_POSES_DEG[index]).reshape(3, 2)
    rows = [deg[min(t, 2)] for t in range(n_segments)]
    return np.radians(np.concatenate(rows))


def _time_axis(rate: float, duration: float) -> np.ndarray:
    count = int(round(rate * duration))
    if count < 1:
        raise ScenarioError(f"rate x duration: gives {count} samples; need at least 1")
    return np.arange(count) / rate


def _steps(count: int, pieces: int) -> np.ndarray:
    """Index (0..pieces-1) of the equal piece each of ``count`` samples falls in."""
    return np.minimum((np.arange(count) * pieces) // max(count, 1), pieces - 1)


def _fixed(robot: Robot, *, rate: float, duration: float | None, **kw) -> ScenarioSamples:
    """Table III pose 1; no load, then the paper's loads 15..45 g at the probe tip, each for 1/5."""
    t = _time_axis(rate, 5.0 if duration is None else duration)
    psi = np.tile(table3_pose(0, robot.n_segments), (t.size, 1))
    loads = np.array((0.0,) + PAPER_LOADS_N)[_steps(t.size, 5)]
    force = loads[:, None] * LOAD_DIRECTION
    return samples_from_truth("fixed", robot, t, psi, probe_tip_wrench(robot, psi, force, tool_offset=kw["tool_offset"]),
                              **kw)


def _table3(robot: Robot, *, rate: float, duration: float | None, **kw) -> ScenarioSamples:
    """The three Table III poses in turn, each with the loads 15, 25, 35, 45 g in turn (12 equal steps)."""
    t = _time_axis(rate, 12.0 if duration is None else duration)
    step = _steps(t.size, 12)
    poses = np.stack([table3_pose(i, robot.n_segments) for i in range(3)])
    psi = poses[step // 4]
    loads = np.asarray(PAPER_LOADS_N)[step % 4]
    force = loads[:, None] * LOAD_DIRECTION
    return samples_from_truth("table3", robot, t, psi,
                              probe_tip_wrench(robot, psi, force, tool_offset=kw["tool_offset"]), **kw)


def _sweep(robot: Robot, *, rate: float, duration: float | None, **kw) -> ScenarioSamples:
    """Configuration sweep with a sinusoidal 6-D wrench about the tool point (end disk by default).

    The pose moves smoothly from Table III pose 2 to pose 3 and back with a
    +-5 deg ripple on every angle: a region where J_nx stays well conditioned
    for the Table II robot (chi 0.33 ... 0.56; pose 1 lies on the other side of
    a singular surface of J_nx, so a path to it would cross a singularity).
    Wrench: 0.3 N per force axis, 2 mN m per torque axis, periodic in ``duration``.
    """
    duration = 10.0 if duration is None else duration
    t = _time_axis(rate, duration)
    w = 2.0 * math.pi / duration
    n = robot.n_segments
    a, b = table3_pose(1, n), table3_pose(2, n)
    s = 0.5 - 0.5 * np.cos(w * t)
    ripple_freq = 4.0 * w * (1.0 + 0.5 * np.arange(2 * n))
    psi = a + s[:, None] * (b - a) + np.radians(5.0) * np.sin(np.outer(t, ripple_freq) + np.arange(2 * n))
    amp = np.array([0.3, 0.3, 0.3, 0.002, 0.002, 0.002])
    wrench_freq = w * np.array([3.0, 5.0, 7.0, 4.0, 6.0, 8.0])
    wrench = amp * np.sin(np.outer(t, wrench_freq) + np.arange(6) * (math.pi / 3))
    return samples_from_truth("sweep", robot, t, psi, wrench, **kw)


def _zero(robot: Robot, *, rate: float, duration: float | None, **kw) -> ScenarioSamples:
    """No wrench; slow, smooth pose change from Table III pose 2 to pose 3 and back."""
    duration = 10.0 if duration is None else duration
    t = _time_axis(rate, duration)
    a, b = table3_pose(1, robot.n_segments), table3_pose(2, robot.n_segments)
    s = 0.5 - 0.5 * np.cos(2.0 * math.pi * t / duration)
    psi = a + s[:, None] * (b - a)
    return samples_from_truth("zero", robot, t, psi, np.zeros((t.size, 6)), **kw)


def _palpation(robot: Robot, **kw) -> ScenarioSamples:
    """The phantom's palpation scan, :func:`contwrench_ros.sim.phantom.palpation_scenario` (same keywords)."""
    return palpation_scenario(robot, **kw)


SCENARIOS: Mapping[str, Callable[..., ScenarioSamples]] = {
    "fixed": _fixed,
    "table3": _table3,
    "sweep": _sweep,
    "zero": _zero,
    "palpation": _palpation,
}


def build_scenario(name: str, robot: Robot, *, rate: float = 1000.0, duration: float | None = None,
                   load_cell: LoadCellModel | None = None, seed: int | None = 0, preload=0.0,
                   tool_offset: Sequence[float] | None = None, solve_rate: float = DEFAULT_SOLVE_RATE,
                   progress=None) -> ScenarioSamples:
    """Build scenario ``name`` (a key of :data:`SCENARIOS`) sampled at ``rate`` Hz.

    With ``robot.model`` constant curvature, the truth poses are held by its
    statics (13) directly.  With another model (the Cosserat rod) the poses
    are targets: :func:`~contwrench_ros.sim.simulation.plant_samples` solves
    the robot's model under the targets' actuation forces at ``solve_rate``
    Hz (and at every edge of a held or jumping stretch) and interpolates;
    ``progress(done, total)`` follows its solves.

    ``duration`` [s] None takes the scenario's default (fixed 5 s, table3 12 s,
    sweep and zero 10 s).  ``seed`` fixes the load-cell noise; ``preload`` [N
    per backbone, scalar or per segment] is the common-mode backbone tension;
    ``tool_offset`` (end-disk frame) is the point the truth wrench is taken about.
    """
    if name not in SCENARIOS:
        raise ScenarioError(f"scenario: unknown name {name!r}; choose one of {', '.join(SCENARIOS)}")
    if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
        raise ScenarioError(f"rate: must be a finite number > 0 Hz, got {rate!r}")
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise ScenarioError(f"duration: must be a finite number > 0 s, got {duration!r}")
    pre = np.asarray(preload, dtype=float)
    if not np.all(np.isfinite(pre)) or pre.ndim > 1 or (pre.ndim == 1 and pre.size != robot.n_segments):
        raise ScenarioError(f"preload: must be one finite number or {robot.n_segments} of them, got {preload!r}")
    offset = np.zeros(3) if tool_offset is None else np.asarray(tool_offset, dtype=float)
    if offset.shape != (3,) or not np.all(np.isfinite(offset)):
        raise ScenarioError(f"tool_offset: must be 3 finite numbers [m], got {tool_offset!r}")
    if get_model(robot.model).name == TARGET_MODEL:
        return SCENARIOS[name](robot, rate=float(rate), duration=duration, load_cell=load_cell, seed=seed,
                               preload=preload, tool_offset=offset)
    targets = SCENARIOS[name](robot.replace(model=TARGET_MODEL), rate=float(rate), duration=duration,
                              load_cell=None, seed=seed, preload=preload, tool_offset=offset)
    return plant_samples(targets, robot, load_cell=load_cell, seed=seed, preload=preload,
                         solve_rate=solve_rate, progress=progress)
