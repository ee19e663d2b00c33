"""Capstan friction and kink loads of the rod (models/cosserat, issue 28).

The data here are the rod's own (consistency checks of the implementation)
or closed forms: whole-robot equilibrium (rod plus backbones: the base
reaction equals the tip wrench), the sign of friction from one backbone's
free body, the fast path against the general path, and the plumbing of the
per-row sliding directions through streams, chunks and helper shares.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import contwrench_ros.models.cosserat as cosserat
from contwrench_ros.core.robot import load_preset
from contwrench_ros.models.cosserat import MODEL, ode
from contwrench_ros.models.cosserat.rows import sliding_rows
from contwrench_ros.models.cosserat.section import rod_sections
from contwrench_ros.models.cosserat.shooting import jacobian_pass, straight_guess

PRESET = load_preset()
MU = 0.1
ROBOT = dataclasses.replace(PRESET, friction_coefficient=MU)
TAU = 8.0 * np.array([-1.0, 0.5, 0.5, 0.3, -0.6, 0.3, -0.2, -0.2, 0.4])
W = np.array([0.3, -0.2, 0.5, 0.002, -0.001, 0.003])
SLIDING = np.array([1, -1, 1, 1, 1, -1, -1, 1, -1.0])
STEPS = 16


def rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


def base_imbalance(robot, sol, W):
    """Whole-robot equilibrium: (rod + backbones at s = 0) minus the tip wrench moved to the base (f, m).

    The base reaction is the rod's internal wrench n(0), m(0) plus every backbone's force N t(0) at its
    offset, N = -tau the load cell's tension; with no distributed load it must equal the tip wrench W
    (moment about the base).  The disks' friction and kink loads are internal: they cancel.
    """
    sec = rod_sections(robot)
    EI, GJ, EA, GA = sec.stiffness[0]
    b = sol.base_wrench
    e, u = b[:3] / np.array([GA, GA, EA]), b[3:] / np.array([EI, EI, GJ])
    q = e + (0.0, 0.0, 1.0) + np.cross(u, sec.offsets)
    Nt = (-sol.tau)[:, None] * q / np.linalg.norm(q, axis=1)[:, None]
    f = b[:3] + Nt.sum(axis=0)
    m = b[3:] + np.cross(sec.offsets, Nt).sum(axis=0)
    return f - W[:3], m - (W[3:] + np.cross(sol.tip_position, W[:3]))


def test_the_whole_robot_is_in_equilibrium_with_friction_at_the_integrators_order():
    errors = []
    for steps in (16, 32, 64):
        sol = MODEL.forward(ROBOT, TAU, W, sliding=SLIDING, steps=steps)
        assert sol.converged
        f, m = base_imbalance(ROBOT, sol, W)
        errors.append(max(np.abs(f).max(), np.abs(m).max() / 0.1))  # moments over ~the robot length
    # RK4: 2^4 = 16 per halving; at 64 steps a few nN against tensions of 8 N
    assert all(10.0 < errors[i] / errors[i + 1] < 25.0 for i in range(2)), errors
    assert errors[-1] < 1e-7


def test_the_first_revisions_junction_rule_breaks_whole_robot_equilibrium(monkeypatch):
    """Leaving the kink of the continuing backbones out loses tens of mN between the tip and the base."""
    monkeypatch.setattr(ode, "KINK_LOADS", False)
    sol = MODEL.forward(PRESET, TAU, W, steps=STEPS)
    f, _ = base_imbalance(PRESET, sol, W)
    assert np.abs(f).max() > 1e-2


def test_friction_short_circuits_with_mu_zero_or_no_sliding():
    """mu = 0, sliding None or all 0: the very pass without friction (the same code path)."""
    ref = MODEL.forward(PRESET, TAU, W, steps=STEPS)
    same = [MODEL.forward(PRESET, TAU, W, steps=STEPS, sliding=SLIDING),
            MODEL.forward(ROBOT, TAU, W, steps=STEPS, sliding=np.zeros(9)),
            MODEL.forward(ROBOT, TAU, W, steps=STEPS)]
    for sol in same:
        for key in ("psi", "q", "base_wrench", "tip_position"):
            assert np.array_equal(getattr(sol, key), getattr(ref, key)), key
    assert sliding_rows(SLIDING, 9, (), 0.0) is None and sliding_rows(np.zeros(9), 9, (), MU) is None
    moved = MODEL.forward(ROBOT, TAU, W, steps=STEPS, sliding=SLIDING)
    assert np.abs(moved.psi - ref.psi).max() > 1e-3  # and friction does change the pose


def test_the_sign_of_friction_follows_one_backbones_free_body():
    """A pulled backbone sliding toward the base (+1) is held back by the disks: it carries less
    force distally and bends its segment less; sliding away (-1) it carries more."""
    tau = np.zeros(9)
    tau[6] = -6.0  # pull backbone 1 of segment 3 only: its tension bends all three segments
    tau[:6] = -0.5  # a small preload on the others, no sliding for them
    bend = {}
    for s in (-1.0, 0.0, 1.0):
        sl = np.zeros(9)
        sl[6] = s
        sol = MODEL.forward(ROBOT, tau, np.zeros(6), sliding=sl, steps=STEPS)
        assert sol.converged
        bend[s] = np.pi / 2 - sol.psi[4]  # segment 3's bending angle (theta = pi/2 - phi)
    assert bend[1.0] < bend[0.0] < bend[-1.0]
    # capstan: segment 3's tension is N exp(-s mu Theta_3), Theta_3 the angle segments 1-2 wrap; its
    # moment on segment 3 scales with it, so the bend changes by about mu Theta_3 (first order)
    Theta = (np.pi / 2 - MODEL.forward(ROBOT, tau, np.zeros(6), steps=STEPS).psi[[0, 2]]).sum()
    ratio = bend[1.0] / bend[0.0]
    assert 0.7 * MU * Theta < 1.0 - ratio < 1.3 * MU * Theta  # first order, and the preloads' share


def test_the_capstan_factor_of_a_pushed_backbone():
    sec = rod_sections(ROBOT)
    T = np.array([[2.0, -2.0, 2.0, -2.0, 0.0, 2.0, 2.0, 2.0, 2.0]])
    s = np.array([[1.0, 1.0, -1.0, -1.0, 1.0, 0.0, 1.0, 1.0, 1.0]])
    f = ode.friction_factors(sec, s, T, np.array([0.5]))[0]
    # pulled in: less distally; pushed while sliding in: more; reversed sliding: the opposite; N = 0 or s = 0: 1
    assert f[0] < 1.0 < f[1] and f[2] > 1.0 > f[3] and f[4] == 1.0 and f[5] == 1.0
    assert f[0] == pytest.approx(np.exp(-MU * 0.5), rel=1e-15)


def test_the_kink_junction_conserves_the_total_wrench_across_a_disk():
    """Two Newton steps from the first-revision state meet F_dist(e+, u+) = F_prox(e-, u-) to rounding."""
    sec = rod_sections(ROBOT)
    c1, c2 = ode._segment_constants(sec, 0), ode._segment_constants(sec, 1)
    rng = np.random.default_rng(3)
    e = 1e-4 * rng.normal(size=(4, 3))
    u = np.array([8.0, -5.0, 1.5]) * rng.uniform(0.5, 1.5, (4, 3))
    N1 = -TAU * rng.uniform(0.5, 1.5, (4, 9))
    N2 = N1.copy()
    N2[:, :3] = 0.0
    N2 *= 0.97  # a friction jump at the disk
    T1, T2 = N1 @ sec.members[0], N2 @ sec.members[1]
    n_b, m_b = ode._disk_side_wrench(e, u, c1.kse, c1.kbt, N1 - N2, sec.offsets)
    x0 = np.concatenate([n_b / c2.kse, m_b / c2.kbt], axis=1)
    x = ode.kink_junction(e, u, T1, T2, c1, c2, x0, ode.KINK_NEWTON_STEPS)
    target, _ = ode._section_wrench(e, u, T1, c1)
    got, _ = ode._section_wrench(x[:, :3], x[:, 3:], T2, c2)
    scale = np.abs(target).max()  # the largest force that cancels (tensions ~ 10 N)
    assert np.abs(got - target).max() < 1e-12 * scale
    before, _ = ode._section_wrench(x0[:, :3], x0[:, 3:], T2, c2)
    assert np.abs(before - target).max() > 1e-6  # the kink load the first revision left out


def test_the_fast_path_equals_the_general_path_with_friction(monkeypatch):
    pytest.importorskip("numba")
    sec = rod_sections(ROBOT)
    rng = np.random.default_rng(5)
    tau = 0.25 * TAU * rng.uniform(0.5, 1.5, (4, 9))  # 1-3 N: a perturbed straight guess stays in range
    sl = rng.integers(-1, 2, (4, 9)).astype(float)
    base = straight_guess(sec, tau, np.tile(W, (4, 1))) * (1 + 0.02 * rng.normal(size=(4, 6)))
    assert ode.jit_enabled()
    fast = ode.shoot(sec, tau, base, STEPS, sliding=sl)
    jf = jacobian_pass(sec, tau, base, STEPS, extra_tau=True, sliding=sl)
    sol_f = MODEL.forward(ROBOT, tau, W, steps=STEPS, sliding=sl)
    monkeypatch.setenv(ode.NO_JIT_ENV, "1")
    slow = ode.shoot(sec, tau, base, STEPS, sliding=sl)
    js = jacobian_pass(sec, tau, base, STEPS, extra_tau=True, sliding=sl)
    sol_s = MODEL.forward(ROBOT, tau, W, steps=STEPS, sliding=sl)
    assert fast.ok.all() and slow.ok.all()
    # the same arithmetic in another order: rounding of ~1e-16 over 3 x 16 RK4 steps
    for a, b in zip(fast[:4], slow[:4]):
        assert rel(a, b) < 1e-12
    assert rel(jf.wrench, js.wrench) < 1e-12
    assert sol_f.converged.all() and sol_s.converged.all()
    assert rel(sol_f.psi, sol_s.psi) < 1e-10  # both solved to the shooting tolerance (1e-10)


def test_the_estimate_with_sliding_inverts_the_forward_with_sliding():
    """Consistency check (the rod's own data): W back to the solver's tolerance; without the sliding
    directions the estimate misses by the friction's share (tens of mN here)."""
    sol = MODEL.forward(ROBOT, TAU, W, sliding=SLIDING, steps=STEPS)
    est = MODEL.estimate(ROBOT, sol.psi, TAU, sliding=SLIDING, steps=STEPS)
    assert est.valid and np.abs(est.wrench - W).max() < 1e-8
    blind = MODEL.estimate(ROBOT, sol.psi, TAU, steps=STEPS)
    assert np.abs(blind.wrench[:3] - W[:3]).max() > 5e-3
    # from the joint values: the same
    est_q = MODEL.estimate(ROBOT, None, TAU, joint_values=sol.q, sliding=SLIDING, steps=STEPS)
    assert est_q.valid and np.abs(est_q.wrench[:3] - W[:3]).max() < 1e-6


def test_sliding_travels_per_row_through_streams_chunks_and_helper_shares(monkeypatch):
    rng = np.random.default_rng(7)
    rows = 40
    t = np.arange(rows)[:, None] * 1e-2
    tau = TAU + 0.5 * np.sin(2 * np.pi * t + np.arange(9))
    sl = rng.integers(-1, 2, (rows, 9)).astype(float)
    sol = MODEL.forward(ROBOT, tau, W, sliding=sl, steps=STEPS, stream=True)
    assert sol.converged.all() and sol.sliding.shape == (rows, 9)
    for i in (0, 17, 39):  # a row of the stream = that row solved alone
        one = MODEL.forward(ROBOT, tau[i], W, sliding=sl[i], steps=STEPS)
        assert rel(sol.psi[i], one.psi) < 1e-8
    est = MODEL.estimate(ROBOT, sol.psi, tau, sliding=sl, steps=STEPS)
    assert est.valid.all() and np.abs(est.wrench - W).max() < 1e-7
    # a batch large enough for the helper processes: the sliding rows are an input of each share
    monkeypatch.setattr(cosserat, "PARALLEL_ROWS", 16)
    shared = MODEL.estimate(ROBOT, sol.psi, tau, sliding=sl, steps=STEPS)
    assert shared.rod_sensitivity is None  # the helper path ran (it sends no sensitivities back)
    assert shared.valid.all() and np.abs(shared.wrench - W).max() < 1e-7


def test_the_shape_of_a_solution_follows_its_sliding():
    sol = MODEL.forward(ROBOT, TAU, W, sliding=SLIDING, steps=STEPS)
    shp = MODEL.shape(ROBOT, sol, 4, steps=STEPS)
    assert np.abs(shp.positions[-1] - sol.tip_position).max() < 1e-12
    free = MODEL.shape(ROBOT, sol, 4, steps=STEPS, sliding=np.zeros(9))
    assert np.abs(free.positions[-1] - sol.tip_position).max() > 1e-5


def test_friction_keeps_the_shooting_converging_and_says_why_it_fails():
    rng = np.random.default_rng(11)
    tau = TAU * rng.uniform(0.2, 1.5, (24, 9)) * rng.choice([-1.0, 1.0], (24, 9))
    Ws = W * rng.uniform(-2, 2, (24, 6))
    sl = rng.integers(-1, 2, (24, 9)).astype(float)
    robot = dataclasses.replace(PRESET, friction_coefficient=0.3)
    sol = MODEL.forward(robot, tau, Ws, sliding=sl, steps=STEPS)
    assert np.isfinite(sol.psi).all() and np.isfinite(sol.residual).all()
    assert sol.converged.mean() > 0.9
    assert (sol.residual[sol.converged] < 1e-10).all()
    assert all(r for r in sol.reason[~sol.converged])
    huge = MODEL.forward(robot, 1e4 * TAU, W, sliding=SLIDING, steps=STEPS)
    assert not huge.converged and huge.reason and np.isfinite(huge.psi).all()


@pytest.mark.parametrize("bad, what", [(np.full(9, 2.0), "-1, 0 or \\+1"), (np.ones(5), "broadcastable"),
                                       (np.full(9, np.nan), "-1, 0 or \\+1")])
def test_bad_sliding_is_refused_with_its_name(bad, what):
    with pytest.raises(ValueError, match="sliding: .*" + what):
        MODEL.forward(ROBOT, TAU, W, sliding=bad)
    with pytest.raises(ValueError, match="sliding"):
        MODEL.estimate(ROBOT, np.full(6, 1.2), TAU, sliding=bad)
