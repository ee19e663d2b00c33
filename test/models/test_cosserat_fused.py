"""The rod's wrench from the encoders and the tracker fused (issue 27's goal beyond one source).

Consistency checks (labelled as such): the data are made by the same rod model that estimates, so they
test the weighted least squares, not the model's accuracy (bench/accuracy_lab.py, on lab-like
recordings, gives that).
"""
import numpy as np
import pytest

from contwrench_ros.core.robot import load_preset
from contwrench_ros.estimation.estimator import estimate_from_joint_values
from contwrench_ros.models.cosserat import MODEL
from contwrench_ros.models.cosserat.inverse import tilt_weight
from contwrench_ros.models.cosserat.outputs import tilt_from_psi
from contwrench_ros.sim.rod_lab import _pose_forces

ROBOT = load_preset().replace(model="cosserat")
ENCODER_STD, TRACKER_STD = 5e-6, np.radians(0.3)
RHO = tilt_weight(ENCODER_STD, TRACKER_STD)


def _loaded(count, seed):
    rng = np.random.default_rng(seed)
    tau = _pose_forces(ROBOT, rng, count, np.radians(50.0), 0.5)
    W = np.column_stack([rng.normal(0.0, 0.15, (count, 3)), rng.normal(0.0, 1e-3, (count, 3))])
    return rng, tau, W, MODEL.forward(ROBOT, tau, W)


def _fused_cost(tau, W, q, psi):
    """|[q(W) - q; rho (w(W) - w)]|^2 of the rod under tau and W against the measured q and psi."""
    sol = MODEL.forward(ROBOT, tau, W)
    assert sol.converged.all()
    r = np.concatenate([sol.q - q, RHO * (tilt_from_psi(sol.psi) - tilt_from_psi(psi))], axis=1)
    return np.sum(r * r, axis=1)


def test_tilt_weight_is_the_ratio_of_the_noise_levels():
    assert tilt_weight(5e-6, np.radians(0.3)) == pytest.approx(9.549e-4, rel=1e-3)
    with pytest.raises(ValueError, match="tilt_weight"):
        tilt_weight(0.0, 1e-3)


def test_consistency_fused_estimate_recovers_the_applied_wrench_on_exact_data():
    _, tau, W, sol = _loaded(8, 3)
    est = MODEL.estimate(ROBOT, sol.psi, tau, joint_values=sol.q, tracker_weight=RHO, stream=False)
    assert est.valid.all()
    exact = est.residual < 1e-9  # m: both sources fitted at the truth (the q rows may stop in a local minimum)
    assert exact.sum() >= 6 and np.all(np.abs(est.wrench - W).max(axis=1)[exact] < 1e-6)


def test_consistency_fused_answer_is_the_weighted_least_squares_minimum_on_noisy_data():
    """With noise on both sources neither one-source answer fits both: the fused one has the least
    fused cost of the three (at least as small as either, up to the solver's tolerance)."""
    rng, tau, W, sol = _loaded(6, 4)
    q = sol.q + rng.normal(0.0, ENCODER_STD, sol.q.shape)
    psi = sol.psi + rng.normal(0.0, TRACKER_STD, sol.psi.shape)
    fused = MODEL.estimate(ROBOT, psi, tau, joint_values=q, tracker_weight=RHO, stream=False)
    from_q = MODEL.estimate(ROBOT, None, tau, joint_values=q, stream=False)
    from_psi = MODEL.estimate(ROBOT, psi, tau, stream=False)
    ok = fused.valid & from_q.valid & from_psi.valid
    assert ok.sum() >= 5
    c_fused = _fused_cost(tau[ok], fused.wrench[ok], q[ok], psi[ok])
    slack = 1e-6 * c_fused + 1e-22  # m^2: the fit stops on a relative step of 1e-10
    assert np.all(c_fused <= _fused_cost(tau[ok], from_q.wrench[ok], q[ok], psi[ok]) + slack)
    assert np.all(c_fused <= _fused_cost(tau[ok], from_psi.wrench[ok], q[ok], psi[ok]) + slack)
    assert np.allclose(np.sqrt(c_fused), fused.residual[ok], rtol=1e-3, atol=1e-9)


def test_fusing_needs_both_sources_and_the_rod():
    _, tau, W, sol = _loaded(1, 5)
    with pytest.raises(ValueError, match="tracker_weight"):
        MODEL.estimate(ROBOT, None, tau, joint_values=sol.q, tracker_weight=RHO)
    with pytest.raises(ValueError, match="psi and tracker_weight"):
        estimate_from_joint_values(ROBOT, sol.q, tau, psi=sol.psi)
    with pytest.raises(ValueError, match="needs the rod"):
        estimate_from_joint_values(ROBOT.replace(model="constant_curvature"), sol.q, tau, psi=sol.psi,
                                   tracker_weight=RHO)
    est = estimate_from_joint_values(ROBOT, sol.q, tau, psi=sol.psi, tracker_weight=RHO)
    assert est.valid.all() and np.abs(est.wrench - W).max() < 1e-6
