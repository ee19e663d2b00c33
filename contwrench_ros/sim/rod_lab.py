"""Lab-like recordings made by the Cosserat rod (issue 27; simulation floor).

The truth is the rod of :mod:`contwrench_ros.models.cosserat`, integrated at
``truth_steps`` RK4 steps per segment (twice the estimator's default), with
what a real robot has and the description does not (:class:`RodLabEffects`;
every effect can be switched off alone):

* a modulus factor per segment, secret to the estimator (uniform in
  ``1 +- modulus_spread``), on every backbone of that segment: it changes the
  lumped section of that segment and of every proximal one it crosses;
* the truth's Poisson ratio ``poisson_ratio`` (NiTi: about 0.33, the
  description's default is 0.3), so the torsional stiffness differs from
  the bending stiffness's ratio: a bending scale alone cannot absorb it;
* load cells with a bias (Gaussian, ``bias_std``) and a gain error
  (Gaussian, ``gain_std``): ``tau_measured = tau / gain + bias + noise``, so
  the correction the description carries is ``load_cell_offsets = bias``,
  ``load_cell_gains = gain`` (``tau = gains (tau_measured - offsets)``);
* a tracker with ``tracker_std`` (rad) of rotation noise on each end disk
  (psi from the noisy frames), and encoders with ``encoder_std`` (m) on q;
* held joints: a pose is set by joint forces tau_0 at zero load (its q_0);
  under a load the actuators hold q_0 and tau changes (solved so that the
  loaded rod has q = q_0 to 1e-10 m);
* (issue 28, off unless set) capstan friction in the spacer disks with the
  truth's ``friction_coefficient`` (the rod's ``sliding`` input, cosserat.md
  "What real robots add"), and actuation lines that stretch: the encoders
  read ``q = q_path + c tau`` with the truth's compliance c per line
  (``compliance`` m/N, uniform in ``1 +- compliance_spread`` of it); the
  actuators then hold the measured q.  Trajectories with moves and holds,
  whose sliding directions follow the q history, are
  :mod:`contwrench_ros.sim.rod_trajectory`.

The physics that makes the data (``RodLabEffects.physics``): ``"rod"`` (the
default) is the package's rod above, i.e. the estimator's own model at finer
steps; ``"discrete"`` is the independent variational rod of
:mod:`contwrench_ros.sim.discrete_rod` (``discrete_elements`` elements per
segment, its own section derivation; no friction: refused), so that an
accuracy figure is not judged on the estimator's own model.

Unloaded sweeps are for calibration; loaded poses (a force of 0.05-0.45 N
in a random direction and a moment up to 3 mN m on the end disk) are held
out.  Each pose is held for ``samples_per_pose`` samples with fresh noise.
The data are the rod's, not the constant-curvature model's: say so with
every figure made from them.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import numpy as np

from contwrench_ros.core.robot import Robot, RodSection
from contwrench_ros.models.cosserat import MODEL, section_table
from contwrench_ros.models.cosserat.ode import DEFAULT_STEPS
from contwrench_ros.models.cosserat.outputs import psi_from_rotations, relative_rotations
from contwrench_ros.sim import discrete_rod
from contwrench_ros.sim.frames import absolute_disk_rotations, small_rotations
from contwrench_ros.sim.realism import scale_moduli
from contwrench_ros.sim.simulation import ScenarioSamples

__all__ = ["RodLabEffects", "RodLoadCells", "RodPoses", "rod_lab_truth", "rod_lab_poses", "measure_poses",
           "rod_lab_recording", "hold_means", "lab_forward", "EFFECT_NAMES", "NO_EFFECTS", "LAB_EFFECTS",
           "PHYSICS", "check_physics"]

EFFECT_NAMES = ("modulus", "torsion", "bias", "gain", "tracker", "encoder", "load_cell_noise", "friction",
                "compliance")
_OFF = {"modulus": ("modulus_spread", 0.0), "torsion": ("poisson_ratio", None), "bias": ("bias_std", 0.0),
        "gain": ("gain_std", 0.0), "tracker": ("tracker_std", 0.0), "encoder": ("encoder_std", 0.0),
        "load_cell_noise": ("load_cell_noise", 0.0), "friction": ("friction_coefficient", 0.0),
        "compliance": ("compliance", 0.0)}
HOLD_TOL = 1e-10   # m: the loaded rod's q equals the held q_0 to this
HOLD_ITERATIONS = 8
PHYSICS = ("rod", "discrete")  # the package rod (models/cosserat) or the independent discrete rod


def check_physics(physics: str, friction_coefficient: float = 0.0) -> None:
    """A clear error for an unknown ``physics`` or friction with the discrete rod (which has none)."""
    if physics not in PHYSICS:
        raise ValueError(f"physics: expected one of {', '.join(PHYSICS)}, got {physics!r}")
    if physics == "discrete" and friction_coefficient > 0.0:
        raise ValueError(f"physics: 'discrete' models no friction in the disks; friction_coefficient must be 0, "
                         f"got {friction_coefficient}")


@dataclasses.dataclass(frozen=True)
class RodLabEffects:
    """Sizes of what the lab robot has beyond its description (zeros: that effect off)."""

    modulus_spread: float = 0.06            # per-segment modulus factor uniform in 1 +- this
    poisson_ratio: float | None = 0.33      # the truth's nu (None: the description's)
    bias_std: float = 0.03                  # N
    gain_std: float = 0.01                  # relative
    tracker_std: float = math.radians(0.3)  # rad per axis of each end disk's frame
    encoder_std: float = 5e-6               # m
    load_cell_noise: float = 0.003          # N
    truth_steps: int = 2 * DEFAULT_STEPS
    friction_coefficient: float = 0.0       # the truth's mu (issue 28; LAB_EFFECTS: 0.08)
    compliance: float = 0.0                 # m/N per actuation line (LAB_EFFECTS: 4e-5)
    compliance_spread: float = 0.0          # per line uniform in 1 +- this, times ``compliance``
    physics: str = "rod"                    # what makes the data: one of PHYSICS (module docstring)
    discrete_elements: int = discrete_rod.DEFAULT_ELEMENTS  # per segment, physics "discrete"

    def __post_init__(self) -> None:
        check_physics(self.physics, self.friction_coefficient)

    def only(self, effect: str) -> "RodLabEffects":
        """These sizes with every effect but ``effect`` (one of :data:`EFFECT_NAMES`) off."""
        if effect not in EFFECT_NAMES:
            raise ValueError(f"effect: {effect!r} is not one of {', '.join(EFFECT_NAMES)}")
        return dataclasses.replace(self, **{key: value for name, (key, value) in _OFF.items() if name != effect})

    def without(self, effect: str) -> "RodLabEffects":
        """These sizes with ``effect`` (one of :data:`EFFECT_NAMES`) off and the others as they are."""
        if effect not in EFFECT_NAMES:
            raise ValueError(f"effect: {effect!r} is not one of {', '.join(EFFECT_NAMES)}")
        return dataclasses.replace(self, **{_OFF[effect][0]: _OFF[effect][1]})


NO_EFFECTS = RodLabEffects(0.0, None, 0.0, 0.0, 0.0, 0.0, 0.0)
#: Issue 28's lab: issue 27's effects plus friction (mu 0.08) and actuation compliance (4e-5 m/N +- 20 %).
LAB_EFFECTS = RodLabEffects(friction_coefficient=0.08, compliance=4e-5, compliance_spread=0.2)


def lab_forward(robot: Robot, tau, wrench=None, warm_start=None, *, steps: int, sliding=None):
    """The rod's forward statics; ``sliding`` (.., 3n) in {-1, 0, +1} is passed only when the robot has
    friction (mu = 0: the first revision's rod, which takes no sliding directions)."""
    if robot.friction_coefficient > 0.0:
        if sliding is None:
            raise ValueError("lab_forward: a robot with friction needs the sliding directions")
        return MODEL.forward(robot, tau, wrench, warm_start=warm_start, steps=steps, sliding=sliding)
    return MODEL.forward(robot, tau, wrench, warm_start=warm_start, steps=steps)


@dataclasses.dataclass(frozen=True)
class RodLoadCells:
    """The lab's load cells: ``tau_measured = tau / gain + bias + N(0, noise_std)``."""

    bias: np.ndarray
    gain: np.ndarray
    noise_std: float


def rod_lab_truth(nominal: Robot, effects: RodLabEffects = RodLabEffects(), seed: int = 0
                  ) -> tuple[Robot, RodLoadCells, np.ndarray]:
    """(truth robot with explicit ``rod:`` sections, its load cells, the modulus factors (n,)).

    The truth's sections are derived from the nominal backbones with each
    segment's moduli times its factor and the truth's Poisson ratio (by the
    physics of ``effects.physics``: the package rod's derivation or the
    discrete rod's own).
    """
    check_physics(effects.physics, effects.friction_coefficient)
    rng = np.random.default_rng(seed)
    n = nominal.n_segments
    factor = 1.0 + effects.modulus_spread * rng.uniform(-1.0, 1.0, n)
    derived = nominal.replace(segments=tuple(dataclasses.replace(seg, rod=None) for seg in nominal.segments))
    nu = nominal.poisson_ratio if effects.poisson_ratio is None else effects.poisson_ratio
    scaled_robot = scale_moduli(derived, factor).replace(poisson_ratio=nu)
    table = (discrete_rod.section_stiffness if effects.physics == "discrete" else section_table)(scaled_robot)
    with_rod = tuple(dataclasses.replace(seg, rod=RodSection(*map(float, row)))
                     for seg, row in zip(nominal.segments, table))
    cells = RodLoadCells(bias=rng.normal(0.0, effects.bias_std, 3 * n) if effects.bias_std else np.zeros(3 * n),
                         gain=1.0 + (rng.normal(0.0, effects.gain_std, 3 * n) if effects.gain_std else 0.0)
                         * np.ones(3 * n), noise_std=effects.load_cell_noise)
    compliance = effects.compliance * (1.0 + effects.compliance_spread * rng.uniform(-1.0, 1.0, 3 * n))
    truth = nominal.replace(name=nominal.name + "_rod_lab_truth", segments=with_rod, model="cosserat",
                            load_cell_offsets=np.zeros(3 * n), load_cell_gains=None,
                            friction_coefficient=float(effects.friction_coefficient),
                            actuation_compliance=compliance)
    return truth, cells, factor


def pose_forces(robot: Robot, rng: np.random.Generator, count: int, bending_max: float,
                 preload_max: float) -> np.ndarray:
    """Joint forces tau_0 (count, 3n) bending segment t by up to ``bending_max`` rad (unloaded arcs, the
    backbones' lumped EI) in a random direction, plus a common-mode preload per segment."""
    n = robot.n_segments
    EI = section_table(robot)[:, 0]
    L = np.asarray(robot.lengths, float)
    phi = rng.uniform(0.1, bending_max, (count, n))
    delta = rng.uniform(-np.pi, np.pi, (count, n))
    u = (phi / L)[..., None] * np.stack([np.sin(delta), np.cos(delta)], -1)  # body curvature (x, y)
    M = u * EI[None, :, None]
    M[:, :-1] -= M[:, 1:].copy()            # each segment's own tendons carry the difference
    s = np.arange(3) * 2.0 * np.pi / 3.0
    lever = np.stack([-np.sin(s), np.cos(s)], -1)  # tendon i's moment per unit tension / r
    r = np.asarray(robot.radii, float)
    T = (2.0 / 3.0) * np.einsum("nta,ia->nti", M, lever) / r[None, :, None]
    T += rng.uniform(-preload_max, preload_max, (count, n, 1))
    return -T.reshape(count, 3 * n)         # tau = -T (push > 0)


_pose_forces = pose_forces   # the name tests of issue 27 import


def held_forces(truth: Robot, tau0: np.ndarray, q0: np.ndarray, wrench: np.ndarray, steps: int, sliding=None):
    """tau with which the loaded rod keeps the measured joint values q0 = q_path + c tau (the truth's
    ``actuation_compliance`` c; Newton on tau, dq/dtau at fixed W by forward differences); (tau, converged)."""
    N, m = tau0.shape
    c = np.asarray(truth.actuation_compliance, float)
    S = None if sliding is None else np.broadcast_to(sliding, (N, m))
    h = 1e-3
    tau, base = tau0.copy(), None
    ok = np.ones(N, bool)
    done = np.zeros(N, bool)
    for _ in range(HOLD_ITERATIONS):
        act = np.flatnonzero(ok & ~done)
        if act.size == 0:
            break
        cols = np.repeat(tau[act, None], m + 1, axis=1)
        cols[:, 1:] += h * np.eye(m)
        warm = None if base is None else np.repeat(base[act], m + 1, axis=0)
        sol = lab_forward(truth, cols.reshape(-1, m), np.repeat(wrench[act], m + 1, axis=0), warm_start=warm,
                          steps=steps, sliding=None if S is None else np.repeat(S[act], m + 1, axis=0))
        qc = sol.q.reshape(act.size, m + 1, m) + c * cols
        base = np.zeros((N, 6)) if base is None else base
        base[act] = sol.base_wrench.reshape(act.size, m + 1, 6)[:, 0]
        ok[act] &= sol.converged.reshape(act.size, m + 1).all(axis=1)
        err = q0[act] - qc[:, 0]
        done[act] = np.abs(err).max(axis=1) < HOLD_TOL
        J = np.moveaxis((qc[:, 1:] - qc[:, :1]) / h, 1, -1)
        move = ~done[act]
        tau[act[move]] += np.linalg.solve(J[move], err[move, :, None])[..., 0]
    return tau, ok & done


@dataclasses.dataclass(frozen=True)
class RodPoses:
    """Held poses of the rod, noise-free: joint forces, wrench, joint values and end-disk frames in {b1}."""

    tau: np.ndarray        # (P, 3n) what the backbones carry
    wrench: np.ndarray     # (P, 6) applied, about the end-disk centre
    q: np.ndarray          # (P, 3n) what the encoders read without noise (q_path + c tau)
    disks: np.ndarray      # (P, n, 3, 3) end-disk rotations in {b1}
    sliding: np.ndarray | None = None  # (P, 3n) the backbones' sliding directions (with friction)


def rod_lab_poses(truth: Robot, *, poses: int = 200, loaded: bool = False, steps: int = 2 * DEFAULT_STEPS,
                  force_range: tuple[float, float] = (0.05, 0.45), moment_max: float = 3e-3,
                  bending_max: float = math.radians(60.0), preload_max: float = 1.0, seed: int = 0,
                  physics: str = "rod", elements: int = discrete_rod.DEFAULT_ELEMENTS) -> RodPoses:
    """``poses`` held poses of the rod ``truth`` (unloaded, or loaded with the joints held; the module
    docstring).  Poses whose rod does not converge are replaced by further draws (a ValueError if too few
    remain).  With friction (the truth's ``friction_coefficient`` > 0) each backbone of each pose slides in
    a random direction (+-1; a trajectory's come from its moves: :mod:`contwrench_ros.sim.rod_trajectory`).
    ``physics``: ``"rod"`` (the package rod at ``steps``) or ``"discrete"`` (the discrete rod with
    ``elements`` per segment; ``steps`` unused; no friction)."""
    if poses < 1:
        raise ValueError(f"poses: need >= 1, got {poses}")
    check_physics(physics, truth.friction_coefficient)
    rng = np.random.default_rng(seed)
    n, steps = truth.n_segments, int(steps)
    draw = poses + max(8, poses // 5)
    tau0 = pose_forces(truth, rng, draw, bending_max, preload_max)
    W = np.zeros((draw, 6))
    S = rng.choice([-1.0, 1.0], (draw, 3 * n)) if truth.friction_coefficient > 0.0 else None
    if physics == "discrete":
        return _discrete_poses(truth, tau0, W, rng, poses, loaded, force_range, moment_max, elements)
    zero = lab_forward(truth, tau0, steps=steps, sliding=S)
    if loaded:
        _random_loads(rng, W, force_range, moment_max)
        tau, ok = held_forces(truth, tau0, zero.q + truth.actuation_compliance * tau0, W, steps, S)
        ok &= zero.converged
    else:
        tau, ok = tau0, zero.converged
    keep = np.flatnonzero(ok)[:poses]
    if keep.size < poses:
        raise ValueError(f"rod_lab_poses: only {keep.size} of {poses} poses converged")
    sol = lab_forward(truth, tau[keep], W[keep], steps=steps, sliding=None if S is None else S[keep])
    return RodPoses(tau[keep], W[keep], sol.q + truth.actuation_compliance * tau[keep],
                    absolute_disk_rotations(sol.disk_rotations), None if S is None else S[keep])


def _random_loads(rng: np.random.Generator, W: np.ndarray, force_range, moment_max: float) -> None:
    draw = W.shape[0]
    d = rng.normal(size=(draw, 3))
    W[:, :3] = d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(*force_range, (draw, 1))
    m = rng.normal(size=(draw, 3))
    W[:, 3:] = m / np.linalg.norm(m, axis=1, keepdims=True) * rng.uniform(0.0, moment_max, (draw, 1))


def _discrete_poses(truth: Robot, tau0: np.ndarray, W: np.ndarray, rng: np.random.Generator, poses: int,
                    loaded: bool, force_range, moment_max: float, elements: int) -> RodPoses:
    """:func:`rod_lab_poses` made by the discrete rod (the same draws; the held problem solves for tau)."""
    c = np.asarray(truth.actuation_compliance, float)
    if loaded:
        _random_loads(rng, W, force_range, moment_max)
    keep, sols = [], []
    for i in range(tau0.shape[0]):     # solve only as many draws as needed
        sol = (discrete_rod.held(truth, tau0[i], W[i], elements=elements) if loaded
               else discrete_rod.forward(truth, tau0[i], elements=elements))
        if sol.converged[0]:
            keep.append(i)
            sols.append(sol)
        if len(keep) == poses:
            break
    if len(keep) < poses:
        raise ValueError(f"rod_lab_poses: only {len(keep)} of {poses} poses converged (discrete rod)")
    tau = np.concatenate([s.tau for s in sols])
    q = np.concatenate([s.q for s in sols]) + c * tau
    return RodPoses(tau, W[keep], q, np.concatenate([s.frames for s in sols]))


def measure_poses(held: RodPoses, cells: RodLoadCells, *, samples_per_pose: int = 1,
                  effects: RodLabEffects = RodLabEffects(), rate: float = 100.0, seed: int = 0,
                  name: str = "rod_lab", index: np.ndarray | None = None) -> ScenarioSamples:
    """What the lab records of ``held``: ``samples_per_pose`` samples per pose with the tracker, encoder and
    load-cell effects of ``effects`` (bias and gain are ``cells``'; its noise is ``effects.load_cell_noise``).
    ``index`` (N,): record pose ``index[k]`` as sample k instead (a trajectory's states)."""
    if samples_per_pose < 1:
        raise ValueError(f"samples_per_pose: need >= 1, got {samples_per_pose}")
    rng = np.random.default_rng(seed)
    poses, n = held.disks.shape[:2]
    rep = np.repeat(np.arange(poses), samples_per_pose) if index is None else np.asarray(index, int)
    N = rep.size
    seen = held.disks[rep]
    if effects.tracker_std > 0.0:
        seen = seen @ small_rotations(rng, (N, n), effects.tracker_std)
    psi = psi_from_rotations(relative_rotations(seen))
    q = held.q[rep] + (rng.normal(0.0, effects.encoder_std, (N, 3 * n)) if effects.encoder_std else 0.0)
    tau_true = held.tau[rep]
    noise = rng.normal(0.0, effects.load_cell_noise, (N, 3 * n)) if effects.load_cell_noise else 0.0
    measured = tau_true / cells.gain + cells.bias + noise
    return ScenarioSamples(name, np.arange(N) / rate, psi, held.wrench[rep], tau_true, measured, q, np.zeros(3))


def rod_lab_recording(truth: Robot, cells: RodLoadCells, *, poses: int = 200, samples_per_pose: int = 5,
                      loaded: bool = False, effects: RodLabEffects = RodLabEffects(), rate: float = 100.0,
                      seed: int = 0, **pose_options) -> ScenarioSamples:
    """Held poses of the rod ``truth``, ``samples_per_pose`` noisy samples each (see the module docstring).

    ``tau_true`` is what the backbones carry, ``tau`` what the load cells
    read; ``q`` the encoders, ``psi`` the tracker.  ``wrench`` (truth) is
    about the end-disk centre.  ``pose_options``: those of :func:`rod_lab_poses` (``physics`` and
    ``elements`` default to ``effects.physics`` and ``effects.discrete_elements``).
    """
    if samples_per_pose < 1:
        raise ValueError(f"poses, samples_per_pose: need >= 1, got {poses}, {samples_per_pose}")
    pose_options.setdefault("physics", effects.physics)
    pose_options.setdefault("elements", effects.discrete_elements)
    held = rod_lab_poses(truth, poses=poses, loaded=loaded, steps=effects.truth_steps, seed=seed, **pose_options)
    return measure_poses(held, dataclasses.replace(cells, noise_std=effects.load_cell_noise),
                         samples_per_pose=samples_per_pose, effects=effects, rate=rate, seed=seed + 7919,
                         name="rod_lab_" + ("loaded" if loaded else "unloaded"))


def truth_corrections(cells: RodLoadCells) -> dict:
    """The load-cell correction that undoes ``cells`` (``load_cell_offsets``, ``load_cell_gains``)."""
    return {"load_cell_offsets": np.asarray(cells.bias, float), "load_cell_gains": np.asarray(cells.gain, float)}


def hold_means(samples: ScenarioSamples, samples_per_pose: int) -> ScenarioSamples:
    """One sample per held pose: the mean of its ``samples_per_pose`` samples (psi, tau, q)."""
    N = len(samples)
    if N % samples_per_pose:
        raise ValueError(f"samples_per_pose: {samples_per_pose} does not divide the {N} samples")
    mean = lambda a: a.reshape(N // samples_per_pose, samples_per_pose, -1).mean(axis=1)  # noqa: E731
    first = slice(0, N, samples_per_pose)
    return ScenarioSamples(samples.name + "_means", samples.time[first], mean(samples.psi), samples.wrench[first],
                           samples.tau_true[first], mean(samples.tau), mean(samples.q), samples.tool_offset)


def effects_used(effects: RodLabEffects) -> Sequence[str]:
    """Names of the effects that are on (for the caption of a figure)."""
    on = {"modulus": effects.modulus_spread > 0, "torsion": effects.poisson_ratio is not None,
          "bias": effects.bias_std > 0, "gain": effects.gain_std > 0, "tracker": effects.tracker_std > 0,
          "encoder": effects.encoder_std > 0, "load_cell_noise": effects.load_cell_noise > 0,
          "friction": effects.friction_coefficient > 0, "compliance": effects.compliance > 0}
    return [name for name in EFFECT_NAMES if on[name]]
