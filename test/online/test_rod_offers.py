"""When the rod worker is offered a sample (online/rod_offers.py)."""
import pytest

from contwrench_ros.online.rod_offers import OFFER_REACH, OfferSchedule

MS = 1_000_000


def test_offers_fall_on_the_grid_and_a_late_one_does_not_push_the_grid():
    s = OfferSchedule(10 * MS)
    assert s.due(0)
    s.taken(0)
    assert not s.due(5 * MS) and s.due(10 * MS)
    s.taken(13 * MS)  # late (the worker was busy): the next grid point stays at 20 ms
    assert not s.due(19 * MS) and s.due(20 * MS)
    s.taken(45 * MS)  # far behind: the grid restarts from now, the next offer at once
    assert s.due(45 * MS)
    s.taken(46 * MS)
    assert not s.due(54 * MS) and s.due(55 * MS)
    assert (s.offered, s.offered_early) == (4, 0)


def test_a_sample_beyond_the_trusted_radius_is_offered_at_once_off_the_grid():
    s = OfferSchedule(10 * MS)
    s.taken(0)
    s.served(3.0)  # |x - x0| three times the trusted radius: served extrapolated
    assert s.due(3 * MS)
    s.taken(3 * MS)  # off the grid: the next grid point is still 10 ms
    assert s.offered_early == 1 and s.next_ns == 10 * MS
    s.served(0.0)
    assert not s.due(6 * MS) and s.due(10 * MS)


def test_a_sample_past_the_offer_reach_of_the_radius_is_offered_early_and_one_inside_is_not():
    s = OfferSchedule(10 * MS)
    s.taken(0)
    s.served(0.99 * OFFER_REACH)
    assert not s.due(3 * MS)
    s.served(OFFER_REACH)  # still trusted, but the answer comes a solve later: ask now
    assert s.due(3 * MS)
    s.taken(3 * MS)
    assert s.offered_early == 1 and s.next_ns == 10 * MS
    s.served(0.0)  # served in time (no radius): the grid only
    assert not s.due(6 * MS)


def test_a_period_must_be_positive():
    with pytest.raises(ValueError, match="period_ns"):
        OfferSchedule(0)
