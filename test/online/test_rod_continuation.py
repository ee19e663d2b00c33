"""The rod correction continued in the state (issue 25): rules on synthetic fields, then on the rod itself."""
from __future__ import annotations

import math

import numpy as np

from contwrench_ros.core.robot import load_preset
from contwrench_ros.estimation.covariance import estimate_with_covariance
from contwrench_ros.models.cosserat import MODEL
from contwrench_ros.online.rod_continuation import NOISE_FORCE, StateContinuation, anchor_state, state_of

M = 15  # [tau (9), psi (6)]
RNG = np.random.default_rng(25)
B_ROD = RNG.normal(size=(6, M))
B_CC = RNG.normal(size=(6, M))


def _affine(x):
    """W_rod, W_cc affine in x, and G = dW_rod/dx."""
    return 0.1 + B_ROD @ x, -0.2 + B_CC @ x, B_ROD


def test_an_affine_rod_answer_is_continued_exactly_in_the_state():
    c = StateContinuation(trust_force=1e-3)
    x0, x1 = RNG.normal(size=M), RNG.normal(size=M)
    for k, x in enumerate((x0, x1)):
        assert c.add(k, x, *_affine(x)) == ""
    assert c.radius == math.inf  # no curvature seen: an affine field is trusted everywhere
    for _ in range(5):
        x = x1 + RNG.normal(size=M)
        W_rod, W_cc, _ = _affine(x)
        dW, how = c.correct(2, x, W_cc)
        assert how == "state"
        # rounding of B x for |x| ~ 4, |B| ~ 4: a few hundred eps times the sizes that cancel
        assert np.abs(W_cc + dW - W_rod).max() <= 1e3 * np.finfo(float).eps * (1 + np.abs(W_rod).max())


def _quadratic(x, kappa):
    """W_rod with a second-order term kappa |s x|^2 along fx (s: B's force column norms); CC affine."""
    W_rod, W_cc, G = _affine(x)
    s = np.linalg.norm(B_ROD[:3], axis=0)
    W_rod = W_rod + np.array([kappa * float(np.sum((s * x) ** 2)), 0, 0, 0, 0, 0])
    G = G.copy()
    G[0] += 2 * kappa * s * s * x
    return W_rod, W_cc, G


def test_the_trusted_radius_follows_the_measured_curvature_and_bounds_the_error():
    kappa, trust = 0.05, 2e-3
    c = StateContinuation(trust_force=trust)
    assert c.radius == 0.0  # nothing measured yet
    x0 = np.zeros(M)
    c.add(0, x0, *_quadratic(x0, kappa))
    W_rod, W_cc, _ = _quadratic(x0 + 0.01, kappa)
    dW, how = c.correct(1, x0 + 0.01, W_cc)
    assert how == "extrapolated"  # one anchor: W_rod(x0) only
    assert np.abs(W_cc + dW - c.anchor.wrench).max() <= 1e-12 * (1 + np.abs(W_cc).max())
    x1 = 0.2 * RNG.normal(size=M)
    d = c.anchor.distance(x1)
    assert c.add(1, x1, *_quadratic(x1, kappa)) == ""
    # the prediction from x0 misses x1 by exactly kappa d^2 here (G(x0) has no second-order part)
    expected = math.sqrt(trust / (kappa - NOISE_FORCE / d ** 2))
    assert abs(c.radius - expected) <= 1e-9 * expected
    r, s = c.radius, c.anchor.scale
    direction = RNG.normal(size=M)
    direction /= np.linalg.norm(s * direction)
    inside, outside = x1 + 0.9 * r * direction, x1 + 3.0 * r * direction
    W_rod, W_cc, _ = _quadratic(inside, kappa)
    dW, how = c.correct(2, inside, W_cc)
    assert how == "state"
    assert abs(c.reach - 0.9) <= 1e-9  # how far into the radius (the offer rule reads it)
    # the error is kappa |s dx|^2 with s of G(x0) against |dx| in G(x1)'s scale: 0.81 trust, some slack
    assert np.linalg.norm((W_cc + dW - W_rod)[:3]) <= trust
    W_rod, W_cc, _ = _quadratic(outside, kappa)
    dW, how = c.correct(2, outside, W_cc)
    assert how == "extrapolated" and abs(c.reach - 3.0) <= 1e-9
    # beyond r the first-order step stops at r
    at_r = c.anchor.wrench + c.anchor.G @ (r * direction)
    assert np.abs(W_cc + dW - at_r).max() <= 1e-9 * (1 + np.abs(at_r).max())


def test_a_rod_answer_at_high_chi_or_far_off_is_flagged_and_a_confirmed_jump_is_taken():
    c = StateContinuation(jump_force=0.5, max_chi=100.0)
    x0 = np.zeros(M)
    assert c.add(0, x0, *_affine(x0), chi=5.0) == ""
    x1 = 0.01 * np.ones(M)
    assert c.add(1, x1, *_affine(x1), chi=150.0) == "chi"
    assert c.anchor.stamp == 0
    off = np.array([2.0, 0, 0, 0, 0, 0])
    W_rod, W_cc, G = _affine(x1)
    assert c.add(2, x1, W_rod + off, W_cc, G) == "jump"
    assert c.anchor.stamp == 0 and c.candidate.stamp == 2
    # the next answer agrees with the candidate (the same offset): the stream moves there
    x2 = 0.02 * np.ones(M)
    W_rod, W_cc, G = _affine(x2)
    assert c.add(3, x2, W_rod + off, W_cc, G) == ""
    assert c.anchor.stamp == 3 and c.candidate is None
    dW, _ = c.correct(4, x2, W_cc)
    assert np.abs(W_cc + dW - (W_rod + off)).max() <= 1e-12 * (1 + np.abs(W_rod).max())


def test_without_a_sensitivity_the_time_continuation_serves_and_stale_samples_are_not_corrected():
    c = StateContinuation(timeout_ns=100, max_gap_ns=50)
    c.add(0, None, np.ones(6), np.zeros(6))
    c.add(10, None, 2 * np.ones(6), np.zeros(6))
    dW, how = c.correct(15, np.zeros(M), np.zeros(6))
    assert how == "time" and np.abs(dW - 2.5).max() <= 1e-15
    dW, how = c.correct(40, None)  # continued for at most one anchor interval
    assert how == "time" and np.abs(dW - 3.0).max() <= 1e-15
    assert c.correct(200, None) == (None, "stale")
    c.add(100, None, np.ones(6), np.zeros(6))  # 90 ns after the last: a gap, no rate
    assert c.previous is None
    assert StateContinuation().correct(0, None) == (None, "none")


def test_on_the_rod_the_continued_answer_matches_full_estimates_and_beats_the_cc_difference_form():
    """A consistency check on the model itself: rod-made data (64 steps), rod estimates (16 steps)."""
    robot = load_preset()
    t = np.linspace(0.0, 1.0, 41)
    tau = 3.0 * np.array([-1.0, 0.5, 0.5, -0.8, 0.3, 0.5, -0.5, 0.2, 0.3]) * (1 + 0.02 * t[:, None])
    wrench = np.array([0.3, -0.2, 0.4, 0.002, -0.003, 0.001]) * (1 + 0.1 * np.sin(3 * t[:, None]))
    sol = MODEL.forward(robot, tau, wrench, steps=64, stream=True)
    assert sol.converged.all()
    psi = sol.psi
    full = MODEL.estimate(robot, psi, tau, steps=16)
    assert full.valid.all()
    cc, cov = estimate_with_covariance(robot.replace(model="constant_curvature"), psi, tau, 1.0, 1.0)
    W_cc = cc.wrench
    G_cc = np.concatenate([cov.joint_force_map, cov.configuration_map], axis=2)
    c = StateContinuation(trust_force=2e-3)
    errors, cc_form = [], []
    for k in range(len(t)):
        x = state_of(psi[k], tau[k])
        a = k - k % 10  # an anchor every tenth sample, as the worker at 100 Hz beside a 1 kHz stream
        if k == a:
            x_a, G_a = anchor_state(psi[k], tau[k], full.wrench_sensitivity[k])
            assert c.add(k, x_a, full.wrench[k], W_cc[k], G_a, full.chi[k]) == ""
            continue
        dW, how = c.correct(k, x, W_cc[k])
        error = np.linalg.norm((W_cc[k] + dW - full.wrench[k])[:3])
        if k > 10:  # from the second anchor on a curvature is known (before: W_rod(x0) held, r = 0)
            errors.append(error)
        if how == "state":
            assert error <= c.trust_force
        if cov.valid[a]:  # the form W_cc(x) + dW(x0) + (G - G_cc)(x - x0): CC's remainder stays in
            dx = np.concatenate([tau[k] - tau[a], psi[k] - psi[a]])  # G and G_cc in [tau, psi] columns
            other = W_cc[k] + full.wrench[a] - W_cc[a] + (full.wrench_sensitivity[a] - G_cc[a]) @ dx
            cc_form.append(np.linalg.norm((other - full.wrench[k])[:3]))
    assert max(errors) <= 5e-3  # N: beyond the radius the step is cut, never more than the rod's own change
    assert np.median(errors) <= 1e-2 * np.median(cc_form)


def test_a_bending_direction_that_wraps_by_two_pi_is_a_small_step():
    tau = np.zeros(9)
    psi0 = np.array([1.2, np.pi - 0.01, 1.0, 0.5, 1.4, -2.0])  # delta_1 just below pi
    psi1 = psi0.copy()
    psi1[1] = -np.pi + 0.01  # 0.02 rad further on, written 2 pi lower
    step = state_of(psi1, tau) - state_of(psi0, tau)
    phi = np.pi / 2 - psi0[0]
    # the tilt of segment 1 turns by 0.02 rad at radius phi: a chord of 2 phi sin(0.01)
    assert abs(np.linalg.norm(step[9:11]) - 2 * phi * math.sin(0.01)) <= 1e-14
    assert not np.delete(step, [9, 10]).any()


def _tilt_jacobian(psi):
    """dw/dpsi (2n, 2n) of w_t = phi_t [cos delta_t, -sin delta_t] (a second writing, for the test)."""
    J = np.zeros((psi.size, psi.size))
    for t in range(0, psi.size, 2):
        phi, d = np.pi / 2 - psi[t], psi[t + 1]
        J[t:t + 2, t:t + 2] = [[-math.cos(d), -phi * math.sin(d)], [math.sin(d), -phi * math.cos(d)]]
    return J


def test_the_sensitivity_in_tilt_columns_is_the_same_field_and_stays_finite_where_a_segment_is_straight():
    # a field affine in [tau, w]: its psi sensitivity is A_w J(psi); anchor_state must give A_w back,
    # also where a segment is within 1e-7 rad of straight (J's delta column ~ phi there)
    A = RNG.normal(size=(6, M))
    for phi_2 in (0.4, 1e-7, -0.3):
        psi = np.array([1.1, 0.7, np.pi / 2 - phi_2, 2.9, 1.3, -1.2])
        G_psi = A.copy()
        G_psi[:, 9:] = A[:, 9:] @ _tilt_jacobian(psi)
        x, G_x = anchor_state(psi, np.ones(9), G_psi)
        assert np.array_equal(x[:9], np.ones(9))
        # rounding: J's entries are O(1), 1/phi amplifies the delta column's rounding, which is O(eps phi)
        assert np.abs(G_x - A).max() <= 64 * np.finfo(float).eps * np.abs(A).max() * 4
    assert anchor_state(psi, np.ones(9), None)[1] is None


def test_the_second_order_term_along_the_last_motion_is_exact_for_a_quadratic_field():
    kappa = 0.05
    c = StateContinuation(trust_force=1e3)  # trust everything: the term itself is tested
    u = 0.1 * RNG.normal(size=M)
    c.add(0, np.zeros(M), *_quadratic(np.zeros(M), kappa))
    c.add(1, u, *_quadratic(u, kappa))
    x = u + 0.7 * u  # on along the same line
    W_rod, W_cc, _ = _quadratic(x, kappa)
    dW, how = c.correct(2, x, W_cc)
    assert how == "state"
    first = c.anchor.wrench + c.anchor.G @ (x - u)
    assert np.linalg.norm((first - W_rod)[:3]) > 1e-4  # the first-order answer misses by kappa |s 0.7 u|^2
    # H u = G(u) - G(0) exactly for a quadratic: only rounding remains
    assert np.abs(W_cc + dW - W_rod).max() <= 1e-12 * (1 + np.abs(W_rod).max())
    off = StateContinuation(trust_force=1e3, second_order=False)
    off.add(0, np.zeros(M), *_quadratic(np.zeros(M), kappa))
    off.add(1, u, *_quadratic(u, kappa))
    assert np.abs(W_cc + off.correct(2, x, W_cc)[0] - first).max() <= 1e-12 * (1 + np.abs(first).max())
