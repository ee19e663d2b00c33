"""The compiled one-sample path of the constant-curvature model against the float path and the batch.

``models/constant_curvature/_jit_one.py`` evaluates the system (15) of one
sample with the formulas of ``_one_sample.system_one`` and solves it by its
own 6x6 LU with partial pivoting, compiled by numba's JIT or ahead of time
(``_aot.py``, the ``_cc_aot`` extension); ``model._estimate_float`` (floats +
LAPACK dgesv) is the reference.  The two LUs round differently, so results are
compared within bounds from the arithmetic: a backward-stable 6x6 solve
perturbs the solution by about ``eps * cond`` relative (cond the Frobenius
condition number), and a few ulps of the inputs (sin, atan2 of the two
builds) add their own ``eps * cond``; ``SLACK`` ulps of that are allowed.
The data are random poses of the model itself: these tests check the
implementation, not the model.
"""
from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import types

import numpy as np
import pytest

pytest.importorskip("numba")

from contwrench_ros.core.robot import load_preset, simple_robot  # noqa: E402
from contwrench_ros.estimation.estimator import estimate_wrench  # noqa: E402
from contwrench_ros.models.constant_curvature import _aot, _jit_one, kinematics, model  # noqa: E402
from contwrench_ros.models.constant_curvature._fast_one import Kernels  # noqa: E402
from contwrench_ros.models.constant_curvature.kinematics import THETA_0  # noqa: E402
from contwrench_ros.models.constant_curvature.model import MODEL, _estimate_float, _estimate_single  # noqa: E402

EPS = np.finfo(float).eps
SLACK = 64.0
PRESET = load_preset()


@pytest.fixture(params=["jit", "aot"])
def kernels(request, monkeypatch):
    """The model's compiled path set to numba's JIT or to the ahead-of-time module (make build's)."""
    if request.param == "jit":
        chosen = Kernels(_jit_one.estimate_jit, _jit_one.configuration_jit, "jit")
    else:
        chosen = model._aot_kernels()
        if chosen is None:
            pytest.skip("no current _cc_aot module (make build compiles it)")
    monkeypatch.setattr(model, "compiled_kernels", lambda: chosen)
    return chosen


def _robots():
    return [
        ("preset", PRESET),
        ("nested", PRESET.replace(nested_backbone_energy=True)),
        ("simple_theta_c", simple_robot([0.05, 0.04, 0.03], kappas=[1.07] * 3, theta_cs=[0.12] * 3)),
    ]


def _poses(rng, count):
    psi = np.empty((count, 6))
    psi[:, 0::2] = THETA_0 - rng.uniform(-0.3, 2.0, (count, 3))
    psi[::7, 0::2] = THETA_0 - rng.uniform(-0.04, 0.04, (len(psi[::7]), 3))  # the series branch
    psi[:, 1::2] = rng.uniform(-np.pi, np.pi, (count, 3))
    return psi


def _assert_close(fast, ref):
    """(W, chi, cond, residual, Y, X, Y Y^T) of the compiled path within SLACK * eps * cond of the float path."""
    W, chi, cond, residual, Y, X, YYt = fast
    W0, chi0, cond0, residual0, Y0, X0, YYt0 = ref
    tol = SLACK * EPS * cond0
    assert abs(cond - cond0) <= tol * cond0
    assert abs(chi - chi0) <= tol * chi0
    for a, b in ((W, W0), (Y, Y0), (X, X0), (YYt, YYt0)):
        assert a.shape == b.shape
        assert np.abs(a - b).max() <= tol * np.abs(b).max()
    # the residual ||A W - b|| is rounding itself: both below what a backward-stable solve leaves,
    # eps (||A|| ||W|| + ||b||) <= 2 eps ||A||_F ||W||, with ||A||_F = cond / ||X||_F
    bound = SLACK * EPS * 2.0 * cond0 / np.linalg.norm(X0) * np.linalg.norm(W0)
    assert residual <= bound and residual0 <= bound


@pytest.mark.parametrize("name,robot", _robots())
def test_compiled_equals_float_path(name, robot, kernels):
    assert model.compiled_kernels() is kernels
    rng = np.random.default_rng(len(name))
    solved = 0
    for k, (psi, tau) in enumerate(zip(_poses(rng, 150), rng.normal(0.0, 4.0, (150, 9)))):
        tool = None if k % 3 == 0 else rng.normal(0.0, 0.02, 3).tolist()
        p, t = psi.tolist(), tau.tolist()
        ref = _estimate_float(p, t, robot, tool, 1e-12)
        fast = _estimate_single(p, t, robot, tool, 1e-12)
        assert (fast is None) == (ref is None)
        if ref is not None:
            _assert_close(fast, ref)
            solved += 1
    assert solved > 100


def test_load_cell_offsets_and_gains(monkeypatch, kernels):
    robot = PRESET.replace(load_cell_offsets=np.linspace(-0.5, 0.7, 9), load_cell_gains=np.linspace(0.9, 1.1, 9))
    assert robot.has_load_cell_offsets
    rng = np.random.default_rng(7)
    psi, taus = _poses(rng, 30), rng.normal(0.0, 4.0, (30, 9))
    fast = [MODEL.solve_one(robot, p.tolist(), t.tolist(), None, 1e-12, True) for p, t in zip(psi, taus)]
    monkeypatch.setattr(model, "compiled_kernels", lambda: None)  # the float path
    for (reason, one), p, t in zip(fast, psi, taus):
        reason0, ref = MODEL.solve_one(robot, p.tolist(), t.tolist(), None, 1e-12, True)
        assert reason == reason0 == ""
        _assert_close(one, ref)


def test_compiled_equals_batch_path(kernels):
    rng = np.random.default_rng(11)
    psi, tau = _poses(rng, 40), rng.normal(0.0, 4.0, (40, 9))
    tool = [0.003, -0.01, 0.02]
    batch = estimate_wrench(PRESET, psi, tau, tool_offset=tool)
    for k in range(len(psi)):
        one = estimate_wrench(PRESET, psi[k], tau[k], tool_offset=tool)
        tol = SLACK * EPS * float(batch.cond[k])
        assert np.abs(one.wrench - batch.wrench[k]).max() <= tol * np.abs(batch.wrench[k]).max()
        assert abs(float(one.chi) - float(batch.chi[k])) <= tol * float(batch.chi[k])


def test_none_cases_agree(kernels):
    rng = np.random.default_rng(5)
    p, t = _poses(rng, 1)[0].tolist(), rng.normal(0.0, 4.0, 9).tolist()
    straight = list(p)
    straight[2] = THETA_0
    assert _estimate_single(straight, t, PRESET, None, 1e-12) is None
    assert _estimate_float(straight, t, PRESET, None, 1e-12) is None
    cond = _estimate_float(p, t, PRESET, None, 1e-12)[2]
    for rcond, accepted in ((0.99 / cond, True), (1.01 / cond, False)):  # the Frobenius-condition rule
        assert (_estimate_single(p, t, PRESET, None, rcond) is not None) is accepted
        assert (_estimate_float(p, t, PRESET, None, rcond) is not None) is accepted
    two = simple_robot([0.05, 0.04])  # not square (4 x 6): the general path
    assert _estimate_single(p[:4], t[:6], two, None, 1e-12) is None
    for tool in ([0.0, 0.01], [0.0, 0.0, 0.01, 0.0]):  # a tool offset of the wrong length: the float path's error
        with pytest.raises(ValueError, match="values to unpack"):
            _estimate_single(p, t, PRESET, tool, 1e-12)


def test_gravity_takes_the_float_path(monkeypatch, kernels):
    heavy = simple_robot([0.05, 0.04, 0.03], mass_per_length=0.01, gravity=(0.0, 0.0, -9.81))
    assert heavy.has_gravity
    rng = np.random.default_rng(9)
    p, t = _poses(rng, 1)[0].tolist(), rng.normal(0.0, 4.0, 9).tolist()
    ref = _estimate_float(p, t, heavy, None, 1e-12)

    def refuse(*args):
        raise AssertionError("the compiled kernel ran for a robot with gravity")

    monkeypatch.setattr(kernels, "estimate_one", refuse)
    one = _estimate_single(p, t, heavy, None, 1e-12)
    for a, b in zip(one, ref):
        np.testing.assert_array_equal(a, b)  # the same float path: the same operations


def test_no_jit_env_selects_the_float_path():
    code = ("import sys, numpy as np\n"
            "from contwrench_ros.core.robot import load_preset\n"
            "from contwrench_ros.estimation.estimator import estimate_wrench\n"
            "from contwrench_ros.models.constant_curvature import model\n"
            "r = load_preset()\n"
            "e = estimate_wrench(r, np.array([1.0, 0.3, 0.9, 1.0, 1.2, -2.0]), np.linspace(-3, 3, 9))\n"
            "psi = model.MODEL.configuration_from_joint_values(r, np.linspace(-1e-3, 1e-3, 9))\n"
            "print('kernels', model.compiled_kernels(), 'numba', 'numba' in sys.modules, bool(e.valid))\n")
    env = dict(os.environ, CONTWRENCH_NO_JIT="1")
    out = subprocess.run([sys.executable, "-P", "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "kernels None numba False True" in out.stdout


def test_configuration_from_joint_values_equals_closed_form(kernels):
    rng = np.random.default_rng(13)
    for name, robot in _robots():
        psi = _poses(rng, 200)
        psi[::9, 0::2] = THETA_0  # straight segments: a = 0, delta = 0
        Q = kinematics.joint_values(robot, psi)
        for q in Q:
            fast = MODEL.configuration_from_joint_values(robot, q)
            ref = kinematics.configuration_from_joint_values(robot, q[None])[0]  # the float components
            assert fast.shape == (6,)
            # atan2, hypot and the sums round alike; a few ulps of q / r over kappa
            assert np.abs(fast - ref).max() <= SLACK * EPS * (1.0 + np.abs(ref).max()), name
        # not one contiguous float sample: the general path, same values
        strided = np.repeat(Q[:1], 2, axis=1)[0, ::2]
        np.testing.assert_allclose(MODEL.configuration_from_joint_values(robot, strided),
                                   kinematics.configuration_from_joint_values(robot, Q[0]), rtol=0, atol=1e-15)
        assert MODEL.configuration_from_joint_values(robot, Q[:3]).shape == (3, 6)
    for n in (1, 2, 4):  # the psi(q) kernel is written for any n
        robot = simple_robot([0.05, 0.04, 0.03, 0.02][:n], kappas=[1.07] * n, theta_cs=[0.12] * n)
        psi = np.empty((50, 2 * n))
        psi[:, 0::2] = THETA_0 - rng.uniform(0.2, 2.0, (50, n))
        psi[:, 1::2] = rng.uniform(-np.pi, np.pi, (50, n))
        for q in kinematics.joint_values(robot, psi):
            fast, ref = MODEL.configuration_from_joint_values(robot, q), \
                kinematics.configuration_from_joint_values(robot, q[None])[0]
            assert fast.shape == (2 * n,)
            assert np.abs(fast - ref).max() <= SLACK * EPS * (1.0 + np.abs(ref).max())


def test_stale_ahead_of_time_module_is_not_used(monkeypatch):
    name = "contwrench_ros.models.constant_curvature._cc_aot"
    fake = types.ModuleType(name)
    fake.estimate3, fake.configuration = _jit_one.estimate_jit, _jit_one.configuration_jit
    monkeypatch.setitem(sys.modules, name, fake)
    fake.stamp = lambda: _aot.source_stamp() ^ 1  # built from another _jit_one.py
    assert model._aot_kernels() is None
    fake.stamp = _aot.source_stamp
    assert model._aot_kernels().source == "aot"


def test_ahead_of_time_build_equals_jit(tmp_path):
    """``_aot.build`` (numba's pycc; needs a C compiler) compiles the same source: same results, same stamp."""
    try:
        path = _aot.build(tmp_path)
    except Exception as exc:  # no C compiler on this machine: the JIT path remains (make build says so)
        pytest.skip(f"ahead-of-time build unavailable: {type(exc).__name__}: {exc}")
    spec = importlib.util.spec_from_file_location(_aot.MODULE, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.stamp() == _aot.source_stamp()
    aot = Kernels(module.estimate3, module.configuration, "aot")
    jit = Kernels(_jit_one.estimate_jit, _jit_one.configuration_jit, "jit")
    rng = np.random.default_rng(17)
    for k, (psi, tau) in enumerate(zip(_poses(rng, 60), rng.normal(0.0, 4.0, (60, 9)))):
        tool = None if k % 2 else rng.normal(0.0, 0.02, 3).tolist()
        a = aot.estimate_one(PRESET, psi.tolist(), tau.tolist(), tool, 1e-12)
        ref = _estimate_float(psi.tolist(), tau.tolist(), PRESET, tool, 1e-12)
        b = jit.estimate_one(PRESET, psi.tolist(), tau.tolist(), tool, 1e-12)
        assert (a is None) == (b is None) == (ref is None)
        if ref is not None:
            _assert_close(a, ref)
            _assert_close(a, b)
        q = kinematics.joint_values(PRESET, psi)
        ref_psi = kinematics.configuration_from_joint_values(PRESET, q[None])[0]
        assert np.abs(aot.configuration_one(PRESET, q) - ref_psi).max() <= SLACK * EPS * (1.0 + np.abs(ref_psi).max())
