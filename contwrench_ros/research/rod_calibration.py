"""Calibration of the Cosserat rod from joint values (issue 27; research floor).

What the rod needs to be right at the scale of the tip loads: holding a
60 degree bend of segment 1 takes about 30 N on a backbone, the tip loads are
0.3 N, so 1 % of stiffness or of load-cell gain is as large as the load (the
paper's Section IV: the modelling terms must be calibrated away).

Parameters (bounded):

* per segment t a *bending scale* a_t (multiplies the lumped EI_t and EA_t of
  the rod section, cosserat.md) in [``SCALE_BOUNDS``], and a *torsion scale*
  g_t (GJ_t and GA_t) where the data identify it;
* per load cell an offset o_j (N, within +-``OFFSET_BOUND``) and a gain
  c_j (in ``GAIN_BOUNDS``), the description's ``load_cell_offsets`` and
  ``load_cell_gains``: ``tau = c (tau_measured - o)``;
* on request (issue 28) the friction coefficient mu of the spacer disks
  (global, in [0, ``MU_MAX``]; the description's ``friction_coefficient``)
  and the actuation compliance k_j per line (m/N, in [0, ``COMPLIANCE_MAX``];
  ``actuation_compliance``): the encoders read ``q = q_path + k tau``.
  Friction needs each sample's sliding directions (from the q history of
  the recording: back-and-forth moves hold each pose from both sides, and
  the band between the two shows mu); compliance shows as the measured q
  growing with |tau| beyond the path's length change.  A value at the lower
  bound 0 of these two is a valid answer (no friction, a stiff line).

Data: samples (q_k, tau_k) with a known wrench W_k (zero for an unloaded
sweep).  Residual per sample: ``(q_rod(c (tau_k - o), W_k) + k c (tau_k - o) - q_k) / sigma_q``
(the rod's joint values, cosserat.md, under the corrected joint forces),
sigma_q the encoder noise.  With zero wrench the statics are homogeneous in
(stiffness, joint force): scaling every gain and every section by one factor
changes nothing (up to the axial terms), so the gains' geometric mean is held
at 1 by a prior row unless known loads are given; this common factor scales
the estimated wrench by the same factor (0.3 % of gain spread: 1 mN at 0.3 N).

Identifiability: 1-sigma of every fitted value from ``s2 (J^T J)^-1``
(s2 the reduced chi-square); a torsion scale whose 1-sigma exceeds
``TORSION_SIGMA`` is not identifiable: it stays at 1 and the fit is redone
without it.  A fitted value on a bound means the data want it outside the
accepted range: :class:`RodCalibrationError` says which, and nothing is written.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from contwrench_ros.core.robot import Robot, RodSection
from contwrench_ros.models.cosserat import section_table
from contwrench_ros.sim.rod_lab import lab_forward

__all__ = ["RodCalibrationResult", "RodCalibrationError", "calibrate_rod", "apply_rod_parameters",
           "rod_parameter_names", "wrench_errors", "SCALE_BOUNDS", "GAIN_BOUNDS", "OFFSET_BOUND", "MU_MAX",
           "COMPLIANCE_MAX", "error_percentiles"]

SCALE_BOUNDS = (0.5, 2.0)
GAIN_BOUNDS = (0.8, 1.25)
OFFSET_BOUND = 1.0        # N
TORSION_SIGMA = 0.05      # 1-sigma above which a torsion scale is not identifiable
GAIN_PRIOR = 1e-4         # std of the gains' mean log (the common scale; unloaded data do not see it)
TAU_STEP = 1e-3           # N, finite-difference step of the joint forces
SCALE_STEP = 1e-4         # relative finite-difference step of the section scales
BOUND_MARGIN = 0.01       # a fitted value this close to a bound (share of the range) ran against it
MU_MAX = 0.5              # friction coefficient's upper bound
COMPLIANCE_MAX = 1e-3     # m/N, actuation compliance's upper bound
MU_STEP = 1e-3            # finite-difference step of mu


class RodCalibrationError(ValueError):
    """The fit cannot give a description the package accepts (the message says why)."""


def rod_parameter_names(n: int) -> list[str]:
    return ([f"bending_scale_{t + 1}" for t in range(n)] + [f"torsion_scale_{t + 1}" for t in range(n)]
            + [f"offset_{t + 1}{i + 1}" for t in range(n) for i in range(3)]
            + [f"gain_{t + 1}{i + 1}" for t in range(n) for i in range(3)] + ["friction_coefficient"]
            + [f"compliance_{t + 1}{i + 1}" for t in range(n) for i in range(3)])


def _sections(robot: Robot, bending: np.ndarray, torsion: np.ndarray) -> Robot:
    table = section_table(robot)
    segments = []
    for t, seg in enumerate(robot.segments):
        ei, gj, ea, ga = table[t]
        segments.append(dataclasses.replace(seg, rod=RodSection(float(ei * bending[t]), float(gj * torsion[t]),
                                                                float(ea * bending[t]), float(ga * torsion[t]))))
    return robot.replace(segments=tuple(segments))


def apply_rod_parameters(robot: Robot, x: np.ndarray) -> Robot:
    """``robot`` with the scales of x applied to its rod sections (written as ``rod:``), x's load cells and
    (when x has them: 11 n + 1 values) its friction coefficient and actuation compliance."""
    n = robot.n_segments
    x = np.asarray(x, float)
    out = _sections(robot, x[:n], x[n:2 * n])
    out = out.replace(load_cell_offsets=x[2 * n:5 * n], load_cell_gains=x[5 * n:8 * n])
    if x.size > 8 * n:
        out = out.replace(friction_coefficient=float(x[8 * n]), actuation_compliance=x[8 * n + 1:])
    return out


@dataclass(eq=False)
class RodCalibrationResult:
    """Outcome of :func:`calibrate_rod`."""

    robot: Robot                 # calibrated description (rod: sections, offsets, gains; model cosserat)
    names: list[str]
    values: np.ndarray
    uncertainty: np.ndarray      # 1-sigma; 0 where not fitted
    fitted: np.ndarray           # bool per parameter
    notes: list[str]             # what was not identifiable and why
    rms_before: float            # q residual RMS [m]
    rms_after: float
    samples: int


def _q(robot: Robot, tau: np.ndarray, wrench: np.ndarray, warm, steps: int, sliding=None):
    """The rod's path lengths (no compliance) and base wrenches; sliding is used when the robot has mu > 0."""
    sol = lab_forward(robot.replace(actuation_compliance=None), tau, wrench, warm_start=warm, steps=steps,
                      sliding=sliding)
    if not sol.converged.all():
        bad = int((~sol.converged).sum())
        raise RodCalibrationError(f"the rod does not converge on {bad} samples at these parameters "
                                  f"({sol.reason[~sol.converged][0]})")
    return sol.q, sol.base_wrench


def calibrate_rod(robot: Robot, q, tau, wrench=None, *, q_sigma: float = 5e-6, fit_torsion: bool = True,
                  steps: int | None = None, max_nfev: int = 30, sliding=None, fit_friction: bool = False,
                  fit_compliance: bool = False, loss: str = "linear") -> RodCalibrationResult:
    """Fit bending/torsion scales, load-cell offsets and gains to samples q, tau (N, 3n), wrench (N, 6) or None;
    with ``fit_friction`` mu (needs ``sliding`` (N, 3n) in {-1, 0, +1}, each sample's sliding directions),
    with ``fit_compliance`` the actuation compliance per line.  ``loss``: that of
    ``scipy.optimize.least_squares`` (``"soft_l1"`` bounds the pull of samples whose sliding directions are
    wrong; the 1-sigma are then those of the linearized fit at the solution).

    ``robot``: the nominal description (its sections, derived or ``rod:``,
    are what the scales multiply; its offsets, gains, mu and compliance are the start).
    """
    from scipy.optimize import least_squares

    from contwrench_ros.models.cosserat.ode import DEFAULT_STEPS

    steps = DEFAULT_STEPS if steps is None else int(steps)
    q, tau = np.asarray(q, float), np.asarray(tau, float)
    n, m = robot.n_segments, robot.n_joints
    N = q.shape[0]
    if q.shape != (N, m) or tau.shape != (N, m):
        raise RodCalibrationError(f"samples: q {q.shape} / tau {tau.shape} do not match a {n}-segment robot")
    if not (np.isfinite(q).all() and np.isfinite(tau).all()):
        raise RodCalibrationError("samples: q or tau holds NaN or inf")
    loaded = wrench is not None and np.any(np.asarray(wrench) != 0.0)
    W = np.zeros((N, 6)) if wrench is None else np.asarray(wrench, float).reshape(N, 6)
    S = None
    if sliding is not None:
        S = np.asarray(sliding, float)
        if S.shape != (N, m) or not np.isin(S, (-1.0, 0.0, 1.0)).all():
            raise RodCalibrationError(f"sliding: expected ({N}, {m}) values in {{-1, 0, +1}}, got {S.shape}")
    if (fit_friction or robot.friction_coefficient > 0.0) and S is None:
        raise RodCalibrationError("friction: the fit needs each sample's sliding directions (from the q history)")
    names = rod_parameter_names(n)
    base_robot = _sections(robot, np.ones(n), np.ones(n)).replace(model="cosserat")
    x0 = np.concatenate([np.ones(2 * n), robot.load_cell_offsets, robot.load_cell_gains,
                         [robot.friction_coefficient], robot.actuation_compliance])
    lower = np.concatenate([np.full(2 * n, SCALE_BOUNDS[0]), np.full(m, -OFFSET_BOUND), np.full(m, GAIN_BOUNDS[0]),
                            np.zeros(1 + m)])
    upper = np.concatenate([np.full(2 * n, SCALE_BOUNDS[1]), np.full(m, OFFSET_BOUND), np.full(m, GAIN_BOUNDS[1]),
                            [MU_MAX], np.full(m, COMPLIANCE_MAX)])
    P = x0.size
    warm = [None]

    def model_q(x):
        trial = apply_rod_parameters(base_robot, x)
        t_c = trial.corrected_joint_forces(tau)
        qm, base = _q(trial, t_c, W, warm[0], steps, S)
        warm[0] = base
        return qm + x[8 * n + 1:] * t_c

    def run(free: np.ndarray):
        def full(z):
            x = x0.copy()
            x[free] = z
            return x

        def prior(x):
            return [] if loaded else [np.mean(np.log(x[5 * n:8 * n])) / GAIN_PRIOR]

        def residual(z):
            x = full(z)
            return np.concatenate([((model_q(x) - q) / q_sigma).ravel(), prior(x)])

        def jacobian(z):
            x = full(z)
            trial = apply_rod_parameters(base_robot, x)
            t_c = trial.corrected_joint_forces(tau)
            cols = np.repeat(t_c[:, None], m + 1, axis=1)
            cols[:, 1:] += TAU_STEP * np.eye(m)
            qc, _ = _q(trial, cols.reshape(-1, m), np.repeat(W, m + 1, axis=0),
                       None if warm[0] is None else np.repeat(warm[0], m + 1, axis=0), steps,
                       None if S is None else np.repeat(S, m + 1, axis=0))
            qc = qc.reshape(N, m + 1, m)
            k_line = x[8 * n + 1:]
            dq_dtau = (qc[:, 1:] - qc[:, :1]) / TAU_STEP + k_line[None, None, :] * np.eye(m)  # (N, j, 3n)
            J = np.zeros((N, m, P))
            raw = tau - x[2 * n:5 * n]
            J[:, :, 2 * n:5 * n] = -np.swapaxes(dq_dtau, 1, 2) * x[5 * n:8 * n][None, None, :]
            J[:, :, 5 * n:8 * n] = np.swapaxes(dq_dtau, 1, 2) * raw[:, None, :]
            J[:, np.arange(m), 8 * n + 1 + np.arange(m)] = t_c
            q_here = qc[:, 0] + k_line * t_c
            for j in free[(free < 2 * n) | (free == 8 * n)]:
                step = MU_STEP if j == 8 * n else SCALE_STEP
                xs = x.copy()
                xs[j] += step
                J[:, :, j] = (model_q(xs) - q_here) / step
            rows = [J.reshape(N * m, -1) / q_sigma]
            if not loaded:
                g = np.zeros(P)
                g[5 * n:8 * n] = 1.0 / (m * x[5 * n:8 * n] * GAIN_PRIOR)
                rows.append(g[None])
            return np.concatenate(rows)[:, free]

        sol = least_squares(residual, x0[free], jac=jacobian, bounds=(lower[free], upper[free]), method="trf",
                            x_scale=np.select([free < 5 * n, free <= 8 * n], [0.02, 0.01], 1e-5),
                            max_nfev=max_nfev, loss=loss, f_scale=3.0)
        dof = max(sol.fun.size - free.size, 1)
        s2 = float(np.sum(sol.fun ** 2)) / dof
        JtJ = sol.jac.T @ sol.jac
        # a direction the data do not see gets a huge variance (not the pseudo-inverse's 0)
        cov = np.linalg.inv(JtJ + 1e-12 * np.trace(JtJ) * np.eye(free.size)) * max(s2, 1.0)
        return full(sol.x), np.sqrt(np.maximum(np.diag(cov), 0.0)), sol

    free = np.arange(8 * n) if fit_torsion else np.r_[np.arange(n), np.arange(2 * n, 8 * n)]
    free = np.r_[free, [8 * n] if fit_friction else [],
                 np.arange(8 * n + 1, P) if fit_compliance else []].astype(int)
    rms_before = float(np.sqrt(np.mean((model_q(x0) - q) ** 2)))
    x, sig, sol = run(free)
    notes = []
    weak = [j for k, j in enumerate(free) if n <= j < 2 * n and sig[k] > TORSION_SIGMA]
    if weak:
        notes += [f"{names[j]}: not identifiable from these data (1-sigma {sig[list(free).index(j)]:.3g} > "
                  f"{TORSION_SIGMA}); kept at 1" for j in weak]
        free = np.array([j for j in free if j not in weak])
        x, sig, sol = run(free)
    if not loaded:
        notes.append("the common scale of gains and stiffness is not seen by unloaded data: the gains' "
                     "geometric mean is held at 1")
    span = upper - lower
    floor_ok = free >= 8 * n     # mu and the compliance may lie at 0
    at_bound = [j for j, ok0 in zip(free, floor_ok) if (upper[j] - x[j]) < BOUND_MARGIN * span[j]
                or (not ok0 and x[j] - lower[j] < BOUND_MARGIN * span[j])]
    if at_bound:
        raise RodCalibrationError("the fit leaves the accepted range: " + ", ".join(
            f"{names[j]} = {x[j]:.6g} at its bound [{lower[j]:g}, {upper[j]:g}]" for j in at_bound)
            + "; nothing written (check the recording: joint values, joint forces, the applied wrench)")
    unc = np.zeros(P)
    unc[free] = sig
    fitted = np.zeros(P, bool)
    fitted[free] = True
    rms_after = float(np.sqrt(np.mean((model_q(x) - q) ** 2)))
    final = apply_rod_parameters(base_robot, x)
    return RodCalibrationResult(final, names, x, unc, fitted, notes, rms_before, rms_after, N)


def wrench_errors(robot: Robot, tau, wrench, *, q=None, psi=None, steps: int | None = None,
                  sliding=None, tracker_weight: float | None = None) -> dict:
    """Force [N] and moment [N m] errors of the rod estimate from q (or psi) against the truth wrench.

    One estimate per sample, each started cold (independent samples).  The
    robot's actuation compliance is taken off the measured q here
    (:meth:`Robot.path_joint_values` at the corrected joint forces); with its
    friction coefficient the rod is told ``sliding`` (N, 3n), each sample's
    directions (zeros: friction ignored; None on a robot with mu > 0: zeros).
    ``tracker_weight`` (m/rad) with both q and psi: the two fused (``MODEL.estimate``).
    Returns ``{"force", "moment"}`` (NaN where rejected) and ``"valid"``.
    """
    from contwrench_ros.models.cosserat import MODEL
    from contwrench_ros.models.cosserat.ode import DEFAULT_STEPS

    if q is not None and robot.has_actuation_compliance:
        q = robot.path_joint_values(np.asarray(q, float), robot.corrected_joint_forces(np.asarray(tau, float)))
    extra = {}
    if robot.friction_coefficient > 0.0:
        extra["sliding"] = np.zeros(np.shape(tau)) if sliding is None else np.asarray(sliding, float)
    if tracker_weight is not None:
        extra["tracker_weight"] = tracker_weight
    est = MODEL.estimate(robot.replace(model="cosserat", actuation_compliance=None), psi, tau, joint_values=q,
                         stream=False, steps=DEFAULT_STEPS if steps is None else int(steps), **extra)
    wrench = np.asarray(wrench, float)
    f = np.linalg.norm(est.wrench[:, :3] - wrench[:, :3], axis=1)
    mo = np.linalg.norm(est.wrench[:, 3:] - wrench[:, 3:], axis=1)
    return {"force": np.where(est.valid, f, np.nan), "moment": np.where(est.valid, mo, np.nan),
            "valid": est.valid}


def summary(errors: dict) -> dict:
    """Median, p90, p99 of the force error and median of the moment error (valid samples; N, N m)."""
    f = errors["force"][errors["valid"]]
    mo = errors["moment"][errors["valid"]]
    if f.size == 0:
        return {"force_median": float("nan"), "force_p90": float("nan"), "force_p99": float("nan"),
                "moment_median": float("nan"), "valid": 0.0}
    return {"force_median": float(np.median(f)), "force_p90": float(np.percentile(f, 90)),
            "force_p99": float(np.percentile(f, 99)), "moment_median": float(np.median(mo)),
            "valid": float(np.mean(errors["valid"]))}


def error_percentiles(force: np.ndarray, moment: np.ndarray) -> dict:
    """``force_median``, ``force_p90``, ``force_p99`` and the same of ``moment`` (NaN for no samples)."""
    row = {}
    for name, v in (("force", np.asarray(force, float)), ("moment", np.asarray(moment, float))):
        row.update({f"{name}_{k}": float(np.percentile(v, q)) if v.size else float("nan")
                    for k, q in (("median", 50), ("p90", 90), ("p99", 99))})
    return row


def summaries(names: Sequence[str], values: Sequence[dict]) -> str:
    """One line per estimator: force median / p90 / p99 [mN], moment median [mN m], share valid."""
    lines = [f"{'estimator':46} {'F med':>7} {'p90':>7} {'p99':>7} {'M med':>7} {'valid':>6}"]
    for name, s in zip(names, values):
        lines.append(f"{name:46} {1e3 * s['force_median']:7.1f} {1e3 * s['force_p90']:7.1f} "
                     f"{1e3 * s['force_p99']:7.1f} {1e3 * s['moment_median']:7.2f} {s['valid']:6.3f}")
    return "\n".join(lines)
