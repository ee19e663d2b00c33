"""The one-sample API over the compiled constant-curvature kernels (numba-free).

:mod:`._jit_one` holds the kernels' source: the estimate of one sample (the
system (15), its 6x6 LU solve, cond, chi, residual) and psi from q.  They are
compiled either ahead of time into the extension module ``_cc_aot`` (by
``make build``, :mod:`._aot`: importing it needs no numba) or by numba's JIT
on first use (cached on disk; numba's import and its LLVM make the process
far larger: the figures are in docs/performance.md, issue 24).  :class:`Kernels` puts either pair behind
:meth:`~Kernels.estimate_one` and :meth:`~Kernels.configuration_one`, with the
robot's constants as one array prepared once per :class:`Robot` (cached by
identity: ``Robot`` compares and hashes by identity, ``eq=False``).
"""
from __future__ import annotations

import math
import weakref

import numpy as np

from contwrench_ros.core.robot import Robot

__all__ = ["Kernels", "pack_robot"]

_CONST = 6   # per-segment columns before the backbones: L, kappa, theta_c, ei_primary, r, backbone count
_WORK = 256  # scratch floats per robot (n = 3 needs 204, then the 19 inputs at _INPUT)
_INPUT = 224

_PACKS: "weakref.WeakKeyDictionary[Robot, tuple]" = weakref.WeakKeyDictionary()
_LAST: list = [None, None]  # the last robot and its pack (one robot per node: skips the weak lookup)


def pack_robot(robot: Robot) -> tuple:
    """``(K, work)``: the robot's constants as one (n, 6 + 2 b) array and a scratch buffer (cached).

    Row t of K: ``L, kappa, theta_c, ei_primary, r, b`` then ``(r, E I)`` of
    the b secondary backbones that bend in segment t (``Robot.bending_backbones``).
    """
    if robot is _LAST[0]:
        return _LAST[1]
    pack = _PACKS.get(robot)
    if pack is None:
        n = robot.n_segments
        nb = max((len(b) for b in robot.bending_backbones), default=0)
        K = np.zeros((n, _CONST + 2 * nb))
        for t, const in enumerate(robot.segment_constants):
            K[t, :_CONST] = (const.lengths, const.kappas, const.theta_cs, const.ei_primary, const.radii,
                             len(robot.bending_backbones[t]))
            for k, (r, ei) in enumerate(robot.bending_backbones[t]):
                K[t, _CONST + 2 * k:_CONST + 2 * k + 2] = (r, ei)
        pack = (K, np.empty(max(_WORK, 32 * n + 78)))
        _PACKS[robot] = pack
    _LAST[:] = [robot, pack]
    return pack


_NO_TOOL = [0.0, 0.0, 0.0]
_vdot, _sqrt = np.vdot, math.sqrt


class Kernels:
    """The two compiled entry points (``estimate3``, ``configuration``) and where they come from."""

    def __init__(self, estimate3, configuration, source: str) -> None:
        self._estimate3 = estimate3
        self._configuration = configuration
        self.source = source  # "aot" (the extension module) or "jit" (numba at run time)

    def __repr__(self) -> str:
        return f"Kernels({self.source})"

    def estimate_one(self, robot: Robot, psi: list, tau: list, tool_offset, rcond: float):
        """``(W, chi, cond, residual, Y, X, Y Y^T)`` of one sample of a square system without gravity, or None.

        The caller (:func:`.model._estimate_single`) has checked the sample and
        the robot (n = 3, no gravity).
        """
        K, work = pack_robot(robot)
        out = np.empty(135)  # W (6), chi, cond, residual, Y (6 x 9), X (6 x 6), Y Y^T (6 x 6)
        if self._estimate3(*psi, *tau, *(_NO_TOOL if tool_offset is None else tool_offset), rcond, K, work, out):
            return None
        _, cond, residual = out[6:9].tolist()
        Y = out[9:63]
        # chi = ||Y||_F summed as the float path sums it (numpy's vdot): exactly that of the returned Y
        return (out[:6], _sqrt(_vdot(Y, Y)), cond, residual, Y.reshape(6, 9), out[63:99].reshape(6, 6),
                out[99:].reshape(6, 6))

    def configuration_one(self, robot: Robot, q: np.ndarray) -> np.ndarray:
        """psi (2n) from one sample's q (3n, a C-contiguous float array), the closed form."""
        out = np.empty(robot.n_config)
        self._configuration(q, pack_robot(robot)[0], out)
        return out
