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
  ``load_cell_gains``: ``tau = c (tau_measured - o)``.

Data: samples (q_k, tau_k) with a known wrench W_k (zero for an unloaded
sweep).  Residual per sample: ``(q_rod(c (tau_k - o), W_k) - q_k) / sigma_q``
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
from contwrench_ros.models.cosserat import MODEL, section_table

__all__ = ["RodCalibrationResult", "RodCalibrationError", "calibrate_rod", "apply_rod_parameters",
           "rod_parameter_names", "wrench_errors", "SCALE_BOUNDS", "GAIN_BOUNDS", "OFFSET_BOUND"]

SCALE_BOUNDS = (0.5, 2.0)
GAIN_BOUNDS = (0.8, 1.25)
OFFSET_BOUND = 1.0        # N
TORSION_SIGMA = 0.05      # 1-sigma above which a torsion scale is not identifiable
GAIN_PRIOR = 1e-4         # std of the gains' mean log (the common scale; unloaded data do not see it)
TAU_STEP = 1e-3           # N, finite-difference step of the joint forces
SCALE_STEP = 1e-4         # relative finite-difference step of the section scales
BOUND_MARGIN = 0.01       # a fitted value this close to a bound (share of the range) ran against it


class RodCalibrationError(ValueError):
    """The fit cannot give a description the package accepts (the message says why)."""


def rod_parameter_names(n: int) -> list[str]:
    return ([f"bending_scale_{t + 1}" for t in range(n)] + [f"torsion_scale_{t + 1}" for t in range(n)]
            + [f"offset_{t + 1}{i + 1}" for t in range(n) for i in range(3)]
            + [f"gain_{t + 1}{i + 1}" for t in range(n) for i in range(3)])


def _sections(robot: Robot, bending: np.ndarray, torsion: np.ndarray) -> Robot:
    table = section_table(robot)
    segments = []
    for t, seg in enumerate(robot.segments):
        ei, gj, ea, ga = table[t]
        segments.append(dataclasses.replace(seg, rod=RodSection(float(ei * bending[t]), float(gj * torsion[t]),
                                                                float(ea * bending[t]), float(ga * torsion[t]))))
    return robot.replace(segments=tuple(segments))


def apply_rod_parameters(robot: Robot, x: np.ndarray) -> Robot:
    """``robot`` with the scales of x applied to its rod sections (written as ``rod:``) and x's load cells."""
    n = robot.n_segments
    x = np.asarray(x, float)
    out = _sections(robot, x[:n], x[n:2 * n])
    return out.replace(load_cell_offsets=x[2 * n:5 * n], load_cell_gains=x[5 * n:8 * n])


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


def _q(robot: Robot, tau: np.ndarray, wrench: np.ndarray, warm, steps: int):
    sol = MODEL.forward(robot, tau, wrench, warm_start=warm, steps=steps)
    if not sol.converged.all():
        bad = int((~sol.converged).sum())
        raise RodCalibrationError(f"the rod does not converge on {bad} samples at these parameters "
                                  f"({sol.reason[~sol.converged][0]})")
    return sol.q, sol.base_wrench


def calibrate_rod(robot: Robot, q, tau, wrench=None, *, q_sigma: float = 5e-6, fit_torsion: bool = True,
                  steps: int | None = None, max_nfev: int = 30) -> RodCalibrationResult:
    """Fit bending/torsion scales, load-cell offsets and gains to samples q, tau (N, 3n), wrench (N, 6) or None.

    ``robot``: the nominal description (its sections, derived or ``rod:``,
    are what the scales multiply; its offsets and gains are the start).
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
    names = rod_parameter_names(n)
    base_robot = _sections(robot, np.ones(n), np.ones(n)).replace(model="cosserat")
    x0 = np.concatenate([np.ones(2 * n), robot.load_cell_offsets, robot.load_cell_gains])
    lower = np.concatenate([np.full(2 * n, SCALE_BOUNDS[0]), np.full(m, -OFFSET_BOUND), np.full(m, GAIN_BOUNDS[0])])
    upper = np.concatenate([np.full(2 * n, SCALE_BOUNDS[1]), np.full(m, OFFSET_BOUND), np.full(m, GAIN_BOUNDS[1])])
    warm = [None]

    def model_q(x):
        trial = apply_rod_parameters(base_robot, x)
        qm, base = _q(trial, trial.corrected_joint_forces(tau), W, warm[0], steps)
        warm[0] = base
        return qm

    def run(free: np.ndarray):
        def full(z):
            x = x0.copy()
            x[free] = z
            return x

        def prior(x):
            return [] if loaded else [np.mean(np.log(x[5 * n:])) / GAIN_PRIOR]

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
                       None if warm[0] is None else np.repeat(warm[0], m + 1, axis=0), steps)
            qc = qc.reshape(N, m + 1, m)
            dq_dtau = (qc[:, 1:] - qc[:, :1]) / TAU_STEP          # (N, j, 3n): column j
            J = np.zeros((N, m, 8 * n))
            raw = tau - x[2 * n:5 * n]
            J[:, :, 2 * n:5 * n] = -np.swapaxes(dq_dtau, 1, 2) * x[5 * n:][None, None, :]
            J[:, :, 5 * n:] = np.swapaxes(dq_dtau, 1, 2) * raw[:, None, :]
            for k in np.flatnonzero(free < 2 * n):
                j = free[k]
                xs = x.copy()
                xs[j] += SCALE_STEP
                J[:, :, j] = (model_q(xs) - qc[:, 0]) / SCALE_STEP
            rows = [J.reshape(N * m, -1) / q_sigma]
            if not loaded:
                g = np.zeros(8 * n)
                g[5 * n:] = 1.0 / (m * x[5 * n:] * GAIN_PRIOR)
                rows.append(g[None])
            return np.concatenate(rows)[:, free]

        sol = least_squares(residual, x0[free], jac=jacobian, bounds=(lower[free], upper[free]), method="trf",
                            x_scale=np.where(free < 2 * n, 0.02, np.where(free < 5 * n, 0.02, 0.01)),
                            max_nfev=max_nfev)
        dof = max(sol.fun.size - free.size, 1)
        s2 = 2.0 * sol.cost / dof
        JtJ = sol.jac.T @ sol.jac
        # a direction the data do not see gets a huge variance (not the pseudo-inverse's 0)
        cov = np.linalg.inv(JtJ + 1e-12 * np.trace(JtJ) * np.eye(free.size)) * max(s2, 1.0)
        return full(sol.x), np.sqrt(np.maximum(np.diag(cov), 0.0)), sol

    free = np.arange(8 * n) if fit_torsion else np.r_[np.arange(n), np.arange(2 * n, 8 * n)]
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
    at_bound = [j for j in free if min(x[j] - lower[j], upper[j] - x[j]) < BOUND_MARGIN * span[j]]
    if at_bound:
        raise RodCalibrationError("the fit leaves the accepted range: " + ", ".join(
            f"{names[j]} = {x[j]:.6g} at its bound [{lower[j]:g}, {upper[j]:g}]" for j in at_bound)
            + "; nothing written (check the recording: joint values, joint forces, the applied wrench)")
    unc = np.zeros(8 * n)
    unc[free] = sig
    fitted = np.zeros(8 * n, bool)
    fitted[free] = True
    rms_after = float(np.sqrt(np.mean((model_q(x) - q) ** 2)))
    final = apply_rod_parameters(base_robot, x)
    return RodCalibrationResult(final, names, x, unc, fitted, notes, rms_before, rms_after, N)


def wrench_errors(robot: Robot, tau, wrench, *, q=None, psi=None, steps: int | None = None) -> dict:
    """Force [N] and moment [N m] errors of the rod estimate from q (or psi) against the truth wrench.

    One estimate per sample, each started cold (independent samples).
    Returns ``{"force", "moment"}`` (NaN where rejected) and ``"valid"``.
    """
    from contwrench_ros.models.cosserat.ode import DEFAULT_STEPS

    est = MODEL.estimate(robot.replace(model="cosserat"), psi, tau, joint_values=q, stream=False,
                         steps=DEFAULT_STEPS if steps is None else int(steps))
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


def summaries(names: Sequence[str], values: Sequence[dict]) -> str:
    """One line per estimator: force median / p90 / p99 [mN], moment median [mN m], share valid."""
    lines = [f"{'estimator':46} {'F med':>7} {'p90':>7} {'p99':>7} {'M med':>7} {'valid':>6}"]
    for name, s in zip(names, values):
        lines.append(f"{name:46} {1e3 * s['force_median']:7.1f} {1e3 * s['force_p90']:7.1f} "
                     f"{1e3 * s['force_p99']:7.1f} {1e3 * s['moment_median']:7.2f} {s['valid']:6.3f}")
    return "\n".join(lines)
