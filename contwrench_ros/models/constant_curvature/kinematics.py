"""Kinematics of the constant-curvature model for n segments, eqs. (1)-(10) and (25)-(26).

Conventions (``docs/conventions.md``): ``psi = [theta_1L, delta_1, ...]``,
``theta_0 = pi/2`` is straight, ``phi_t = theta_0 - theta_tL`` the bending
angle.  Segment t bends toward ``[cos delta, -sin delta, 0]`` of its base disk
frame {b_t}; secondary backbone i sits at angle ``(i-1) beta``,
``beta = 2 pi / 3``.  Twists are ``[v; w]`` of the distal end disk (or of a
tool point), both in {b1}.

Public functions take ``psi`` with any leading batch shape ``(..., 2n)`` and
return arrays with the same leading shape.

Implementation: the formulas are written once, component by component
(:func:`pose_components`), on values that are either Python floats (one
sample: no array overhead) or numpy vectors over the samples of a batch (one
vector operation per formula term, never a Python loop over samples).  The
single-sample and the batch paths therefore run the same code.

Model correction (25), as read in this package: the ideal backbone length
``L_ti = L_t - r cos(delta_ti) phi_t`` (2) becomes
``L_ti = L_t - r cos(delta_ti) (kappa_t phi_t - theta_tc)``; the printed form
``kappa theta_L - theta_c`` cannot hold with ``theta_0 = 90 deg``.  J_tqpsi
(26) is its derivative.  Coupling (10): the backbones of segment t run through
every proximal segment k <= t at segment t's pitch radius and the same angles,
so joint block (t, k) is segment k's J_kqpsi scaled to radius r_t.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from contwrench_ros.core.arcs import arc_frames
from contwrench_ros.core.linalg import _add, _dot, _mm, _mv, as_samples
from contwrench_ros.core.linalg import as_batch as _as_batch
from contwrench_ros.core.robot import Robot

__all__ = [
    "THETA_0",
    "BETA",
    "PoseComponents",
    "pose_components",
    "ConfigurationState",
    "evaluate",
    "as_samples",
    "forward_kinematics",
    "jacobian_x",
    "jacobian_q",
    "joint_values",
    "configuration_from_joint_values",
    "disk_frames",
    "backbone_points",
]

THETA_0 = math.pi / 2
BETA = 2.0 * math.pi / 3.0
_BACKBONE_ANGLES = np.array([0.0, BETA, 2.0 * BETA])
_COS_B = np.cos(_BACKBONE_ANGLES)
_SIN_B = np.sin(_BACKBONE_ANGLES)
_H3 = math.sqrt(3.0) / 2.0
SERIES_LIMIT = 0.05  # |phi| below which Taylor series replace closed forms that lose digits


# ----------------------------------------------------------------- backends
class _Scalar:
    """Operations on Python floats (one sample)."""

    sin = staticmethod(math.sin)
    cos = staticmethod(math.cos)
    sqrt = staticmethod(math.sqrt)
    abs = staticmethod(abs)
    hypot = staticmethod(math.hypot)
    atan2 = staticmethod(math.atan2)

    @staticmethod
    def where(cond: bool, a: float, b: float) -> float:
        return a if cond else b


class _Vector:
    """Operations on numpy vectors (a batch of samples)."""

    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)
    sqrt = staticmethod(np.sqrt)
    abs = staticmethod(np.abs)
    hypot = staticmethod(np.hypot)
    atan2 = staticmethod(np.arctan2)
    where = staticmethod(np.where)


def _horner(coefficients: tuple[float, ...]):
    """Polynomial in x2 = phi^2: sum c_k x2^k."""
    rev = coefficients[::-1]

    def poly(x2):
        acc = rev[0]
        for c in rev[1:]:
            acc = acc * x2 + c
        return acc

    return poly


_K = range(1, 7)
# Series of the arc functions about phi = 0 (enough terms for double precision below SERIES_LIMIT)
_f3_poly = _horner(tuple((-1) ** k / math.factorial(2 * k + 1) for k in range(0, 6)))        # sin p / p
_f1_poly = _horner(tuple((-1) ** (k + 1) / math.factorial(2 * k) for k in _K))              # (1-cos p)/p / p
_g2_poly = _f1_poly                                                                           # (1-cos p)/p^2
_f4_poly = _horner(tuple((-1) ** (k + 1) * 2 * k / math.factorial(2 * k + 1) for k in _K))  # (sin p - p cos p)/p^2 / p
_g1_poly = _horner(tuple((-1) ** (k + 1) / math.factorial(2 * k + 1) for k in _K))          # (p - sin p)/p^2 / p
_dg1_poly = _horner(tuple((-1) ** (k + 1) * (2 * k - 1) / math.factorial(2 * k + 1) for k in _K))
_dg2_poly = _horner(tuple((-1) ** (k + 1) * (2 * k - 2) / math.factorial(2 * k) for k in range(2, 8)))


@dataclass(eq=False)
class SegmentTerms:
    """Per-segment quantities of one segment (floats or vectors)."""

    phi: Any
    sd: Any
    cd: Any
    sp: Any
    cp: Any
    small: Any
    safe: Any
    omc: Any          # 1 - cos phi
    cos_i: tuple      # cos(delta + (i-1) beta), i = 1..3
    sin_i: tuple
    a: Any            # kappa phi - theta_c (25)
    p: tuple          # end disk in {b_t}
    R: tuple          # b_t R g_t (4), row-major
    jv: tuple         # (J_v theta column, J_v delta column), each a 3-tuple, {b_t}
    jw: tuple


@dataclass(eq=False)
class PoseComponents:
    """Kinematics of one sample or one batch, component by component.

    ``segments[t]`` holds the single-segment terms; ``R_base[t]`` is
    ``b1 R b_t`` (None for the identity of segment 1), ``P_base[t]`` /
    ``P_end[t]`` the base / end disk centres in {b1}; ``v_end[t]`` and
    ``w[t]`` the columns of segment t's twist of its own end disk in {b1};
    ``jx`` the 2n columns of J_nx (6-tuples) at the reference point.
    """

    xp: Any
    robot: Robot
    segments: list
    R_base: list
    P_base: list
    P_end: list
    P_tip: tuple
    P_ref: tuple
    v_end: list
    w: list
    jx: list

    @cached_property
    def R_tip(self) -> tuple:
        """``b1 R g_n``, the distal end disk's rotation: composed on first use (the estimator needs it
        only with a tool offset)."""
        return _mm(self.R_base[-1], self.segments[-1].R)


def _arc_closed(phi, sp, cp, omc, safe):
    """Closed forms: sin p/p, (1-cos p)/p, (1-cos p)/p^2, (sin p - p cos p)/p^2."""
    safe2 = safe * safe
    return sp / safe, omc / safe, omc / safe2, (sp - phi * cp) / safe2


def _arc_series(phi):
    """The same four functions by their Taylor series (|phi| < SERIES_LIMIT)."""
    p2 = phi * phi
    return _f3_poly(p2), phi * _f1_poly(p2), _g2_poly(p2), phi * _f4_poly(p2)


def _arc_functions(vector: bool, phi, sp, cp, omc):
    """Arc functions of the bending angle and the divisor used (phi, or 1 near 0)."""
    if not vector:
        if abs(phi) < SERIES_LIMIT:
            return _arc_series(phi), 1.0, True
        return _arc_closed(phi, sp, cp, omc, phi), phi, False
    small = np.abs(phi) < SERIES_LIMIT
    if not small.any():
        return _arc_closed(phi, sp, cp, omc, phi), phi, small
    safe = np.where(small, 1.0, phi)
    values = [np.array(v, dtype=float) for v in _arc_closed(phi, sp, cp, omc, safe)]
    for v, series in zip(values, _arc_series(phi[small])):
        v[small] = series
    return tuple(values), safe, small


def _segment_terms(xp, vector: bool, theta, delta, L, kappa, theta_c) -> SegmentTerms:
    phi = THETA_0 - theta
    sp, cp = xp.sin(phi), xp.cos(phi)
    sd, cd = xp.sin(delta), xp.cos(delta)
    h = xp.sin(0.5 * phi)
    omc = 2.0 * h * h
    (f3, f1, g2, f4), safe, small = _arc_functions(vector, phi, sp, cp, omc)
    f2 = g2 - f3
    zero = 0.0 * phi
    Lf1 = L * f1
    p = (Lf1 * cd, -Lf1 * sd, L * f3)
    cs_omc = cd * sd * omc
    R = (cd * cd * cp + sd * sd, cs_omc, cd * sp,
         cs_omc, sd * sd * cp + cd * cd, -sd * sp,
         -cd * sp, sd * sp, cp)
    Lf2 = L * f2
    jv = ((Lf2 * cd, -Lf2 * sd, L * f4), (-Lf1 * sd, -Lf1 * cd, zero))
    jw = ((-sd, -cd, zero), (cd * sp, -sd * sp, cp - 1.0))
    hs, hc = _H3 * sd, _H3 * cd
    cos_i = (cd, -0.5 * cd - hs, -0.5 * cd + hs)
    sin_i = (sd, -0.5 * sd + hc, -0.5 * sd - hc)
    a = kappa * phi - theta_c
    return SegmentTerms(phi, sd, cd, sp, cp, small, safe, omc, cos_i, sin_i, a, p, R, jv, jw)


def pose_components(robot: Robot, psi_columns, tool_offset=None, vector: bool | None = None) -> PoseComponents:
    """Kinematics from the 2n configuration components (floats or equal-length vectors).

    Builds the single-segment terms (1), (3), (4), stacks them (5)-(8): the
    column block of segment t is ``[R_t (J_tv - (p_t->ref)^ J_tw); R_t J_tw]``
    with ``R_t = b1 R b_t`` and ``p_t->ref`` from segment t's end disk to the
    reference point.
    """
    if vector is None:
        vector = isinstance(psi_columns[0], np.ndarray)
    xp = _Vector if vector else _Scalar
    segments = []
    R_base, P_base, P_end, v_end, w = [], [], [], [], []
    R = None
    P = (0.0, 0.0, 0.0)
    for t, const in enumerate(robot.segment_constants):
        seg = _segment_terms(xp, vector, psi_columns[2 * t], psi_columns[2 * t + 1],
                             const.lengths, const.kappas, const.theta_cs)
        segments.append(seg)
        R_base.append(R)
        P_base.append(P)
        if R is None:  # segment 1: {b1} itself
            P = _add(P, seg.p)
            P_end.append(P)
            v_end.append(seg.jv)
            w.append(seg.jw)
            R = seg.R
            continue
        # the products of _mv / _mm written out (same order of operations, no calls)
        r0, r1, r2, r3, r4, r5, r6, r7, r8 = R
        cols = []
        for x, y, z in (seg.p, seg.jv[0], seg.jv[1], seg.jw[0], seg.jw[1]):
            cols.append((r0 * x + r1 * y + r2 * z, r3 * x + r4 * y + r5 * z, r6 * x + r7 * y + r8 * z))
        P = _add(P, cols[0])
        P_end.append(P)
        v_end.append((cols[1], cols[2]))
        w.append((cols[3], cols[4]))
        if t + 1 < robot.n_segments:  # the tip's own rotation is composed on demand (R_tip)
            R = _mm(R, seg.R)
    pose = PoseComponents(xp, robot, segments, R_base, P_base, P_end, P, P, v_end, w, [])
    if tool_offset is not None and any(float(c) != 0.0 for c in tool_offset):
        pose.P_ref = _add(P, _mv(pose.R_tip, tuple(float(c) for c in tool_offset)))
    px, py, pz = pose.P_ref
    for t in range(robot.n_segments):
        e = P_end[t]
        a0, a1, a2 = px - e[0], py - e[1], pz - e[2]  # arm from segment t's end disk to the reference
        for (v0, v1, v2), wc in zip(v_end[t], w[t]):
            w0, w1, w2 = wc  # v + w x arm, then w
            pose.jx.append((v0 + (w1 * a2 - w2 * a1), v1 + (w2 * a0 - w0 * a2), v2 + (w0 * a1 - w1 * a0),
                            w0, w1, w2))
    return pose


def joint_forces_projection(pose: PoseComponents, tau) -> list:
    """``J_nq^T tau`` (2n components) using the block structure of (10), (26).

    With ``S_ki = sum_{t >= k} r_t tau_ti``: the theta entry of segment k is
    ``kappa_k sum_i cos(delta_ki) S_ki`` and the delta entry
    ``a_k sum_i sin(delta_ki) S_ki``.
    """
    robot = pose.robot
    n = robot.n_segments
    out = [None] * (2 * n)
    S = None
    for k in range(n - 1, -1, -1):
        const = robot.segment_constants[k]
        r = const.radii
        own = (r * tau[3 * k], r * tau[3 * k + 1], r * tau[3 * k + 2])
        S = own if S is None else _add(S, own)
        seg = pose.segments[k]
        out[2 * k] = const.kappas * _dot(seg.cos_i, S)
        out[2 * k + 1] = seg.a * _dot(seg.sin_i, S)
    return out


# --------------------------------------------------------------- array API
def _stack(components, N: int) -> np.ndarray:
    """Stack vector/scalar components along a new last axis: (N, k)."""
    return np.stack([np.broadcast_to(np.asarray(c, float), (N,)) for c in components], axis=-1)


@dataclass(eq=False)
class ConfigurationState:
    """A batch of poses with array views (N, ...) of the kinematic quantities.

    ``pose`` holds the component form (vectors over the N samples);
    ``batch_shape`` restores the caller's shape.
    """

    robot: Robot
    psi: np.ndarray  # (N, 2n)
    batch_shape: tuple[int, ...]
    tool_offset: np.ndarray  # (3,) in the distal end-disk frame

    @cached_property
    def pose(self) -> PoseComponents:
        cols = [np.ascontiguousarray(self.psi[:, j]) for j in range(self.robot.n_config)]
        return pose_components(self.robot, cols, self.tool_offset, vector=True)

    @property
    def N(self) -> int:
        return self.psi.shape[0]

    @property
    def phi(self) -> np.ndarray:
        """Bending angles ``phi_t = theta_0 - theta_tL``, (N, n)."""
        return _stack([s.phi for s in self.pose.segments], self.N)

    @cached_property
    def jacobian_x(self) -> np.ndarray:
        """Stacked J_nx, general form of (6) and (8): (N, 6, 2n), twist in {b1}."""
        N = self.N
        return np.stack([_stack(col, N) for col in self.pose.jx], axis=-1)

    @cached_property
    def jacobian_q(self) -> np.ndarray:
        """Coupled J_nq (10) from corrected J_tqpsi (26): (N, 3n, 2n)."""
        robot = self.robot
        n, N = robot.n_segments, self.N
        J = np.zeros((N, 3 * n, 2 * n))
        for k, seg in enumerate(self.pose.segments):
            theta_col = _stack([robot.kappas[k] * c for c in seg.cos_i], N)
            delta_col = _stack([seg.a * s for s in seg.sin_i], N)
            for t in range(k, n):
                r = robot.radii[t]
                J[:, 3 * t:3 * t + 3, 2 * k] = r * theta_col
                J[:, 3 * t:3 * t + 3, 2 * k + 1] = r * delta_col
        return J

    @cached_property
    def joint_values(self) -> np.ndarray:
        """Actuator displacements q (coupled, (10)), (N, 3n), in metres."""
        robot = self.robot
        N = self.N
        q = np.zeros((N, robot.n_joints))
        shortening = np.zeros((N, 3))
        for t, seg in enumerate(self.pose.segments):
            shortening = shortening - _stack(seg.cos_i, N) * np.asarray(seg.a)[..., None]
            q[:, 3 * t:3 * t + 3] = robot.radii[t] * shortening
        return q

    @cached_property
    def tip_position(self) -> np.ndarray:
        return _stack(self.pose.P_tip, self.N)

    @cached_property
    def tip_rotation(self) -> np.ndarray:
        return _stack(self.pose.R_tip, self.N).reshape(self.N, 3, 3)

    @cached_property
    def reference_point(self) -> np.ndarray:
        return _stack(self.pose.P_ref, self.N)

    @cached_property
    def base_positions(self) -> np.ndarray:
        return np.stack([_stack(p, self.N) for p in self.pose.P_base], axis=1)

    @cached_property
    def base_rotations(self) -> np.ndarray:
        eye = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
        mats = [_stack(eye if R is None else R, self.N).reshape(self.N, 3, 3) for R in self.pose.R_base]
        return np.stack(mats, axis=1)

    def restore(self, arr: np.ndarray) -> np.ndarray:
        """Reshape a flat-sample array back to the caller's batch shape."""
        return arr.reshape(self.batch_shape + arr.shape[1:])


def evaluate(robot: Robot, psi, tool_offset=None) -> ConfigurationState:
    """Evaluate a batch of configurations ``psi (..., 2n)`` for reuse."""
    flat, shape = _as_batch(robot, psi, robot.n_config, "psi")
    offset = np.zeros(3) if tool_offset is None else np.asarray(tool_offset, float).reshape(3)
    return ConfigurationState(robot, flat, shape, offset)


def forward_kinematics(robot: Robot, psi, tool_offset=None) -> tuple[np.ndarray, np.ndarray]:
    """Position (..., 3) and rotation (..., 3, 3) of the distal end disk in {b1}.

    With ``tool_offset`` (a point in the distal end-disk frame, e.g. the
    paper's 25 mm probe ``[0, 0, 0.025]``) the position is that of the tool
    point; the rotation is the end disk's.
    """
    state = evaluate(robot, psi, tool_offset)
    return state.restore(state.reference_point), state.restore(state.tip_rotation)


def jacobian_x(robot: Robot, psi, tool_offset=None) -> np.ndarray:
    """J_nx (general (6), (8)): twist of the end disk (or tool point) in {b1}, (..., 6, 2n)."""
    state = evaluate(robot, psi, tool_offset)
    return state.restore(state.jacobian_x)


def jacobian_q(robot: Robot, psi) -> np.ndarray:
    """Coupled J_nq (10) with corrections (26), (..., 3n, 2n)."""
    state = evaluate(robot, psi)
    return state.restore(state.jacobian_q)


def joint_values(robot: Robot, psi) -> np.ndarray:
    """Backbone displacements q (..., 3n) [m], ``q_ti = L_ti - L_t`` summed over the coupling."""
    state = evaluate(robot, psi)
    return state.restore(state.joint_values)


def configuration_from_joint_values(robot: Robot, q, return_common_mode: bool = False):
    """Inverse of :func:`joint_values`: psi (..., 2n) from q (..., 3n), closed form.

    Segment by segment from the base, the displacement that proximal segments
    impose on the backbones of segment t (coupling (10)) is removed, then
    ``a cos(delta) = -2/(3r) sum_i q_i cos((i-1) beta)`` and
    ``a sin(delta) = 2/(3r) sum_i q_i sin((i-1) beta)`` give
    ``a = kappa phi - theta_c >= 0`` and delta.  The branch ``a >= 0`` is taken
    (for theta_c > 0, bending angles below ``theta_c / kappa`` are not
    distinguishable from the model; with the ideal model the map is exact).
    A straight segment (a = 0) gets delta = 0.  The common mode of each
    segment's three displacements (which the model cannot produce) is ignored;
    with ``return_common_mode`` it is returned, (..., n), in metres.
    """
    flat, shape = _as_batch(robot, q, robot.n_joints, "q")
    N = flat.shape[0]
    if N == 1:
        psi, common = _configuration_components(robot, flat[0].tolist(), _Scalar)
        psi, common = np.array(psi, dtype=float)[None], np.array(common, dtype=float)[None]
    else:
        psi, common = _configuration_components(robot, [flat[:, j] for j in range(robot.n_joints)], _Vector)
        psi, common = _stack(psi, N), _stack(common, N)
    psi = psi.reshape(shape + (robot.n_config,))
    if return_common_mode:
        return psi, common.reshape(shape + (robot.n_segments,))
    return psi


def _configuration_components(robot: Robot, q: list, xp) -> tuple[list, list]:
    """The closed-form inverse map on components (floats or vectors); see above."""
    psi, common = [], []
    shortening = (0.0, 0.0, 0.0)  # sum over proximal k of -cos(delta_ki) a_k (per unit radius)
    for t, const in enumerate(robot.segment_constants):
        r = const.radii
        own = [q[3 * t + i] / r - shortening[i] for i in range(3)]  # this segment's -cos(delta_i) a
        common.append(r * (own[0] + own[1] + own[2]) / 3.0)
        a_cos = -2.0 * (own[0] - 0.5 * own[1] - 0.5 * own[2]) / 3.0  # sum_i own_i cos((i-1) beta)
        a_sin = 2.0 * _H3 * (own[1] - own[2]) / 3.0                    # sum_i own_i sin((i-1) beta)
        a = xp.hypot(a_cos, a_sin)
        delta = xp.where(a > 0.0, xp.atan2(a_sin, a_cos), 0.0)
        psi += [THETA_0 - (a + const.theta_cs) / const.kappas, delta]
        # cos(delta + (i-1) beta) a, from a cos(delta) and a sin(delta)
        ca = (a_cos, -0.5 * a_cos - _H3 * a_sin, -0.5 * a_cos + _H3 * a_sin)
        shortening = tuple(shortening[i] - ca[i] for i in range(3))
    return psi, common


def disk_frames(robot: Robot, psi) -> tuple[np.ndarray, np.ndarray]:
    """Positions (..., n+1, 3) and rotations (..., n+1, 3, 3) of all disks, base first."""
    state = evaluate(robot, psi)
    P = np.concatenate([state.base_positions, state.tip_position[:, None]], axis=1)
    R = np.concatenate([state.base_rotations, state.tip_rotation[:, None]], axis=1)
    return state.restore(P), state.restore(R)


def backbone_points(robot: Robot, psi, points_per_segment: int = 20) -> np.ndarray:
    """Points along the primary backbone (..., n * points_per_segment + 1, 3), for plots."""
    state = evaluate(robot, psi)
    N = state.N
    s = np.linspace(0.0, 1.0, points_per_segment + 1)[1:]  # fraction of each segment
    parts = [np.zeros((N, 1, 3))]
    R_base = state.base_rotations
    P_base = state.base_positions
    for t, seg in enumerate(state.pose.segments):
        phi = np.broadcast_to(np.asarray(seg.phi, float), (N,))
        delta = np.arctan2(np.broadcast_to(np.asarray(seg.sd, float), (N,)),
                           np.broadcast_to(np.asarray(seg.cd, float), (N,)))
        local, _ = arc_frames(phi, delta, robot.lengths[t], s, rotations=False)  # (N, m, 3)
        parts.append(np.einsum("nij,nmj->nmi", R_base[:, t], local) + P_base[:, t, None])
    return state.restore(np.concatenate(parts, axis=1))
