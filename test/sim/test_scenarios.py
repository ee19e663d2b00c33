"""Scenarios and the load-cell model (contwrench_ros.sim.scenarios); no ROS needed."""
from __future__ import annotations

import numpy as np
import pytest

from contwrench_ros.estimation.estimator import estimate_wrench, performance_index
from contwrench_ros.models.constant_curvature.kinematics import forward_kinematics, joint_values
from contwrench_ros.core.robot import load_preset
from contwrench_ros.sim.scenarios import (
    LOAD_DIRECTION, PAPER_LOADS_N, PAPER_RESOLUTION, PROBE_OFFSET, SCENARIOS, LoadCellModel,
    ScenarioError, ScenarioSamples, build_scenario, table3_pose)
from contwrench_ros.models.constant_curvature.statics import joint_forces_for_wrench

ROBOT = load_preset("xu_simaan_2010")
BUILT_IN = ("fixed", "table3", "sweep", "zero")


# ------------------------------------------------------------ load-cell model
def test_noise_statistics_match_noise_std():
    sigma = 0.02
    tau = np.zeros((40000, 9))
    out = LoadCellModel(noise_std=sigma).measure(tau, rng=np.random.default_rng(5))
    n = out.size
    assert abs(out.mean()) < 5 * sigma / np.sqrt(n)
    assert out.std() == pytest.approx(sigma, rel=0.01)
    # channels independent: correlation between two channels is small
    assert abs(np.corrcoef(out[:, 0], out[:, 1])[0, 1]) < 0.03


def test_quantization_gives_multiples_of_the_resolution_within_half_a_step():
    rng = np.random.default_rng(1)
    tau = rng.uniform(-3, 3, size=(5000, 9))
    out = LoadCellModel(resolution=PAPER_RESOLUTION).measure(tau)
    steps = out / PAPER_RESOLUTION
    assert np.allclose(steps, np.round(steps), atol=1e-9)
    assert np.abs(out - tau).max() <= PAPER_RESOLUTION / 2 + 1e-12
    assert PAPER_RESOLUTION == pytest.approx(0.0049, abs=1e-4)


def test_friction_sign_follows_motion_and_is_held_while_still():
    q = np.array([0.0, 0.0, 1.0, 2.0, 2.0, 2.0, 1.5, 1.5, 1.5])[:, None] * np.ones((1, 2))
    q[:, 1] = -q[:, 1]  # second channel moves the other way
    out = LoadCellModel(friction=0.1).measure(np.zeros_like(q), q)
    expected = np.array([0, 0, 1, 1, 1, 1, -1, -1, -1]) * 0.1
    assert np.allclose(out[:, 0], expected)
    assert np.allclose(out[:, 1], -expected)


def test_friction_needs_q_and_bias_needs_one_value_per_channel():
    with pytest.raises(ScenarioError, match="friction"):
        LoadCellModel(friction=0.1).measure(np.zeros((3, 9)))
    with pytest.raises(ScenarioError, match="bias"):
        LoadCellModel(bias=(0.1, 0.2)).measure(np.zeros((3, 9)))
    with pytest.raises(ScenarioError, match="noise_std"):
        LoadCellModel(noise_std=-1.0)


def test_bias_is_added_per_channel():
    bias = tuple(np.arange(9) * 0.01)
    out = LoadCellModel(bias=bias).measure(np.ones((4, 9)))
    assert np.allclose(out, 1.0 + np.asarray(bias))


def test_ideal_model_returns_its_input_exactly():
    tau = np.random.default_rng(2).normal(size=(10, 9))
    assert np.array_equal(LoadCellModel().measure(tau), tau)


# ------------------------------------------------------------ scenarios
def test_reproducible_by_seed_and_different_for_another_seed():
    model = LoadCellModel(noise_std=0.01, resolution=0.001)
    a = build_scenario("sweep", ROBOT, rate=100, load_cell=model, seed=7)
    b = build_scenario("sweep", ROBOT, rate=100, load_cell=model, seed=7)
    c = build_scenario("sweep", ROBOT, rate=100, load_cell=model, seed=8)
    assert np.array_equal(a.tau, b.tau) and np.array_equal(a.psi, b.psi)
    assert not np.array_equal(a.tau, c.tau)
    assert np.array_equal(a.tau_true, c.tau_true)


@pytest.mark.parametrize("name", BUILT_IN)
def test_shapes_times_and_joint_values(name):
    s = build_scenario(name, ROBOT, rate=50.0, duration=4.0)
    assert isinstance(s, ScenarioSamples) and s.name == name
    assert len(s) == 200
    assert np.allclose(np.diff(s.time), 1 / 50.0) and s.time[0] == 0.0
    assert s.psi.shape == (200, 6) and s.wrench.shape == (200, 6)
    assert s.tau.shape == s.tau_true.shape == s.q.shape == (200, 9)
    assert np.allclose(s.q, joint_values(ROBOT, s.psi))
    assert np.all(np.isfinite(s.tau))


@pytest.mark.parametrize("name", BUILT_IN)
@pytest.mark.parametrize("tool", [None, [0.0, 0.0, 0.025]])
def test_forward_statics_consistency_estimate_of_tau_true_is_the_truth(name, tool):
    s = build_scenario(name, ROBOT, rate=40.0, preload=1.5, tool_offset=tool)
    est = estimate_wrench(ROBOT, s.psi, s.tau_true, tool_offset=s.tool_offset)
    assert est.valid.all()
    assert np.abs(est.wrench - s.wrench).max() < 1e-9


def test_table3_loads_are_the_papers_in_turn_on_each_pose():
    s = build_scenario("table3", ROBOT, rate=100.0)
    assert len(s) == 1200
    magnitudes = np.linalg.norm(s.wrench[:, :3], axis=1)
    expected = np.tile(np.repeat(PAPER_LOADS_N, 100), 3)
    assert np.allclose(magnitudes, expected, rtol=1e-12)
    assert np.allclose(PAPER_LOADS_N, [0.147, 0.245, 0.343, 0.441], atol=1e-3)
    assert np.allclose(s.wrench[:, :3] / magnitudes[:, None], LOAD_DIRECTION)
    for i in range(3):
        assert np.allclose(s.psi[400 * i:400 * (i + 1)], table3_pose(i))
    assert np.allclose(np.degrees(table3_pose(1)), [50, 90, 75, 30, 10, 60])


def test_table3_moment_about_the_end_disk_is_probe_arm_cross_force():
    s = build_scenario("table3", ROBOT, rate=10.0)
    _, R = forward_kinematics(ROBOT, s.psi)
    arm = R @ PROBE_OFFSET
    assert np.allclose(s.wrench[:, 3:], np.cross(arm, s.wrench[:, :3]), atol=1e-15)
    # about the probe tip the same load is a pure force, and the joint forces are the same
    t = build_scenario("table3", ROBOT, rate=10.0, tool_offset=PROBE_OFFSET)
    assert np.allclose(t.wrench[:, 3:], 0.0, atol=1e-15)
    assert np.allclose(t.tau_true, s.tau_true, atol=1e-12)


def test_fixed_holds_pose_one_with_no_load_then_the_papers_loads():
    s = build_scenario("fixed", ROBOT, rate=20.0)
    assert np.allclose(s.psi, table3_pose(0))
    magnitudes = np.linalg.norm(s.wrench[:, :3], axis=1)
    assert np.allclose(np.unique(magnitudes.round(12)), np.round([0.0, *PAPER_LOADS_N], 12))
    assert np.all(np.diff(magnitudes) >= 0)


def test_zero_scenario_has_no_wrench_and_a_moving_pose():
    s = build_scenario("zero", ROBOT, rate=20.0)
    assert not s.wrench.any()
    assert np.ptp(s.psi, axis=0).max() > 0.5


def test_sweep_stays_well_conditioned_and_moves():
    s = build_scenario("sweep", ROBOT, rate=50.0)
    chi = performance_index(ROBOT, s.psi)
    assert chi.max() < 1.0
    assert np.ptp(s.psi, axis=0).min() > 0.1
    assert np.abs(s.wrench[:, :3]).max() == pytest.approx(0.3, rel=0.01)


def test_preload_is_common_mode_per_segment_and_does_not_change_the_estimate():
    a = build_scenario("table3", ROBOT, rate=5.0)
    b = build_scenario("table3", ROBOT, rate=5.0, preload=[1.0, 2.0, 3.0])
    assert np.allclose(b.tau_true - a.tau_true, np.repeat([1.0, 2.0, 3.0], 3))
    est = estimate_wrench(ROBOT, b.psi, b.tau_true)
    assert np.allclose(est.wrench, a.wrench, atol=1e-9)


def test_tau_true_is_the_forward_statics_of_the_truth():
    s = build_scenario("sweep", ROBOT, rate=10.0)
    assert np.allclose(s.tau_true, joint_forces_for_wrench(ROBOT, s.psi, s.wrench), atol=1e-12)


def test_scenarios_work_for_a_one_segment_robot():
    robot = load_preset("one_segment")
    for name in BUILT_IN:
        s = build_scenario(name, robot, rate=10.0)
        assert s.psi.shape[1] == 2 and s.tau.shape[1] == 3
        assert np.all(np.isfinite(s.tau))


def test_bad_names_and_settings_are_named_in_the_error():
    with pytest.raises(ScenarioError, match="unknown name 'nope'"):
        build_scenario("nope", ROBOT)
    with pytest.raises(ScenarioError, match="rate"):
        build_scenario("table3", ROBOT, rate=0.0)
    with pytest.raises(ScenarioError, match="duration"):
        build_scenario("table3", ROBOT, duration=-1.0)
    with pytest.raises(ScenarioError, match="tool_offset"):
        build_scenario("table3", ROBOT, tool_offset=[0.0, 1.0])
    with pytest.raises(ScenarioError, match="preload"):
        build_scenario("table3", ROBOT, preload=[1.0, 2.0])


def test_palpation_is_delegated_to_the_palpation_module():
    assert "palpation" in SCENARIOS
    s = build_scenario("palpation", ROBOT, rate=100.0)
    assert isinstance(s, ScenarioSamples) and len(s) > 0
    assert s.name == "palpation" and np.all(np.isfinite(s.tau))
