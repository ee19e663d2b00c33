"""The rod's wrench from joint values q and joint forces tau (issue 27): no tracker.

Consistency checks (labelled as such): the data are made by the same rod model
that estimates, so they test the solver, not the model's accuracy (that is
test/research/test_rod_calibration.py, on lab-like recordings).
"""
import numpy as np

from contwrench_ros.core.robot import load_preset
from contwrench_ros.models.cosserat import MODEL
from contwrench_ros.sim.rod_lab import _pose_forces

ROBOT = load_preset().replace(model="cosserat")


def _loaded(count, seed):
    rng = np.random.default_rng(seed)
    tau = _pose_forces(ROBOT, rng, count, np.radians(50.0), 0.5)
    W = np.column_stack([rng.normal(0.0, 0.15, (count, 3)), rng.normal(0.0, 1e-3, (count, 3))])
    return tau, W, MODEL.forward(ROBOT, tau, W)


def test_consistency_wrench_from_q_and_tau_recovers_the_applied_wrench():
    tau, W, sol = _loaded(16, 0)
    assert sol.converged.all()
    est = MODEL.estimate(ROBOT, None, tau, joint_values=sol.q, stream=False)
    assert est.valid.all()
    # the shooting tolerance is 1e-10 (scaled); the fit of the 9 q rows is exact at the truth
    err = np.abs(est.wrench - W).max(axis=1)
    exact = est.residual < 1e-9            # m of joint values
    # most poses reach the exact solution; the others stop in a local minimum of the q rows, a few um
    # of joint values away (inverse.py says so), never beyond the residual limit
    assert exact.sum() >= 12 and np.all(err[exact] < 1e-6)
    assert np.all(est.residual < 1e-4)
    assert np.all(est.chi > 0) and np.all(np.isfinite(est.chi))


def test_joint_values_use_the_load_cell_offsets_and_gains():
    tau, W, sol = _loaded(4, 1)
    offsets, gains = np.full(9, 0.02), np.linspace(0.99, 1.01, 9)
    robot = ROBOT.replace(load_cell_offsets=offsets, load_cell_gains=gains)
    measured = tau / gains + offsets
    est = MODEL.estimate(robot, None, measured, joint_values=sol.q, stream=False)
    ref = MODEL.estimate(ROBOT, None, tau, joint_values=sol.q, stream=False)
    assert est.valid.all() and ref.valid.all()
    assert np.abs(est.wrench - ref.wrench).max() < 1e-6


def test_bad_joint_values_are_rejected_with_a_reason():
    tau, W, sol = _loaded(2, 2)
    q = sol.q.copy()
    q[1, 3] = np.nan
    est = MODEL.estimate(ROBOT, None, tau, joint_values=q, stream=False)
    assert est.valid[0] and not est.valid[1]
    assert "q or tau is not finite" in est.reason[1]
    assert np.all(est.wrench[1] == 0.0)


def test_consistency_noisy_q_fit_converges_where_40_iterations_did_not():
    """5 um of encoder noise on q (a residual the 9 rows cannot fit): the least squares creeps; the
    lines 40 iterations left 'did not settle' (issue 27's ~4 % of rejected lab samples) converge."""
    from contwrench_ros.models.cosserat.inverse import MAX_ITERATIONS, solve_inverse
    from contwrench_ros.models.cosserat.section import rod_sections

    rng = np.random.default_rng(0)
    tau = _pose_forces(ROBOT, rng, 60, np.radians(60.0), 1.0)
    d = rng.normal(size=(60, 3))
    W = np.zeros((60, 6))
    W[:, :3] = d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(0.05, 0.45, (60, 1))
    sol = MODEL.forward(ROBOT, tau, W)
    q = sol.q + rng.normal(0.0, 5e-6, sol.q.shape)
    rows = [13, 29, 48, 50]
    short = solve_inverse(rod_sections(ROBOT), ROBOT, None, tau[rows], max_iterations=MAX_ITERATIONS,
                          joint_values=q[rows])
    assert not short[5].any() and all("did not settle" in r for r in short[6])
    est = MODEL.estimate(ROBOT, None, tau[rows], joint_values=q[rows], stream=False)
    assert est.valid.all()
    # the fit explains q to about the noise (9 rows of 5 um: 15 um rms-sum) and the force is near the truth
    assert np.all(est.residual < 4.0 * np.sqrt(9) * 5e-6)
    assert np.all(np.linalg.norm(est.wrench[:, :3] - W[rows, :3], axis=1) < 0.05)
