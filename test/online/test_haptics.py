"""Property and behaviour tests of the haptic bridge core (no ROS)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from contwrench_ros.online.haptics import (BridgeConfig, BridgeState, HapticBridge, apply_deadband,
                                    first_order_alpha, quaternion_to_matrix, rate_limit,
                                    saturate)

TICK = 1.0e-3
EPS = 1.0e-9


def plain(**overrides) -> BridgeConfig:
    """A configuration where only the feature under test acts."""
    values = dict(force_scale=1.0, torque_scale=1.0, max_force=1.0e3, max_torque=1.0e3,
                  rate_limit_force=1.0e9, rate_limit_torque=1.0e9, deadband_force=0.0,
                  deadband_torque=0.0, filter_cutoff=0.0, input_timeout=0.1,
                  use_performance_index=False, start_enabled=True)
    values.update(overrides)
    return BridgeConfig(**values)


def run_constant(bridge: HapticBridge, force, torque, t0: float, duration: float,
                 tick: float = TICK):
    """Feed one fresh sample per tick and step; return the last output and time."""
    t = t0
    out = None
    for _ in range(int(round(duration / tick))):
        t += tick
        bridge.update_input(t, force, torque, now=t)
        out = bridge.step(t)
    return out, t


# --------------------------------------------------------------------------
# Adversarial random streams: limits, rate limit, finiteness, zero after stop
# --------------------------------------------------------------------------

finite_component = st.floats(min_value=-50.0, max_value=50.0, allow_nan=False)
special_component = st.sampled_from([1000.0, -1000.0, 1.0e7, math.nan, math.inf, -math.inf])
component = st.one_of(finite_component, finite_component, finite_component, special_component)
vector = st.lists(component, min_size=3, max_size=3)

event = st.one_of(
    # a tick after a delay: regular, jittery, or a long gap
    st.tuples(st.just('tick'), st.one_of(st.just(TICK),
                                         st.floats(min_value=1e-5, max_value=5e-3),
                                         st.floats(min_value=0.05, max_value=1.0))),
    # a sample, stamped relative to now (negative: late; positive: from the future)
    st.tuples(st.just('input'), st.floats(min_value=-0.3, max_value=0.03), vector, vector),
    # a burst of identical samples with increasing stamps
    st.tuples(st.just('burst'), st.integers(min_value=2, max_value=30), vector, vector),
    # chi, sometimes above the threshold, sometimes invalid
    st.tuples(st.just('chi'), st.sampled_from([0.3, 0.7, 1.9, 2.5, 50.0, math.nan, -1.0])),
    st.tuples(st.just('clutch'), st.booleans()),
)

config_strategy = st.builds(
    BridgeConfig,
    force_scale=st.floats(min_value=0.0, max_value=5.0),
    torque_scale=st.floats(min_value=0.0, max_value=5.0),
    max_force=st.floats(min_value=0.1, max_value=20.0),
    max_torque=st.floats(min_value=0.01, max_value=2.0),
    rate_limit_force=st.floats(min_value=1.0, max_value=500.0),
    rate_limit_torque=st.floats(min_value=0.1, max_value=50.0),
    deadband_force=st.floats(min_value=0.0, max_value=1.0),
    deadband_torque=st.floats(min_value=0.0, max_value=0.1),
    filter_cutoff=st.sampled_from([0.0, 5.0, 30.0, 200.0]),
    input_timeout=st.floats(min_value=0.005, max_value=0.5),
    chi_threshold=st.just(2.0),
    use_performance_index=st.booleans(),
    rotation=st.sampled_from([(0.0, 0.0, 0.0, 1.0), (0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)),
                              (0.5, -0.5, 0.5, 0.5)]),
    start_enabled=st.booleans(),
)


def check_step(cfg: BridgeConfig, previous, out, dt: float) -> None:
    force, torque = out.force, out.torque
    assert np.all(np.isfinite(force)) and np.all(np.isfinite(torque))
    assert np.linalg.norm(force) <= cfg.max_force * (1 + 1e-12) + EPS
    assert np.linalg.norm(torque) <= cfg.max_torque * (1 + 1e-12) + EPS
    assert np.linalg.norm(force - previous[0]) <= cfg.rate_limit_force * dt + EPS
    assert np.linalg.norm(torque - previous[1]) <= cfg.rate_limit_torque * dt + EPS


@settings(max_examples=300, deadline=None)
@given(cfg=config_strategy, events=st.lists(event, min_size=1, max_size=120))
def test_random_adversarial_streams_respect_limits_and_stop(cfg, events):
    bridge = HapticBridge(cfg)
    now = 0.0
    previous = (np.zeros(3), np.zeros(3))
    bridge.step(now)
    newest_stamp = -math.inf
    for ev in events:
        kind = ev[0]
        if kind == 'tick':
            now += ev[1]
            out = bridge.step(now)
            check_step(cfg, previous, out, ev[1])
            previous = (out.force, out.torque)
        elif kind == 'input':
            stamp = now + ev[1]
            verdict = bridge.update_input(stamp, ev[2], ev[3], now=now)
            if verdict.accepted:
                assert stamp <= now + bridge.future_tolerance
                newest_stamp = max(newest_stamp, stamp)
        elif kind == 'burst':
            for k in range(ev[1]):
                stamp = now + k * 1e-6
                if bridge.update_input(stamp, ev[2], ev[3], chi=1.0, now=now).accepted:
                    newest_stamp = max(newest_stamp, stamp)
        elif kind == 'chi':
            bridge.update_chi(now, ev[1])
        else:
            bridge.set_enabled(ev[1])
    # The input stops: the output must be exactly zero by the newest stamp
    # plus the timeout plus the ramp time (one tick of slack for the grid).
    deadline = max(now, newest_stamp + cfg.input_timeout) + cfg.ramp_time + 2 * TICK
    while now < deadline:
        now += TICK
        out = bridge.step(now)
        check_step(cfg, previous, out, TICK)
        previous = (out.force, out.torque)
    assert out.state.is_safe_state
    assert np.all(out.force == 0.0) and np.all(out.torque == 0.0)


@settings(max_examples=100, deadline=None)
@given(spike=st.floats(min_value=100.0, max_value=1.0e5),
       direction=st.lists(st.floats(min_value=-1, max_value=1), min_size=3, max_size=3)
       .filter(lambda v: np.linalg.norm(v) > 0.1))
def test_force_spike_is_saturated_and_rate_limited(spike, direction):
    cfg = BridgeConfig(max_force=3.0, rate_limit_force=30.0, filter_cutoff=0.0,
                       deadband_force=0.0, use_performance_index=False, start_enabled=True)
    bridge = HapticBridge(cfg)
    unit = np.asarray(direction) / np.linalg.norm(direction)
    bridge.step(0.0)
    norms = []
    for k in range(1, 300):
        t = k * TICK
        bridge.update_input(t, spike * unit, np.zeros(3), now=t)
        norms.append(np.linalg.norm(bridge.step(t).force))
    assert max(norms) <= 3.0 + EPS
    assert norms[0] == pytest.approx(30.0 * TICK)          # ramps in, no step
    assert norms[-1] == pytest.approx(3.0)                 # saturated, not dropped
    np.testing.assert_allclose(bridge.output[0] / 3.0, unit, atol=1e-12)  # direction kept


# --------------------------------------------------------------------------
# The pipeline stages
# --------------------------------------------------------------------------

def test_deadband_removes_small_forces_and_is_continuous():
    bridge = HapticBridge(plain(deadband_force=0.5, deadband_torque=0.01))
    bridge.step(0.0)
    out, t = run_constant(bridge, [0.3, 0.0, 0.4], [0.0, 0.006, 0.008], 0.0, 0.01)
    assert np.all(out.force == 0.0) and np.all(out.torque == 0.0)    # norms 0.5 and 0.01
    out, _ = run_constant(bridge, [0.0, 0.0, 2.0], [0.0, 0.0, 0.03], t, 0.01)
    np.testing.assert_allclose(out.force, [0.0, 0.0, 1.5], atol=1e-12)
    np.testing.assert_allclose(out.torque, [0.0, 0.0, 0.02], atol=1e-12)
    # continuous: just above the deadband gives just above zero
    assert np.linalg.norm(apply_deadband(np.array([0.5 + 1e-9, 0, 0]), 0.5)) < 1e-8


@given(scale=st.floats(min_value=0.0, max_value=10.0),
       tscale=st.floats(min_value=0.0, max_value=10.0),
       f=st.lists(st.floats(min_value=-10, max_value=10), min_size=3, max_size=3),
       m=st.lists(st.floats(min_value=-0.1, max_value=0.1), min_size=3, max_size=3))
@settings(max_examples=100, deadline=None)
def test_scaling_multiplies_force_and_torque(scale, tscale, f, m):
    bridge = HapticBridge(plain(force_scale=scale, torque_scale=tscale))
    bridge.step(0.0)
    out, _ = run_constant(bridge, f, m, 0.0, 0.003)
    np.testing.assert_allclose(out.force, scale * np.asarray(f), atol=1e-12)
    np.testing.assert_allclose(out.torque, tscale * np.asarray(m), atol=1e-12)


def test_live_scale_change_is_rate_limited():
    bridge = HapticBridge(plain(rate_limit_force=10.0))
    bridge.step(0.0)
    out, t = run_constant(bridge, [1.0, 0, 0], [0, 0, 0], 0.0, 0.2)
    assert out.force[0] == pytest.approx(1.0)
    bridge.set_scales(force_scale=3.0)
    out, t = run_constant(bridge, [1.0, 0, 0], [0, 0, 0], t, TICK)
    assert out.force[0] == pytest.approx(1.0 + 10.0 * TICK)
    out, _ = run_constant(bridge, [1.0, 0, 0], [0, 0, 0], t, 0.3)
    assert out.force[0] == pytest.approx(3.0)


def test_rotation_maps_base_axes_into_master_frame():
    # master_R_base = 90 degrees about z: base x is master y, base y is master -x
    q = [0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)]
    bridge = HapticBridge(plain(rotation=tuple(q)))
    bridge.step(0.0)
    out, _ = run_constant(bridge, [2.0, 0.0, 0.0], [0.0, 0.05, 0.0], 0.0, 0.003)
    np.testing.assert_allclose(out.force, [0.0, 2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(out.torque, [-0.05, 0.0, 0.0], atol=1e-12)


@given(q=st.lists(st.floats(min_value=-1, max_value=1), min_size=4, max_size=4)
       .filter(lambda v: np.linalg.norm(v) > 0.1))
def test_quaternion_gives_a_proper_rotation(q):
    q = np.asarray(q) / np.linalg.norm(q)
    rot = quaternion_to_matrix(q)
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(rot) == pytest.approx(1.0)


@pytest.mark.parametrize('quaternion, words', [
    ([0.0, 0.0, 0.0], 'shape'),
    ([0.0, 0.0, 1.0, 1.0], 'unit norm'),
    ([0.0, 0.0, 0.0, 0.0], 'unit norm'),
    ([math.nan, 0.0, 0.0, 1.0], 'finite'),
])
def test_bad_rotation_is_refused_with_a_clear_error(quaternion, words):
    with pytest.raises(ValueError, match=words):
        BridgeConfig(rotation=tuple(quaternion))


@pytest.mark.parametrize('name, value', [
    ('max_force', 0.0), ('max_torque', -1.0), ('rate_limit_force', math.nan),
    ('input_timeout', 0.0), ('force_scale', -2.0), ('deadband_force', math.inf)])
def test_bad_config_value_names_the_parameter(name, value):
    with pytest.raises(ValueError, match=name):
        BridgeConfig(**{name: value})


def test_low_pass_step_response_follows_first_order_law():
    cutoff = 10.0
    bridge = HapticBridge(plain(filter_cutoff=cutoff))
    bridge.step(0.0)
    time_constant = 1.0 / (2 * math.pi * cutoff)
    out, t = run_constant(bridge, [1.0, 0, 0], [0, 0, 0], 0.0, 0.05)
    assert out.force[0] == pytest.approx(1.0 - math.exp(-t / time_constant), rel=1e-9)


def test_low_pass_does_not_depend_on_the_tick_interval():
    results = []
    for tick in (1e-3, 2.5e-4):
        bridge = HapticBridge(plain(filter_cutoff=20.0))
        bridge.step(0.0)
        out, _ = run_constant(bridge, [0, 2.0, 0], [0, 0, 0], 0.0, 0.02, tick=tick)
        results.append(out.force[1])
    assert results[0] == pytest.approx(results[1], rel=1e-9)


def test_filter_alpha_limits():
    assert first_order_alpha(0.0, 1e-3) == 1.0
    assert first_order_alpha(10.0, 0.0) == 0.0
    assert 0.0 < first_order_alpha(10.0, 1e-3) < 1.0


def test_saturation_keeps_direction():
    v = np.array([3.0, 4.0, 0.0])
    np.testing.assert_allclose(saturate(v, 1.0), [0.6, 0.8, 0.0])
    np.testing.assert_array_equal(saturate(v, 10.0), v)


def test_rate_limit_moves_along_the_straight_line():
    moved = rate_limit(np.zeros(3), np.array([0.0, 3.0, 4.0]), 1.0)
    np.testing.assert_allclose(moved, [0.0, 0.6, 0.8])
    np.testing.assert_array_equal(rate_limit(np.ones(3), np.zeros(3), 0.0), np.ones(3))


# --------------------------------------------------------------------------
# Safe states and the clutch
# --------------------------------------------------------------------------

def test_stale_input_ramps_down_within_timeout_plus_ramp_time():
    cfg = BridgeConfig(max_force=3.0, rate_limit_force=30.0, max_torque=0.1,
                       rate_limit_torque=1.0, filter_cutoff=0.0, input_timeout=0.1,
                       use_performance_index=False, start_enabled=True)
    bridge = HapticBridge(cfg)
    bridge.step(0.0)
    out, t_stop = run_constant(bridge, [10.0, 0, 0], [0, 0, 1.0], 0.0, 0.5)
    assert np.linalg.norm(out.force) == pytest.approx(3.0)
    for k in range(1, 100):                             # age up to 0.099 s: holds
        out = bridge.step(t_stop + k * TICK)
    assert out.state is BridgeState.ACTIVE and out.force[0] == pytest.approx(3.0)
    t = t_stop + 0.1 + TICK / 2                        # just older than the timeout
    out = bridge.step(t)
    assert out.state is BridgeState.STALE_INPUT
    assert out.force[0] == pytest.approx(3.0 - 30.0 * 1.5 * TICK)  # ramp, not a step
    while t < t_stop + cfg.input_timeout + cfg.ramp_time + 2 * TICK:
        t += TICK
        out = bridge.step(t)
    assert np.all(out.force == 0.0) and np.all(out.torque == 0.0)


def test_nan_input_gives_zero_until_valid_input_returns_then_ramps_in():
    bridge = HapticBridge(plain(rate_limit_force=20.0, max_force=5.0))
    bridge.step(0.0)
    out, t = run_constant(bridge, [2.0, 0, 0], [0, 0, 0], 0.0, 0.3)
    assert out.force[0] == pytest.approx(2.0)
    for bad in ([math.nan, 0, 0], [0, math.inf, 0], [1e9, 0, 0]):
        t += TICK
        verdict = bridge.update_input(t, bad, [0, 0, 0], now=t)
        assert not verdict.accepted and verdict.reason in ('non_finite', 'implausible')
    assert bridge.rejection_counts['non_finite'] == 2
    assert bridge.rejection_counts['implausible'] == 1
    for _ in range(200):   # no new input at all: stays zero, says why
        t += TICK
        out = bridge.step(t)
    assert out.state is BridgeState.INVALID_INPUT
    assert np.all(out.force == 0.0)
    t += TICK
    assert bridge.update_input(t, [2.0, 0, 0], [0, 0, 0], now=t).accepted
    out = bridge.step(t)
    assert out.state is BridgeState.ACTIVE
    assert out.force[0] == pytest.approx(20.0 * TICK)             # ramp in


def test_clutch_ramps_out_and_in():
    bridge = HapticBridge(plain(rate_limit_force=10.0, start_enabled=False))
    out = bridge.step(0.0)
    assert out.state is BridgeState.DISABLED
    out, t = run_constant(bridge, [1.0, 0, 0], [0, 0, 0], 0.0, 0.05)
    assert out.state is BridgeState.DISABLED and np.all(out.force == 0.0)
    bridge.set_enabled(True)
    forces = []
    for _ in range(150):
        out, t = run_constant(bridge, [1.0, 0, 0], [0, 0, 0], t, TICK)
        forces.append(out.force[0])
    np.testing.assert_allclose(forces[:99], 10.0 * TICK * np.arange(1, 100), rtol=1e-9)
    assert forces[-1] == pytest.approx(1.0)
    bridge.set_enabled(False)
    out, t = run_constant(bridge, [1.0, 0, 0], [0, 0, 0], t, TICK)
    assert out.state is BridgeState.DISABLED
    assert out.force[0] == pytest.approx(1.0 - 10.0 * TICK)
    out, t = run_constant(bridge, [1.0, 0, 0], [0, 0, 0], t, 0.11)
    assert np.all(out.force == 0.0)


def test_chi_above_threshold_gates_the_output():
    bridge = HapticBridge(plain(use_performance_index=True, chi_threshold=1.0))
    bridge.step(0.0)
    t = 0.0
    for _ in range(10):
        t += TICK
        bridge.update_input(t, [1.0, 0, 0], [0, 0, 0], chi=0.5, now=t)
        out = bridge.step(t)
    assert out.state is BridgeState.ACTIVE and out.force[0] == pytest.approx(1.0)
    t += TICK
    bridge.update_input(t, [1.0, 0, 0], [0, 0, 0], chi=1.5, now=t)
    out = bridge.step(t)
    assert out.state is BridgeState.CHI_GATED and np.all(out.force == 0.0)
    t += TICK
    bridge.update_input(t, [1.0, 0, 0], [0, 0, 0], chi=0.9, now=t)
    assert bridge.step(t).state is BridgeState.ACTIVE


def test_missing_stale_or_invalid_chi_gates_when_required():
    bridge = HapticBridge(plain(use_performance_index=True))
    bridge.step(0.0)
    bridge.update_input(0.001, [1.0, 0, 0], [0, 0, 0], now=0.001)
    assert bridge.step(0.001).state is BridgeState.CHI_MISSING
    bridge.update_chi(0.001, 0.5)
    assert bridge.step(0.002).state is BridgeState.ACTIVE
    verdict = bridge.update_chi(0.003, math.nan)
    assert not verdict.accepted and bridge.rejection_counts['chi_invalid'] == 1
    assert bridge.step(0.003).state is BridgeState.CHI_MISSING
    bridge.update_chi(0.004, 0.5)
    bridge.update_input(0.2, [1.0, 0, 0], [0, 0, 0], now=0.2)
    assert bridge.step(0.2).state is BridgeState.CHI_MISSING     # chi older than timeout


def test_chi_is_ignored_when_not_required():
    bridge = HapticBridge(plain(use_performance_index=False))
    bridge.step(0.0)
    bridge.update_input(0.001, [1.0, 0, 0], [0, 0, 0], chi=100.0, now=0.001)
    assert bridge.step(0.001).state is BridgeState.ACTIVE


def test_out_of_order_duplicate_future_and_malformed_samples_are_rejected():
    bridge = HapticBridge(plain())
    bridge.step(0.0)
    assert bridge.update_input(0.010, [1, 0, 0], [0, 0, 0], now=0.010).accepted
    assert bridge.update_input(0.009, [5, 0, 0], [0, 0, 0], now=0.011).reason == 'out_of_order'
    assert bridge.update_input(0.010, [5, 0, 0], [0, 0, 0], now=0.011).reason == 'out_of_order'
    assert bridge.update_input(0.5, [5, 0, 0], [0, 0, 0], now=0.011).reason == 'future_stamp'
    assert bridge.update_input(0.011, [5, 0], [0, 0, 0], now=0.011).reason == 'bad_shape'
    assert bridge.update_input(math.nan, [5, 0, 0], [0, 0, 0]).reason == 'bad_stamp'
    assert bridge.rejection_counts['out_of_order'] == 2
    out = bridge.step(0.011)
    assert out.force[0] == pytest.approx(1.0)            # the old sample kept
    assert bridge.accepted_count == 1


def test_clock_jump_backwards_forgets_input_and_ramps_down():
    bridge = HapticBridge(plain(rate_limit_force=10.0))
    bridge.step(100.0)
    out, t = run_constant(bridge, [1.0, 0, 0], [0, 0, 0], 100.0, 0.2)
    assert out.force[0] == pytest.approx(1.0)
    out = bridge.step(1.0)                                  # the clock restarted
    assert bridge.clock_jumps == 1
    assert out.force[0] == pytest.approx(1.0)              # held for that tick
    out = bridge.step(1.0 + TICK)
    assert out.state is BridgeState.NO_INPUT
    assert out.force[0] == pytest.approx(1.0 - 10.0 * TICK)


# --------------------------------------------------------------------------
# Uncertainty gate on the force std (wrench_stddev), off by default
# --------------------------------------------------------------------------

def test_force_std_gate_is_off_by_default():
    bridge = HapticBridge(plain())
    assert bridge.config.force_std_threshold == 0.0
    bridge.step(0.0)
    bridge.update_stddev(0.001, [50.0, 50.0, 50.0])  # huge, ignored without a threshold
    bridge.update_input(0.001, [1.0, 0, 0], [0, 0, 0], now=0.001)
    out = bridge.step(0.001)
    assert out.state is BridgeState.ACTIVE and out.force[0] == pytest.approx(1.0)


def test_uncertain_force_ramps_down_like_a_stale_one():
    bridge = HapticBridge(plain(force_std_threshold=0.1, rate_limit_force=10.0))
    bridge.step(0.0)
    t = 0.0
    for _ in range(150):  # ramps in at 10 N/s
        t += TICK
        bridge.update_input(t, [1.0, 0, 0], [0, 0, 0.01], now=t)
        bridge.update_stddev(t, [0.03, 0.04, 0.0])  # |s| = 0.05 N
        out = bridge.step(t)
    assert out.state is BridgeState.ACTIVE and out.force[0] == pytest.approx(1.0)
    assert bridge.force_std == pytest.approx(0.05)
    t += TICK
    bridge.update_input(t, [1.0, 0, 0], [0, 0, 0.01], now=t)
    bridge.update_stddev(t, [0.06, 0.08, 0.0])  # |s| = 0.1 N: at the threshold, still active
    assert bridge.step(t).state is BridgeState.ACTIVE
    t += TICK
    bridge.update_input(t, [1.0, 0, 0], [0, 0, 0.01], now=t)
    bridge.update_stddev(t, [0.09, 0.0, 0.0001])
    bridge.update_stddev(t + 1e-4, [0.0, 0.2, 0.0])  # the newest std counts
    out = bridge.step(t)
    assert out.state is BridgeState.FORCE_UNCERTAIN and out.state.is_safe_state
    assert out.force[0] == pytest.approx(1.0 - 10.0 * TICK)  # ramped at the rate limit, not cut
    for _ in range(200):
        t += TICK
        out = bridge.step(t)
    assert np.all(out.force == 0.0) and np.all(out.torque == 0.0)


def test_missing_stale_or_invalid_std_is_a_safe_state_when_gated():
    bridge = HapticBridge(plain(force_std_threshold=0.1))
    bridge.step(0.0)
    bridge.update_input(0.001, [1.0, 0, 0], [0, 0, 0], now=0.001)
    assert bridge.step(0.001).state is BridgeState.STDDEV_MISSING  # none yet
    assert bridge.update_stddev(0.001, [0.01, 0.01, 0.01]).accepted
    assert bridge.step(0.002).state is BridgeState.ACTIVE
    for bad in ([math.nan, 0, 0], [-0.01, 0, 0], [0.01, 0.01], [math.inf, 0, 0]):
        verdict = bridge.update_stddev(0.003, bad)
        assert not verdict.accepted and verdict.reason == 'stddev_invalid'
        assert bridge.step(0.003).state is BridgeState.STDDEV_MISSING
    assert bridge.rejection_counts['stddev_invalid'] == 4
    bridge.update_stddev(0.004, [0.01, 0.0, 0.0])
    bridge.update_input(0.2, [1.0, 0, 0], [0, 0, 0], now=0.2)
    assert bridge.step(0.2).state is BridgeState.STDDEV_MISSING  # std older than input_timeout


def test_fade_attenuates_force_and_torque_linearly_below_the_threshold():
    bridge = HapticBridge(plain(force_std_threshold=0.2, force_std_fade=0.1))
    bridge.step(0.0)
    t = 0.0
    for s, factor in ((0.05, 1.0), (0.1, 1.0), (0.125, 0.75), (0.15, 0.5), (0.19, 0.1), (0.2, 0.0)):
        t += TICK
        bridge.update_input(t, [1.0, 0, 0], [0, 0.02, 0], now=t)
        bridge.update_stddev(t, [s, 0.0, 0.0])
        assert bridge.uncertainty_factor() == pytest.approx(factor)
        out = bridge.step(t)
        assert out.state is BridgeState.ACTIVE
        assert out.force[0] == pytest.approx(factor) and out.torque[1] == pytest.approx(0.02 * factor)


@pytest.mark.parametrize('values, words', [
    (dict(force_std_threshold=-1.0), ['force_std_threshold']),
    (dict(force_std_threshold=math.nan), ['force_std_threshold']),
    (dict(force_std_threshold=0.1, force_std_fade=0.2), ['force_std_fade', 'force_std_threshold']),
])
def test_bad_std_gate_settings_name_the_parameter(values, words):
    with pytest.raises(ValueError) as info:
        BridgeConfig(**values)
    for w in words:
        assert w in str(info.value)
