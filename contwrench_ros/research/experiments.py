"""Experiment I of Xu & Simaan (2010), Section V-A and Table III, in simulation.

Table III as printed
--------------------
Three configurations; for each, four loads (weights of 15, 25, 35 and 45 g
on a Kevlar thread tied to the tip of a 25 mm probe).  Each load has two rows
of forces [g] and moments [mN m].  The OCR lost the gray shading that marks
the actual (applied) row, so it is decided from the numbers: in every pair the
FIRST row is the actual wrench and the second the sensed one, because

* the actual moment is that of a force at the probe tip, ``m = d x f``, so it
  is perpendicular to the force: the first rows have ``|cos(f, m)| <= 0.07``
  (11 of 12 below 0.02), the second rows up to 0.68;
* the paper's outlier "column 4 row 10" (counting the two header rows of the
  first block) is then the sensed m_x = -6.3 mN m of the 45 g load of
  configuration 1 against an actual -0.6 mN m;
* the first rows' force magnitudes grow by 10 g per load (14.9, 24.8, 34.8,
  44.7 g in configuration 1), as the weights do.

:data:`TABLE3_ACTUAL` and :data:`TABLE3_SENSED` hold the rows, (3, 4, 6) in
the paper's units.  :func:`paper_error_statistics` recomputes the error
statistics from them (the paper gives -0.35 +- 0.94 g and 0.11 +- 1.70 mN m).

Simulated experiment
--------------------
For every configuration and load, the actual wrench of the table (force and
moment about the end disk, converted to SI) is applied to the robot model:
forward statics (13) gives the joint forces, a load-cell model
(:class:`~contwrench_ros.sim.simulation.LoadCellModel`: bias, friction-like error,
Gaussian noise, quantization) turns them into readings, and the estimator
(17) senses the wrench again.  The friction-like error is that of a backbone
that last moved in a random direction before the pose was held: each channel
carries ``+-friction`` with a random sign per configuration and trial.

On another model (``robot.model`` the Cosserat rod) the configurations are
targets: the constant-curvature actuation forces at zero load (plus the
preload) drive the rod under each actual wrench, the rod's end-disk
orientations are the configuration the estimator reads and its joint
values drive the friction model, and the wrench is estimated with
constant curvature (``estimator``, the paper's method) unless told
otherwise.  The data model and the estimator are printed with the table.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from contwrench_ros.estimation.estimator import estimate_wrench, performance_index
from contwrench_ros.models import get_model
from contwrench_ros.core.robot import Robot
from contwrench_ros.sim.scenarios import (PAPER_LOADS_G, PAPER_RESOLUTION, STANDARD_GRAVITY, TABLE3_POSES_DEG,
                        LoadCellModel, table3_pose)

__all__ = [
    "GRAM_FORCE",
    "MILLI_NEWTON_METRE",
    "TABLE3_ROWS",
    "TABLE3_ACTUAL",
    "TABLE3_SENSED",
    "PAPER_STATISTICS",
    "DEFAULT_LOAD_CELL",
    "ErrorStatistics",
    "ExperimentResult",
    "paper_error_statistics",
    "error_statistics",
    "table3_wrenches",
    "run_experiment1",
    "format_table",
]

GRAM_FORCE = 1e-3 * STANDARD_GRAVITY  # N per gram-force
MILLI_NEWTON_METRE = 1e-3  # N m per mN m

# Table III as printed: per configuration, 8 rows of [fx fy fz (g), mx my mz (mN m)],
# in pairs (actual, sensed) for the loads 15, 25, 35, 45 g.
TABLE3_ROWS = np.array([
    [[14.19, -0.61, 4.51, 0.2, -1.8, -0.8], [14.08, 0.1, 4.87, 0.2, -1.3, -0.3],
     [23.62, -1.39, 7.43, 0.2, -2.6, -1.0], [23.28, -1.93, 8.23, 0.2, -3.3, -1.2],
     [33.11, -1.38, 10.51, -0.9, -4.8, 2.3], [33.37, -0.40, 10.94, 0.25, -5.2, 1.7],
     [42.43, 1.51, 14.06, -0.6, -6.2, 1.1], [41.71, 0.03, 15.57, -6.3, -6.4, -0.5]],
    [[13.55, 5.65, 4.55, 1.4, -1.9, -1.8], [13.71, 5.30, 4.90, 0.4, -3.1, -3.2],
     [22.64, 9.53, 7.31, 2.5, -4.2, -2.1], [23.03, 9.36, 7.67, 1.9, -5.3, -3.5],
     [31.73, 13.14, 10.35, 3.9, -6.9, -3.2], [31.75, 12.95, 10.54, 5.5, -7.1, -4.8],
     [40.83, 16.89, 13.18, 5.0, -9.7, -3.0], [40.68, 16.84, 13.34, 6.5, -11.2, -4.8]],
    [[-13.40, 0.31, 6.56, 1.1, 2.2, 2.2], [-12.86, 0.35, 7.58, 2.2, 4.0, 3.3],
     [-21.99, 0.40, 11.64, 1.7, 4.2, 3.0], [-22.05, 0.44, 12.07, 2.2, 5.1, 2.5],
     [-30.68, -0.11, 16.60, 0.8, 6.3, 1.5], [-29.17, -1.56, 18.20, 2.9, 7.7, 1.6],
     [-39.14, 0.21, 21.85, 0.6, 8.2, 1.1], [-39.94, -0.38, 25.42, 2.6, 9.7, 1.9]],
])
TABLE3_ACTUAL = TABLE3_ROWS[:, 0::2]  # (3 configurations, 4 loads, 6)
TABLE3_SENSED = TABLE3_ROWS[:, 1::2]


@dataclass(frozen=True)
class ErrorStatistics:
    """Mean and standard deviation of sensed minus actual, over all components."""

    force_mean_g: float
    force_std_g: float
    moment_mean_mnm: float
    moment_std_mnm: float
    count: int


#: The paper's figures (Section V-A).
PAPER_STATISTICS = ErrorStatistics(-0.35, 0.94, 0.11, 1.70, 36)

#: Default load-cell model of the simulated experiment, in N: resolution
#: +-0.5 g (the paper's 12-bit A/D figure, :data:`PAPER_RESOLUTION`), 0.5 g
#: Gaussian noise, and a friction-like error of +-4.5 g per channel (the paper
#: estimates up to +-10 g with friction in the joints; 4.5 g gives the force
#: error spread of Section V-A, 0.94 g, with the Table II model).
DEFAULT_LOAD_CELL = LoadCellModel(noise_std=0.5 * GRAM_FORCE, resolution=PAPER_RESOLUTION,
                                  friction=4.5 * GRAM_FORCE)


def error_statistics(actual: np.ndarray, sensed: np.ndarray) -> ErrorStatistics:
    """Statistics of ``sensed - actual`` for rows (..., 6) in g and mN m (population std)."""
    err = np.asarray(sensed, float) - np.asarray(actual, float)
    f = err[..., :3].ravel()
    m = err[..., 3:].ravel()
    return ErrorStatistics(float(f.mean()), float(f.std()), float(m.mean()), float(m.std()),
                           int(err.reshape(-1, 6).shape[0]))


def paper_error_statistics() -> ErrorStatistics:
    """Error statistics recomputed from the printed Table III rows."""
    return error_statistics(TABLE3_ACTUAL, TABLE3_SENSED)


def table3_wrenches() -> np.ndarray:
    """Actual wrenches of Table III in SI, (3, 4, 6): [N, N, N, N m, N m, N m], {b1}, about the end disk."""
    w = TABLE3_ACTUAL.copy()
    w[..., :3] *= GRAM_FORCE
    w[..., 3:] *= MILLI_NEWTON_METRE
    return w


@dataclass(eq=False)
class ExperimentResult:
    """Result of :func:`run_experiment1`; wrench arrays in the paper's units (g, mN m)."""

    psi: np.ndarray            # (3, 2n) configurations [rad]
    actual: np.ndarray         # (3, 4, 6) applied (Table III actual rows)
    sensed: np.ndarray         # (trials, 3, 4, 6) estimates
    chi: np.ndarray            # (3,) performance index per configuration
    load_cell: LoadCellModel
    statistics: ErrorStatistics          # over all trials
    trial_statistics: list = field(default_factory=list)  # per trial
    data_model: str = "constant_curvature"  # the model that made the data
    estimator: str = "constant_curvature"   # the model that estimated

    @property
    def first_trial(self) -> np.ndarray:
        return self.sensed[0]


def run_experiment1(robot: Robot, load_cell: LoadCellModel = DEFAULT_LOAD_CELL, *, trials: int = 1,
                    seed: int | None = 0, preload: float = 0.0, estimator: str | None = None) -> ExperimentResult:
    """Simulate Experiment I: apply Table III's actual wrenches, measure, estimate (17).

    One vectorized forward-statics and one estimation call over
    ``trials x 3 configurations x 4 loads`` samples.  ``preload`` [N] is the
    common-mode tension on every backbone (invisible to the estimator).
    The data are made by ``robot.model``; ``estimator`` names the model that
    estimates (default: constant curvature, the paper's).
    """
    if trials < 1:
        raise ValueError(f"trials: must be >= 1, got {trials}")
    rng = np.random.default_rng(seed)
    n_pose, n_load = TABLE3_ACTUAL.shape[:2]
    poses = np.stack([table3_pose(i, robot.n_segments) for i in range(n_pose)])  # (3, 2n)
    shape = (trials, n_pose, n_load)
    psi = np.broadcast_to(poses[None, :, None, :], shape + (robot.n_config,))
    wrench = np.broadcast_to(table3_wrenches()[None], (trials, n_pose, n_load, 6))
    mechanics = get_model(robot.model)
    estimator = "constant_curvature" if estimator is None else get_model(estimator).name
    if mechanics.name == "constant_curvature":
        tau_true = mechanics.joint_forces_for_wrench(robot, psi, wrench, preload=preload)  # (T, 3, 4, 3n)
        q_pose = mechanics.joint_values(robot, poses)[:, None, :]  # (3, 1, 3n)
    else:
        psi, tau_true, q_pose = _plant_data(robot, mechanics, poses, preload, shape)
    flat_true = tau_true.reshape(-1, robot.n_joints)
    # friction-like error: the sign of each backbone's last motion before the pose was held,
    # random per configuration and trial, fed to the load-cell model as a previous pose
    approach = rng.choice([-1.0, 1.0], size=(trials, n_pose, 1, robot.n_joints))
    q = np.broadcast_to(q_pose[None], tau_true.shape).reshape(-1, robot.n_joints)
    q_before = (q.reshape(tau_true.shape) - 1e-4 * approach).reshape(-1, robot.n_joints)
    # measure sample pairs (before, held) so that every held sample carries its own motion sign
    stacked_true = np.stack([flat_true, flat_true], axis=1).reshape(-1, robot.n_joints)
    stacked_q = np.stack([q_before, q], axis=1).reshape(-1, robot.n_joints)
    tau = _measure_pairs(load_cell, stacked_true, stacked_q, rng)
    est_robot = robot.replace(model=estimator)
    est = estimate_wrench(est_robot, psi.reshape(-1, robot.n_config), tau)
    sensed = est.wrench.reshape(trials, n_pose, n_load, 6).copy()
    sensed[..., :3] /= GRAM_FORCE
    sensed[..., 3:] /= MILLI_NEWTON_METRE
    chi = performance_index(robot.replace(model="constant_curvature"), poses)
    stats = error_statistics(np.broadcast_to(TABLE3_ACTUAL, sensed.shape), sensed)
    per_trial = [error_statistics(TABLE3_ACTUAL, sensed[k]) for k in range(trials)]
    return ExperimentResult(poses, TABLE3_ACTUAL.copy(), sensed, chi, load_cell, stats, per_trial,
                            mechanics.name, estimator)


def _plant_data(robot: Robot, plant, poses: np.ndarray, preload: float, shape: tuple):
    """psi, tau_true (T, 3, 4, .) and q (3, 4, 3n) of Table III on a model that is solved forward (the rod).

    The targets' constant-curvature actuation forces at zero load plus the
    preload, the same in every trial; the model solved once per
    configuration and load under the actual wrench.
    """
    target = get_model("constant_curvature")
    n_pose, n_load = shape[1:]
    grid = np.broadcast_to(poses[:, None, :], (n_pose, n_load, robot.n_config)).reshape(-1, robot.n_config)
    tau = target.joint_forces_for_wrench(robot, grid, np.zeros((grid.shape[0], 6)), preload=preload)
    sol = plant.forward(robot, tau, table3_wrenches().reshape(-1, 6))
    if not np.all(sol.converged):
        bad = int(np.flatnonzero(~np.asarray(sol.converged))[0])
        raise ValueError(f"experiment1: the {plant.name} model did not converge at configuration "
                         f"{bad // n_load + 1}, load {PAPER_LOADS_G[bad % n_load]:g} g: "
                         f"{'' if sol.reason is None else sol.reason[bad]}")
    psi = np.broadcast_to(sol.psi.reshape(1, n_pose, n_load, -1), shape + (robot.n_config,))
    tau_true = np.broadcast_to(tau.reshape(1, n_pose, n_load, -1), shape + (robot.n_joints,))
    return psi, tau_true, sol.q.reshape(n_pose, n_load, -1)


def _measure_pairs(load_cell: LoadCellModel, tau_true: np.ndarray, q: np.ndarray,
                   rng: np.random.Generator) -> np.ndarray:
    """Apply the load-cell model to (before, held) pairs; return the held readings.

    The model's friction sign comes from ``diff(q)`` along the samples; each
    pair is measured as its own two-sample series (vectorized by stacking the
    pairs along the channel axis).
    """
    pairs = tau_true.reshape(-1, 2, tau_true.shape[1])
    qp = q.reshape(-1, 2, q.shape[1])
    m = pairs.shape[0]
    wide_true = pairs.transpose(1, 0, 2).reshape(2, -1)  # (2, pairs * channels)
    wide_q = qp.transpose(1, 0, 2).reshape(2, -1)
    model = load_cell
    if load_cell.bias is not None:
        model = LoadCellModel(load_cell.noise_std, load_cell.resolution, load_cell.friction,
                              tuple(np.tile(load_cell.bias, m)))
    measured = model.measure(wide_true, wide_q, rng=rng)
    return measured[1].reshape(m, -1)


def _fmt_row(values: np.ndarray) -> str:
    f = " ".join(f"{v:8.2f}" for v in values[:3])
    m = " ".join(f"{v:7.2f}" for v in values[3:])
    return f"{f} | {m}"


def format_table(result: ExperimentResult, trial: int = 0) -> str:
    """Table III layout: per configuration, an actual and a sensed row per load; then statistics."""
    lines = []
    sensed = result.sensed[trial]
    for i, pose in enumerate(TABLE3_POSES_DEG):
        head = ", ".join(f"{name} = {v:g} deg" for name, v in zip(
            ("theta_1L", "delta_1", "theta_2L", "delta_2", "theta_3L", "delta_3"), pose))
        lines.append(head + f"   (chi = {result.chi[i]:.3f})")
        lines.append(f"{'load':>5} {'row':>7} {'fx':>8} {'fy':>8} {'fz':>8} | {'mx':>7} {'my':>7} {'mz':>7}")
        lines.append(f"{'':>5} {'':>7} {'X-Y-Z components (grams)':>26} | {'X-Y-Z (mN m)':>23}")
        for j, load in enumerate(PAPER_LOADS_G):
            lines.append(f"{load:4.0f}g {'actual':>7} " + _fmt_row(result.actual[i, j]))
            lines.append(f"{'':>5} {'sensed':>7} " + _fmt_row(sensed[i, j]))
        lines.append("")
    sim = result.statistics
    paper = PAPER_STATISTICS
    table = paper_error_statistics()
    lines.append("Error = sensed - actual, over all components "
                 f"({sim.count} wrenches in {len(result.trial_statistics)} trial(s)):")
    lines.append(f"{'':22} {'force mean [g]':>15} {'force std [g]':>14} "
                 f"{'moment mean [mN m]':>19} {'moment std [mN m]':>18}")
    for name, s in (("simulation", sim), ("paper (Section V-A)", paper),
                    ("paper Table III rows", table)):
        lines.append(f"{name:22} {s.force_mean_g:15.2f} {s.force_std_g:14.2f} "
                     f"{s.moment_mean_mnm:19.2f} {s.moment_std_mnm:18.2f}")
    lines.append(f"Data made by the {result.data_model} model; estimated with the {result.estimator} model"
                 + (" (the same model: the error shown is only that of the load-cell model)"
                    if result.data_model == result.estimator else ""))
    lc = result.load_cell
    lines.append(f"Load-cell model: resolution {lc.resolution / GRAM_FORCE:.3g} g, noise std "
                 f"{lc.noise_std / GRAM_FORCE:.3g} g, friction +-{lc.friction / GRAM_FORCE:.3g} g, "
                 f"bias {'none' if lc.bias is None else 'given'}")
    return "\n".join(lines)
