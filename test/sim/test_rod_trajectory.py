"""Trajectories of the rod with friction and actuation compliance (contwrench_ros.sim.rod_trajectory, issue 28)."""
import dataclasses

import numpy as np
import pytest

from contwrench_ros.core.robot import load_preset
from contwrench_ros.sim.rod_lab import NO_EFFECTS, LAB_EFFECTS, rod_lab_truth
from contwrench_ros.sim.rod_trajectory import rod_lab_trajectory
from contwrench_ros.sim.sliding_history import sliding_from_history

NOMINAL = load_preset().replace(segments=tuple(dataclasses.replace(s, kappa=1.0, theta_c=0.0)
                                               for s in load_preset().segments))
SHORT = {"poses": 2, "move_time": 0.03, "hold_time": 0.03}


def test_sliding_follows_the_last_change_above_the_threshold_and_holds_while_still():
    q = np.array([[0.0, 0.0], [5.0, -1.0], [12.0, -1.5], [11.0, -3.0], [2.0, -3.0], [2.5, -3.0]])
    S = sliding_from_history(q, threshold=4.0)
    # channel 0: +5 from 0 (> 4): lengthens, -1; then +7 from 5: -1; 11 is within 4 of 12: held; 2: shortens, +1
    assert S[:, 0].tolist() == [0.0, -1.0, -1.0, -1.0, 1.0, 1.0]
    # channel 1 never moves more than 4 from its first value: unknown (0) throughout
    assert S[:, 1].tolist() == [0.0] * 6
    assert sliding_from_history(q, 4.0, initial=np.array([1.0, 1.0]))[0].tolist() == [1.0, 1.0]
    with pytest.raises(ValueError, match="q_path"):
        sliding_from_history(np.zeros(3), 1.0)


def test_compliance_reads_in_q_and_the_joints_hold_the_measured_values_under_load():
    effects = dataclasses.replace(NO_EFFECTS, compliance=4e-5, compliance_spread=0.2)
    truth, cells, _ = rod_lab_truth(NOMINAL, effects, seed=1)
    c = truth.actuation_compliance
    assert np.all(np.abs(c / 4e-5 - 1.0) <= 0.2) and np.ptp(c) > 0
    tr = rod_lab_trajectory(truth, cells, effects=effects, loaded=True, back_and_forth=False, seed=3, **SHORT)
    s = tr.samples
    assert len(tr) == 2 * (3 + 3) and tr.holding.sum() == 6
    # the encoders read the path plus the line's stretch, c tau (no noise here)
    assert np.abs(s.q - (tr.q_path + c * s.tau_true)).max() < 1e-15 + 1e-12 * np.abs(s.q).max()
    hold = tr.holding & (np.abs(s.wrench).max(axis=1) > 0)
    assert hold.sum() >= 3
    for j in np.unique(tr.waypoint[hold]):
        at = hold & (tr.waypoint == j)
        move_end = np.flatnonzero(~tr.holding & (tr.waypoint == j))[-1]
        # the actuators hold the measured q of the unloaded pose reached by the move; tau takes the load
        assert np.abs(s.q[at] - s.q[move_end]).max() < 1e-9
        assert np.abs(s.tau_true[at] - s.tau_true[move_end]).max() > 1e-3
        # the paths move by the stretch of the lines: q_path = q - c tau
        assert np.abs(tr.q_path[at] - tr.q_path[move_end]).max() > 1e-9


def test_friction_makes_a_hysteresis_band_between_the_two_sides_of_a_pose():
    bands = {}
    for mu in (0.0, 0.08):
        effects = dataclasses.replace(NO_EFFECTS, friction_coefficient=mu)
        truth, cells, _ = rod_lab_truth(NOMINAL, effects, seed=2)
        tr = rod_lab_trajectory(truth, cells, effects=effects, seed=4, **SHORT)
        s = tr.samples
        # back and forth: waypoints 3k and 3k + 2 are target k reached from below and from above
        first = s.q[tr.holding & (tr.waypoint == 0)][0]
        again = s.q[tr.holding & (tr.waypoint == 2)][0]
        assert np.array_equal(s.tau_true[tr.holding & (tr.waypoint == 0)][0],
                              s.tau_true[tr.holding & (tr.waypoint == 2)][0])
        bands[mu] = np.abs(first - again).max()
        S = tr.sliding[tr.holding & (tr.waypoint == 2)][0]
        if mu > 0:
            # reached from above: the backbones slid back, opposite to the way they came
            came = tr.sliding[tr.holding & (tr.waypoint == 0)][0]
            assert np.mean(S == -came) > 0.5
    assert bands[0.0] < 1e-9       # no friction: the same forces give the same pose
    assert bands[0.08] > 1e-5      # friction: the band is tens of um at least


def test_lab_effects_switch_off_one_at_a_time():
    off = LAB_EFFECTS.without("friction")
    assert off.friction_coefficient == 0.0 and off.compliance == LAB_EFFECTS.compliance
    assert LAB_EFFECTS.only("compliance").friction_coefficient == 0.0
    assert LAB_EFFECTS.only("compliance").compliance == 4e-5
    with pytest.raises(ValueError, match="effect"):
        LAB_EFFECTS.without("backlash")
