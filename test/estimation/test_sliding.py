"""The backbones' sliding directions from the history of q (issue 28): the rule, the series, the tracker."""
from __future__ import annotations

import numpy as np
import pytest

from contwrench_ros.estimation.sliding import (DEFAULT_SLIDING_THRESHOLD, SlidingState, SlidingTracker,
                                           sliding_series, unknown_rows)

T = 1e-6  # threshold of the hand-made cases [m]


def _feed(Q, threshold=T):
    tracker = SlidingTracker(np.shape(Q)[1], threshold)
    return np.array([tracker.update(q) for q in Q]), tracker


def test_the_rule_on_one_backbone_by_hand():
    # still, jitter below T, a rise beyond T, held while still, a fall that starts at the peak, jitter
    q = np.array([0.0, 0.4, -0.4, 0.9, 1.5, 3.0, 3.0, 2.5, 2.1, 1.9, 1.95, 1.5, 2.4, 2.6]) * T
    expected = [0, 0, 0, 0, -1, -1, -1, -1, -1, 1, 1, 1, 1, -1]
    # 1.5 T - 0 > T: rising (-1, away from the base); the peak 3 T: the fall turns at q < 2 T (1.9 T: +1,
    # toward the base); 1.95 / 1.5 / 2.4 T stay within T of the trough 1.5 T; 2.6 T > 1.5 T + T turns it
    signs, _ = _feed(q[:, None])
    assert signs[:, 0].tolist() == expected
    series, _ = sliding_series(q[:, None], T)
    assert series[:, 0].tolist() == expected


def test_signs_follow_the_contract():
    # +1 = toward the base (q decreasing), -1 = away from it (q increasing), per backbone
    Q = np.array([[0.0, 0.0, 0.0], [-5 * T, 5 * T, 0.5 * T]])
    signs, _ = _feed(Q)
    assert signs[-1].tolist() == [1, -1, 0]
    assert unknown_rows(signs).tolist() == [True, True]
    assert unknown_rows(signs[:, :2]).tolist() == [True, False]


def _random_series(rng, N, m):
    """Moves between poses, holds, encoder-like jitter, a few NaN samples: (N, m)."""
    steps = rng.normal(0, 1, (N, m)) * np.where(rng.random((N, 1)) < 0.5, 3 * T, 0.2 * T)
    Q = np.cumsum(steps, axis=0) + rng.normal(0, 0.3 * T, (N, m))
    Q[rng.random((N, m)) < 0.01] = np.nan
    return Q


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_series_equals_the_tracker_sample_by_sample(seed):
    rng = np.random.default_rng(seed)
    Q = _random_series(rng, 3000, 9)
    fed, tracker = _feed(Q)
    series, state = sliding_series(Q, T)
    assert (series == fed).all()  # integer signs from the same float comparisons: equal, not close
    assert (state.sign == tracker.state.sign).all()
    np.testing.assert_array_equal(state.anchor, tracker.state.anchor)
    assert len({*fed[:, 0].tolist()}) == 3  # the case has turns both ways and an unknown start


def test_the_series_continues_a_state_across_pieces():
    rng = np.random.default_rng(7)
    Q = _random_series(rng, 2000, 6)
    whole, _ = sliding_series(Q, T)
    tracker = SlidingTracker(6, T)
    pieces = [tracker.series(Q[a:b]) for a, b in ((0, 1), (1, 700), (700, 701), (701, 2000))]
    assert (np.concatenate(pieces) == whole).all()


def test_nan_changes_nothing_and_a_nan_start_waits_for_a_number():
    Q = np.array([[np.nan], [np.nan], [0.0], [np.nan], [2 * T], [np.nan], [0.5 * T]])
    signs, _ = _feed(Q)
    assert signs[:, 0].tolist() == [0, 0, 0, 0, -1, -1, 1]
    assert (sliding_series(Q, T)[0] == signs).all()


def test_threshold_zero_and_bad_thresholds():
    Q = np.array([[0.0], [1e-12], [1e-12], [0.0]])
    assert sliding_series(Q, 0.0)[0][:, 0].tolist() == [0, -1, -1, 1]
    for bad in (-1e-6, np.nan, np.inf):
        with pytest.raises(ValueError, match="sliding_threshold"):
            SlidingTracker(3, bad)
        with pytest.raises(ValueError, match="sliding_threshold"):
            sliding_series(Q, bad)
    with pytest.raises(ValueError, match="series"):
        sliding_series(np.zeros(3), T)
    assert SlidingState.start(3).sign.tolist() == [0, 0, 0]
    assert DEFAULT_SLIDING_THRESHOLD > 0
