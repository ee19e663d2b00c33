"""Compiled (numba) one-sample kernels: the estimator node's fast path at 1 kHz.

Two entry points, each one call per sample:

* :func:`estimate3`: the system (15) of one sample (n = 3), the same
  formulas as :func:`._one_sample.system_one` ((1)-(8) for J_nx, (14)/(25)
  for grad E, (10)/(26) for ``J_nq^T tau``) in the same order of operations,
  then ``A [W | X] = [b | I]`` by LU with partial pivoting written out for
  6x6 (the algorithm of LAPACK ``dgesv``), the Frobenius condition
  ``||A||_F ||X||_F`` under the batch path's rule (``cond * rcond < 1``),
  chi (23) from ``Y = X J_nq^T`` and the residual ``||A W - b||``; 1 (the
  general path) for a straight segment or an exactly singular or
  ill-conditioned system;
* :func:`configuration`: psi from q, the closed form of
  :func:`.kinematics._configuration_components`.

They are plain Python here, compiled twice from the same source: by numba's
JIT (:data:`estimate_jit`, :data:`configuration_jit`, cached on disk) and
ahead of time into ``_cc_aot`` (:mod:`._aot`, run by ``make build``).
:class:`._fast_one.Kernels` gives either pair the model's one-sample API.
Importing this module imports numba (and compiles the JIT pair or loads it
from numba's cache).  The float path stays the reference: a test holds the
two equal within rounding.
"""
from __future__ import annotations

import math

import numpy as np

from contwrench_ros.core.jit import njit
from contwrench_ros.models.constant_curvature._fast_one import _CONST, _INPUT
from contwrench_ros.models.constant_curvature.kinematics import _H3, SERIES_LIMIT, THETA_0

__all__ = ["ESTIMATE_SIGNATURE", "CONFIGURATION_SIGNATURE", "estimate3", "configuration"]

# Taylor coefficients of the arc functions in phi^2 (as kinematics._f3_poly ... _f4_poly), highest first
_F3 = np.array([(-1) ** k / math.factorial(2 * k + 1) for k in range(0, 6)][::-1])
_F1 = np.array([(-1) ** (k + 1) / math.factorial(2 * k) for k in range(1, 7)][::-1])
_F4 = np.array([(-1) ** (k + 1) * 2 * k / math.factorial(2 * k + 1) for k in range(1, 7)][::-1])


@njit(error_model="numpy", inline="always")
def _horner(c, x2):
    acc = c[0]
    for i in range(1, c.shape[0]):
        acc = acc * x2 + c[i]
    return acc


@njit("int64(float64[::1], float64[:, ::1], float64[::1], float64[::1])", error_model="numpy")
def _estimate_kernel(v, K, work, out):
    """One sample: v = psi (2n) + tau (3n) + tool offset (3) + [rcond]; 0 when solved, else 1."""
    n = K.shape[0]
    m = 2 * n
    nj = 3 * n
    to = m + nj
    ox, oy, oz = v[to], v[to + 1], v[to + 2]
    rcond = v[to + 3]
    tool = ox != 0.0 or oy != 0.0 or oz != 0.0
    # scratch: end disks (3n), twist columns (12n: v0 v1 v2 w0 w1 w2 of the theta and delta columns),
    # cos/sin/a (7n), A (m x 6), rhs (m), C_k rows (3m), LU (36), right-hand sides (6 x 7)
    ends = work[0:3 * n]
    tw = work[3 * n:15 * n]
    cs = work[15 * n:22 * n]
    o = 22 * n
    A = work[o:o + 6 * m]
    rhs = work[o + 6 * m:o + 7 * m]
    rows = work[o + 7 * m:o + 10 * m]
    o += 10 * m
    LU = work[o:o + 36]
    B = work[o + 36:o + 78]
    r0 = r1 = r2 = r3 = r4 = r5 = r6 = r7 = r8 = 0.0
    px = py = pz = 0.0
    for t in range(n):
        L, kappa = K[t, 0], K[t, 1]
        phi = THETA_0 - v[2 * t]
        if phi == 0.0:
            return 1  # a straight segment: the general path
        delta = v[2 * t + 1]
        sp, cp = math.sin(phi), math.cos(phi)
        sd, cd = math.sin(delta), math.cos(delta)
        h = math.sin(0.5 * phi)
        omc = 2.0 * h * h
        if abs(phi) < SERIES_LIMIT:
            p2 = phi * phi
            f3, f1, g2, f4 = _horner(_F3, p2), phi * _horner(_F1, p2), _horner(_F1, p2), phi * _horner(_F4, p2)
        else:
            safe2 = phi * phi
            f3, f1, g2, f4 = sp / phi, omc / phi, omc / safe2, (sp - phi * cp) / safe2
        f2 = g2 - f3
        Lf1 = L * f1
        Lf2 = L * f2
        hs, hc = _H3 * sd, _H3 * cd
        c1, c2, c3 = cd, -0.5 * cd - hs, -0.5 * cd + hs
        s1, s2, s3 = sd, -0.5 * sd + hc, -0.5 * sd - hc
        a = kappa * phi - K[t, 2]
        j = 7 * t
        cs[j], cs[j + 1], cs[j + 2], cs[j + 3], cs[j + 4], cs[j + 5], cs[j + 6] = c1, c2, c3, s1, s2, s3, a
        j = 6 * t
        rows[j], rows[j + 1], rows[j + 2] = kappa * c1, kappa * c2, kappa * c3
        rows[j + 3], rows[j + 4], rows[j + 5] = a * s1, a * s2, a * s3
        # segment terms (1), (3), (4) in {b_t}: end disk q, twist columns jv / jw
        qx, qy, qz = Lf1 * cd, -Lf1 * sd, L * f3
        v0x, v0y, v0z = Lf2 * cd, -Lf2 * sd, L * f4
        v1x, v1y, v1z = -Lf1 * sd, -Lf1 * cd, 0.0
        w0x, w0y, w0z = -sd, -cd, 0.0
        w1x, w1y, w1z = cd * sp, -sd * sp, cp - 1.0
        rotate = t + 1 < n or tool
        if rotate:
            cs_omc = cd * sd * omc
            b0, b1, b2 = cd * cd * cp + sd * sd, cs_omc, cd * sp
            b3, b4, b5 = cs_omc, sd * sd * cp + cd * cd, -sd * sp
            b6, b7, b8 = -cd * sp, sd * sp, cp
        if t > 0:  # into {b1}: b1 R b_t times each vector, then b1 R b_t+1
            qx, qy, qz = (r0 * qx + r1 * qy + r2 * qz, r3 * qx + r4 * qy + r5 * qz,
                          r6 * qx + r7 * qy + r8 * qz)
            v0x, v0y, v0z = (r0 * v0x + r1 * v0y + r2 * v0z, r3 * v0x + r4 * v0y + r5 * v0z,
                             r6 * v0x + r7 * v0y + r8 * v0z)
            v1x, v1y, v1z = (r0 * v1x + r1 * v1y + r2 * v1z, r3 * v1x + r4 * v1y + r5 * v1z,
                             r6 * v1x + r7 * v1y + r8 * v1z)
            w0x, w0y, w0z = (r0 * w0x + r1 * w0y + r2 * w0z, r3 * w0x + r4 * w0y + r5 * w0z,
                             r6 * w0x + r7 * w0y + r8 * w0z)
            w1x, w1y, w1z = (r0 * w1x + r1 * w1y + r2 * w1z, r3 * w1x + r4 * w1y + r5 * w1z,
                             r6 * w1x + r7 * w1y + r8 * w1z)
            if rotate:
                r0, r1, r2, r3, r4, r5, r6, r7, r8 = (
                    r0 * b0 + r1 * b3 + r2 * b6, r0 * b1 + r1 * b4 + r2 * b7, r0 * b2 + r1 * b5 + r2 * b8,
                    r3 * b0 + r4 * b3 + r5 * b6, r3 * b1 + r4 * b4 + r5 * b7, r3 * b2 + r4 * b5 + r5 * b8,
                    r6 * b0 + r7 * b3 + r8 * b6, r6 * b1 + r7 * b4 + r8 * b7, r6 * b2 + r7 * b5 + r8 * b8)
        elif rotate:
            r0, r1, r2, r3, r4, r5, r6, r7, r8 = b0, b1, b2, b3, b4, b5, b6, b7, b8
        px, py, pz = px + qx, py + qy, pz + qz
        ends[3 * t], ends[3 * t + 1], ends[3 * t + 2] = px, py, pz
        j = 12 * t
        tw[j], tw[j + 1], tw[j + 2], tw[j + 3], tw[j + 4], tw[j + 5] = v0x, v0y, v0z, w0x, w0y, w0z
        tw[j + 6], tw[j + 7], tw[j + 8], tw[j + 9], tw[j + 10], tw[j + 11] = v1x, v1y, v1z, w1x, w1y, w1z
        # elastic grad E (14) with the lengths (25), as statics._elastic
        half_phi2 = 0.5 * phi * phi
        dphi = K[t, 3] / L * phi
        ddelta = 0.0
        for k in range(int(K[t, 5])):
            r = K[t, _CONST + 2 * k]
            ei = K[t, _CONST + 2 * k + 1]
            for i in range(3):
                c = c1 if i == 0 else (c2 if i == 1 else c3)
                s = s1 if i == 0 else (s2 if i == 1 else s3)
                inv_len = 1.0 / (L - r * c * a)
                w = ei * inv_len
                u = w * inv_len * half_phi2 * r
                dphi = dphi + w * phi + u * c * kappa
                ddelta = ddelta - u * s * a
        rhs[2 * t] = -dphi
        rhs[2 * t + 1] = ddelta
    if tool:
        px, py, pz = (px + (r0 * ox + r1 * oy + r2 * oz), py + (r3 * ox + r4 * oy + r5 * oz),
                      pz + (r6 * ox + r7 * oy + r8 * oz))
    # J_nq^T tau (10), (26), from the distal segment back
    S0 = S1 = S2 = 0.0
    for k in range(n - 1, -1, -1):
        r = K[k, 4]
        o0, o1, o2 = r * v[m + 3 * k], r * v[m + 3 * k + 1], r * v[m + 3 * k + 2]
        if k == n - 1:
            S0, S1, S2 = o0, o1, o2
        else:
            S0, S1, S2 = S0 + o0, S1 + o1, S2 + o2
        j = 7 * k
        rhs[2 * k] = rhs[2 * k] - K[k, 1] * (cs[j] * S0 + cs[j + 1] * S1 + cs[j + 2] * S2)
        rhs[2 * k + 1] = rhs[2 * k + 1] - cs[j + 6] * (cs[j + 3] * S0 + cs[j + 4] * S1 + cs[j + 5] * S2)
    # J_nx^T (6)/(8): row 2t + c is column c of segment t, v + w x arm and w, arm to the reference
    for t in range(n):
        a0, a1, a2 = px - ends[3 * t], py - ends[3 * t + 1], pz - ends[3 * t + 2]
        for c in range(2):
            j = 12 * t + 6 * c
            x0, x1, x2, y0, y1, y2 = tw[j], tw[j + 1], tw[j + 2], tw[j + 3], tw[j + 4], tw[j + 5]
            e = 6 * (2 * t + c)
            A[e], A[e + 1], A[e + 2] = x0 + (y1 * a2 - y2 * a1), x1 + (y2 * a0 - y0 * a2), x2 + (y0 * a1 - y1 * a0)
            A[e + 3], A[e + 4], A[e + 5] = y0, y1, y2
    if m != 6:
        return 1
    # A [W | X] = [b | I]: LU with partial pivoting (dgetrf's choice of pivots), then the two triangles
    for i in range(36):
        LU[i] = A[i]
    for i in range(6):
        B[7 * i] = rhs[i]
        for c in range(6):
            B[7 * i + 1 + c] = 1.0 if c == i else 0.0
    for col in range(6):
        piv = col
        big = abs(LU[6 * col + col])
        for r_ in range(col + 1, 6):
            val = abs(LU[6 * r_ + col])
            if val > big:
                big = val
                piv = r_
        if big == 0.0 or big != big:
            return 1  # exactly singular (dgesv's info > 0) or NaN
        if piv != col:
            for c in range(6):
                tmp = LU[6 * col + c]
                LU[6 * col + c] = LU[6 * piv + c]
                LU[6 * piv + c] = tmp
            for c in range(7):
                tmp = B[7 * col + c]
                B[7 * col + c] = B[7 * piv + c]
                B[7 * piv + c] = tmp
        d = LU[6 * col + col]
        for r_ in range(col + 1, 6):
            f = LU[6 * r_ + col] / d
            if f != 0.0:
                for c in range(col + 1, 6):
                    LU[6 * r_ + c] -= f * LU[6 * col + c]
                for c in range(7):
                    B[7 * r_ + c] -= f * B[7 * col + c]
    for r_ in range(5, -1, -1):
        d = LU[6 * r_ + r_]
        for c in range(7):
            s = B[7 * r_ + c]
            for k in range(r_ + 1, 6):
                s -= LU[6 * r_ + k] * B[7 * k + c]
            B[7 * r_ + c] = s / d
    # out: W (6), chi, cond, residual, Y = X J_nq^T (6 x 3n), X (6 x 6)
    aa = 0.0
    for i in range(36):
        aa += A[i] * A[i]
    xx = 0.0
    xo = 9 + 6 * nj
    for i in range(6):
        for c in range(6):
            val = B[7 * i + 1 + c]
            out[xo + 6 * i + c] = val
            xx += val * val
    cond = math.sqrt(aa * xx)
    if not cond * rcond < 1.0:
        return 1
    rr = 0.0
    for i in range(6):
        out[i] = B[7 * i]
    for i in range(6):
        s = 0.0
        for c in range(6):
            s += A[6 * i + c] * out[c]
        s -= rhs[i]
        rr += s * s
    yy = 0.0
    for i in range(6):
        for t in range(n):
            for k in range(3):
                s = 0.0
                for j in range(2 * t + 2):  # rows of the segments k' <= t carry segment t's radius
                    s += B[7 * i + 1 + j] * (rows[3 * j + k] * K[t, 4])
                out[9 + nj * i + 3 * t + k] = s
                yy += s * s
    for i in range(6):  # Y Y^T (6 x 6) at 99: the joint-force covariance per unit variance (issue 15)
        for j in range(i, 6):
            s = 0.0
            for c in range(nj):
                s += out[9 + nj * i + c] * out[9 + nj * j + c]
            out[99 + 6 * i + j] = s
            out[99 + 6 * j + i] = s
    out[6] = math.sqrt(yy)
    out[7] = cond
    out[8] = math.sqrt(rr)
    return 0


ESTIMATE_SIGNATURE = "int64(" + "float64, " * 19 + "float64[:, ::1], float64[::1], float64[::1])"
CONFIGURATION_SIGNATURE = "void(float64[::1], float64[:, ::1], float64[::1])"


def estimate3(p0, p1, p2, p3, p4, p5, t0, t1, t2, t3, t4, t5, t6, t7, t8, ox, oy, oz, rcond, K, work, out):
    """:func:`_estimate_kernel` for n = 3 with the inputs as scalars (cheaper to pass than a new array)."""
    v = work[_INPUT:_INPUT + 19]
    v[0], v[1], v[2], v[3], v[4], v[5] = p0, p1, p2, p3, p4, p5
    v[6], v[7], v[8], v[9], v[10], v[11], v[12], v[13], v[14] = t0, t1, t2, t3, t4, t5, t6, t7, t8
    v[15], v[16], v[17], v[18] = ox, oy, oz, rcond
    return _estimate_kernel(v, K, work[:_INPUT], out)


def configuration(q, K, out):
    """psi (2n) from q (3n), the closed form of kinematics._configuration_components."""
    sh0 = sh1 = sh2 = 0.0  # sum over proximal k of -cos(delta_ki) a_k (per unit radius)
    for t in range(K.shape[0]):
        r = K[t, 4]
        own0 = q[3 * t] / r - sh0
        own1 = q[3 * t + 1] / r - sh1
        own2 = q[3 * t + 2] / r - sh2
        a_cos = -2.0 * (own0 - 0.5 * own1 - 0.5 * own2) / 3.0
        a_sin = 2.0 * _H3 * (own1 - own2) / 3.0
        a = math.hypot(a_cos, a_sin)
        out[2 * t] = THETA_0 - (a + K[t, 2]) / K[t, 1]
        out[2 * t + 1] = math.atan2(a_sin, a_cos) if a > 0.0 else 0.0
        sh0 = sh0 - a_cos
        sh1 = sh1 - (-0.5 * a_cos - _H3 * a_sin)
        sh2 = sh2 - (-0.5 * a_cos + _H3 * a_sin)


# the entry points compiled here (numba's JIT, cached); models/constant_curvature/_aot.py compiles the same
# Python functions ahead of time
estimate_jit = njit(ESTIMATE_SIGNATURE, error_model="numpy")(estimate3)
configuration_jit = njit(CONFIGURATION_SIGNATURE, error_model="numpy")(configuration)
