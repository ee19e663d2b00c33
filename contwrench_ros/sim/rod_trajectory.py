"""Lab-like trajectories of the Cosserat rod: moves between poses, then holds (issue 28; simulation floor).

A lab records a robot that moves: the actuators drive the backbones from
pose to pose, then hold them while a load is applied.  With capstan friction
in the spacer disks (cosserat.md, "What real robots add") the joint forces
that hold a pose depend on the way the pose was reached: each backbone's
sliding direction follows its history, s = +1 while its path shortens
(q decreasing, sliding toward the base), -1 while it lengthens, held at its
last value while it is still (the hysteresis band; a change below
``threshold`` does not turn it).

The trajectory (``rate`` Hz, every sample solved by the rod at the truth's
``truth_steps``):

* waypoints: ``poses`` targets from joint forces tau_k (bends up to
  ``bending_max`` in random directions, a common-mode preload), visited in
  turn; with ``back_and_forth`` each target is reached from below, then an
  overshoot 1 + ``overshoot`` times its forces, then reached again from
  above, so every target is held once in each sliding direction;
* a move of ``move_time`` s between waypoints: the joint forces follow a
  smooth step (3 s^2 - 2 s^3), unloaded, the sliding directions those of the
  move's change of path length (found by a few passes, since with friction
  the path lengths depend on them; a direction that still turns after
  ``MAX_SLIDING_PASSES`` is stuck inside the hysteresis band and gets 0, no
  friction on that backbone for that waypoint);
* a hold of ``hold_time`` s at each waypoint: unloaded at tau_k, or (with
  ``loaded``) the actuators hold the measured joint values
  q = q_path + c tau (the truth's actuation compliance c) while a load is on
  the end disk (a force of ``force_range`` N in a random direction and a
  moment up to ``moment_max``), so tau changes; the paths move by -c dtau
  as the lines stretch, and a path that moves more than ``threshold`` that
  way slides that way (a direction that keeps turning is stuck: 0); the
  directions then stay for the hold (a
  hold whose loaded rod does not converge, about 1 in 20 with friction, is
  recorded unloaded: judge on the samples with a nonzero wrench).

Each sample is then measured as :func:`contwrench_ros.sim.rod_lab.measure_poses`
measures a pose (fresh noise per sample).  The data are the rod's (with
friction when the truth has it): say so with every figure made from them.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from contwrench_ros.core.robot import Robot
from contwrench_ros.sim.frames import absolute_disk_rotations
from contwrench_ros.sim.rod_lab import (LAB_EFFECTS, RodLabEffects, RodLoadCells, RodPoses, held_forces,
                                        lab_forward, measure_poses, pose_forces)
from contwrench_ros.sim.simulation import ScenarioSamples
from contwrench_ros.sim.sliding_history import sliding_from_history

__all__ = ["RodTrajectory", "rod_lab_trajectory", "SLIDING_THRESHOLD"]

SLIDING_THRESHOLD = 1e-5   # m: a change of path length below this does not turn a backbone's sliding
MAX_SLIDING_PASSES = 4


@dataclasses.dataclass(frozen=True)
class RodTrajectory:
    """A recorded trajectory: the measured samples and what only the truth knows."""

    samples: ScenarioSamples  # measured tau, q, psi; truth wrench (zero during moves)
    holding: np.ndarray       # (N,) bool: the sample belongs to a hold
    waypoint: np.ndarray      # (N,) int: the waypoint the sample moves to or holds
    sliding: np.ndarray       # (N, 3n) the backbones' sliding directions (truth)
    q_path: np.ndarray        # (N, 3n) the backbone paths' length changes (truth, no compliance)

    def __len__(self) -> int:
        return len(self.samples)


def _waypoints(targets: np.ndarray, back_and_forth: bool, overshoot: float) -> np.ndarray:
    if not back_and_forth:
        return targets
    return np.stack([targets, targets * (1.0 + overshoot), targets], axis=1).reshape(-1, targets.shape[1])


def _loaded_holds(truth: Robot, tau_w, q_path_w, S_w, W, steps: int, threshold: float):
    """Joint forces of the loaded holds with the actuators at the measured q of each waypoint, and the
    sliding directions there: under the load the paths move by -c dtau (the lines stretch), and a path that
    moves more than ``threshold`` slides that way; a direction that keeps turning is stuck (0)."""
    c = np.asarray(truth.actuation_compliance, float)
    target = q_path_w + c * tau_w
    S, tau = S_w.copy(), tau_w
    stuck = np.zeros(S.shape, bool)
    for k in range(MAX_SLIDING_PASSES):
        tau, ok = held_forces(truth, tau, target, W, steps, S)
        d = (target - c * tau) - q_path_w              # the held path lengths' change under the load
        new = np.where(stuck, 0.0, np.where(np.abs(d) > threshold, -np.sign(d), S_w))
        turned = (new != S) & ok[:, None]
        if not turned.any() or not c.any():
            break
        if k >= 1:
            stuck |= turned
            new[stuck] = 0.0
        S = np.where(ok[:, None], new, S)
    return tau, S, ok


def rod_lab_trajectory(truth: Robot, cells: RodLoadCells, *, effects: RodLabEffects = LAB_EFFECTS,
                       poses: int = 10, loaded: bool = False, back_and_forth: bool = True,
                       overshoot: float = 0.5, move_time: float = 0.1, hold_time: float = 0.3,
                       rate: float = 100.0, threshold: float = SLIDING_THRESHOLD, seed: int = 0,
                       force_range: tuple[float, float] = (0.05, 0.45), moment_max: float = 3e-3,
                       bending_max: float = math.radians(60.0), preload_max: float = 1.0) -> RodTrajectory:
    """A trajectory of the rod ``truth`` through ``poses`` targets (the module docstring), measured with
    ``effects`` and ``cells`` (``effects.truth_steps`` RK4 steps per segment).  A ValueError names a
    waypoint whose rod does not converge."""
    if poses < 1 or move_time <= 0.0 or hold_time <= 0.0 or rate <= 0.0:
        raise ValueError(f"poses >= 1, move_time, hold_time, rate > 0: got {poses}, {move_time}, {hold_time}, "
                         f"{rate}")
    rng = np.random.default_rng(seed)
    steps, m = int(effects.truth_steps), truth.n_joints
    tau_w = _waypoints(pose_forces(truth, rng, poses, bending_max, preload_max), back_and_forth, overshoot)
    P = tau_w.shape[0]
    start = np.zeros((1, m))
    ends = np.concatenate([start, tau_w])
    # the sliding directions follow the path lengths, which (with friction) depend on them: a few passes
    S = np.zeros((P + 1, m))
    unsettled = np.zeros(S.shape, bool)
    for k in range(MAX_SLIDING_PASSES + 1):
        sol = lab_forward(truth, ends, steps=steps, sliding=S)
        if not sol.converged.all():
            raise ValueError(f"rod_lab_trajectory: the rod does not converge at waypoint "
                             f"{int(np.flatnonzero(~sol.converged)[0])}")
        new = np.where(unsettled, 0.0, sliding_from_history(sol.q, threshold))
        if np.array_equal(new, S) or k == MAX_SLIDING_PASSES:
            break
        if k == MAX_SLIDING_PASSES - 1:
            # a direction that still turns is stuck inside the band: no sliding, no friction on it
            unsettled |= new != S
            new[unsettled] = 0.0
        S = new
    M, H = max(1, round(move_time * rate)), max(1, round(hold_time * rate))
    s = np.arange(1, M + 1) / M
    blend = 3.0 * s ** 2 - 2.0 * s ** 3                          # (M,)
    move_tau = (ends[:-1, None] + (ends[1:] - ends[:-1])[:, None] * blend[None, :, None]).reshape(-1, m)
    move_S = np.repeat(S[1:], M, axis=0)
    move = lab_forward(truth, move_tau, steps=steps, sliding=move_S)
    W = np.zeros((P, 6))
    hold_tau, hold_S = tau_w, S[1:]
    if loaded:
        d = rng.normal(size=(P, 3))
        W[:, :3] = d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(*force_range, (P, 1))
        mo = rng.normal(size=(P, 3))
        W[:, 3:] = mo / np.linalg.norm(mo, axis=1, keepdims=True) * rng.uniform(0.0, moment_max, (P, 1))
        hold_tau, hold_S, ok = _loaded_holds(truth, tau_w, sol.q[1:], S[1:], W, steps, threshold)
        W[~ok], hold_tau[~ok] = 0.0, tau_w[~ok]     # a hold whose loaded rod does not converge stays unloaded
        hold_S[~ok] = S[1:][~ok]
    hold = lab_forward(truth, hold_tau, W, steps=steps, sliding=hold_S)
    if not (move.converged.all() and hold.converged.all()):
        raise ValueError("rod_lab_trajectory: the rod does not converge along a move or in a hold")
    c = np.asarray(truth.actuation_compliance, float)
    # states: the P*M move samples, then the P holds; the samples index them in time order
    tau_all = np.concatenate([move_tau, hold_tau])
    q_path = np.concatenate([move.q, hold.q])
    states = RodPoses(tau_all, np.concatenate([np.zeros((P * M, 6)), W]), q_path + c * tau_all,
                      absolute_disk_rotations(np.concatenate([move.disk_rotations, hold.disk_rotations])),
                      np.concatenate([move_S, hold_S]))
    index = np.concatenate([np.concatenate([j * M + np.arange(M), np.full(H, P * M + j)]) for j in range(P)])
    samples = measure_poses(states, dataclasses.replace(cells, noise_std=effects.load_cell_noise),
                            effects=effects, rate=rate, seed=seed + 7919, index=index,
                            name="rod_lab_trajectory_" + ("loaded" if loaded else "unloaded"))
    holding = index >= P * M
    waypoint = np.where(holding, index - P * M, index // M)
    return RodTrajectory(samples, holding, waypoint, states.sliding[index], q_path[index])
