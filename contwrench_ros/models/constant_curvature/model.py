"""The constant-curvature model (Xu & Simaan 2010, eqs. (1)-(14), corrections (25)-(26)).

Kinematics and the q <-> psi map are in :mod:`.kinematics`, the energy and
forward statics in :mod:`.statics`, the one-sample float formulas of the
system (15) in :mod:`._one_sample` (the fast path, a private detail held
equal to the component path by a test).  This module puts them behind the
:class:`~contwrench_ros.models.base.Model` interface.
"""
from __future__ import annotations

import functools
import importlib
import logging
import math
from itertools import chain
from typing import Sequence

import numpy as np

from contwrench_ros.core.jit import jit_requested
from contwrench_ros.core.linalg import frobenius_inner
from contwrench_ros.core.robot import Robot
from contwrench_ros.models.base import LinearSystem, Model
from contwrench_ros.models.constant_curvature import kinematics, statics
from contwrench_ros.models.constant_curvature._one_sample import system_one
from contwrench_ros.models.constant_curvature.forward import forward_solution
from contwrench_ros.models.constant_curvature.kinematics import THETA_0, joint_forces_projection, pose_components

__all__ = ["ConstantCurvature", "MODEL", "MAX_BENDING_ANGLE"]

MAX_BENDING_ANGLE = np.pi  # |phi_t| beyond this the constant-curvature model folds onto itself


def check_samples(robot: Robot, psi: np.ndarray, tau: np.ndarray | None = None) -> np.ndarray:
    """Per-sample reasons ('' when usable) for flat arrays psi (N, 2n), tau (N, 3n)."""
    N = psi.shape[0]
    reasons = np.full(N, "", dtype=object)
    with np.errstate(invalid="ignore"):
        if tau is not None:
            bad_tau = ~(np.abs(tau) <= 1e12).all(axis=1)
            reasons[bad_tau] = "joint forces tau must be finite numbers (got NaN, inf or a value beyond 1e12 N)"
        bad_psi = ~(np.abs(psi) <= 1e6).all(axis=1)
        reasons[bad_psi] = "configuration psi must be finite numbers (got NaN, inf or a value beyond 1e6 rad)"
        phi = np.pi / 2 - psi[:, 0::2]
        beyond = ~bad_psi & (np.abs(phi) > MAX_BENDING_ANGLE).any(axis=1)
    for i in np.flatnonzero(beyond):
        t = int(np.argmax(np.abs(phi[i]) > MAX_BENDING_ANGLE))
        reasons[i] = (f"configuration out of model range: bending angle of segment {t + 1} "
                      f"phi = {phi[i, t]:.4g} rad exceeds pi")
    return reasons


def _check_one(psi: list[float], tau: list[float]) -> str:
    """Scalar twin of :func:`check_samples` for one sample (no array overhead)."""
    for v in tau:  # NaN fails both comparisons
        if not -1e12 <= v <= 1e12:
            return "joint forces tau must be finite numbers (got NaN, inf or a value beyond 1e12 N)"
    for v in psi:
        if not -1e6 <= v <= 1e6:
            return "configuration psi must be finite numbers (got NaN, inf or a value beyond 1e6 rad)"
    for t, theta in enumerate(psi[0::2]):
        phi = math.pi / 2 - theta
        if abs(phi) > MAX_BENDING_ANGLE:
            return (f"configuration out of model range: bending angle of segment {t + 1} "
                    f"phi = {phi:.4g} rad exceeds pi")
    return ""


def _system_components(robot: Robot, cols: list, taus: list, tool_offset, vector: bool):
    """Components of J_nx^T (row by row), of ``grad E - J_nq^T tau`` and of the C_k rows."""
    pose = pose_components(robot, cols, tool_offset, vector=vector)
    grad = statics.pose_energy_gradient(pose)
    proj = joint_forces_projection(pose, taus)
    rhs = [g - p for g, p in zip(grad, proj)]
    entries = list(chain.from_iterable(pose.jx))
    rows = []
    for seg, const in zip(pose.segments, robot.segment_constants):
        kappa, a = const.kappas, seg.a
        c1, c2, c3 = seg.cos_i
        s1, s2, s3 = seg.sin_i
        rows += [kappa * c1, kappa * c2, kappa * c3, a * s1, a * s2, a * s3]
    return entries, rhs, rows


def _pack(components: list, N: int) -> np.ndarray:
    """Components (floats, or vectors of length N) as an (N, k) array (a transposed view)."""
    if N == 1:
        return np.array(components, dtype=float)[None]
    out = np.empty((len(components), N))
    for j, comp in enumerate(components):
        out[j] = comp
    return out.T


def _coupling_entries(robot: Robot, rows: list) -> list:
    """``S = J_nq^T J_nq`` (2n x 2n, row-major) from the C_k rows, entry by entry (floats or vectors).

    ``S[j, l] = rho_max(k, k') (C_k[c] . C_k'[c'])`` for ``j = 2k + c``, ``l = 2k' + c'``
    (block structure of (10), ``C_k = [kappa_k cos(delta_ki); a_k sin(delta_ki)]``,
    ``rho_m = sum_{t >= m} r_t^2``); on vectors this is cheaper than a stacked
    (N, 2n, 3) @ (N, 3, 2n) product.
    """
    m = robot.n_config
    weights = robot.coupling_weights.tolist()
    R = [rows[3 * j:3 * j + 3] for j in range(m)]  # row j of C_k
    S = [None] * (m * m)
    for j in range(m):
        for l in range(j, m):
            (x0, x1, x2), (y0, y1, y2) = R[j], R[l]
            S[m * j + l] = S[m * l + j] = weights[j][l] * (x0 * y0 + x1 * y1 + x2 * y2)
    return S


_IDENTITY6 = [float(i == j) for i in range(6) for j in range(6)]
_vdot, _sqrt = np.vdot, math.sqrt


@functools.cache
def compiled_kernels():
    """The compiled one-sample kernels (a :class:`._fast_one.Kernels`), or None for the float path.

    Decided once per process, at the first call (a per-sample environment
    lookup would cost more than the kernel): None when ``CONTWRENCH_NO_JIT``
    is set (not '' or '0'); else the ahead-of-time module ``_cc_aot`` that
    ``make build`` compiles (no numba import; used only when its stamp
    matches ``_jit_one.py``), else numba's JIT of the same source (imports
    numba and compiles, or loads numba's cache; its memory and time:
    docs/performance.md, issue 24), else None (numba missing: said once, a
    logging warning).
    """
    return (_aot_kernels() or _jit_kernels()) if jit_requested() else None


def _aot_kernels():
    from contwrench_ros.models.constant_curvature._fast_one import Kernels
    try:  # an extension module (no .py source): imported by name
        _cc_aot = importlib.import_module("contwrench_ros.models.constant_curvature._cc_aot")
    except ImportError:
        return None
    from contwrench_ros.models.constant_curvature._aot import source_stamp
    if _cc_aot.stamp() != source_stamp():
        logging.getLogger(__name__).info("constant_curvature: _cc_aot was built from another _jit_one.py "
                                         "(make build rebuilds it); numba's JIT runs instead")
        return None
    return Kernels(_cc_aot.estimate3, _cc_aot.configuration, "aot")


def _jit_kernels():
    from contwrench_ros.models.constant_curvature._fast_one import Kernels
    try:
        from contwrench_ros.models.constant_curvature import _jit_one
    except Exception as exc:  # ImportError, or numba's errors at compile time
        logging.getLogger(__name__).warning(
            "constant_curvature: the compiled single-sample path is unavailable (%s: %s); "
            "the float path runs", type(exc).__name__, exc)
        return None
    return Kernels(_jit_one.estimate_jit, _jit_one.configuration_jit, "jit")


def _estimate_single(psi: list, tau: list, robot: Robot, tool_offset, rcond: float):
    """The fast path for one valid sample of a square system (n = 3).

    The system (15) on floats (:func:`._one_sample.system_one`), then one
    LAPACK ``dgesv`` (LU with partial pivoting) for ``A [W | X] = [b | I]``:
    the wrench and the inverse X = (J_nx^T)^-1 at once; chi (23) as
    ``||X J_nq^T||_F`` with J_nq^T spread from the C_k rows by
    ``Robot.coupling_radii``.  Every array comes from one buffer, because at
    one sample each numpy call costs more than its arithmetic.  The LU
    result is accepted under the rule of the batch path (Frobenius condition
    below ``1 / rcond``); None when the sample needs the general path (not
    square, a straight segment, ill-conditioned).  Returns
    ``(W, chi, cond, residual, Y, X, Y Y^T)`` with ``Y = X J_nq^T``, which chi
    needs anyway and the covariance uses (dW/dtau = -Y; its joint-force part
    is the variance times ``Y Y^T``).  Without gravity the
    same steps run compiled (:mod:`._jit_one`, its own 6x6 LU) unless
    :func:`compiled_kernels` says the float path (:func:`_estimate_float`).
    """
    if robot.n_config != 6 or THETA_0 in psi[0::2]:
        return None
    fast = compiled_kernels()
    if fast is not None and not robot.has_gravity and (tool_offset is None or len(tool_offset) == 3):
        return fast.estimate_one(robot, psi, tau, tool_offset, rcond)
    return _estimate_float(psi, tau, robot, tool_offset, rcond)


def _estimate_float(psi: list, tau: list, robot: Robot, tool_offset, rcond: float):
    """:func:`_estimate_single` on Python floats and LAPACK (the reference; robots with gravity)."""
    from scipy.linalg.lapack import dgesv  # here: the compiled path runs without scipy

    system = system_one(robot, psi, tau, tool_offset)
    entries, rhs, rows = (system if system is not None
                          else _system_components(robot, psi, tau, tool_offset, vector=False))
    buf = np.array(entries + rhs + _IDENTITY6 + rows)
    a = buf[:36]
    A = a.reshape(6, 6)
    B = buf[36:78].reshape(7, 6).T  # [b | I], column-major as LAPACK wants it
    _, _, x, info = dgesv(A, B)
    if info != 0:
        return None
    X = x[:, 1:]
    cond = _sqrt(_vdot(a, a) * _vdot(X, X))
    if not cond * rcond < 1.0:
        return None
    W = x[:, 0]
    Y = X @ (buf[78:].reshape(6, 1, 3) * robot.coupling_radii).reshape(6, 9)  # X J_nq^T
    r = A @ W
    r -= B[:, 0]
    return W, _sqrt(_vdot(Y, Y)), cond, _sqrt(_vdot(r, r)), Y, X, Y @ Y.T


class ConstantCurvature(Model):
    """The paper's model: every segment a circular arc, backbones at a fixed pitch radius."""

    name = "constant_curvature"
    capabilities = frozenset({"forward", "estimate", "shape", "configuration"})

    def check(self, robot: Robot, psi: np.ndarray, tau: np.ndarray | None = None) -> np.ndarray:
        return check_samples(robot, psi, tau)

    def linear_system(self, robot: Robot, psi: np.ndarray, tau: np.ndarray,
                      tool_offset: Sequence[float] | None = None) -> LinearSystem:
        """The system (15) of every sample from the component formulas (floats for one, vectors for many)."""
        N = psi.shape[0]
        n = robot.n_segments
        if N > 1:
            cols = [np.ascontiguousarray(psi[:, j]) for j in range(2 * n)]
            taus = [np.ascontiguousarray(tau[:, j]) for j in range(3 * n)]
        else:
            cols, taus = psi[0].tolist(), tau[0].tolist()
        entries, rhs, rows = _system_components(robot, cols, taus, tool_offset, vector=N > 1)
        A = _pack(entries, N).reshape(N, 2 * n, 6)
        b = _pack(rhs, N)
        S = _pack(_coupling_entries(robot, rows), N).reshape(N, 2 * n, 2 * n)
        return LinearSystem(A, b, S, frobenius_inner(A, A), (psi[:, 0::2] == THETA_0).any(axis=1))

    def solve_one(self, robot: Robot, psi: list, tau: list, tool_offset, rcond: float, subtract_offsets: bool):
        """Reason ('' when usable) and the fast-path solution of one sample (None: the general path)."""
        reason = _check_one(psi, tau)
        if reason:
            return reason, None
        if subtract_offsets and robot.has_load_cell_offsets:
            tau = robot.corrected_joint_forces(np.asarray(tau, float)).tolist()
        return "", _estimate_single(psi, tau, robot, tool_offset, rcond)

    def check_one(self, psi: list, tau: list) -> str:
        return _check_one(psi, tau)

    def forward(self, robot, tau, wrench=None, warm_start=None):
        """Forward statics (13): psi under tau (.., 3n) and a tip wrench (.., 6) [default zero].

        Newton with a line search (:mod:`.forward`) from ``warm_start`` (a
        previous solution or psi) or from the straight pose; rows that do not
        converge get ``converged = False``, a ``reason`` and the straight pose.
        """
        return forward_solution(self, robot, tau, wrench, warm_start)

    def joint_forces_for_wrench(self, robot, psi, wrench, preload=0.0, tool_offset=None):
        return statics.joint_forces_for_wrench(robot, psi, wrench, preload, tool_offset)

    def joint_values(self, robot, psi) -> np.ndarray:
        return kinematics.joint_values(robot, psi)

    def configuration_from_joint_values(self, robot, q) -> np.ndarray:
        """psi from q, closed form (:func:`.kinematics.configuration_from_joint_values`); one sample
        as a float array (3n,) goes to the compiled kernel (same formulas) when there is one."""
        if type(q) is np.ndarray and q.shape == (robot.n_joints,) and q.dtype == np.float64 \
                and q.flags.c_contiguous:
            fast = compiled_kernels()
            if fast is not None:
                return fast.configuration_one(robot, q)
        return kinematics.configuration_from_joint_values(robot, q)

    def tip_pose(self, robot, psi, tool_offset=None):
        return kinematics.forward_kinematics(robot, psi, tool_offset)

    def shape(self, robot, psi, points_per_segment: int = 20):
        return (kinematics.backbone_points(robot, psi, points_per_segment),
                kinematics.disk_frames(robot, psi)[1])


MODEL = ConstantCurvature()
