"""Compiled (numba) shooting pass: the private fast path of :func:`.ode.shoot`.

The same computation as the numpy path of :mod:`.ode`, written per
trajectory with scalar loops so that numba compiles it to machine code: the
Rucker & Webster right-hand side (IEEE T-RO 27(6), 2011, straight routing),

    [K_se + A, G; G^T, K_bt + H] [e'; u'] = [d; c]

assembled as ``K + sum_g c_g Q_g - sum_g c_g z_g z_g^T`` (see :mod:`.ode`)
and solved by Gaussian elimination with partial pivoting written out for
6x6; fixed-step RK4 over every segment with the junction conditions (the
point loads of the backbones that end at a disk); the tip wrench W, the end
disks and the backbone path-length changes q.  Every trajectory (sample or
finite-difference column) is integrated in one compiled loop.

Compiled by :func:`contwrench_ros.core.jit.njit` (``cache=True`` where a
cache directory is writable, else once per process) with
``error_model='numpy'`` (a division by zero gives inf/NaN as in numpy, which
ends as ``ok = False``, never as an exception).  Importing this module
imports numba; :mod:`.ode` does so only on the first pass.
"""
from __future__ import annotations

import math

import numpy as np

from contwrench_ros.core.jit import njit

__all__ = ["pack_sections", "shoot_kernel"]

MAX_STRAIN = 0.5
MAX_BEND_PER_SEGMENT = 2.0 * math.pi


def pack_sections(sec) -> tuple:
    """The rod's sections as plain arrays for the kernel (cached on ``sec``)."""
    cached = getattr(sec, "_jit_pack", None)
    if cached is not None:
        return cached
    n = sec.n
    gmax = max(g.shape[0] for g in sec.groups)
    stiff = np.empty((n, 6))
    groups = np.zeros((n, gmax, 3))
    gcount = np.empty(n, np.int64)
    members = np.zeros((n, 3 * n, gmax))
    ending = np.empty((n, 3, 3))
    fext = np.zeros((n, 3))
    hasf = np.zeros(n, np.bool_)
    for k in range(n):
        EI, GJ, EA, GA = sec.stiffness[k]
        stiff[k] = (GA, GA, EA, EI, EI, GJ)
        G = sec.groups[k].shape[0]
        gcount[k] = G
        groups[k, :G] = sec.groups[k]
        members[k, :, :G] = sec.members[k]
        ending[k] = sec.ending[k]
        if sec.gamma[k] != 0.0 and np.any(sec.gravity):
            fext[k] = sec.gamma[k] * sec.gravity
            hasf[k] = True
    out = (stiff, groups, gcount, members, ending, np.asarray(sec.lengths, float), fext, hasf)
    object.__setattr__(sec, "_jit_pack", out)
    return out


@njit(error_model="numpy")
def _solve6(M, b, x):
    """x = M^-1 b for a 6x6 M (Gaussian elimination, partial pivoting; M and b are overwritten)."""
    for col in range(6):
        piv = col
        big = abs(M[col, col])
        for r in range(col + 1, 6):
            a = abs(M[r, col])
            if a > big:
                big = a
                piv = r
        if piv != col:
            for c in range(col, 6):
                tmp = M[col, c]
                M[col, c] = M[piv, c]
                M[piv, c] = tmp
            tmp = b[col]
            b[col] = b[piv]
            b[piv] = tmp
        d = M[col, col]
        for r in range(col + 1, 6):
            f = M[r, col] / d
            if f != 0.0:
                for c in range(col + 1, 6):
                    M[r, c] -= f * M[col, c]
                b[r] -= f * b[col]
    for r in range(5, -1, -1):
        s = b[r]
        for c in range(r + 1, 6):
            s -= M[r, c] * x[c]
        x[r] = s / M[r, r]


@njit(error_model="numpy")
def _solve6_symmetric(M, b, x):
    """x = M^-1 b for a symmetric 6x6 M from its upper triangle (elimination without pivoting).

    The rod's matrix has the shear and axial stiffness (GA, EA: 1e3-1e4 N)
    on the leading diagonal, far above the tendon terms (~T), and the bending
    block's Schur complement is close to diag(EI, EI, GJ): no pivot is ever
    needed.  A pivot that is nevertheless tiny falls back to partial pivoting.
    """
    scale = 0.0
    for i in range(6):
        scale = max(scale, abs(M[i, i]))
    for k in range(6):
        d = M[k, k]
        if not abs(d) > 1e-12 * scale:
            for i in range(6):  # restore the lower triangle, then pivot
                for j in range(i):
                    M[i, j] = M[j, i]
            _solve6(M, b, x)
            return
        for i in range(k + 1, 6):
            f = M[k, i] / d
            if f != 0.0:
                for j in range(i, 6):
                    M[i, j] -= f * M[k, j]
                b[i] -= f * b[k]
    for r in range(5, -1, -1):
        s = b[r]
        for c in range(r + 1, 6):
            s -= M[r, c] * x[c]
        x[r] = s / M[r, r]


@njit(error_model="numpy", inline="always")
def _path_tangent(v0, v1, v2, u0, u1, u2, r0, r1, r2):
    """q = v + u x r, a backbone's body-frame tangent at offset r, and |q|."""
    q0 = v0 + (u1 * r2 - u2 * r1)
    q1 = v1 + (u2 * r0 - u0 * r2)
    q2 = v2 + (u0 * r1 - u1 * r0)
    return q0, q1, q2, math.sqrt(q0 * q0 + q1 * q1 + q2 * q2)


@njit(error_model="numpy")
def _derivative(y, G, rg, Tg, kse, kbt, f, hasf, dy, M, rhs, x, z):
    """dy/ds of one state y (19 + G) under the group tensions Tg (G); M is filled in its upper triangle."""
    e0, e1, e2 = y[12], y[13], y[14]
    u0, u1, u2 = y[15], y[16], y[17]
    v0, v1, v2 = e0, e1, e2 + 1.0
    for i in range(6):
        rhs[i] = 0.0
        for j in range(i, 6):
            M[i, j] = 0.0
    C = 0.0  # sums over the groups for sum_g c_g Q_g, Q_g = [I, -r^; r^, |r|^2 I - r r^T]
    c0 = c1 = c2 = 0.0
    s00 = s11 = s22 = s01 = s02 = s12 = 0.0
    for g in range(G):
        r0, r1, r2 = rg[g, 0], rg[g, 1], rg[g, 2]
        q0, q1, q2, nq = _path_tangent(v0, v1, v2, u0, u1, u2, r0, r1, r2)
        t0, t1, t2 = q0 / nq, q1 / nq, q2 / nq
        c = Tg[g] / nq
        dy[19 + g] = nq
        C += c
        c0 += c * r0
        c1 += c * r1
        c2 += c * r2
        s00 += c * r0 * r0
        s11 += c * r1 * r1
        s22 += c * r2 * r2
        s01 += c * r0 * r1
        s02 += c * r0 * r2
        s12 += c * r1 * r2
        # - c z z^T, z = [t; r x t] (upper triangle)
        z[0], z[1], z[2] = t0, t1, t2
        z[3] = r1 * t2 - r2 * t1
        z[4] = r2 * t0 - r0 * t2
        z[5] = r0 * t1 - r1 * t0
        for i in range(6):
            ci = c * z[i]
            for j in range(i, 6):
                M[i, j] -= ci * z[j]
        # a_g = c (w - t (t . w)), w = u x q; rhs -= [a; r x a]
        w0 = u1 * q2 - u2 * q1
        w1 = u2 * q0 - u0 * q2
        w2 = u0 * q1 - u1 * q0
        tw = t0 * w0 + t1 * w1 + t2 * w2
        a0 = c * (w0 - t0 * tw)
        a1 = c * (w1 - t1 * tw)
        a2 = c * (w2 - t2 * tw)
        rhs[0] -= a0
        rhs[1] -= a1
        rhs[2] -= a2
        rhs[3] -= r1 * a2 - r2 * a1
        rhs[4] -= r2 * a0 - r0 * a2
        rhs[5] -= r0 * a1 - r1 * a0
    srr = s00 + s11 + s22
    M[0, 0] += kse[0] + C
    M[1, 1] += kse[1] + C
    M[2, 2] += kse[2] + C
    M[0, 4] += c2
    M[0, 5] -= c1
    M[1, 3] -= c2
    M[1, 5] += c0
    M[2, 3] += c1
    M[2, 4] -= c0
    M[3, 3] += kbt[0] + (srr - s00)
    M[4, 4] += kbt[1] + (srr - s11)
    M[5, 5] += kbt[2] + (srr - s22)
    M[3, 4] -= s01
    M[3, 5] -= s02
    M[4, 5] -= s12
    n0, n1, n2 = e0 * kse[0], e1 * kse[1], e2 * kse[2]
    m0, m1, m2 = u0 * kbt[0], u1 * kbt[1], u2 * kbt[2]
    rhs[0] -= u1 * n2 - u2 * n1
    rhs[1] -= u2 * n0 - u0 * n2
    rhs[2] -= u0 * n1 - u1 * n0
    rhs[3] -= (u1 * m2 - u2 * m1) + (v1 * n2 - v2 * n1)
    rhs[4] -= (u2 * m0 - u0 * m2) + (v2 * n0 - v0 * n2)
    rhs[5] -= (u0 * m1 - u1 * m0) + (v0 * n1 - v1 * n0)
    if hasf:  # rhs[:3] -= R^T f
        for i in range(3):
            rhs[i] -= y[3 + i] * f[0] + y[6 + i] * f[1] + y[9 + i] * f[2]
    for i in range(3):  # p' = R v; row i of R' = R u^ is (row i of R) x u
        a, b, c3 = y[3 + 3 * i], y[4 + 3 * i], y[5 + 3 * i]
        dy[i] = a * v0 + b * v1 + c3 * v2
        dy[3 + 3 * i] = b * u2 - c3 * u1
        dy[4 + 3 * i] = c3 * u0 - a * u2
        dy[5 + 3 * i] = a * u1 - b * u0
    dy[18] = math.sqrt(u0 * u0 + u1 * u1)  # the wrapped bending angle (capstan friction)
    _solve6_symmetric(M, rhs, x)
    for i in range(6):
        dy[12 + i] = x[i]


@njit(error_model="numpy")
def _section_wrench(x, G, rg, Tg, kse, kbt, M, F):
    """Total body wrench F (6) of a section at strains x = [e; u] (rod + backbones) and, in the upper
    triangle of M, its derivative in x (the ODE's matrix, see :func:`.ode._tendon_terms`)."""
    e0, e1, e2, u0, u1, u2 = x[0], x[1], x[2], x[3], x[4], x[5]
    v0, v1, v2 = e0, e1, e2 + 1.0
    for i in range(6):
        for j in range(i, 6):
            M[i, j] = 0.0
    F[0], F[1], F[2] = e0 * kse[0], e1 * kse[1], e2 * kse[2]
    F[3], F[4], F[5] = u0 * kbt[0], u1 * kbt[1], u2 * kbt[2]
    for i in range(3):
        M[i, i] = kse[i]
        M[3 + i, 3 + i] = kbt[i]
    for g in range(G):
        r0, r1, r2 = rg[g, 0], rg[g, 1], rg[g, 2]
        q0, q1, q2, nq = _path_tangent(v0, v1, v2, u0, u1, u2, r0, r1, r2)
        t0, t1, t2 = q0 / nq, q1 / nq, q2 / nq
        T = Tg[g]
        c = T / nq
        z0, z1, z2 = t0, t1, t2
        z3 = r1 * t2 - r2 * t1
        z4 = r2 * t0 - r0 * t2
        z5 = r0 * t1 - r1 * t0
        F[0] += T * z0
        F[1] += T * z1
        F[2] += T * z2
        F[3] += T * z3
        F[4] += T * z4
        F[5] += T * z5
        zz = (z0, z1, z2, z3, z4, z5)
        # c (Q - z z^T), Q = [I, -r^; r^, |r|^2 I - r r^T] (upper triangle)
        rr = r0 * r0 + r1 * r1 + r2 * r2
        M[0, 0] += c
        M[1, 1] += c
        M[2, 2] += c
        M[0, 4] += c * r2
        M[0, 5] -= c * r1
        M[1, 3] -= c * r2
        M[1, 5] += c * r0
        M[2, 3] += c * r1
        M[2, 4] -= c * r0
        M[3, 3] += c * (rr - r0 * r0)
        M[4, 4] += c * (rr - r1 * r1)
        M[5, 5] += c * (rr - r2 * r2)
        M[3, 4] -= c * r0 * r1
        M[3, 5] -= c * r0 * r2
        M[4, 5] -= c * r1 * r2
        for i in range(6):
            ci = c * zz[i]
            for j in range(i, 6):
                M[i, j] -= ci * zz[j]


@njit(error_model="numpy")
def shoot_kernel(stiff, groups, gcount, members, ending, lengths, fext, hasf, T_all, base, steps,
                 mu, sliding, newton):
    """RK4 over all segments for K trajectories; returns (W, disk positions, disk rotations, q, ok).

    ``mu`` > 0 with ``sliding`` (K, 3n): capstan friction (the tension of every backbone in segment k is
    its base tension times exp(-s sgn(N) mu Theta_k)); ``mu`` = 0: no friction (``sliding`` is not read).
    ``newton``: Newton steps of the kink-load junction (0: the first revision's junction rule).
    """
    K = base.shape[0]
    n = lengths.shape[0]
    nj = 3 * n
    gmax = groups.shape[1]
    S = 19 + gmax
    W = np.empty((K, 6))
    P = np.empty((K, n, 3))
    Rs = np.empty((K, n, 3, 3))
    q = np.zeros((K, nj))
    ok = np.ones(K, np.bool_)
    y = np.empty(S)
    yt = np.empty(S)
    k1 = np.empty(S)
    k2 = np.empty(S)
    k3 = np.empty(S)
    k4 = np.empty(S)
    M = np.empty((6, 6))
    rhs = np.empty(6)
    x = np.empty(6)
    z = np.empty(6)
    Tg = np.empty(gmax)
    Tn = np.empty(gmax)
    Nseg = np.empty(nj)
    Nnext = np.empty(nj)
    xs = np.empty(6)
    F = np.empty(6)
    Ft = np.empty(6)
    dx = np.empty(6)
    for kk in range(K):
        for i in range(S):
            y[i] = 0.0
        y[3], y[7], y[11] = 1.0, 1.0, 1.0
        for i in range(3):
            y[12 + i] = base[kk, i] / stiff[0, i]
            y[15 + i] = base[kk, 3 + i] / stiff[0, 3 + i]
        for j in range(nj):
            Nseg[j] = T_all[kk, j]
        alive = True
        for seg in range(n):
            G = gcount[seg]
            L = lengths[seg]
            h = L / steps
            kse = stiff[seg, 0:3]
            kbt = stiff[seg, 3:6]
            rg = groups[seg]
            f = fext[seg]
            hf = hasf[seg]
            m = 19 + G
            for g in range(G):
                s = 0.0
                for j in range(nj):
                    s += Nseg[j] * members[seg, j, g]
                Tg[g] = s
            for _ in range(steps):
                _derivative(y, G, rg, Tg, kse, kbt, f, hf, k1, M, rhs, x, z)
                for i in range(m):
                    yt[i] = y[i] + (0.5 * h) * k1[i]
                _derivative(yt, G, rg, Tg, kse, kbt, f, hf, k2, M, rhs, x, z)
                for i in range(m):
                    yt[i] = y[i] + (0.5 * h) * k2[i]
                _derivative(yt, G, rg, Tg, kse, kbt, f, hf, k3, M, rhs, x, z)
                for i in range(m):
                    yt[i] = y[i] + h * k3[i]
                _derivative(yt, G, rg, Tg, kse, kbt, f, hf, k4, M, rhs, x, z)
                for i in range(m):
                    y[i] = y[i] + (h / 6.0) * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
            finite = True
            for i in range(m):
                if not math.isfinite(y[i]):
                    finite = False
            if not finite:  # nothing sensible follows: stop this trajectory
                alive = False
                break
            for i in range(3):
                P[kk, seg, i] = y[i]
                for j in range(3):
                    Rs[kk, seg, i, j] = y[3 + 3 * i + j]
            e0, e1, e2 = y[12], y[13], y[14]
            u0, u1, u2 = y[15], y[16], y[17]
            emax = max(abs(e0), max(abs(e1), abs(e2)))
            if not (emax < MAX_STRAIN and math.sqrt(u0 * u0 + u1 * u1 + u2 * u2) * L < MAX_BEND_PER_SEGMENT):
                ok[kk] = False
            for j in range(nj):
                s = 0.0
                cnt = 0.0
                for g in range(G):
                    s += y[19 + g] * members[seg, j, g]
                    cnt += members[seg, j, g]
                q[kk, j] += s - L * cnt
            # tensions distal of the disk: the backbones of segments <= seg end here, the others carry
            # their base tension times the capstan factor of the angle wrapped so far
            for j in range(nj):
                if j < 3 * (seg + 1):
                    Nnext[j] = 0.0
                elif mu > 0.0:
                    Tb = T_all[kk, j]
                    sg = 1.0 if Tb > 0.0 else (-1.0 if Tb < 0.0 else 0.0)
                    Nnext[j] = Tb * math.exp(-(sliding[kk, j] * sg) * (mu * y[18]))
                else:
                    Nnext[j] = T_all[kk, j]
            # the rod's wrench on the distal side of the disk, first estimate: sum (N- - N+) t- of every
            # backbone (the first revision's rule where only ending backbones have N+ != N-)
            v0, v1, v2 = e0, e1, e2 + 1.0
            nb0, nb1, nb2 = e0 * kse[0], e1 * kse[1], e2 * kse[2]
            mb0, mb1, mb2 = u0 * kbt[0], u1 * kbt[1], u2 * kbt[2]
            sn0 = sn1 = sn2 = 0.0
            sm0 = sm1 = sm2 = 0.0
            for j in range(3 * seg, nj):
                dN = Nseg[j] - Nnext[j]
                if dN == 0.0:
                    continue
                r0, r1, r2 = ending[j // 3, j % 3, 0], ending[j // 3, j % 3, 1], ending[j // 3, j % 3, 2]
                q0, q1, q2, nq = _path_tangent(v0, v1, v2, u0, u1, u2, r0, r1, r2)
                f0, f1, f2 = dN * (q0 / nq), dN * (q1 / nq), dN * (q2 / nq)
                sn0 += f0
                sn1 += f1
                sn2 += f2
                sm0 += r1 * f2 - r2 * f1
                sm1 += r2 * f0 - r0 * f2
                sm2 += r0 * f1 - r1 * f0
            nb0, nb1, nb2 = nb0 + sn0, nb1 + sn1, nb2 + sn2
            mb0, mb1, mb2 = mb0 + sm0, mb1 + sm1, mb2 + sm2
            if seg + 1 < n:
                y[19:S] = 0.0
                xs[0] = nb0 / stiff[seg + 1, 0]
                xs[1] = nb1 / stiff[seg + 1, 1]
                xs[2] = nb2 / stiff[seg + 1, 2]
                xs[3] = mb0 / stiff[seg + 1, 3]
                xs[4] = mb1 / stiff[seg + 1, 4]
                xs[5] = mb2 / stiff[seg + 1, 5]
                if newton > 0:  # kink loads: F_next(e+, u+) = F_seg(e-, u-), Newton from xs
                    G2 = gcount[seg + 1]
                    for g in range(G2):
                        s = 0.0
                        for j in range(nj):
                            s += Nnext[j] * members[seg + 1, j, g]
                        Tn[g] = s
                    for i in range(6):
                        dx[i] = y[12 + i]
                    _section_wrench(dx, G, rg, Tg, kse, kbt, M, Ft)
                    kse2 = stiff[seg + 1, 0:3]
                    kbt2 = stiff[seg + 1, 3:6]
                    for _ in range(newton):
                        _section_wrench(xs, G2, groups[seg + 1], Tn, kse2, kbt2, M, F)
                        for i in range(6):
                            F[i] -= Ft[i]
                        _solve6_symmetric(M, F, dx)
                        for i in range(6):
                            xs[i] -= dx[i]
                for i in range(6):
                    y[12 + i] = xs[i]
                for j in range(nj):
                    Nseg[j] = Nnext[j]
            else:
                for i in range(3):
                    a, b, c = y[3 + 3 * i], y[4 + 3 * i], y[5 + 3 * i]
                    W[kk, i] = a * nb0 + b * nb1 + c * nb2
                    W[kk, 3 + i] = a * mb0 + b * mb1 + c * mb2
        if not alive:
            ok[kk] = False
            for i in range(6):
                W[kk, i] = np.nan
            for j in range(nj):
                q[kk, j] = np.nan
            for s2 in range(n):
                for i in range(3):
                    P[kk, s2, i] = np.nan
                    for j in range(3):
                        Rs[kk, s2, i, j] = np.nan
            continue
        for i in range(6):
            if not math.isfinite(W[kk, i]):
                ok[kk] = False
        for j in range(nj):
            if not math.isfinite(q[kk, j]):
                ok[kk] = False
    return W, P, Rs, q, ok
