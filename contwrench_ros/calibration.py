"""Model calibration from data (Xu & Simaan 2010, Section IV, as a least-squares fit).

Fitted parameters: per segment the corrections ``kappa_t`` and ``theta_tc``
of (25)/(26), one scale ``s`` of every backbone's bending stiffness, and a
bias per load-cell channel.  Data: samples (psi_k, tau_k) with a known
applied wrench W_k (zero, or the truth of a bag's /wrench_truth).

Residual per sample, in the 2n-dimensional generalized-force space of (13):

    r_k = J_nq^T (tau_k - b) + J_nx^T W_k - grad E(psi_k)

with J_nq (26) and grad E (14) of the trial robot.  Joint-force noise of
std ``sigma`` per channel gives r_k the covariance ``sigma^2 J_nq^T J_nq``;
each r_k is whitened by it (eigen-decomposition; directions the joint
forces do not reach, eigenvalue below ``1e-9`` of the largest, are dropped),
so every sample counts with its own noise model.  Poses where J_nx^T is
nearly singular, whose wrench estimates are hugely amplified noise, are no
worse than any other here: nothing is inverted through J_nx.

Identifiability: a bias common to the three backbones of a segment lies in
the null space of J_nq^T (it does no work), so it is removed from the fit a
priori: each segment's bias is parameterized by 2 differential coordinates
and the written offsets keep the input robot's common mode.  The remaining
directions are checked with the SVD of the whitened Jacobian (columns
scaled to unit norm): singular values below ``identifiability_tolerance`` of
the largest mark directions the data cannot fix, and the parameters with the
largest weight in them are reported.  Uncertainties are the square roots of
the diagonal of ``s2 (J^T J)^+``, ``s2`` the reduced chi-square.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .kinematics import evaluate
from .robot import Backbone, Robot
from .statics import state_energy_gradient

__all__ = ["CalibrationResult", "calibrate", "parameter_names", "apply_parameters", "nominal_parameters",
           "calibration_scenario", "COMMON_MODE_NOTE"]

# orthonormal basis of the differential (non common-mode) bias of one segment's three channels
_DIFF_BASIS = np.array([[1.0, -1.0, 0.0], [1.0, 1.0, -2.0]]).T / np.array([np.sqrt(2.0), np.sqrt(6.0)])
COMMON_MODE_NOTE = ("the bias common to a segment's three load cells does no work (null space of J_nq^T) "
                    "and cannot be identified; it is kept from the input robot")


def parameter_names(n: int) -> list[str]:
    """Names of the fitted parameters of an n-segment robot, in vector order."""
    return ([f"kappa_{t + 1}" for t in range(n)] + [f"theta_c_{t + 1}" for t in range(n)]
            + ["stiffness_scale"] + [f"bias_{t + 1}_d{j + 1}" for t in range(n) for j in range(2)])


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
    Same keywords as the scenarios of :mod:`contwrench_ros.scenarios`;
    returns a :class:`~contwrench_ros.scenarios.ScenarioSamples`.
    """
    from .scenarios import samples_from_truth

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
    uncertainty: np.ndarray       # 1-sigma, NaN where not identifiable
    identifiable: np.ndarray      # bool per parameter
    singular_values: np.ndarray   # of the column-normalized whitened Jacobian, relative to the largest
    weak_directions: list[dict]   # {"singular_value", "parameters": [(name, weight), ...]}
    rms_before: float             # whitened residual RMS (units of sigma)
    rms_after: float
    residual_generalized: np.ndarray  # (N,) |r_k| after the fit, unwhitened [N m / rad]
    whitened_before: np.ndarray       # (N,) |W_k r_k| at the initial parameters (units of sigma)
    whitened_after: np.ndarray        # (N,) |W_k r_k| after the fit
    samples: int
    used_dimensions: int
    success: bool
    message: str


def _whiteners(robot: Robot, psi: np.ndarray, sigma: float, tool_offset) -> np.ndarray:
    """(N, 2n, 2n) matrices W_k with W_k cov_k W_k^T = I on the directions the noise reaches."""
    state = evaluate(robot, psi, tool_offset)
    Jq = state.jacobian_q  # (N, 3n, 2n)
    cov = sigma**2 * np.einsum("nij,nik->njk", Jq, Jq)
    lam, U = np.linalg.eigh(cov)
    keep = lam > 1e-9 * lam[:, -1:]
    inv_sqrt = np.where(keep, 1.0 / np.sqrt(np.where(keep, lam, 1.0)), 0.0)
    return inv_sqrt[:, :, None] * U.transpose(0, 2, 1), int(keep.sum())


def _generalized_residual(robot: Robot, psi: np.ndarray, tau: np.ndarray, wrench: np.ndarray,
                          tool_offset) -> np.ndarray:
    state = evaluate(robot, psi, tool_offset)
    JqT = state.jacobian_q.transpose(0, 2, 1)
    Jx = state.jacobian_x
    return (np.einsum("nij,nj->ni", JqT, tau - robot.load_cell_offsets)
            + np.einsum("nij,ni->nj", Jx, wrench) - state_energy_gradient(state))


def calibrate(robot: Robot, psi, tau, wrench=None, *, sigma: float = 0.01, tool_offset: Sequence[float] | None = None,
              fit: Sequence[str] = ("kappa", "theta_c", "stiffness_scale", "bias"),
              identifiability_tolerance: float = 1e-3, passes: int = 2) -> CalibrationResult:
    """Fit the parameters of ``robot`` to samples psi (N, 2n), tau (N, 3n), wrench (N, 6) or None (zero).

    ``sigma`` [N] is the joint-force noise per channel (it scales the
    uncertainties only through the reduced chi-square).  ``fit`` selects
    parameter groups; the others stay at the robot's values.  The whitening
    is computed at the start of each of ``passes`` passes from the current
    parameters.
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
    free = np.array(sorted(i for g in fit for i in groups[g]), dtype=int)
    names = parameter_names(n)
    x0 = nominal_parameters(robot)
    x = x0.copy()
    base = robot

    def full(z):
        out = x.copy()
        out[free] = z
        return out

    def residual(z, W=None):
        trial = apply_parameters(base, full(z))
        r, Wt, _ = _whitened_terms(trial, psi, tau, wrench, sigma, tool_offset)
        return np.einsum("nij,nj->ni", Wt if W is None else W, r).ravel()

    W, used = _whiteners(apply_parameters(base, x), psi, sigma, tool_offset)
    r0 = residual(x[free], W).reshape(N, -1)
    rms_before = float(np.sqrt(np.mean(r0**2)))
    sol = None
    sol = least_squares(residual, x[free], x_scale="jac", method="trf")
    x = full(sol.x)
    J = sol.jac
    m = J.shape[0]
    dof = max(used - free.size, 1)
    s2 = 2.0 * sol.cost / dof
    norms = np.linalg.norm(J, axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    U, sv, Vt = np.linalg.svd(J / norms, full_matrices=False)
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
    # covariance on the identifiable subspace (pseudo-inverse), back to parameter units
    keep = ~weak
    cov_n = (Vt[keep].T / sv[keep] ** 2) @ Vt[keep]
    unc = np.full(len(names), np.nan)
    unc_free = np.sqrt(np.maximum(np.diag(cov_n) * s2, 0.0)) / norms
    unc[free] = np.where(ident[free], unc_free, np.nan)
    fixed = np.setdiff1d(np.arange(len(names)), free)
    unc[fixed] = 0.0
    final = apply_parameters(base, x)
    r_after = _generalized_residual(final, psi, tau, wrench, tool_offset)
    rms_after = float(np.sqrt(2.0 * sol.cost / m))
    r1 = residual(sol.x, W).reshape(N, -1)
    return CalibrationResult(final, names, x, x0, unc, ident, rel, weak_dirs, rms_before, rms_after,
                             np.linalg.norm(r_after, axis=1), np.linalg.norm(r0, axis=1),
                             np.linalg.norm(r1, axis=1), N, used, bool(sol.success), str(sol.message))


def _whitened_terms(robot: Robot, psi, tau, wrench, sigma, tool_offset):
    """Residual r_k and whiteners L_k^-1 with L_k L_k^T = sigma_k^2 J_nq^T J_nq (Cholesky: smooth in the parameters)."""
    state = evaluate(robot, psi, tool_offset)
    Jq = state.jacobian_q
    r = (np.einsum("nji,nj->ni", Jq, tau - robot.load_cell_offsets)
         + np.einsum("nij,ni->nj", state.jacobian_x, wrench) - state_energy_gradient(state))
    sig = np.broadcast_to(np.asarray(sigma, float), (psi.shape[0],))
    cov = np.einsum("nij,nik->njk", Jq, Jq) * (sig**2)[:, None, None]
    cov = cov + 1e-12 * np.trace(cov, axis1=1, axis2=2)[:, None, None] * np.eye(cov.shape[1])
    L = np.linalg.cholesky(cov)
    return r, np.linalg.inv(L), cov.shape[1] * psi.shape[0]
