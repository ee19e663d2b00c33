"""Simulation on the Cosserat rod (the plant) driven by constant-curvature targets; experiment1 on rod data.

A handful of rod solves each (the rod is slow); round trips of the rod's own
data are consistency checks, not accuracy claims.
"""
from __future__ import annotations

import numpy as np

from contwrench_ros.research.experiments import format_table, run_experiment1
from contwrench_ros.models import MODELS
from contwrench_ros.core.robot import load_preset
from contwrench_ros.sim.scenarios import LoadCellModel, build_scenario
from contwrench_ros.sim.simulation import solve_knots

CC_ROBOT = load_preset()
ROD_ROBOT = CC_ROBOT.replace(model="cosserat")
CC, ROD = MODELS["constant_curvature"], MODELS["cosserat"]


def test_knots_cover_held_stretches_jumps_and_every_kth_sample():
    smooth = np.linspace(0.0, 1.0, 21)[:, None]
    assert solve_knots(21, smooth, 5).tolist() == [0, 5, 10, 15, 20]
    held = np.repeat([[0.0], [1.0], [1.5]], [6, 6, 6], axis=0)
    knots = solve_knots(18, held, 100)
    assert {0, 5, 6, 11, 12, 17} <= set(knots.tolist())  # both ends of each held stretch
    jump = np.r_[np.linspace(0, 0.1, 10), np.linspace(5, 5.1, 10)][:, None]
    assert {9, 10} <= set(solve_knots(20, jump, 100).tolist())


def test_rod_scenario_publishes_the_rods_configuration_under_the_targets_forces():
    targets = build_scenario("table3", CC_ROBOT, rate=1.0)  # 12 held poses x loads: 12 rod solves
    rod = build_scenario("table3", ROD_ROBOT, rate=1.0)
    np.testing.assert_array_equal(rod.wrench, targets.wrench)  # truth: the applied wrench (about the end disk)
    np.testing.assert_allclose(rod.tau_true, CC.joint_forces_for_wrench(CC_ROBOT, targets.psi, np.zeros((12, 6))))
    np.testing.assert_array_equal(rod.tau, rod.tau_true)  # ideal load cells
    assert np.isfinite(rod.psi).all() and np.isfinite(rod.q).all()
    assert np.abs(rod.psi - targets.psi).max() > 1e-3  # the rod is not the constant-curvature model
    sol = ROD.forward(ROD_ROBOT, rod.tau_true[5], rod.wrench[5])
    np.testing.assert_allclose(rod.psi[5], sol.psi, atol=1e-9)
    np.testing.assert_allclose(rod.q[5], sol.q, atol=1e-12)


def test_rod_scenario_interpolates_between_knots():
    seen = []
    # the scenario's own pace (10 s from Table III pose 2 to 3 and back), solved at a quarter of the rate
    rod = build_scenario("zero", ROD_ROBOT, rate=10.0, duration=10.0, solve_rate=2.5,
                         progress=lambda done, total: seen.append((done, total)))
    assert seen and seen[-1][0] == seen[-1][1] == 26  # knots 0, 4, ..., 96 and 99
    k = 30  # between the knots 28 and 32, where the pose moves fastest
    sol = ROD.forward(ROD_ROBOT, rod.tau_true[k])
    assert np.abs(rod.psi[k] - sol.psi).max() < 1e-3
    assert np.abs(rod.q[k] - sol.q).max() < 1e-6


def test_experiment1_on_rod_data_estimates_with_constant_curvature_and_says_so():
    res = run_experiment1(ROD_ROBOT, LoadCellModel(), trials=1)
    assert res.data_model == "cosserat" and res.estimator == "constant_curvature"
    assert np.isfinite(res.sensed).all()
    text = format_table(res)
    assert "Data made by the cosserat model; estimated with the constant_curvature model" in text
    same = run_experiment1(ROD_ROBOT, LoadCellModel(), trials=1, estimator="cosserat")
    # the rod's own data inverted by the rod: a consistency check (no load-cell error here)
    assert abs(same.statistics.force_std_g) < 0.01 and "only that of the load-cell model" in format_table(same)
    assert res.statistics.force_std_g > same.statistics.force_std_g
