"""The compiled (numba) shooting pass of models/cosserat equals the numpy path.

Both paths integrate the same rod (RK4, the Rucker & Webster system); the
numpy path is the general one and the reference here.  Compared: one pass of
several trajectories (tip wrench, end disks, q, the range flags), the
finite-difference Jacobian built from it, and whole forward solves and
estimates run once with each path (``CONTWRENCH_NO_JIT=1`` forces numpy).
The data are the rod's own: these tests check the implementation, not the
model.
"""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("numba")

from contwrench_ros.models.cosserat import MODEL, ode  # noqa: E402
from contwrench_ros.models.cosserat.section import rod_sections  # noqa: E402
from contwrench_ros.models.cosserat.shooting import base_columns, jacobian_pass, straight_guess  # noqa: E402
from contwrench_ros.core.robot import load_preset, robot_from_dict, robot_to_dict, simple_robot  # noqa: E402

PRESET = load_preset()
TAU = np.array([-1.0, 0.5, 0.5, 0.3, -0.6, 0.3, -0.2, -0.2, 0.4, 0.1, -0.05, -0.05])
W0 = np.array([0.3, -0.2, 0.5, 0.002, -0.001, 0.003])


def robots():
    """1-4 segments; gravity on and off; equal and different pitch radii (tendon groups shared or not)."""
    out = []
    for n in (1, 2, 3):
        d = robot_to_dict(PRESET)
        d["segments"] = d["segments"][:n]
        out.append((f"preset{n}", robot_from_dict(d)))
    d = robot_to_dict(PRESET)
    d["gravity"] = [0.0, -9.81, -3.0]
    for t, seg in enumerate(d["segments"]):
        seg["mass_per_length"] = 0.02 * (t + 1)
        seg["backbone_radius"] = 0.003 - 0.0005 * t  # nine tendon groups in segment 1
    out.append(("gravity3", robot_from_dict(d)))
    out.append(("simple4", simple_robot([0.03, 0.03, 0.025, 0.02])))
    return out


ROBOTS = robots()


def rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


@pytest.fixture
def numpy_path(monkeypatch):
    """A callable that runs ``fn`` with the numpy path forced."""
    def run(fn):
        monkeypatch.setenv(ode.NO_JIT_ENV, "1")
        try:
            assert not ode.jit_enabled()
            return fn()
        finally:
            monkeypatch.delenv(ode.NO_JIT_ENV)
    return run


def test_the_fast_path_is_selected_and_the_variable_forces_numpy(monkeypatch):
    assert ode.jit_enabled()
    monkeypatch.setenv(ode.NO_JIT_ENV, "1")
    assert not ode.jit_enabled()
    monkeypatch.setenv(ode.NO_JIT_ENV, "0")
    assert ode.jit_enabled()


@pytest.mark.parametrize("name,robot", ROBOTS, ids=[r[0] for r in ROBOTS])
def test_one_pass_and_its_jacobian_equal_the_numpy_path(name, robot, numpy_path):
    n = robot.n_segments
    sec = rod_sections(robot)
    rng = np.random.default_rng(n)
    tau = TAU[:3 * n] * rng.uniform(0.5, 1.5, (5, 3 * n))
    W = W0 * rng.uniform(-1, 1, (5, 6))
    base = straight_guess(sec, tau, W) * (1 + 0.05 * rng.normal(size=(5, 6)))
    fast = ode.shoot(sec, tau, base, 16)
    slow = numpy_path(lambda: ode.shoot(sec, tau, base, 16))
    assert fast.ok.all() and (fast.ok == slow.ok).all()
    for a, b in zip(fast[:4], slow[:4]):
        assert a.shape == b.shape and rel(a, b) < 1e-12
    # the shooting Jacobian: the same finite differences; their rounding (1e-16 of W over a step
    # of 1e-7) bounds the agreement
    jf = jacobian_pass(sec, tau, base, 16)
    js = numpy_path(lambda: jacobian_pass(sec, tau, base, 16))
    assert rel(jf.wrench, js.wrench) < 1e-12
    assert rel(base_columns(jf.wrench, jf.h), base_columns(js.wrench, js.h)) < 1e-7


@pytest.mark.parametrize("name,robot", ROBOTS[1:], ids=[r[0] for r in ROBOTS[1:]])
def test_forward_and_estimate_equal_the_numpy_path(name, robot, numpy_path):
    n = robot.n_segments
    tau = np.stack([TAU[:3 * n], 0.8 * TAU[:3 * n] + 0.05])
    W = np.stack([W0, -0.5 * W0])
    steps = 12
    fast = MODEL.forward(robot, tau, W, steps=steps)
    slow = numpy_path(lambda: MODEL.forward(robot, tau, W, steps=steps))
    assert fast.converged.all() and slow.converged.all()
    for key in ("psi", "twist", "q", "tip_position", "tip_rotation", "base_wrench"):
        assert rel(getattr(fast, key), getattr(slow, key)) < 1e-12, key
    prior, tool = ("min_norm", [0.0, 0.002, 0.02]) if n >= 3 else ("force", None)
    if prior == "force":  # a pure force at the disk centre, so that the force prior can explain it
        W[:, 3:] = 0.0
        fast = MODEL.forward(robot, tau, W, steps=steps)
    ef = MODEL.estimate(robot, fast.psi, tau, prior=prior, tool_offset=tool, steps=steps)
    es = numpy_path(lambda: MODEL.estimate(robot, fast.psi, tau, prior=prior, tool_offset=tool, steps=steps))
    assert ef.valid.all() and es.valid.all()
    assert rel(ef.wrench, es.wrench) < 1e-10
    assert rel(ef.residual + 1e-12, es.residual + 1e-12) < 1e-2
    assert rel(ef.chi, es.chi) < 1e-5 and rel(ef.cond, es.cond) < 1e-5 and (ef.rank == es.rank).all()


def test_a_pass_out_of_range_reports_not_ok_and_no_exception(numpy_path):
    sec = rod_sections(PRESET)
    base = np.array([[0.0, 0.0, -1e6, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1e3, 0.0, 0.0],
                     [np.nan, 0.0, 0.0, 0.0, 0.0, 0.0]])
    shot = ode.shoot(sec, np.zeros((3, 9)), base, 8)
    assert not shot.ok.any()
    assert (numpy_path(lambda: ode.shoot(sec, np.zeros((3, 9)), base, 8)).ok == shot.ok).all()
    sol = MODEL.forward(PRESET, np.zeros(9), [0.0, 0.0, -1e6, 0.0, 0.0, 0.0], steps=8)
    assert not sol.converged and sol.reason and np.isfinite(sol.psi).all() and np.isfinite(sol.q).all()


def test_without_numba_the_model_runs_on_numpy_and_says_so_once():
    code = (
        "import sys, logging, numpy as np\n"
        "sys.modules['numba'] = None\n"  # import numba now fails
        "logging.basicConfig(level=logging.WARNING)\n"
        "from contwrench_ros.models.cosserat import MODEL, ode\n"
        "from contwrench_ros.core.robot import load_preset, robot_from_dict, robot_to_dict\n"
        "d = robot_to_dict(load_preset()); d['segments'] = d['segments'][:1]\n"
        "r = robot_from_dict(d)\n"
        "a = MODEL.forward(r, [-0.5, 0.2, 0.3], [0.05, 0, 0, 0, 0, 0], steps=8)\n"
        "b = MODEL.forward(r, [-0.5, 0.2, 0.3], [0.05, 0, 0, 0, 0, 0], steps=8, warm_start=a)\n"
        "print('jit', ode.jit_enabled(), 'ok', bool(a.converged and b.converged))\n"
    )
    env = dict(os.environ)
    env.pop(ode.NO_JIT_ENV, None)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "jit False ok True" in out.stdout
    assert out.stderr.count("compiled fast path is unavailable") == 1, out.stderr


def test_a_warm_start_along_a_stream_needs_few_passes(monkeypatch):
    """Chord steps: a sample warm-started from the previous one costs a few 1-trajectory passes.

    The previous solution's Jacobian is reused (each step cuts the residual
    about 100-fold, from ~1e-3 to 1e-10): cheaper than one 7-trajectory
    Jacobian pass plus the two Newton trials a fresh Jacobian would need.
    """
    import contwrench_ros.models.cosserat.shooting as shooting

    t = np.arange(6)[:, None] * 1e-3
    tau = TAU[:9] + 0.05 * np.sin(2 * np.pi * t + np.arange(9))
    W = W0 * (1 + 0.1 * np.sin(4 * np.pi * t))
    prev = MODEL.forward(PRESET, tau[0], W[0], steps=16)
    calls = []
    real = shooting.shoot
    monkeypatch.setattr(shooting, "shoot", lambda sec, tau_, base, steps, *a, **kw: calls.append(base.shape[0])
                        or real(sec, tau_, base, steps, *a, **kw))
    for i in range(1, 6):
        calls.clear()
        prev = MODEL.forward(PRESET, tau[i], W[i], warm_start=prev, steps=16)
        assert prev.converged and prev.residual < 1e-10
        assert len(calls) <= 6 and sum(calls) <= 7 + 2, calls


def test_an_estimate_along_a_stream_equals_cold_estimates():
    """Warm starts and reused sensitivities change the path to the solution, not the solution or its chi/cond."""
    t = np.arange(5)[:, None] * 1e-3
    tau = TAU[:9] + 0.05 * np.sin(2 * np.pi * t + np.arange(9))
    W = W0 * (1 + 0.1 * np.sin(4 * np.pi * t))
    sol = MODEL.forward(PRESET, tau, W, steps=16, stream=True)
    assert sol.converged.all()
    warm = MODEL.estimate(PRESET, sol.psi, tau, steps=16)                 # one chunk: each from the previous
    cold = MODEL.estimate(PRESET, sol.psi, tau, steps=16, stream=False)   # every sample from the unloaded rod
    one = MODEL.estimate(PRESET, sol.psi[3], tau[3], steps=16, warm_start=MODEL.estimate(
        PRESET, sol.psi[2], tau[2], steps=16))                            # warm_start= a previous estimate
    assert warm.valid.all() and cold.valid.all() and one.valid
    assert np.abs(warm.wrench - W).max() < 1e-8 and np.abs(cold.wrench - W).max() < 1e-8
    assert rel(warm.chi, cold.chi) < 1e-4 and rel(warm.cond, cold.cond) < 1e-4
    assert rel(one.chi, cold.chi[3]) < 1e-4 and np.abs(one.wrench - W[3]).max() < 1e-8
