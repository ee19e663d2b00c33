"""The cold starts of a rod estimate and the choice between their solutions (issue 27, starts.py).

Consistency checks (labelled as such): the data are made by the same rod that
estimates.  The two loaded poses are lines of ``bench/rod_branch_check.py``
(seed 27, lines 133 and 59, rounded): from the unloaded start alone the first
lands on another exact solution from psi, the second in a local minimum of
the q fit.
"""
import numpy as np
import pytest

from contwrench_ros.core.robot import load_preset
from contwrench_ros.models.cosserat import MODEL, starts
from contwrench_ros.models.cosserat.outputs import tilt_from_psi
from contwrench_ros.models.cosserat.section import rod_sections

ROBOT = load_preset().replace(model="cosserat")
TWO_BRANCHES = ([5.539744, -6.706609, -1.412108, 4.747572, -3.017381, -2.207038, 0.746654, -1.109196, 0.842416],
                [0.215008, -0.049839, -0.024156, 9e-06, -0.000104, -0.000139])
LOCAL_MINIMUM = ([7.180424, 7.037533, -16.274152, -4.89653, 2.559461, 3.338189, -2.44423, -1.273921, -0.351386],
                 [-0.325494, 0.021043, -0.215913, 0.000391, 0.002043, -0.002086])


def _line(case):
    tau, W = (np.array([v], float) for v in case)
    sol = MODEL.forward(ROBOT, tau, W)
    assert sol.converged.all()
    return tau, W, sol


@pytest.fixture
def single_start(monkeypatch):
    monkeypatch.setattr(starts, "COLD_STARTS", ("unloaded",))


def _force_error(est, W):
    return float(np.linalg.norm(est.wrench[0, :3] - W[0, :3]))


def test_consistency_psi_with_two_exact_solutions_keeps_the_least_moment_one_and_says_ambiguous(monkeypatch):
    tau, W, sol = _line(TWO_BRANCHES)
    est = MODEL.estimate(ROBOT, sol.psi, tau, stream=False)
    assert est.valid[0] and est.residual[0] < 1e-8
    assert _force_error(est, W) < 1e-6          # the applied wrench (shooting tolerance 1e-10, cond ~1e4)
    assert est.ambiguous[0]
    alt = est.alternative_wrench[0]
    assert np.linalg.norm(alt[:3] - W[0, :3]) > 0.01   # another wrench, tens of mN away ...
    other = MODEL.forward(ROBOT, tau, alt[None])        # ... whose tilts are psi's as well
    assert np.linalg.norm(tilt_from_psi(other.psi) - tilt_from_psi(sol.psi)) < 1e-8
    assert np.linalg.norm(alt[3:]) > np.linalg.norm(est.wrench[0, 3:])
    # from the unloaded rod alone the estimate is that other solution, silently
    monkeypatch.setattr(starts, "COLD_STARTS", ("unloaded",))
    one = MODEL.estimate(ROBOT, sol.psi, tau, stream=False)
    assert one.valid[0] and one.residual[0] < 1e-8 and not one.ambiguous[0]
    assert np.linalg.norm(one.wrench[0] - alt) < 1e-6


def test_consistency_q_local_minimum_is_left_for_the_global_one(monkeypatch):
    tau, W, sol = _line(LOCAL_MINIMUM)
    est = MODEL.estimate(ROBOT, None, tau, joint_values=sol.q, stream=False)
    assert est.valid[0] and est.residual[0] < 1e-9 and not est.ambiguous[0]
    assert _force_error(est, W) < 1e-6
    monkeypatch.setattr(starts, "COLD_STARTS", ("unloaded",))
    one = MODEL.estimate(ROBOT, None, tau, joint_values=sol.q, stream=False)
    assert one.residual[0] > 1e-6 and _force_error(one, W) > 0.01   # a few um of q short: another wrench


def test_warm_estimates_use_the_start_given(single_start):
    tau, W, sol = _line(TWO_BRANCHES)
    near = MODEL.forward(ROBOT, tau, W * 0.98)
    est = MODEL.estimate(ROBOT, sol.psi, tau, warm_start=near.base_wrench, stream=False)
    assert _force_error(est, W) < 1e-6 and not est.ambiguous[0]


def _candidate(W, residual, converged):
    W = np.asarray(W, float)
    return (W, None, None, None, np.asarray(residual, float), np.asarray(converged, bool))


def test_choose_keeps_the_least_moment_among_the_exact_ties():
    sec = rod_sections(ROBOT)
    a = [[0.1, 0, 0, 0, 0, 2e-3], [0.1, 0, 0, 0, 0, 0], [0.1, 0, 0, 0, 0, 0]]
    b = [[0.3, 0, 0, 0, 0, 1e-3], [0.2, 0, 0, 0, 0, 0], [0.1, 0, 0, 1e-3, 0, 0]]
    c = [[0.0, 0, 0, 0, 0, 0], [0.1 + 1e-5, 0, 0, 0, 0, 1e-4], [0.5, 0, 0, 0, 0, 0]]
    pick, amb, alt = starts.choose([_candidate(a, [1e-12, 1e-12, 1e-12], [1, 1, 1]),
                                    _candidate(b, [1e-11, 1e-3, 1e-12], [1, 1, 0]),
                                    _candidate(c, [1e-12, 1e-12, 1e-12], [0, 1, 0])], sec, use_q=False)
    # row 0: b has the least moment of the exact ties (c did not converge); a is the runner-up
    # row 1: b's residual is no tie; c is within DISTINCT of a, so one wrench: not ambiguous
    # row 2: only a converged
    assert pick.tolist() == [1, 0, 0] and amb.tolist() == [True, False, False]
    assert np.allclose(alt[0], a[0]) and not alt[1:].any()
    none = starts.choose([_candidate(a[:1], [0.0], [0]), _candidate(b[:1], [0.0], [0])], sec, use_q=True)
    assert none[0].tolist() == [0] and not none[1].any()


def test_an_unknown_start_is_named(monkeypatch):
    monkeypatch.setattr(starts, "COLD_STARTS", ("unloaded", "sideways"))
    tau, W, sol = _line(TWO_BRANCHES)
    with pytest.raises(ValueError, match="sideways"):
        MODEL.estimate(ROBOT, sol.psi, tau, stream=False)


def test_secant_start_extrapolates_along_the_last_step_and_holds_still():
    b0, b1 = np.array([[0.0, 1, 2, 3, 4, 5]]), np.array([[1.0, 1, 2, 3, 4, 7]])
    x0, x1 = np.array([[0.0, 0.0]]), np.array([[1.0, 0.0]])
    assert np.allclose(starts.secant_start(b1, b0, np.array([[2.0, 0.0]]), x1, x0), 2 * b1 - b0)  # alpha 1
    assert np.allclose(starts.secant_start(b1, b0, np.array([[1.5, 3.0]]), x1, x0), b1 + 0.5 * (b1 - b0))
    assert np.allclose(starts.secant_start(b1, b0, x1, x1, x0), b1)  # a hold: the last solution
    assert np.allclose(starts.secant_start(b1, b0, np.array([[2.0, 0.0]]), x1, x1), b1)  # no last step
    far = starts.secant_start(b1, b0, np.array([[50.0, 0.0]]), x1, x0)
    assert np.allclose(far, b1 + starts.SECANT_LIMIT * (b1 - b0))


def test_consistency_a_stream_through_a_branch_crossing_stays_on_the_data_branch(monkeypatch):
    """The rod-made sweep at 50 Hz (a sample every 20 ms, estimated at 32 steps) passes poses where two
    branches of exact solutions for psi cross; started at the previous solution the stream follows the
    other branch after them, predicted along the secant (starts.secant_start) it stays on the data's."""
    from contwrench_ros.sim.scenarios import build_scenario

    s = build_scenario("sweep", ROBOT, rate=50.0, solve_rate=50.0)
    est = MODEL.estimate(ROBOT, s.psi, s.tau, steps=32, parallel=False)
    err = np.linalg.norm((est.wrench - s.wrench)[:, :3], axis=1)
    assert est.valid.all() and err.max() < 1e-4  # N: 32 against the data's 64 steps
    monkeypatch.setattr(starts, "SECANT_LIMIT", 0.0)  # the zero-order start: the data do cross branches
    plain = MODEL.estimate(ROBOT, s.psi, s.tau, steps=32, parallel=False)
    assert (np.linalg.norm((plain.wrench - s.wrench)[:, :3], axis=1) > 0.1).sum() >= 5
