"""An independent physics of the robot: a discrete, variational rod (issue 27; simulation floor).

The lab-like recordings must not come from the model the estimator uses
(``models/cosserat``, a shooting method on the Cosserat ODE).  This is a
second formulation of the same robot, coded apart from it (it imports only
``core``): every segment's lumped rod is cut into M elements of constant
strain (shear, extension, curvature and twist), the frames follow by exact
SE(3) exponentials, the backbones are constraints on their path lengths
whose Lagrange multipliers are the load-cell forces tau, and the tip wrench
does virtual work (:mod:`.equilibrium`).  Newton on the stationarity with
an analytic Jacobian (:mod:`.solver`).  Kink loads and the junctions between
sections come out of the variational form; friction is not modelled (a
robot with ``friction_coefficient`` > 0 is refused).  Converges as h^2
(four times smaller errors per halving of the elements).

Two problems::

    sol = forward(robot, tau, wrench)      # pose: given tau (and W), the strains, frames and q
    sol = held(robot, tau0, wrench)        # the joints held at the q of tau0 while W is applied: tau

Outputs follow docs/cosserat.md, "Outputs": ``disk_rotations`` R_t
relative to the segment's base disk, ``frames`` the end disks in {b1},
``tip_position``, ``q`` (the paths' length changes), ``tau``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from contwrench_ros.core.robot_types import Robot
from contwrench_ros.sim.discrete_rod.description import DiscreteRodData, discrete_rod_data, section_stiffness
from contwrench_ros.sim.discrete_rod.equilibrium import kinematics, path_changes
from contwrench_ros.sim.discrete_rod.solver import Solve, newton, solve_with_continuation

__all__ = ["DiscreteRodSolution", "forward", "held", "DEFAULT_ELEMENTS", "section_stiffness", "discrete_rod_data"]

DEFAULT_ELEMENTS = 32   # per segment


@dataclass(frozen=True)
class DiscreteRodSolution:
    """Batch of solves (N rows).  Rows that did not converge have ``converged`` False, a ``reason`` and
    zero outputs (identity rotations)."""

    tau: np.ndarray            # (N, 3n) what the backbones carry (push positive)
    wrench: np.ndarray         # (N, 6) the tip wrench, {b1}, about the end-disk centre
    q: np.ndarray              # (N, 3n) the backbone paths' length changes [m]
    tip_position: np.ndarray   # (N, 3)
    tip_rotation: np.ndarray   # (N, 3, 3)
    disk_rotations: np.ndarray  # (N, n, 3, 3) R_t relative to the segment's base disk
    frames: np.ndarray         # (N, n, 3, 3) end-disk rotations in {b1}
    strains: np.ndarray        # (N, K, 6) (v, u) of every element
    converged: np.ndarray      # (N,) bool
    reason: np.ndarray         # (N,) str
    residual: np.ndarray       # (N,) scaled residual of the stationarity
    iterations: np.ndarray     # (N,) Newton steps


def _rows(value, width: int, name: str) -> np.ndarray:
    arr = np.asarray(value, float)
    if arr.ndim == 0 or arr.shape[-1] != width:
        raise ValueError(f"{name}: expected (..., {width}) values, got shape {arr.shape}")
    return arr.reshape(-1, width)


def _check(robot: Robot) -> None:
    if robot.friction_coefficient > 0.0:
        raise ValueError(f"friction_coefficient: the discrete rod models no friction in the disks, got "
                         f"{robot.friction_coefficient} (use the package rod, models/cosserat, for friction)")


def _collect(robot: Robot, data: DiscreteRodData, solves: list, wrench: np.ndarray) -> DiscreteRodSolution:
    N, n, K = len(solves), robot.n_segments, data.K
    out = dict(tau=np.zeros((N, 3 * n)), q=np.zeros((N, 3 * n)), tip_position=np.zeros((N, 3)),
               tip_rotation=np.tile(np.eye(3), (N, 1, 1)), disk_rotations=np.tile(np.eye(3), (N, n, 1, 1)),
               frames=np.tile(np.eye(3), (N, n, 1, 1)), strains=np.zeros((N, K, 6)),
               converged=np.zeros(N, bool), reason=np.full(N, "", dtype=object), residual=np.zeros(N),
               iterations=np.zeros(N, int))
    for i, s in enumerate(solves):
        out["reason"][i], out["iterations"][i] = s.reason, s.iterations
        if not s.converged:
            continue
        kin = kinematics(data, s.xi, jacobians=False)
        frames = kin.R[data.ends]
        rel = frames.copy()
        rel[1:] = np.swapaxes(frames[:-1], 1, 2) @ frames[1:]
        values = dict(tau=s.tau, q=path_changes(data, s.xi), tip_position=kin.p[-1], tip_rotation=kin.R[-1],
                      disk_rotations=rel, frames=frames, strains=s.xi, residual=s.residual)
        if not all(np.isfinite(v).all() for v in values.values()):
            out["reason"][i] = "non-finite outputs"
            continue
        for key, value in values.items():
            out[key][i] = value
        out["converged"][i] = True
    W = wrench.copy()
    W[~out["converged"]] = 0.0
    return DiscreteRodSolution(wrench=W, **out)


def forward(robot: Robot, tau, wrench=None, *, elements: int = DEFAULT_ELEMENTS) -> DiscreteRodSolution:
    """The pose problem: the rod under joint forces tau (.., 3n) [N] and a tip wrench (.., 6) [default 0]."""
    _check(robot)
    tau_f = _rows(tau, robot.n_joints, "tau")
    W = np.zeros((tau_f.shape[0], 6)) if wrench is None else np.broadcast_to(
        _rows(wrench, 6, "wrench"), (tau_f.shape[0], 6)).copy()
    data = discrete_rod_data(robot, elements)
    solves = []
    for t, w in zip(tau_f, W):
        if not (np.isfinite(t).all() and np.isfinite(w).all()):
            solves.append(Solve(None, None, np.inf, 0, False, "input: tau or wrench is not finite"))
            continue
        solves.append(solve_with_continuation(data, t, w))
    return _collect(robot, data, solves, W)


def held(robot: Robot, tau0, wrench, *, elements: int = DEFAULT_ELEMENTS, q_held=None,
         compliance=None) -> DiscreteRodSolution:
    """The held problem: the actuators hold the joint values of the unloaded rod at tau0 (.., 3n), or
    ``q_held`` (.., 3n) when given, while the tip wrench (.., 6) is applied; tau is solved for.

    ``compliance`` (3n,) [m/N]: the encoders read ``q_path + c tau`` and the
    actuators hold that (default: the robot's ``actuation_compliance``).
    """
    _check(robot)
    tau_f = _rows(tau0, robot.n_joints, "tau0")
    N = tau_f.shape[0]
    W = np.broadcast_to(_rows(wrench, 6, "wrench"), (N, 6)).copy()
    c = np.asarray(robot.actuation_compliance if compliance is None else compliance, float).reshape(-1)
    c = np.broadcast_to(c, (robot.n_joints,)).copy()
    if not (np.isfinite(c).all() and (c >= 0.0).all()):
        raise ValueError(f"compliance: must be finite and >= 0 (m/N), got {c.tolist()}")
    Q = None if q_held is None else np.broadcast_to(_rows(q_held, robot.n_joints, "q_held"), (N, robot.n_joints))
    data = discrete_rod_data(robot, elements)
    solves = []
    for i in range(N):
        if not (np.isfinite(tau_f[i]).all() and np.isfinite(W[i]).all() and (Q is None or np.isfinite(Q[i]).all())):
            solves.append(Solve(None, None, np.inf, 0, False, "input: tau0, wrench or q_held is not finite"))
            continue
        pose = solve_with_continuation(data, tau_f[i], np.zeros(6))
        if not pose.converged:
            pose.reason = f"unloaded pose: {pose.reason}"
            solves.append(pose)
            continue
        target = path_changes(data, pose.xi) + c * tau_f[i] if Q is None else Q[i]
        sol = newton(data, pose.xi, pose.tau, W[i], target, compliance=c)
        if not sol.converged:
            sol = solve_with_continuation(data, pose.tau, W[i], target, start=pose, compliance=c)
        solves.append(sol)
    return _collect(robot, data, solves, W)
