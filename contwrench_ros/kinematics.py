"""Kinematics of n-segment continuum robots, eqs. (1)-(10) and (25)-(26).

Conventions (``shared/design/model.md``): ``psi = [theta_1L, delta_1, ...]``,
``theta_0 = pi/2`` is straight, ``phi_t = theta_0 - theta_tL`` the bending
angle.  Segment t bends toward ``[cos delta, -sin delta, 0]`` of its base disk
frame {b_t}; secondary backbone i sits at angle ``(i-1) beta``,
``beta = 2 pi / 3``.  Twists are ``[v; w]`` of the distal end disk (or of a
tool point), both in {b1}.

Every function takes ``psi`` with any leading batch shape ``(..., 2n)`` and
returns arrays with the same leading shape: one implementation serves a single
sample and a batch of millions, so the two cannot disagree.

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

import numpy as np

from .robot import Robot

__all__ = [
    "THETA_0",
    "BETA",
    "ConfigurationState",
    "evaluate",
    "forward_kinematics",
    "jacobian_x",
    "jacobian_q",
    "joint_values",
    "configuration_from_joint_values",
    "disk_frames",
    "backbone_points",
    "skew",
]

THETA_0 = math.pi / 2
BETA = 2.0 * math.pi / 3.0
_BACKBONE_ANGLES = np.array([0.0, BETA, 2.0 * BETA])
_COS_B = np.cos(_BACKBONE_ANGLES)
_SIN_B = np.sin(_BACKBONE_ANGLES)
_SERIES_LIMIT = 0.1  # |phi| below which Taylor series replace the closed forms


def _series(coefficients: list[float], power0: int):
    """Taylor series in phi: sum c_k phi^(power0 + 2k), evaluated by Horner."""
    coeffs = np.array(coefficients[::-1])

    def evaluate_series(phi: np.ndarray) -> np.ndarray:
        x2 = phi * phi
        acc = np.full_like(phi, coeffs[0])
        for c in coeffs[1:]:
            acc = acc * x2 + c
        return acc * phi**power0 if power0 else acc

    return evaluate_series


_K = range(1, 9)
# f4 = (sin p - p cos p) / p^2,  g1 = (p - sin p) / p^2 and the derivatives of
# g1 and g2 = (1 - cos p) / p^2; these lose digits near p = 0 in closed form.
_f4_series = _series([(-1) ** (k + 1) * 2 * k / math.factorial(2 * k + 1) for k in _K], 1)
_g1_series = _series([(-1) ** (k + 1) / math.factorial(2 * k + 1) for k in _K], 1)
_dg1_series = _series([(-1) ** (k + 1) * (2 * k - 1) / math.factorial(2 * k + 1) for k in _K], 0)
_dg2_series = _series([(-1) ** (k + 1) * (2 * k - 2) / math.factorial(2 * k) for k in range(2, 10)], 1)


def _sinc(phi: np.ndarray, sp: np.ndarray, small: np.ndarray, safe: np.ndarray):
    """sin(p)/p, (1-cos p)/p and (1-cos p)/p^2 without cancellation."""
    half = np.sin(0.5 * phi)
    one_minus_cos = 2.0 * half * half
    f3 = np.where(small, 1.0 - phi * phi / 6.0 + phi**4 / 120.0 - phi**6 / 5040.0, sp / safe)
    f1 = np.where(small, phi * (0.5 - phi * phi / 24.0 + phi**4 / 720.0 - phi**6 / 40320.0),
                  one_minus_cos / safe)
    g2 = np.where(small, 0.5 - phi * phi / 24.0 + phi**4 / 720.0 - phi**6 / 40320.0,
                  one_minus_cos / (safe * safe))
    return f1, f3, g2, one_minus_cos


def skew(v: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix ``(v)^`` with ``skew(a) @ b == cross(a, b)``."""
    v = np.asarray(v, float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def _as_batch(robot: Robot, values, size: int, what: str) -> tuple[np.ndarray, tuple[int, ...]]:
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != size:
        raise ValueError(f"{what}: expected {size} values per sample for a {robot.n_segments}-segment robot, "
                         f"got shape {arr.shape}")
    return arr.reshape(-1, size), arr.shape[:-1]


@dataclass(eq=False)
class ConfigurationState:
    """Everything the statics and the estimator need about one batch of poses.

    Built once by :func:`evaluate`; the properties are computed on first use.
    Arrays carry a flat sample axis ``N`` first; ``batch_shape`` restores the
    caller's shape.
    """

    robot: Robot
    psi: np.ndarray  # (N, 2n)
    batch_shape: tuple[int, ...]
    tool_offset: np.ndarray  # (3,) in the distal end-disk frame

    # ---- per-segment terms, shape (N, n)
    @cached_property
    def _terms(self) -> dict[str, np.ndarray]:
        theta = self.psi[:, 0::2]
        delta = self.psi[:, 1::2]
        phi = THETA_0 - theta
        small = np.abs(phi) < _SERIES_LIMIT
        safe = np.where(small, 1.0, phi)
        sp, cp = np.sin(phi), np.cos(phi)
        sd, cd = np.sin(delta), np.cos(delta)
        f1, f3, g2, one_minus_cos = _sinc(phi, sp, small, safe)
        f4 = np.where(small, _f4_series(phi), (sp - phi * cp) / (safe * safe))
        return dict(phi=phi, delta=delta, small=small, safe=safe, sp=sp, cp=cp, sd=sd, cd=cd,
                    f1=f1, f2=g2 - f3, f3=f3, f4=f4, g2=g2, omc=one_minus_cos)

    @property
    def phi(self) -> np.ndarray:
        """Bending angles ``phi_t = theta_0 - theta_tL``, shape (N, n)."""
        return self._terms["phi"]

    @cached_property
    def local_position(self) -> np.ndarray:
        """End disk of each segment in its base frame {b_t}, (N, n, 3)."""
        k = self._terms
        L = self.robot.lengths
        return np.stack([L * k["cd"] * k["f1"], -L * k["sd"] * k["f1"], L * k["f3"]], axis=-1)

    @cached_property
    def local_rotation(self) -> np.ndarray:
        """``b_t R g_t = Rz(-delta) Ry(phi) Rz(delta)`` (4), (N, n, 3, 3)."""
        k = self._terms
        c, s, sp, cp = k["cd"], k["sd"], k["sp"], k["cp"]
        omc = k["omc"]
        R = np.empty(c.shape + (3, 3))
        R[..., 0, 0] = c * c * cp + s * s
        R[..., 0, 1] = c * s * omc
        R[..., 0, 2] = c * sp
        R[..., 1, 0] = c * s * omc
        R[..., 1, 1] = s * s * cp + c * c
        R[..., 1, 2] = -s * sp
        R[..., 2, 0] = -c * sp
        R[..., 2, 1] = s * sp
        R[..., 2, 2] = cp
        return R

    @cached_property
    def local_jacobian(self) -> np.ndarray:
        """Single-segment J_txpsi (1): rows [v; w] in {b_t}, cols d/d[theta_L, delta]; (N, n, 6, 2)."""
        k = self._terms
        L = self.robot.lengths
        c, s = k["cd"], k["sd"]
        J = np.zeros(c.shape + (6, 2))
        J[..., 0, 0] = L * c * k["f2"]
        J[..., 1, 0] = -L * s * k["f2"]
        J[..., 2, 0] = L * k["f4"]
        J[..., 0, 1] = -L * s * k["f1"]
        J[..., 1, 1] = -L * c * k["f1"]
        J[..., 3, 0] = -s
        J[..., 4, 0] = -c
        J[..., 3, 1] = c * k["sp"]
        J[..., 4, 1] = -s * k["sp"]
        J[..., 5, 1] = k["cp"] - 1.0
        return J

    # ---- chain of segments (5)-(8)
    @cached_property
    def _chain(self) -> dict[str, np.ndarray]:
        n = self.robot.n_segments
        N = self.psi.shape[0]
        p_loc, R_loc = self.local_position, self.local_rotation
        R_base = np.empty((N, n, 3, 3))
        P_base = np.empty((N, n, 3))
        R = np.broadcast_to(np.eye(3), (N, 3, 3))
        P = np.zeros((N, 3))
        for t in range(n):
            R_base[:, t], P_base[:, t] = R, P
            P = P + np.einsum("nij,nj->ni", R, p_loc[:, t])
            R = R @ R_loc[:, t]
        P_end = np.concatenate([P_base[:, 1:], P[:, None]], axis=1)
        return dict(R_base=R_base, P_base=P_base, P_end=P_end, R_tip=R, P_tip=P)

    @property
    def base_rotations(self) -> np.ndarray:
        """``b1 R b_t`` for every segment, (N, n, 3, 3)."""
        return self._chain["R_base"]

    @property
    def base_positions(self) -> np.ndarray:
        """Base disk centre of every segment in {b1}, (N, n, 3)."""
        return self._chain["P_base"]

    @property
    def end_positions(self) -> np.ndarray:
        """End disk centre of every segment in {b1}, (N, n, 3)."""
        return self._chain["P_end"]

    @property
    def tip_rotation(self) -> np.ndarray:
        """``b1 R g_n``, orientation of the distal end disk, (N, 3, 3)."""
        return self._chain["R_tip"]

    @property
    def tip_position(self) -> np.ndarray:
        """Distal end-disk centre in {b1}, (N, 3)."""
        return self._chain["P_tip"]

    @cached_property
    def reference_point(self) -> np.ndarray:
        """Point about which wrenches are taken: end disk, or tool point, (N, 3)."""
        if not np.any(self.tool_offset):
            return self.tip_position
        return self.tip_position + self.tip_rotation @ self.tool_offset

    @cached_property
    def jacobian_x(self) -> np.ndarray:
        """Stacked J_nx, general form of (6) and (8): (N, 6, 2n), twist in {b1}."""
        J = self.local_jacobian
        R_base = self.base_rotations
        Jv = R_base @ J[..., :3, :]
        Jw = R_base @ J[..., 3:, :]
        arm = self.reference_point[:, None, :] - self.end_positions  # (N, n, 3)
        # (w x arm) = -(arm)^ w : moves the twist from segment end to reference point
        Jv = Jv + np.cross(Jw, arm[..., :, None], axisa=-2, axisb=-2, axisc=-2)
        out = np.concatenate([Jv, Jw], axis=-2)  # (N, n, 6, 2)
        return out.transpose(0, 2, 1, 3).reshape(out.shape[0], 6, -1)

    # ---- joint space (2), (3), (9), (10), (25), (26)
    @cached_property
    def _joint_terms(self) -> dict[str, np.ndarray]:
        k = self._terms
        robot = self.robot
        angle = k["delta"][..., None] + _BACKBONE_ANGLES  # (N, n, 3)
        cos_i, sin_i = np.cos(angle), np.sin(angle)
        a = robot.kappas * k["phi"] - robot.theta_cs  # corrected bending (25)
        return dict(cos_i=cos_i, sin_i=sin_i, a=a)

    @property
    def corrected_bending(self) -> np.ndarray:
        """``kappa_t phi_t - theta_tc`` of (25), (N, n)."""
        return self._joint_terms["a"]

    @cached_property
    def segment_length_changes(self) -> np.ndarray:
        """``-cos(delta_ti) a_t`` per unit radius for each segment's own angles, (N, n, 3)."""
        j = self._joint_terms
        return -j["cos_i"] * j["a"][..., None]

    @cached_property
    def joint_values(self) -> np.ndarray:
        """Actuator displacements q (coupled, (10)), (N, 3n), in metres."""
        # backbone i of segment t shortens in every segment k <= t it runs through
        cumulative = np.cumsum(self.segment_length_changes, axis=1)  # (N, n, 3)
        q = self.robot.radii[:, None] * cumulative
        return q.reshape(q.shape[0], -1)

    @cached_property
    def jacobian_q(self) -> np.ndarray:
        """Coupled J_nq (10) from corrected J_tqpsi (26): (N, 3n, 2n)."""
        j = self._joint_terms
        robot = self.robot
        n = robot.n_segments
        block = np.stack([robot.kappas[:, None] * j["cos_i"], j["a"][..., None] * j["sin_i"]], axis=-1)
        mask = np.tril(np.ones((n, n)))  # block (t, k) present for k <= t
        scale = robot.radii[:, None] * mask  # (t, k)
        full = scale[None, :, None, :, None, None] * block[:, None, None, :, :, :]
        # full: (N, t, 1, k, 3, 2) -> (N, t, 3, k, 2)
        full = full[:, :, 0].transpose(0, 1, 3, 2, 4)
        N = full.shape[0]
        return full.reshape(N, 3 * n, 2 * n)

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
    n = robot.n_segments
    N = flat.shape[0]
    q3 = flat.reshape(N, n, 3)
    psi = np.empty((N, 2 * n))
    common = np.empty((N, n))
    shortening = np.zeros((N, 3))  # sum over proximal k of -cos(delta_ki) a_k (per unit radius)
    for t in range(n):
        r = robot.radii[t]
        own = q3[:, t] / r - shortening  # this segment's own -cos(delta_i) a
        common[:, t] = r * own.mean(axis=1)
        c = own @ _COS_B
        s = own @ _SIN_B
        a_cos = -2.0 * c / 3.0
        a_sin = 2.0 * s / 3.0
        a = np.hypot(a_cos, a_sin)
        delta = np.where(a > 0.0, np.arctan2(a_sin, a_cos), 0.0)
        phi = (a + robot.theta_cs[t]) / robot.kappas[t]
        psi[:, 2 * t] = THETA_0 - phi
        psi[:, 2 * t + 1] = delta
        shortening = shortening - np.cos(delta[:, None] + _BACKBONE_ANGLES) * a[:, None]
    psi = psi.reshape(shape + (2 * n,))
    if return_common_mode:
        return psi, common.reshape(shape + (n,))
    return psi


def disk_frames(robot: Robot, psi) -> tuple[np.ndarray, np.ndarray]:
    """Positions (..., n+1, 3) and rotations (..., n+1, 3, 3) of all disks, base first."""
    state = evaluate(robot, psi)
    P = np.concatenate([state.base_positions, state.tip_position[:, None]], axis=1)
    R = np.concatenate([state.base_rotations, state.tip_rotation[:, None]], axis=1)
    return state.restore(P), state.restore(R)


def backbone_points(robot: Robot, psi, points_per_segment: int = 20) -> np.ndarray:
    """Points along the primary backbone (..., n * points_per_segment + 1, 3), for plots."""
    state = evaluate(robot, psi)
    k = state._terms
    s = np.linspace(0.0, 1.0, points_per_segment + 1)[1:]  # fraction of each segment
    L = robot.lengths
    phi_s = k["phi"][..., None] * s  # (N, n, m)
    small = np.abs(phi_s) < 1e-9
    safe = np.where(small, 1.0, phi_s)
    lateral = np.where(small, 0.5 * phi_s, (1.0 - np.cos(phi_s)) / safe) * (L[:, None] * s)
    axial = np.where(small, 1.0, np.sin(phi_s) / safe) * (L[:, None] * s)
    local = np.stack([k["cd"][..., None] * lateral, -k["sd"][..., None] * lateral, axial], axis=-1)
    world = np.einsum("ntij,ntmj->ntmi", state.base_rotations, local) + state.base_positions[:, :, None]
    N = world.shape[0]
    pts = np.concatenate([np.zeros((N, 1, 3)), world.reshape(N, -1, 3)], axis=1)
    return state.restore(pts)
