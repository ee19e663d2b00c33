"""`make demo`'s program: the three installed nodes, the estimate printed beside the truth."""
from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest


def test_demo_runs_the_graph_and_ends_by_itself(install_prefix, tmp_path):
    env = dict(os.environ, CONTWRENCH_INSTALL_PREFIX=str(install_prefix), PYTHONUNBUFFERED="1")
    result = subprocess.run(
        [sys.executable, "-P", "-m", "contwrench_ros.demo", "--seconds", "120", "--until-wrenches", "300"],
        capture_output=True, text=True, timeout=240, env=env, cwd=tmp_path,
        stdin=subprocess.DEVNULL, start_new_session=True)
    out = result.stdout + result.stderr
    assert result.returncode == 0, out
    received = re.search(r"received wrench (\d+), wrench_truth (\d+)", out)
    assert received and int(received.group(1)) > 100 and int(received.group(2)) > 100, out
    paired = int(re.search(r"paired with truth (\d+)", out).group(1))
    assert paired > 100, out
    # with the default 0.005 N load-cell noise the error is small but not zero
    rms = re.search(r"RMS error \|force\| ([0-9.]+) mN, \|torque\| ([0-9.]+) mN m", out)
    assert rms and 0.0 < float(rms.group(1)) < 50.0, out
    assert "load_cell_sim exit 0, wrench_estimator exit 0, haptic_bridge exit 0" in out, out
    # the summary says what the listener saw against what was stamped, and how far the estimate lagged
    said = re.search(r"wrench: received (\d+) of the (\d+) estimates stamped", out)
    assert said and 0 < int(said.group(1)) <= int(said.group(2)), out
    assert int(said.group(1)) == int(received.group(1)) and paired <= int(said.group(1)), out
    assert re.search(r"first message after wrench [0-9.]+ s, wrench_truth [0-9.]+ s", out), out
    assert re.search(r"latest estimate was -?[0-9.]+ s behind the latest truth", out), out
    assert "'-': nothing received on that topic yet" in out, out


def test_demo_listener_keeps_up_at_a_rate_the_estimator_sustains(install_prefix, tmp_path):
    """At 100 Hz the estimator keeps up even on a busy machine: the listener sees an estimate of (nearly)
    every sample whose truth it saw.

    The run ends on a condition (400 estimates received), not after a fixed time,
    so a slow start-up on a busy machine does not shorten what is counted. The
    estimates are counted against the truths the same listener received between
    the first and the last estimate, not against the stamps in that span: a
    sample that never reached the listener (the simulator dropped it as late, or
    DDS lost it with its truth) has no estimate to see either.
    """
    env = dict(os.environ, CONTWRENCH_INSTALL_PREFIX=str(install_prefix), PYTHONUNBUFFERED="1")
    result = subprocess.run(
        [sys.executable, "-P", "-m", "contwrench_ros.demo", "--seconds", "150", "--rate", "100",
         "--until-wrenches", "400"],
        capture_output=True, text=True, timeout=240, env=env, cwd=tmp_path,
        stdin=subprocess.DEVNULL, start_new_session=True)
    out = result.stdout + result.stderr
    assert result.returncode == 0, out
    received = re.search(r"received wrench (\d+), wrench_truth (\d+)", out)
    assert received and int(received.group(1)) >= 400, out
    share = re.search(r"an estimate of (\d+) of the (\d+) samples whose truth was received", out)
    assert share and int(share.group(1)) >= 0.95 * int(share.group(2)), out


def _wrench_at(stamp_ms: int):
    """A WrenchStamped stamped ``stamp_ms`` milliseconds after the epoch, as the monitor receives one."""
    from geometry_msgs.msg import WrenchStamped

    w = WrenchStamped()
    w.header.stamp.sec, w.header.stamp.nanosec = divmod(stamp_ms * 1_000_000, 1_000_000_000)
    return w


@pytest.mark.dds
def test_monitor_counts_the_truths_between_the_first_and_last_estimate_in_bounded_memory(monkeypatch):
    """The summary's share: truths stamped from the first to the last estimate, counted without keeping
    every stamp (the monitor's memory holds at most ``_TRUTH_MEMORY`` truths however long the demo runs)."""
    from contwrench_ros import demo

    monkeypatch.setattr(demo, "_TRUTH_MEMORY", 50)
    m = demo._Monitor()
    try:
        for k in range(10):        # truths before the estimator starts
            m._on_truth(_wrench_at(k))
        m._on_wrench(_wrench_at(7))       # the first estimate: truths 7, 8, 9 are already in
        for k in range(10, 300):   # far more truths than the memory keeps
            m._on_truth(_wrench_at(k))
            if k % 3 == 0 and k < 290:
                m._on_wrench(_wrench_at(k - 2))
        assert len(m.truth) == 50
        paired = m.paired
        m._on_wrench(_wrench_at(300))     # an estimate before its truth (two topics, no order between them)
        assert m.paired == paired and len(m.unpaired) == 1
        m._on_truth(_wrench_at(300))
        assert m.paired == paired + 1 and not m.unpaired
        m._on_wrench(_wrench_at(286))     # restore the last estimate's stamp for the share below
        grown = {k: len(v) for k, v in vars(m).items() if isinstance(v, (list, dict)) and len(v) > 50}
        assert not grown, f"monitor memory grows with the run: {grown}"
        first_ms, last_ms = (t // 1_000_000 for t in m.wrench_span)
        assert (first_ms, last_ms) == (7, 286)
        assert m.truths_in_span() == last_ms - first_ms + 1   # one truth per millisecond stamp
    finally:
        m.close()


@pytest.mark.dds
def test_monitor_ends_on_estimates_paired_with_their_truth_not_on_estimates_alone():
    """``--until-wrenches``: a run whose truth topic DDS matched late is not ended before any truth came
    (a CI machine's demo once ended after 530 estimates and no truth, and its summary had no error)."""
    from contwrench_ros import demo

    m = demo._Monitor()
    try:
        for k in range(500):       # the estimator's wrenches arrive, the truth is not matched yet
            m._on_wrench(_wrench_at(k))
        assert not m.reached(300)
        for k in range(600):       # the truth arrives, from before the first estimate to after the last
            m._on_truth(_wrench_at(k))
            if k >= 500:
                m._on_wrench(_wrench_at(k))
        assert m.paired == 600 and m.reached(300) and not m.reached(601)
    finally:
        m.close()
