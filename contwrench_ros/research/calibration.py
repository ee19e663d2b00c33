"""Model calibration from data (Xu & Simaan 2010, Section IV, as a maximum-likelihood fit).

Parameters: per segment the corrections ``kappa_t`` and ``theta_tc`` of
(25)/(26), one scale ``s`` of every backbone's bending stiffness (fixed at
the input robot's unless asked for), and the differential bias of each
segment's load cells.  Data: samples (psi_k, tau_k) with a known applied
wrench W_k (zero, or a bag's /wrench_truth).  Consecutive samples with the
same psi and wrench form one static pose and are averaged.

Residual per pose, in the 2n-dimensional generalized-force space of (13):

    r_k = J_nq^T (tau_k - b) + J_nx^T W_k - grad E(psi_k)

with J_nq (26) and grad E (14) of the trial robot.  Load-cell noise of std
``sigma`` per channel gives r_k the covariance ``C_k = sigma_k^2 J_nq^T
J_nq``, and ``sum_k r_k^T C_k^-1 r_k`` (C_k at the *trial* parameters, by a
Cholesky factor that is smooth in them) is the negative log-likelihood once
the unobserved part of tau (below) is eliminated.  Freezing C_k at earlier
parameters, as a reweighting loop does, biases theta_c by several sigma:
the frozen weights reward a smaller J_nq^T.

What the data cannot see:

* A force common to the three backbones of a segment does no work (null
  space of J_nq^T).  The actuation's preload, different at every pose, and
  the common-mode part of the biases live there; they drop out of r_k, so
  the preload needs no parameter, and the written offsets keep the input
  robot's common mode.
* With zero wrench, kappa_t and the stiffness scale trade almost exactly
  (the theta rows of J_nq^T scale with kappa, grad E with s), so the scale
  is not fitted by default; ``priors={"stiffness_scale": std}`` fits it
  with a Gaussian prior around the input robot's value.
* theta_c enters unloaded data only through the second-order dependence of
  the backbone lengths (25) in the energy (14), so it needs many poses: its
  uncertainty, and the correlation with kappa_t, are reported.

Identifiability is checked with the SVD of the whitened Jacobian (columns
scaled to unit norm): singular values below ``identifiability_tolerance`` of
the largest mark directions the data cannot fix.  Uncertainties are the
square roots of the diagonal of ``s2 (J^T J)^+``, ``s2`` the reduced
chi-square; pairs of parameters correlated beyond 0.9 are listed.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from contwrench_ros.models.constant_curvature.kinematics import evaluate
from contwrench_ros.core.robot import Backbone, Robot
from contwrench_ros.models.constant_curvature.statics import state_energy_gradient

__all__ = ["CalibrationResult", "calibrate", "parameter_names", "apply_parameters", "nominal_parameters",
           "calibration_scenario", "group_poses", "validation_errors", "COMMON_MODE_NOTE"]

# orthonormal basis of the differential (non common-mode) bias of one segment's three channels
_DIFF_BASIS = np.array([[1.0, -1.0, 0.0], [1.0, 1.0, -2.0]]).T / np.array([np.sqrt(2.0), np.sqrt(6.0)])
COMMON_MODE_NOTE = ("the bias common to a segment's three load cells does no work (null space of J_nq^T) "
                    "and cannot be identified; it is kept from the input robot")


def parameter_names(n: int) -> list[str]:
    """Names of the fitted parameters of an n-segment robot, in vector order."""
    return ([f"kappa_{t + 1}" for t in range(n)] + [f"theta_c_{t + 1}" for t in range(n)]
            + ["stiffness_scale"] + [f"bias_{t + 1}_d{j + 1}" for t in range(n) for j in range(2)])


KAPPA_BOUNDS = (0.2, 5.0)
THETA_C_BOUND = 1.5          # rad; the description accepts |theta_c| < pi/2
SCALE_BOUNDS = (0.2, 5.0)
BIAS_BOUND = 5.0             # N
BOUND_MARGIN = 0.01          # a fitted value this close to a bound (share of the range) ran against it


def parameter_bounds(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of the parameters (inside what the robot description accepts)."""
    lower = np.r_[np.full(n, KAPPA_BOUNDS[0]), np.full(n, -THETA_C_BOUND), SCALE_BOUNDS[0], np.full(2 * n, -BIAS_BOUND)]
    upper = np.r_[np.full(n, KAPPA_BOUNDS[1]), np.full(n, THETA_C_BOUND), SCALE_BOUNDS[1], np.full(2 * n, BIAS_BOUND)]
    return lower, upper


def nominal_parameters(robot: Robot) -> np.ndarray:
    """Parameter vector of ``robot`` (scale 1, differential bias of its load_cell_offsets)."""
    n = robot.n_segments
    diff = (robot.load_cell_offsets.reshape(n, 3) @ _DIFF_BASIS).ravel()
    return np.concatenate([robot.kappas, robot.theta_cs, [1.0], diff])


def apply_parameters(robot: Robot, x: np.ndarray) -> Robot:
    """``robot`` with the parameters ``x`` (relative to its own bending stiffness)."""
    n = robot.n_segments
    kappa, theta_c, scale = x[:n], x[n:2 * n], x[2 * n]
    diff = x[2 * n + 1:].reshape(n, 2)
    common = robot.load_cell_offsets.reshape(n, 3).mean(axis=1, keepdims=True)
    offsets = (common + diff @ _DIFF_BASIS.T).ravel()
    segments = tuple(
        dataclasses.replace(seg, kappa=float(kappa[t]), theta_c=float(theta_c[t]),
                            primary=_scaled(seg.primary, scale), secondary=_scaled(seg.secondary, scale))
        for t, seg in enumerate(robot.segments))
    return robot.replace(segments=segments, load_cell_offsets=offsets)


def calibration_scenario(robot: Robot, *, rate: float = 100.0, duration: float | None = None,
                         load_cell=None, seed: int | None = 0, preload=0.5,
                         tool_offset: Sequence[float] | None = None, force_std: float = 0.2,
                         torque_std: float = 0.005, bending_range: tuple[float, float] = (0.2, 1.2)):
    """Calibration data: independent random poses, each with a random known wrench.

    Bending angles are uniform in ``bending_range`` [rad] and delta uniform,
    so some poses lie near singular surfaces of J_nx (chi > 10 for the
    Table II robot).  Wrench: Gaussian, ``force_std`` [N] and ``torque_std``
    [N m] per axis, about ``tool_offset``.  ``duration`` defaults to 5 s.
    Same keywords as the scenarios of :mod:`contwrench_ros.sim.scenarios`;
    returns a :class:`~contwrench_ros.sim.scenarios.ScenarioSamples`.
    """
    from contwrench_ros.sim.scenarios import samples_from_truth

    duration = 5.0 if duration is None else float(duration)
    count = int(round(rate * duration))
    if count < 1:
        raise ValueError(f"rate x duration: gives {count} samples; need at least 1")
    rng = np.random.default_rng(None if seed is None else seed + 7919)
    n = robot.n_segments
    psi = np.empty((count, 2 * n))
    psi[:, 0::2] = np.pi / 2 - rng.uniform(*bending_range, size=(count, n))
    psi[:, 1::2] = rng.uniform(-np.pi, np.pi, size=(count, n))
    wrench = np.concatenate([rng.normal(0.0, force_std, (count, 3)), rng.normal(0.0, torque_std, (count, 3))], 1)
    return samples_from_truth("calibration", robot, np.arange(count) / rate, psi, wrench, load_cell=load_cell,
                              seed=seed, preload=preload, tool_offset=tool_offset)


def _scaled(bb: Backbone, scale: float) -> Backbone:
    if scale == 1.0:
        return bb
    return Backbone(bending_stiffness=bb.bending_stiffness * float(scale))


@dataclass(eq=False)
class CalibrationResult:
    """Outcome of :func:`calibrate`."""

    robot: Robot                  # calibrated description (load_cell_offsets = fitted bias)
    names: list[str]
    values: np.ndarray
    initial: np.ndarray
    uncertainty: np.ndarray       # 1-sigma (data and priors), NaN where neither fixes it, 0 where fixed
    identifiable: np.ndarray      # bool per parameter: fixed by the data alone
    singular_values: np.ndarray   # of the column-normalized whitened Jacobian, relative to the largest
    weak_directions: list[dict]   # {"singular_value", "parameters": [(name, weight), ...]}
    rms_before: float             # whitened residual RMS (units of sigma)
    rms_after: float
    residual_generalized: np.ndarray  # (P,) |r_k| after the fit, unwhitened [N m / rad], one per pose
    whitened_before: np.ndarray       # (P,) |W_k r_k| at the initial parameters (units of sigma)
    whitened_after: np.ndarray        # (P,) |W_k r_k| after the fit
    samples: int
    used_dimensions: int
    success: bool
    message: str
    poses: int = 0                    # distinct static poses (consecutive samples with equal psi and wrench)
    pose_first: np.ndarray | None = None  # (P,) index of each pose's first sample
    sigma: float = float("nan")       # joint-force noise per channel used for the weights [N]
    noise_within_poses: float = float("nan")  # std of tau about each pose's mean [N] (NaN: one sample per pose)
    correlations: list = dataclasses.field(default_factory=list)  # (name, name, corr) with |corr| > 0.9
    priors: dict = dataclasses.field(default_factory=dict)        # parameter name -> prior std


def group_poses(psi: np.ndarray, wrench: np.ndarray) -> np.ndarray:
    """Pose index (N,) of each sample: a new pose starts wherever psi or the wrench changes."""
    change = np.ones(psi.shape[0], bool)
    change[1:] = np.any(psi[1:] != psi[:-1], axis=1) | np.any(wrench[1:] != wrench[:-1], axis=1)
    return np.cumsum(change) - 1


def _whitened_terms(robot: Robot, psi, tau, wrench, sigma, tool_offset):
    """Residual r_k (13) and whiteners L_k^-1, L_k L_k^T = sigma_k^2 J_nq^T J_nq.

    A Cholesky factor, unlike an eigenvector basis, is smooth in the parameters
    (eigenvectors can flip sign between two finite-difference steps).
    """
    state = evaluate(robot, psi, tool_offset)
    Jq = state.jacobian_q
    r = (np.einsum("nji,nj->ni", Jq, tau - robot.load_cell_offsets)
         + np.einsum("nij,ni->nj", state.jacobian_x, wrench) - state_energy_gradient(state))
    sig = np.broadcast_to(np.asarray(sigma, float), (psi.shape[0],))
    cov = np.einsum("nij,nik->njk", Jq, Jq) * (sig**2)[:, None, None]
    cov = cov + 1e-12 * np.trace(cov, axis1=1, axis2=2)[:, None, None] * np.eye(cov.shape[1])
    return r, np.linalg.inv(np.linalg.cholesky(cov))


def calibrate(robot: Robot, psi, tau, wrench=None, *, sigma: float | None = None,
              tool_offset: Sequence[float] | None = None, fit: Sequence[str] = ("kappa", "theta_c", "bias"),
              priors: dict[str, float] | None = None, identifiability_tolerance: float = 1e-3) -> CalibrationResult:
    """Fit the parameters of ``robot`` to samples psi (N, 2n), tau (N, 3n), wrench (N, 6) or None (zero).

    Model: ``tau = tau_true + b + noise``, with ``J_nq^T tau_true = grad E -
    J_nx^T W`` (13) and the part of tau_true in the null space of J_nq^T
    (each segment's common mode: the actuation's preload, free per pose)
    unknown.  Eliminating tau_true leaves per pose the residual r_k of the
    module docstring with covariance ``sigma_k^2 J_nq^T J_nq`` *at the trial
    parameters*; the fit minimizes ``sum_k r_k^T C_k^-1 r_k`` (maximum
    likelihood for Gaussian load-cell noise).  Weights frozen at earlier
    parameters bias theta_c: they reward shrinking J_nq^T.  Samples of one
    static pose are averaged first (``sigma_k = sigma / sqrt(m_k)``).

    ``sigma`` [N]: noise per channel; None estimates it from the scatter
    within poses (0.01 if every pose has one sample).  ``fit`` selects the
    groups (kappa, theta_c, stiffness_scale, bias); the others stay at the
    robot's values.  The stiffness scale is not fitted by default: with zero
    wrench only the ratio of stiffness to kappa is seen.  ``priors`` maps a
    group or parameter name to a Gaussian prior std around the robot's
    value (e.g. ``{"stiffness_scale": 0.05}``), added as residual rows.
    """
    from scipy.optimize import least_squares

    psi = np.asarray(psi, float)
    tau = np.asarray(tau, float)
    N = psi.shape[0]
    n = robot.n_segments
    if psi.shape != (N, robot.n_config) or tau.shape != (N, robot.n_joints):
        raise ValueError(f"samples: psi {psi.shape} / tau {tau.shape} do not match a {n}-segment robot")
    wrench = np.zeros((N, 6)) if wrench is None else np.asarray(wrench, float)
    if wrench.shape != (N, 6):
        raise ValueError(f"wrench: expected shape ({N}, 6), got {wrench.shape}")
    finite = np.isfinite(psi).all(1) & np.isfinite(tau).all(1) & np.isfinite(wrench).all(1)
    if not finite.all():
        raise ValueError(f"samples: {int((~finite).sum())} rows hold NaN or inf")
    groups = {"kappa": range(0, n), "theta_c": range(n, 2 * n), "stiffness_scale": range(2 * n, 2 * n + 1),
              "bias": range(2 * n + 1, 4 * n + 1)}
    unknown = set(fit) - set(groups)
    if unknown:
        raise ValueError(f"fit: unknown parameter groups {sorted(unknown)}; choose from {list(groups)}")
    names = parameter_names(n)
    prior_std = np.full(len(names), np.inf)
    for key, std in (priors or {}).items():
        idx = list(groups[key]) if key in groups else [names.index(key)] if key in names else None
        if idx is None:
            raise ValueError(f"priors: unknown parameter {key!r}; choose a group {list(groups)} or a name")
        if not (np.isfinite(std) and std > 0):
            raise ValueError(f"priors: {key}: std must be a finite number > 0, got {std!r}")
        prior_std[idx] = float(std)
    free = np.array(sorted({i for g in fit for i in groups[g]} | set(np.flatnonzero(np.isfinite(prior_std)))),
                    dtype=int)
    # one row per static pose: the mean joint forces of its samples
    pose = group_poses(psi, wrench)
    P = int(pose[-1]) + 1
    count = np.bincount(pose, minlength=P).astype(float)
    first = np.flatnonzero(np.r_[True, pose[1:] != pose[:-1]])
    tau_mean = np.zeros((P, tau.shape[1]))
    np.add.at(tau_mean, pose, tau)
    tau_mean /= count[:, None]
    dof_within = int(N - P) * tau.shape[1]
    within = float(np.sqrt(np.sum((tau - tau_mean[pose]) ** 2) / dof_within)) if dof_within > 0 else float("nan")
    if sigma is None:
        sigma = within if np.isfinite(within) and within > 0 else 0.01
    psi_p, wrench_p = psi[first], wrench[first]
    sig_p = float(sigma) / np.sqrt(count)
    x0 = nominal_parameters(robot)
    prior_rows = np.isfinite(prior_std[free])

    def full(z):
        out = x0.copy()
        out[free] = z
        return out

    def whitened(z):
        r, Linv = _whitened_terms(apply_parameters(robot, full(z)), psi_p, tau_mean, wrench_p, sig_p, tool_offset)
        return np.einsum("nij,nj->ni", Linv, r), r

    def residual(z):
        w = whitened(z)[0].ravel()
        return np.concatenate([w, (z - x0[free])[prior_rows] / prior_std[free][prior_rows]])

    w0 = whitened(x0[free])[0]
    scale = np.array([0.05] * n + [0.1] * n + [0.05] + [0.02] * (2 * n))[free]
    lower, upper = parameter_bounds(n)
    lo, hi = lower[free], upper[free]
    outside = (x0[free] <= lo) | (x0[free] >= hi)
    if outside.any():
        raise ValueError("the input robot lies outside the fit's range: " + ", ".join(
            f"{names[free[i]]} = {x0[free][i]:.6g} not in ({lo[i]:g}, {hi[i]:g})" for i in np.flatnonzero(outside)))
    sol = least_squares(residual, x0[free], x_scale=scale, method="trf", bounds=(lo, hi))
    x = full(sol.x)
    span = hi - lo
    on_bound = np.flatnonzero(np.minimum(sol.x - lo, hi - sol.x) < BOUND_MARGIN * span)
    if on_bound.size:
        raise ValueError("the fit leaves the range the robot description accepts: " + ", ".join(
            f"{names[free[i]]} = {sol.x[i]:.6g} at its bound [{lo[i]:g}, {hi[i]:g}]" for i in on_bound)
            + "; nothing written (the model does not explain these data: for a Cosserat-rod robot use "
              "--model cosserat)")
    J = sol.jac
    used = w0.size
    dof = max(used - free.size + int(prior_rows.sum()), 1)
    s2 = 2.0 * sol.cost / dof
    # identifiability from the data rows alone (a prior can hold a parameter the data do not fix)
    Jd = J[:used]
    norms_d = np.linalg.norm(Jd, axis=0)
    norms_d = np.where(norms_d > 0, norms_d, 1.0)
    _, sv, Vt = np.linalg.svd(Jd / norms_d, full_matrices=False)
    rel = sv / sv[0] if sv[0] > 0 else np.zeros_like(sv)
    weak = rel < identifiability_tolerance
    ident = np.ones(len(names), bool)
    weak_dirs = []
    for k in np.flatnonzero(weak):
        v = Vt[k]
        order = np.argsort(-np.abs(v))
        top = [(names[free[i]], float(v[i])) for i in order[:4] if abs(v[i]) > 0.2]
        weak_dirs.append({"singular_value": float(rel[k]), "parameters": top})
        for i in order:
            if abs(v[i]) > 0.2:
                ident[free[i]] = False
    # uncertainties from data and priors together, on the directions they fix (pseudo-inverse)
    norms = np.linalg.norm(J, axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    _, sv_f, Vt_f = np.linalg.svd(J / norms, full_matrices=False)
    floor = 1e-12 if prior_rows.any() else identifiability_tolerance  # priors make J^T J invertible
    keep = sv_f >= floor * sv_f[0] if sv_f[0] > 0 else np.zeros(sv_f.shape, bool)
    cov_n = (Vt_f[keep].T / sv_f[keep] ** 2) @ Vt_f[keep]
    unc = np.full(len(names), np.nan)
    unc_free = np.sqrt(np.maximum(np.diag(cov_n) * s2, 0.0)) / norms
    unc[free] = np.where(ident[free] | prior_rows.any(), unc_free, np.nan)
    unc[np.setdiff1d(np.arange(len(names)), free)] = 0.0
    d = np.sqrt(np.maximum(np.diag(cov_n), 1e-300))
    corr = cov_n / np.outer(d, d)
    pairs = [(names[free[i]], names[free[j]], float(corr[i, j])) for i in range(free.size)
             for j in range(i + 1, free.size) if abs(corr[i, j]) > 0.9]
    final = apply_parameters(robot, x)
    w1, r1 = whitened(sol.x)
    return CalibrationResult(final, names, x, x0, unc, ident, rel, weak_dirs, float(np.sqrt(np.mean(w0**2))),
                             float(np.sqrt(np.mean(w1**2))), np.linalg.norm(r1, axis=1),
                             np.linalg.norm(w0, axis=1), np.linalg.norm(w1, axis=1), N, used, bool(sol.success),
                             str(sol.message), P, first, float(sigma), within, pairs,
                             {names[i]: float(prior_std[i]) for i in np.flatnonzero(np.isfinite(prior_std))})


def validation_errors(robot: Robot, psi, tau, wrench, tool_offset: Sequence[float] | None = None) -> dict:
    """Force [N] and moment [N m] errors of the wrench (17) estimated with ``robot`` against the truth.

    Returns ``{"force": (N,), "moment": (N,), "valid": (N,) bool}``; samples the
    estimator rejects get NaN.
    """
    from contwrench_ros.estimation.estimator import estimate_wrench

    est = estimate_wrench(robot, psi, tau, tool_offset=tool_offset)
    wrench = np.asarray(wrench, float)
    f = np.linalg.norm(est.force - wrench[:, :3], axis=1)
    m = np.linalg.norm(est.torque - wrench[:, 3:], axis=1)
    return {"force": np.where(est.valid, f, np.nan), "moment": np.where(est.valid, m, np.nan), "valid": est.valid}
