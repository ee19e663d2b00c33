"""The linear system (15) of one sample on Python floats: the estimator's fast path.

The wrench estimator node solves one joint-force sample at a time, at up to
1 kHz. The component formulas of :mod:`~contwrench_ros.models.constant_curvature.kinematics` and
:mod:`~contwrench_ros.models.constant_curvature.statics` (``pose_components``, ``pose_energy_gradient``,
``joint_forces_projection``) run on floats for one sample, but their
generality (a container for every intermediate, helper calls, the vector
backend) costs more than the arithmetic itself. :func:`system_one` evaluates
the same formulas, (1)-(8) for J_nx, (14)/(25) for grad E and (10)/(26) for
``J_nq^T tau``, in the same order of operations, written out on local
variables. Its results equal the component path's bit for bit (a test checks
this over random poses, tool offsets and the nested-backbone option); the
component path stays the reference, and robots with gravity use it.
"""
from __future__ import annotations

import math
from typing import Sequence

from contwrench_ros.models.constant_curvature.kinematics import _H3, SERIES_LIMIT, THETA_0, _arc_series
from contwrench_ros.core.robot import Robot

__all__ = ["system_one"]

_sin, _cos = math.sin, math.cos


def system_one(robot: Robot, psi: Sequence[float], tau: Sequence[float],
               tool_offset: Sequence[float] | None = None) -> tuple[list, list, list] | None:
    """Entries of ``J_nx^T`` (2n x 6, row by row), ``grad E - J_nq^T tau`` (2n) and the C_k rows (6n).

    The same triple as the estimator's component path for one sample; None
    for a robot with gravity (that term is left to the component path).
    """
    if robot.has_gravity:
        return None
    n = robot.n_segments
    rhs: list = [0.0] * (2 * n)
    rows: list = []
    ends, twists, cos_sin = [], [], []
    tool = tool_offset is not None and any(float(c) != 0.0 for c in tool_offset)
    R = None
    px = py = pz = 0.0
    for t, const in enumerate(robot.segment_constants):
        L, kappa = const.lengths, const.kappas
        phi = THETA_0 - psi[2 * t]
        delta = psi[2 * t + 1]
        sp, cp = _sin(phi), _cos(phi)
        sd, cd = _sin(delta), _cos(delta)
        h = _sin(0.5 * phi)
        omc = 2.0 * h * h
        if abs(phi) < SERIES_LIMIT:
            f3, f1, g2, f4 = _arc_series(phi)
        else:
            safe2 = phi * phi
            f3, f1, g2, f4 = sp / phi, omc / phi, omc / safe2, (sp - phi * cp) / safe2
        f2 = g2 - f3
        zero = 0.0 * phi
        Lf1 = L * f1
        Lf2 = L * f2
        hs, hc = _H3 * sd, _H3 * cd
        c1, c2, c3 = cd, -0.5 * cd - hs, -0.5 * cd + hs
        s1, s2, s3 = sd, -0.5 * sd + hc, -0.5 * sd - hc
        a = kappa * phi - const.theta_cs
        cos_sin.append((c1, c2, c3, s1, s2, s3, a))
        rows += [kappa * c1, kappa * c2, kappa * c3, a * s1, a * s2, a * s3]
        # segment terms (1), (3), (4) in {b_t}: end disk p, twist columns jv / jw, rotation
        vectors = ((Lf1 * cd, -Lf1 * sd, L * f3),
                   (Lf2 * cd, -Lf2 * sd, L * f4), (-Lf1 * sd, -Lf1 * cd, zero),
                   (-sd, -cd, zero), (cd * sp, -sd * sp, cp - 1.0))
        rotate = t + 1 < n or tool  # b1 R b_t+1: the last segment's only for a tool offset
        if rotate:
            cs_omc = cd * sd * omc
            Rt = (cd * cd * cp + sd * sd, cs_omc, cd * sp,
                  cs_omc, sd * sd * cp + cd * cd, -sd * sp,
                  -cd * sp, sd * sp, cp)
        if R is None:  # segment 1: {b1} itself
            (qx, qy, qz), v0, v1, w0, w1 = vectors
            if rotate:
                R = Rt
        else:  # into {b1}: b1 R b_t times each vector, then b1 R b_t+1
            r0, r1, r2, r3, r4, r5, r6, r7, r8 = R
            (qx, qy, qz), v0, v1, w0, w1 = [
                (r0 * x + r1 * y + r2 * z, r3 * x + r4 * y + r5 * z, r6 * x + r7 * y + r8 * z)
                for x, y, z in vectors]
            if rotate:
                b0, b1, b2, b3, b4, b5, b6, b7, b8 = Rt
                R = (r0 * b0 + r1 * b3 + r2 * b6, r0 * b1 + r1 * b4 + r2 * b7, r0 * b2 + r1 * b5 + r2 * b8,
                     r3 * b0 + r4 * b3 + r5 * b6, r3 * b1 + r4 * b4 + r5 * b7, r3 * b2 + r4 * b5 + r5 * b8,
                     r6 * b0 + r7 * b3 + r8 * b6, r6 * b1 + r7 * b4 + r8 * b7, r6 * b2 + r7 * b5 + r8 * b8)
        px, py, pz = px + qx, py + qy, pz + qz
        ends.append((px, py, pz))
        twists.append(((v0, w0), (v1, w1)))
        # elastic grad E (14) with the lengths (25), as statics._elastic
        half_phi2 = 0.5 * phi * phi
        ei_p = const.ei_primary
        dphi = ei_p / L * phi
        ddelta = 0.0 * phi
        for r, ei in robot.bending_backbones[t]:
            for c, s in ((c1, s1), (c2, s2), (c3, s3)):
                inv_len = 1.0 / (L - r * c * a)
                w = ei * inv_len
                u = w * inv_len * half_phi2 * r
                dphi = dphi + w * phi + u * c * kappa
                ddelta = ddelta - u * s * a
        rhs[2 * t] = -dphi
        rhs[2 * t + 1] = ddelta
    if tool:
        ox, oy, oz = (float(c) for c in tool_offset)
        r0, r1, r2, r3, r4, r5, r6, r7, r8 = R
        px, py, pz = (px + (r0 * ox + r1 * oy + r2 * oz), py + (r3 * ox + r4 * oy + r5 * oz),
                      pz + (r6 * ox + r7 * oy + r8 * oz))
    # J_nq^T tau (10), (26), from the distal segment back, as kinematics.joint_forces_projection
    S0 = S1 = S2 = None
    for k in range(n - 1, -1, -1):
        const = robot.segment_constants[k]
        r = const.radii
        o0, o1, o2 = r * tau[3 * k], r * tau[3 * k + 1], r * tau[3 * k + 2]
        if S0 is None:
            S0, S1, S2 = o0, o1, o2
        else:
            S0, S1, S2 = S0 + o0, S1 + o1, S2 + o2
        c1, c2, c3, s1, s2, s3, a = cos_sin[k]
        rhs[2 * k] = rhs[2 * k] - const.kappas * (c1 * S0 + c2 * S1 + c3 * S2)
        rhs[2 * k + 1] = rhs[2 * k + 1] - a * (s1 * S0 + s2 * S1 + s3 * S2)
    # J_nx^T (6)/(8): per column, v + w x arm and w, arm from segment t's end disk to the reference
    entries: list = []
    for (ex, ey, ez), columns in zip(ends, twists):
        a0, a1, a2 = px - ex, py - ey, pz - ez
        for (v0, v1, v2), (w0, w1, w2) in columns:
            entries += [v0 + (w1 * a2 - w2 * a1), v1 + (w2 * a0 - w0 * a2), v2 + (w0 * a1 - w1 * a0),
                        w0, w1, w2]
    return entries, rhs, rows
