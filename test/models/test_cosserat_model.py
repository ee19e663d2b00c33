"""Cosserat-rod model (models/cosserat): the self-checks of the rod, round trips and bad input.

The data of these tests are made by the rod itself (self-consistency) or by
the closed forms of a circular arc; accuracy against the constant-curvature
model is checked only where both models must agree (stiff torsion, small loads).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from contwrench_ros.models import get_model
from contwrench_ros.models.cosserat import MODEL, section_table
from contwrench_ros.models.cosserat.ode import shoot
from contwrench_ros.models.cosserat.section import rod_sections
from contwrench_ros.models.cosserat.shooting import scales
from contwrench_ros.core.robot import RobotDescriptionError, RodSection, load_preset, robot_from_dict, robot_to_dict

BETA = 2 * math.pi / 3
PRESET = load_preset()
TAU3 = np.array([-1.0, 0.5, 0.5, 0.3, -0.6, 0.3, -0.2, -0.2, 0.4])
W3 = np.array([0.3, -0.2, 0.5, 0.002, -0.001, 0.003])


def with_rod(robot, scale_shear=1.0, scale_torsion=1.0, bending=None):
    """The robot with explicit rod sections (derived ones, some stiffnesses scaled)."""
    table = section_table(robot)
    for t in range(robot.n_segments):
        ei, gj, ea, ga = table[t]
        ei = ei if bending is None else bending[t]
        robot = robot.with_segment_changes(t, rod=RodSection(ei, gj * scale_torsion, ea * scale_shear,
                                                             ga * scale_shear))
    return robot


def sub_robot(n):
    d = robot_to_dict(PRESET)
    d["segments"] = d["segments"][:n]
    return robot_from_dict(d)


# ---------------------------------------------------------------- sections and robot description


def test_derived_sections_sum_the_crossing_backbones():
    table = section_table(PRESET)
    E, nu = 62e9, 0.3
    I = [math.pi * (D ** 4 - d ** 4) / 64 for D, d in ((0.889e-3, 0.762e-3), (0.635e-3, 0.508e-3), (0.4e-3, 0.0))]
    A = [math.pi * (D ** 2 - d ** 2) / 4 for D, d in ((0.889e-3, 0.762e-3), (0.635e-3, 0.508e-3), (0.4e-3, 0.0))]
    for t in range(3):
        assert table[t, 0] == pytest.approx(4 * E * sum(I[t:]), rel=1e-12)
        assert table[t, 1] == pytest.approx(4 * E / (2 * (1 + nu)) * 2 * sum(I[t:]), rel=1e-12)
        assert table[t, 2] == pytest.approx(E * sum(A[t:]), rel=1e-12)
        assert table[t, 3] == pytest.approx(E / (2 * (1 + nu)) * sum(A[t:]), rel=1e-12)


def test_rod_keys_round_trip_and_errors_name_the_key():
    d = robot_to_dict(PRESET)
    d["segments"][1]["rod"] = {"bending_stiffness": 1e-3, "torsional_stiffness": 2e-3,
                               "axial_stiffness": 1e4, "shear_stiffness": 4e3}
    d["poisson_ratio"] = 0.35
    robot = robot_from_dict(d)
    assert robot.segments[1].rod == RodSection(1e-3, 2e-3, 1e4, 4e3)
    assert robot.poisson_ratio == 0.35
    again = robot_from_dict(robot_to_dict(robot))
    assert again.segments[1].rod == robot.segments[1].rod and again.poisson_ratio == 0.35
    assert section_table(robot)[1].tolist() == [1e-3, 2e-3, 1e4, 4e3]
    d["segments"][1]["rod"] = {"bending_stiffness": 1e-3}
    with pytest.raises(RobotDescriptionError, match=r"segments\[1\]\.rod: missing key"):
        robot_from_dict(d)
    d["segments"][1]["rod"] = {"bending_stiffness": -1, "torsional_stiffness": 2e-3,
                               "axial_stiffness": 1e4, "shear_stiffness": 4e3}
    with pytest.raises(RobotDescriptionError, match=r"segments\[1\]\.rod\.bending_stiffness"):
        robot_from_dict(d)
    d["segments"][1].pop("rod")
    d["poisson_ratio"] = 0.7
    with pytest.raises(RobotDescriptionError, match="poisson_ratio"):
        robot_from_dict(d)


# ---------------------------------------------------------------- forward statics (issue 13)


def test_zero_wrench_is_the_circular_arc_closed_form():
    robot = with_rod(PRESET, scale_shear=1e9)
    sol = MODEL.forward(robot, TAU3, steps=128)
    assert sol.converged and sol.reason == ""
    ei = section_table(robot)[:, 0]
    r = 0.003
    T = -TAU3.reshape(3, 3)
    s = np.arange(3) * BETA
    P, R = np.zeros(3), np.eye(3)
    q_expected = np.zeros(9)
    for t in range(3):
        u = r / ei[t] * np.array([(-T[t:] * np.sin(s)).sum(), (T[t:] * np.cos(s)).sum(), 0.0])
        L = robot.lengths[t]
        phi, delta = np.linalg.norm(u) * L, math.atan2(u[0], u[1])
        assert sol.psi[2 * t] == pytest.approx(math.pi / 2 - phi, rel=1e-9)
        assert sol.psi[2 * t + 1] == pytest.approx(delta, rel=1e-9, abs=1e-12)
        assert abs(sol.twist[t]) < 1e-9
        cd, sd = math.cos(delta), math.sin(delta)
        local = L * np.array([cd * (1 - math.cos(phi)) / phi, -sd * (1 - math.cos(phi)) / phi, math.sin(phi) / phi])
        Rz = lambda a: np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
        Ry = np.array([[math.cos(phi), 0, math.sin(phi)], [0, 1, 0], [-math.sin(phi), 0, math.cos(phi)]])
        P, R = P + R @ local, R @ Rz(-delta) @ Ry @ Rz(delta)
        for k in range(t, 3):  # backbones of segment k cross segment t
            q_expected[3 * k:3 * k + 3] += -r * np.cos(delta + s) * phi
    scale = np.linalg.norm(P)
    assert np.linalg.norm(sol.tip_position - P) < 1e-9 * scale
    assert np.abs(sol.tip_rotation - R).max() < 1e-9
    assert np.abs(sol.q - q_expected).max() < 1e-9 * np.abs(q_expected).max()


def test_step_size_convergence_is_fourth_order():
    robot = sub_robot(2)
    tau, W = TAU3[:6], np.array([0.1, -0.05, 0.2, 0.001, 0.0, 0.002])
    ref = MODEL.forward(robot, tau, W, steps=256)
    errors = []
    for steps in (4, 8, 16):
        sol = MODEL.forward(robot, tau, W, warm_start=ref, steps=steps)
        assert sol.converged
        errors.append(np.linalg.norm(sol.tip_position - ref.tip_position))
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert all(10.0 < ratio < 25.0 for ratio in ratios), (errors, ratios)  # 2^4 = 16 for RK4


def _tip_compliance(robot, tau, W, steps=32):
    base = MODEL.forward(robot, tau, W, steps=steps)
    h = np.array([1e-4, 1e-4, 1e-4, 1e-5, 1e-5, 1e-5])
    C = np.empty((6, 6))
    for j in range(6):
        cols = []
        for sign in (1.0, -1.0):
            Wj = W.copy()
            Wj[j] += sign * h[j]
            sol = MODEL.forward(robot, tau, Wj, warm_start=base, steps=steps)
            dR = sol.tip_rotation @ base.tip_rotation.T
            rot = 0.5 * np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]])
            cols.append(np.concatenate([sol.tip_position - base.tip_position, rot]))
        C[:, j] = (cols[0] - cols[1]) / (2 * h[j])
    return C


def test_maxwell_betti_tip_compliance_is_symmetric():
    # a dead tip force and fixed tendon tensions are conservative: the compliance
    # [dp; dtheta] / [df; dm] is symmetric (a fixed moment vector would not be)
    W = np.array([0.05, -0.02, 0.1, 0.0, 0.0, 0.0])
    C = _tip_compliance(sub_robot(1), np.array([-0.8, 0.3, 0.5]), W)
    assert np.abs(C - C.T).max() < 1e-6 * np.abs(C).max()
    # with junctions: every crossing backbone loads the disk where its path kinks (N+ t+ - N- t-),
    # which keeps the potential; the same bound (central differences, h^2 ~ 1e-8 of the load)
    tau3 = np.array([-0.8, 0.3, 0.5, 0.2, -0.4, 0.2, -0.1, 0.15, -0.05])
    for n in (2, 3):
        C = _tip_compliance(sub_robot(n), tau3[:3 * n], W)
        assert np.abs(C - C.T).max() < 1e-6 * np.abs(C).max(), n


def test_the_first_revisions_junction_rule_was_not_symmetric(monkeypatch):
    """The old rule (only ending backbones load a disk) left a trace in Maxwell-Betti (0.5 %)."""
    from contwrench_ros.models.cosserat import ode
    monkeypatch.setattr(ode, "KINK_LOADS", False)
    W = np.array([0.05, -0.02, 0.1, 0.0, 0.0, 0.0])
    C = _tip_compliance(sub_robot(2), np.array([-0.8, 0.3, 0.5, 0.2, -0.4, 0.2]), W)
    assert 1e-4 < np.abs(C - C.T).max() / np.abs(C).max() < 0.02


def test_agrees_with_constant_curvature_for_stiff_torsion_and_small_loads():
    from contwrench_ros.estimation.estimator import estimate_wrench
    from contwrench_ros.models.constant_curvature.statics import joint_forces_for_wrench

    cc = PRESET.replace(nested_backbone_energy=True)
    d = robot_to_dict(cc)
    for seg in d["segments"]:
        seg["kappa"], seg["theta_c"] = 1.0, 0.0
    cc = robot_from_dict(d).replace(nested_backbone_energy=True)
    # the rod's bending stiffness of segment t = the constant-curvature energy's with nested backbones:
    # every primary and secondary of segments t..n (issue 27: one physical stiffness)
    ei = [sum(s.primary.bending_stiffness + 3 * s.secondary.bending_stiffness for s in cc.segments[t:])
          for t in range(3)]
    rod = with_rod(cc, scale_shear=1e3, scale_torsion=1e4, bending=ei)
    psi = np.array([math.pi / 2 - 0.4, 0.3, math.pi / 2 - 0.3, -1.0, math.pi / 2 - 0.5, 2.0])
    W = np.array([0.02, -0.01, 0.01, 0.0, 0.0, 0.0])
    tau = joint_forces_for_wrench(cc, psi, W, preload=0.5)
    sol = MODEL.forward(rod, tau, W, steps=32)
    assert sol.converged
    phi_cc, phi_rod = math.pi / 2 - psi[0::2], math.pi / 2 - sol.psi[0::2]
    assert np.abs(phi_rod - phi_cc).max() < 0.05 * phi_cc.max()  # first order (secondary lengths L_ti differ)
    assert np.abs(np.angle(np.exp(1j * (sol.psi[1::2] - psi[1::2])))).max() < 0.05
    assert np.abs(sol.twist).max() < 5e-3  # no torsion; what is left is the geometric twist of a non-planar bend
    est = estimate_wrench(cc, sol.psi, tau)
    assert np.linalg.norm(est.wrench[:3] - W[:3]) < 0.05  # a few tens of mN at most


def test_gravity_bends_the_rod_down():
    d = robot_to_dict(sub_robot(1))
    d["gravity"] = [9.81, 0.0, 0.0]
    d["segments"][0]["mass_per_length"] = 0.05
    heavy = robot_from_dict(d)
    tau = np.zeros(3)
    sol = MODEL.forward(heavy, tau, steps=16)
    assert sol.converged and sol.tip_position[0] > 1e-5
    # the same as a distributed force applied by hand: a tip force much like half the weight
    light = MODEL.forward(sub_robot(1), tau, np.array([0.5 * 0.05 * 9.81 * 0.05, 0, 0, 0, 0, 0]), steps=16)
    assert 0.5 < sol.tip_position[0] / light.tip_position[0] < 1.0


# ---------------------------------------------------------------- inverse (issue 14)


def test_round_trip_three_segments_recovers_the_wrench_batch_and_single():
    tau = np.stack([TAU3, TAU3 * 0.8 + 0.1])
    W = np.stack([W3, np.array([-0.2, 0.1, -0.3, -0.001, 0.002, -0.002])])
    sol = MODEL.forward(PRESET, tau, W, steps=16)
    assert sol.converged.all()
    est = MODEL.estimate(PRESET, sol.psi, tau, steps=16)
    assert est.valid.all() and (est.rank == 6).all()
    assert np.abs(est.wrench - W).max() < 1e-8
    assert (est.residual < 1e-9).all() and np.isfinite(est.chi).all() and (est.chi > 0).all()
    assert (est.cond > 1).all() and (est.cond < 1e16).all()
    one = MODEL.estimate(PRESET, sol.psi[1], tau[1], steps=16, warm_start=est.base_wrench[0])
    assert one.wrench.shape == (6,) and np.abs(one.wrench - W[1]).max() < 1e-8


def test_a_looser_step_tolerance_stops_within_its_bound_and_a_bad_one_is_refused():
    # the rod worker's rule (online/rod_worker.py: ONLINE_STEP_TOL): the last accepted step was below
    # step_tol (1 + |W_base|) in scaled units, and a chord step contracts the residual at least tenfold,
    # so the answer is within about that of the converged one (slack 10 for the base-to-tip map)
    sol = MODEL.forward(PRESET, TAU3, W3, steps=16)
    strict = MODEL.estimate(PRESET, sol.psi, TAU3, steps=16)
    tol = 1e-6
    loose = MODEL.estimate(PRESET, sol.psi, TAU3, steps=16, step_tol=tol)
    assert strict.valid and loose.valid
    bound = 10.0 * tol * (1.0 + np.linalg.norm(strict.base_wrench * scales(rod_sections(PRESET))))
    assert np.linalg.norm((loose.wrench - strict.wrench)[:3]) <= bound
    assert np.abs(strict.wrench - W3).max() < 1e-8
    with pytest.raises(ValueError, match="step_tol"):
        MODEL.estimate(PRESET, sol.psi, TAU3, steps=16, step_tol=0.0)


def test_two_segments_force_prior_and_direction_prior():
    robot = sub_robot(2)
    tau = TAU3[:6]
    f = np.array([0.15, -0.1, 0.05])
    sol = MODEL.forward(robot, tau, np.concatenate([f, np.zeros(3)]), steps=16)
    est = MODEL.estimate(robot, sol.psi, tau, prior="force", steps=16)
    assert est.valid and est.rank == 3 and est.cond == 1e16
    assert np.abs(est.wrench - np.concatenate([f, np.zeros(3)])).max() < 1e-8
    est = MODEL.estimate(robot, sol.psi, tau, prior="direction", direction=2.0 * f, steps=16)
    assert est.valid and np.abs(est.wrench[:3] - f).max() < 1e-8


def test_force_prior_at_a_tool_point():
    robot = sub_robot(2)
    tau, f, tool = TAU3[:6], np.array([0.1, 0.05, -0.1]), np.array([0.0, 0.0, 0.025])
    zero = MODEL.forward(robot, tau, np.concatenate([f, np.zeros(3)]), steps=16)
    for _ in range(12):  # the moment about the disk centre of a force at the tool point (R_tip fixed point)
        m = np.cross(zero.tip_rotation @ tool, f)
        zero = MODEL.forward(robot, tau, np.concatenate([f, m]), warm_start=zero, steps=16)
    est = MODEL.estimate(robot, zero.psi, tau, prior="force", tool_offset=tool, steps=16)
    assert est.valid and np.abs(est.wrench - np.concatenate([f, np.zeros(3)])).max() < 1e-6


def test_one_segment_min_norm_explains_the_configuration():
    robot = sub_robot(1)
    tau = np.array([-0.8, 0.3, 0.5])
    sol = MODEL.forward(robot, tau, np.array([0.05, 0.02, 0.0, 0.0, 0.0, 0.0]), steps=16)
    est = MODEL.estimate(robot, sol.psi, tau, steps=16)
    assert est.valid and est.rank == 2 and est.residual < 1e-9
    again = MODEL.forward(robot, tau, est.wrench, steps=16)
    assert np.abs(again.psi - sol.psi).max() < 1e-8
    assert np.linalg.norm(est.wrench) <= np.linalg.norm([0.05, 0.02]) + 1e-9  # minimum norm


# ---------------------------------------------------------------- bad input


def test_bad_inputs_give_clear_errors_and_no_nan():
    robot = sub_robot(1)
    with pytest.raises(ValueError, match="tau: expected 3 values"):
        MODEL.forward(robot, np.zeros(4))
    with pytest.raises(ValueError, match="wrench: expected 6"):
        MODEL.forward(robot, np.zeros(3), np.zeros(5))
    with pytest.raises(ValueError, match="psi: expected 2 values"):
        MODEL.estimate(robot, np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="prior: unknown"):
        MODEL.estimate(robot, [1.2, 0.0], np.zeros(3), prior="magic")
    with pytest.raises(ValueError, match="direction"):
        MODEL.estimate(robot, [1.2, 0.0], np.zeros(3), prior="direction")
    with pytest.raises(ValueError, match="steps"):
        MODEL.forward(robot, np.zeros(3), steps=0)
    sol = MODEL.forward(robot, np.array([[np.nan, 0, 0], [0, 0, 0]]), steps=8)
    assert sol.converged.tolist() == [False, True] and "not finite" in sol.reason[0]
    assert np.isfinite(sol.psi).all() and np.isfinite(sol.q).all()
    est = MODEL.estimate(robot, np.array([[np.nan, 0.0], [math.pi / 2 - 4.0, 0.0]]), np.zeros((2, 3)), steps=8)
    assert not est.valid.any() and np.isfinite(est.wrench).all()
    assert "not finite" in est.reason[0] and "beyond pi" in est.reason[1]


def test_a_load_beyond_range_does_not_converge_and_says_why():
    robot = sub_robot(1)
    sol = MODEL.forward(robot, np.zeros(3), np.array([0.0, 0.0, -1e5, 0.0, 0.0, 0.0]), steps=8)
    assert not sol.converged and sol.reason != ""
    assert np.isfinite(sol.tip_position).all() and np.isfinite(sol.psi).all()


def test_shape_follows_the_solution():
    robot = sub_robot(2)
    sol = MODEL.forward(robot, TAU3[:6], np.array([0.1, 0, 0, 0, 0, 0]), steps=16)
    shp = MODEL.shape(robot, sol, 4, steps=16)
    assert shp.positions.shape == (9, 3) and shp.rotations.shape == (9, 3, 3)
    assert np.abs(shp.positions[-1] - sol.tip_position).max() < 1e-12
    assert np.abs(shp.rotations[-1] - sol.tip_rotation).max() < 1e-12
    assert shp.s[-1] == pytest.approx(robot.lengths.sum())
    arc = MODEL.shape(robot, sol.psi, 4)  # untwisted arcs of the configuration
    assert arc.positions.shape == (9, 3)
    assert np.linalg.norm(arc.positions[-1] - sol.tip_position) < 0.01 * robot.lengths.sum()


def test_four_segments_least_squares_and_a_batch_stream():
    from contwrench_ros.core.robot import simple_robot

    robot = simple_robot([0.03, 0.03, 0.025, 0.02])
    tau = np.array([-0.6, 0.3, 0.3, 0.2, -0.4, 0.2, 0.1, 0.1, -0.2, -0.1, 0.05, 0.05])
    W = np.array([0.05, -0.03, 0.02, 0.0005, 0.0, -0.0005])
    sol = MODEL.forward(robot, tau, W, steps=8)
    est = MODEL.estimate(robot, sol.psi, tau, steps=8)
    assert est.valid and est.rank == 6 and np.abs(est.wrench - W).max() < 1e-7
    # a stream of three samples in one call (blocks warm-started from the previous ones)
    taus = np.stack([tau, tau * 1.01, tau * 1.02])
    sols = MODEL.forward(robot, taus, W, steps=8)
    ests = MODEL.estimate(robot, sols.psi, taus, steps=8)
    assert ests.valid.all() and np.abs(ests.wrench - W).max() < 1e-7


def test_a_large_rod_batch_is_split_between_helper_processes_with_the_same_results(monkeypatch):
    """Issue 14: large offline batches use the helper processes, as constant curvature does."""
    from contwrench_ros.core import parallel
    from contwrench_ros.models import cosserat as cosserat_package

    if parallel.process_count() < 2:
        pytest.skip("one usable CPU: batches run in this process")
    robot = load_preset().replace(model="cosserat")
    rod = get_model("cosserat")
    cc = get_model("constant_curvature")
    t = np.linspace(0.0, 1.0, 64)[:, None]
    psi = np.column_stack([np.pi / 2 - 0.5 - 0.3 * t[:, 0], 0.3 + t[:, 0], np.pi / 2 - 0.4 + 0.0 * t[:, 0],
                           1.0 - t[:, 0], np.pi / 2 - 0.6 + 0.2 * t[:, 0], 2.0 + 0.0 * t[:, 0]])
    tau = cc.joint_forces_for_wrench(robot, psi, np.array([0.2, -0.1, 0.1, 0.0, 0.0, 0.0])) + 0.3
    psi[5] = np.nan  # a rejected row keeps its reason through the split
    serial = rod.estimate(robot, psi, tau, parallel=False)
    monkeypatch.setattr(cosserat_package, "PARALLEL_ROWS", 48)
    try:
        split = rod.estimate(robot, psi, tau)
        assert parallel.helper_pids(), "no helper process took part"
    finally:
        parallel.stop_helpers()  # the next tests time nodes: no idle rod helpers beside them
    np.testing.assert_array_equal(split.valid, serial.valid)
    assert list(split.reason) == list(serial.reason) and "finite" in split.reason[5]
    # a share's first sample starts cold, the serial stream's is warm: equal to the solver's tolerance where
    # the rod fits psi exactly; rows 17-30 it cannot fit (these are constant-curvature data: residual up to
    # 0.05 rad, S of rank < 6), a flat least-squares valley where the stopping point moves with the start
    exact = serial.valid & (serial.residual < 1e-9)
    assert exact.sum() >= 12
    np.testing.assert_allclose(split.wrench[exact], serial.wrench[exact], atol=1e-5)  # N, N m (0.01 mN)
    np.testing.assert_allclose(split.wrench, serial.wrench, atol=1e-3)  # 1 mN in the valley
    np.testing.assert_allclose(split.chi, serial.chi, rtol=1e-3)
    np.testing.assert_array_equal(split.rank, serial.rank)
    np.testing.assert_allclose(split.base_wrench[serial.valid], serial.base_wrench[serial.valid], atol=1e-4)
