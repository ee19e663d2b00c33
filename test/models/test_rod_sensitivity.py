"""G = dW/d[tau, psi] of the rod's estimate (issue 25) against central differences of full estimates."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from contwrench_ros.core.robot import load_preset
from contwrench_ros.models.cosserat import MODEL
from contwrench_ros.models.cosserat.sensitivity import tilt_jacobian
from contwrench_ros.models.cosserat.outputs import tilt_from_psi

PRESET = load_preset()
TAU = 3.0 * np.array([-1.0, 0.5, 0.5, -0.8, 0.3, 0.5, -0.5, 0.2, 0.3])
STEPS = 16


def _central_differences(psi, tau, est, prior, robot=PRESET, sliding=None):
    """dW/d[tau, psi] (6, 15) by central differences of full estimates warm-started at the solution."""
    x = np.concatenate([tau, psi])
    fd = np.zeros((6, x.size))
    for i in range(x.size):
        h = 1e-4 if i >= tau.size else 1e-3  # rad, N: truncation h^2 |W'''| << the bound below
        plus, minus = x.copy(), x.copy()
        plus[i] += h
        minus[i] -= h
        ep = MODEL.estimate(robot, plus[tau.size:], plus[:tau.size], prior=prior, steps=STEPS, warm_start=est,
                            sliding=sliding)
        em = MODEL.estimate(robot, minus[tau.size:], minus[:tau.size], prior=prior, steps=STEPS, warm_start=est,
                            sliding=sliding)
        assert ep.valid and em.valid
        fd[:, i] = (ep.wrench - em.wrench) / (2 * h)
    return fd


@pytest.mark.parametrize("scale, wrench, mu", [
    (1.0, [0.3, -0.2, 0.4, 0.002, -0.003, 0.001], 0.0),
    (0.5, [-1.0, 0.6, -0.3, -0.01, 0.004, 0.002], 0.0),
    (1.0, [0.3, -0.2, 0.4, 0.002, -0.003, 0.001], 0.1),  # capstan friction: finite-difference tangents
])
def test_sensitivity_agrees_with_central_differences_of_full_solves(scale, wrench, mu):
    """The square minimum-norm solve (n = 3, the online default), where the theorem is exact."""
    prior, tau = "min_norm", scale * TAU
    robot = dataclasses.replace(PRESET, friction_coefficient=mu)
    sliding = np.array([1, -1, 1, 1, 1, -1, -1, 1, -1.0]) if mu else None
    sol = MODEL.forward(robot, tau, np.array(wrench), steps=STEPS, sliding=sliding)
    assert sol.converged
    est = MODEL.estimate(robot, sol.psi, tau, prior=prior, steps=STEPS, sliding=sliding)
    assert est.valid
    G = est.wrench_sensitivity
    assert G.shape == (6, 15)
    fd = _central_differences(sol.psi, tau, est, prior, robot, sliding)
    # G's tau columns are forward differences at a step of 1e-6 (1 + |tau|) N inside the solver, the base
    # columns at 1e-7 (scaled): relative truncation ~1e-5; the solver's tolerance (1e-10) over the steps
    # here adds ~1e-7.  A missed term of the implicit-function theorem would be of order one.
    for cols in (slice(0, 9), slice(9, 15)):
        scale = np.abs(fd[:, cols]).max()
        assert np.abs(G[:, cols] - fd[:, cols]).max() <= 1e-3 * scale
    # chi (23) is the Frobenius norm of the tau block
    assert abs(np.linalg.norm(G[:, :9]) - est.chi) <= 1e-12 * est.chi


def test_tilt_jacobian_is_the_derivative_of_the_target_tilts():
    psi = np.array([[1.2, 0.3, 1.0, -2.0, 1.5, 3.0]])
    h = 1e-6
    fd = np.stack([(tilt_from_psi(psi + h * e) - tilt_from_psi(psi - h * e))[0] / (2 * h) for e in np.eye(6)], 1)
    assert np.abs(tilt_jacobian(psi)[0] - fd).max() <= 1e-8  # h^2 |w'''| ~ 1e-12; rounding eps / h ~ 1e-10


def test_a_sample_without_an_estimate_has_zero_sensitivity_and_a_batch_has_one_per_row():
    psi = np.array([[1.2, 0.3, 1.2, 0.3, 1.3, -0.2], [np.nan] * 6])
    est = MODEL.estimate(PRESET, psi, np.stack([TAU, TAU]), steps=STEPS)
    assert est.wrench_sensitivity.shape == (2, 6, 15)
    assert not est.valid[1] and not est.wrench_sensitivity[1].any()
    assert np.isfinite(est.wrench_sensitivity).all()
