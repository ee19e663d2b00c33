"""The backbones' sliding directions from the history of q and tau (issue 28): the rule's two channels by
hand, the rule on a synthetic recording with load steps under a held encoder, the series, the tracker."""
from __future__ import annotations

import numpy as np
import pytest

from contwrench_ros.core.robot import load_preset
from contwrench_ros.estimation.sliding import (DEFAULT_CREEP, DEFAULT_PATH_THRESHOLD, DEFAULT_SLIDING_THRESHOLD,
                                               SlidingState, SlidingTracker, held_encoder_series, line_stretch,
                                               path_sliding, sliding_series, unknown_rows)

T = 1e-6  # path hysteresis of the hand-made cases [m]


def _feed(Q, threshold=0.0, path_threshold=T, creep=0.0, stretch=None):
    tracker = SlidingTracker(np.shape(Q)[1], threshold, path_threshold, creep)
    rows = [None] * len(Q) if stretch is None else stretch
    return np.array([tracker.update(q, s) for q, s in zip(Q, rows)]), tracker


def test_the_path_rule_on_one_backbone_by_hand():
    # no dead band, no stretch: the path is q.  Still, jitter below T, a rise beyond T, held while still, a fall
    # that starts at the peak, jitter
    q = np.array([0.0, 0.4, -0.4, 0.9, 1.5, 3.0, 3.0, 2.5, 2.1, 1.9, 1.95, 1.5, 2.4, 2.6]) * T
    expected = [0, 0, 0, 0, -1, -1, -1, -1, -1, 1, 1, 1, 1, -1]
    # 1.5 T - 0 > T: rising (-1, away from the base); the peak 3 T: the fall turns at q < 2 T (1.9 T: +1,
    # toward the base); 1.95 / 1.5 / 2.4 T stay within T of the trough 1.5 T; 2.6 T > 1.5 T + T turns it
    signs, _ = _feed(q[:, None])
    assert signs[:, 0].tolist() == expected
    series, _ = sliding_series(q[:, None], 0.0, path_threshold=T, creep=0.0)
    assert series[:, 0].tolist() == expected


def test_the_dead_band_by_hand():
    D = 2e-5
    q = np.array([0.0, 0.5, -0.5, 1.5, 3.0, 2.5, 1.0, 0.9, -0.2, np.nan, -1.5]) * D
    # h follows q one band behind it; a reversal moves it only past 2 D (1.0 D against h = 2 D: held;
    # 0.9 D: pulled down to 1.9 D); NaN holds it (reported NaN)
    expected = np.array([0.0, 0.0, 0.0, 0.5, 2.0, 2.0, 2.0, 1.9, 0.8, np.nan, -0.5]) * D
    held = held_encoder_series(q[:, None], D)[:, 0]
    np.testing.assert_allclose(held, expected, rtol=0, atol=1e-12 * D, equal_nan=True)


def test_the_creep_allowance_by_hand():
    D, c, t = 2e-5, 1e-5, 4e-6
    um = 1e-6
    # the encoder rises in clear pushes (h: 0, 20, 60 um), the load comes on (the stretch +5 um: the path
    # retreats to 55 um, a turn), then the still encoder's noise pushes h by 3, 4 and 6 um: 10 um of that is
    # creep, not counted (the path 55, 55, 58 um: within t of its trough), then a clear fall
    q = np.array([0.0, 40.0, 80.0, 80.0, 83.0, 87.0, 93.0, 93.0, 20.0])[:, None] * um
    stretch = np.array([0.0, 0.0, 0.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0])[:, None] * um
    signs, tracker = _feed(q, D, t, c, stretch)
    assert signs[:, 0].tolist() == [0, -1, -1, 1, 1, 1, 1, 1, 1]
    state = tracker.state
    assert abs(state.ignored[0] - 10 * um) < 1e-12 and abs(state.small_start[0] - 13 * um) < 1e-12
    both, _ = sliding_series(q, D, path_threshold=t, creep=c, stretch=stretch)
    assert (both == signs).all()
    # every push counted (no allowance): the creep (58, 62, 68 um) turns it back, the retreat is lost
    creeping, _ = _feed(q, D, t, 0.0, stretch)
    assert creeping[:, 0].tolist() == [0, -1, -1, 1, 1, -1, -1, -1, 1]


def test_signs_follow_the_contract():
    # +1 = toward the base (path decreasing), -1 = away from it (path increasing), per backbone
    Q = np.array([[0.0, 0.0, 0.0], [-5 * T, 5 * T, 0.5 * T]])
    signs, _ = _feed(Q)
    assert signs[-1].tolist() == [1, -1, 0]
    assert unknown_rows(signs).tolist() == [True, True]
    assert unknown_rows(signs[:, :2]).tolist() == [True, False]
    # the stretch counts against the path: q still, the line stretching by 5 T (c tau up) shortens the path
    signs, _ = _feed(np.zeros((2, 1)), stretch=np.array([[0.0], [5 * T]]))
    assert signs[-1].tolist() == [1]


def _load_steps(rng, count, noise=5e-6):
    """A synthetic recording of ``count`` backbones: a rise of 1 mm in 10 samples (smooth step), 10 samples
    held (0.1 s at 100 Hz, as the issue-28 lab recordings), the encoder held still (``noise`` of encoder
    noise on every sample), a load step at the first held
    sample that changes each line's stretch c tau by ``step`` (the path by -step), and 0.1 um of stretch
    noise.  Returns q, the stretch, step (count,) and the first held sample."""
    s = np.arange(1, 11) / 10
    move = np.concatenate([[0.0], 1e-3 * (3 * s ** 2 - 2 * s ** 3)])
    true_q = np.concatenate([move, np.full(10, move[-1])])
    step = rng.choice([25e-6, 15e-6, -15e-6, 3e-6], count)   # +: the path retreats (a turn), -: it goes on
    stretch = np.where(np.arange(true_q.size)[:, None] >= move.size, step[None, :], 0.0)
    q = true_q[:, None] + rng.normal(0.0, noise, (true_q.size, count))
    return q, stretch + rng.normal(0.0, 1e-7, stretch.shape), step, move.size


def test_a_load_step_under_a_held_encoder_turns_the_direction_the_encoder_rule_misses():
    rng = np.random.default_rng(3)
    q, stretch, step, hold = _load_steps(rng, 400)
    new = sliding_series(q, stretch=stretch)[0][hold:]
    assert (new[0] != 0).all()
    turns = step > DEFAULT_PATH_THRESHOLD      # the path retreats 15 or 25 um against the rise: +1
    fifteen = np.abs(step - 15e-6) < 1e-9
    right = np.where(turns, new == 1, new == -1)  # a 3 um retreat (the band) or a further rise: -1 held
    # the old rule: the compensated path q - c tau through one hysteresis of 20 um, no dead band
    old = sliding_series(q - stretch, 0.0, path_threshold=2e-5, creep=0.0)[0][hold:]
    old_right = np.where(turns, old == 1, old == -1)
    # seed 3 (seeds 4, 5: 0.95 / 0.94 against 0.86 / 0.84; 15 um: 0.86 / 0.85 against 0.54 / 0.56)
    assert right.mean() > 0.93 and right.mean() > old_right.mean() + 0.08
    assert right[:, fifteen].mean() > 0.8 and old_right[:, fifteen].mean() < 0.65   # it misses most 15 um turns
    # the dead band alone, without the creep allowance: the noise creep hides some turns
    creeping = sliding_series(q, stretch=stretch, creep=0.0)[0][hold:]
    assert np.where(turns, creeping == 1, creeping == -1).mean() < right.mean() - 0.03


def test_path_sliding_takes_the_stretch_off_with_the_description():
    robot = load_preset().replace(actuation_compliance=4e-5, friction_coefficient=0.08,
                                  load_cell_offsets=np.full(9, 0.5))
    rng = np.random.default_rng(5)
    q, stretch, step, hold = _load_steps(rng, robot.n_joints)
    tau = stretch / 4e-5 + 0.5          # raw joint forces: the cells' offset added
    np.testing.assert_allclose(line_stretch(robot, tau), stretch, rtol=0, atol=1e-12)
    assert (line_stretch(load_preset(), tau) == 0).all()
    S = path_sliding(robot, q, tau)
    assert S.dtype == float
    np.testing.assert_array_equal(S, sliding_series(q, stretch=line_stretch(robot, tau))[0])
    with pytest.raises(ValueError, match="same shape"):
        path_sliding(robot, q, tau[:, :3])


def _random_series(rng, N, m, scale=T):
    """Moves between poses, holds, encoder-like jitter, a few NaN samples: (N, m)."""
    steps = rng.normal(0, 1, (N, m)) * np.where(rng.random((N, 1)) < 0.5, 3 * scale, 0.2 * scale)
    Q = np.cumsum(steps, axis=0) + rng.normal(0, 0.3 * scale, (N, m))
    Q[rng.random((N, m)) < 0.01] = np.nan
    return Q


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_series_equals_the_tracker_sample_by_sample(seed):
    rng = np.random.default_rng(seed)
    Q = _random_series(rng, 3000, 9, 1e-5)       # steps of ~ the dead band, creep and clear pushes
    stretch = np.cumsum(rng.normal(0, 2e-6, Q.shape), axis=0)
    stretch[rng.random(Q.shape) < 0.01] = np.nan
    fed, tracker = _feed(Q, DEFAULT_SLIDING_THRESHOLD, DEFAULT_PATH_THRESHOLD, DEFAULT_CREEP, stretch)
    series, state = sliding_series(Q, stretch=stretch)
    assert (series == fed).all()  # integer signs from the same float operations in the same order
    got = tracker.state
    assert (state.sign == got.sign).all()
    for name in ("anchor", "held", "small_sum", "small_start", "ignored"):
        np.testing.assert_allclose(getattr(state, name), getattr(got, name), rtol=0, atol=1e-15)
    assert len({*fed[:, 0].tolist()}) == 3  # the case has turns both ways and an unknown start
    assert (np.abs(got.ignored) > 0).any()  # and creep that was not counted


def test_the_series_continues_a_state_across_pieces():
    rng = np.random.default_rng(7)
    Q = _random_series(rng, 2000, 6, 1e-5)
    stretch = np.cumsum(rng.normal(0, 2e-6, Q.shape), axis=0)
    whole, _ = sliding_series(Q, stretch=stretch)
    tracker = SlidingTracker(6)
    pieces = [tracker.series(Q[a:b], stretch[a:b]) for a, b in ((0, 1), (1, 700), (700, 701), (701, 2000))]
    assert (np.concatenate(pieces) == whole).all()


def test_nan_changes_nothing_and_a_nan_start_waits_for_a_number():
    Q = np.array([[np.nan], [np.nan], [0.0], [np.nan], [2 * T], [np.nan], [0.5 * T]])
    signs, _ = _feed(Q)
    assert signs[:, 0].tolist() == [0, 0, 0, 0, -1, -1, 1]
    assert (sliding_series(Q, 0.0, path_threshold=T, creep=0.0)[0] == signs).all()


def test_thresholds_zero_and_bad_thresholds():
    Q = np.array([[0.0], [1e-12], [1e-12], [0.0]])
    assert sliding_series(Q, 0.0, path_threshold=0.0, creep=0.0)[0][:, 0].tolist() == [0, -1, -1, 1]
    for bad in (-1e-6, np.nan, np.inf):
        for kwargs, name in (({"threshold": bad}, "sliding_threshold"),
                             ({"path_threshold": bad}, "sliding_path_threshold"), ({"creep": bad}, "sliding_creep")):
            with pytest.raises(ValueError, match=name):
                SlidingTracker(3, **kwargs)
            with pytest.raises(ValueError, match=name):
                sliding_series(Q, **kwargs)
    with pytest.raises(ValueError, match="series"):
        sliding_series(np.zeros(3))
    with pytest.raises(ValueError, match="stretch"):
        sliding_series(np.zeros((4, 3)), stretch=np.zeros((4, 2)))
    with pytest.raises(ValueError, match="stretch"):
        SlidingTracker(3).update(np.zeros(3), np.zeros(2))
    assert SlidingState.start(3).sign.tolist() == [0, 0, 0]
    assert DEFAULT_SLIDING_THRESHOLD > DEFAULT_PATH_THRESHOLD > 0 and DEFAULT_CREEP > 0
