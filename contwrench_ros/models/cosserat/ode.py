"""The tendon-lumped rod ODE and its fixed-step RK4 shooting pass.

State along s (per trajectory): p (3), R (9, rows), e = v - e3 (3), u (3)
and the path integrals of ``|v + u x r_g|`` of every tendon group.  The
tendon loads follow Rucker & Webster (IEEE T-RO 27(6), 2011, straight
routing): with ``q_g = v + u x r_g``, ``t_g = q_g / |q_g|`` and
``c_g = T_g / |q_g|``,

    [K_se + A, G; B, K_bt + H] [e'; u'] = [d; c],
    A = sum c_g (I - t t^T), B = G^T = sum r_g^ A_g, H = -sum r_g^ A_g r_g^,
    d = -u x K_se e - R^T f - sum a_g,  c = -u x K_bt u - v x K_se e - sum r_g x a_g,
    a_g = A_g (u x q_g),

written here as ``K + sum c_g Q_g - sum c_g z_g z_g^T`` with the constant
``Q_g = [I, -r^; r^, -r^2]`` and ``z_g = [t_g; r_g x t_g]``.  e = v - e3 is
carried instead of v so that ``K_se e`` keeps its digits (EA ~ 1e4 N).

Every call integrates K trajectories at once (vectorized over samples and
the finite-difference columns of the shooting Jacobian).

Two implementations of the same pass: the compiled one of :mod:`.jit`
(numba), used when numba imports, and the numpy one below, the general path
(it also records the path for :meth:`shape`).  ``CONTWRENCH_NO_JIT=1`` in
the environment forces the numpy path; without numba the model says so once
(a logging warning) and runs on numpy.
"""
from __future__ import annotations

import contextlib
import logging
from typing import NamedTuple

import numpy as np

from contwrench_ros.core.jit import NO_JIT_ENV, jit_requested
from contwrench_ros.models.cosserat.section import RodSections

__all__ = ["Shot", "shoot", "DEFAULT_STEPS", "jit_enabled", "NO_JIT_ENV", "friction_active", "kink_junction"]

_LOG = logging.getLogger(__name__)
_JIT: list = []  # [module or None, reason] once the import was tried


def _jit_module():
    """The compiled kernels (:mod:`.jit`), or None when numba is unavailable (said once)."""
    if not _JIT:
        try:
            from contwrench_ros.models.cosserat import jit as mod
            _JIT[:] = [mod, ""]
        except Exception as exc:  # ImportError, or numba's RuntimeError when no cache locator works
            _JIT[:] = [None, f"{type(exc).__name__}: {exc}"]
            _LOG.warning("contwrench_ros.models.cosserat: the compiled fast path is unavailable (%s); "
                         "the rod model runs on numpy, 10-100x slower", _JIT[1])
    return _JIT[0]


def jit_enabled() -> bool:
    """True when :func:`shoot` uses the compiled kernel (numba imports and CONTWRENCH_NO_JIT is not set)."""
    if not jit_requested():
        return False
    return _jit_module() is not None

DEFAULT_STEPS = 64
THETA = 18   # state index of the wrapped bending angle, the integral of |u_perp| ds from the base
PATHS = 19   # state index of the first backbone path integral
# every crossing backbone loads a junction disk (N+ t+ - N- t-), solved by this many Newton steps from
# the first-revision state; KINK_LOADS False (private, for one comparison test) restores the first
# revision's rule (only the ending backbones load a disk, with the proximal tangents)
KINK_LOADS = True
KINK_NEWTON_STEPS = 2
MAX_STRAIN = 0.5  # |v - e3| beyond this the rod is torn apart: a load beyond the model's range
MAX_BEND_PER_SEGMENT = 2.0 * np.pi  # |u| L beyond this a segment curls up: beyond range

# hat(u).reshape(9) = u @ _HAT
_HAT = np.zeros((3, 9))
_HAT[2, 1], _HAT[1, 2], _HAT[2, 3], _HAT[0, 5], _HAT[1, 6], _HAT[0, 7] = -1, 1, 1, -1, -1, 1


def _hat(r: np.ndarray) -> np.ndarray:
    return (r @ _HAT).reshape(r.shape[:-1] + (3, 3))


class _SegmentConstants(NamedTuple):
    kse: np.ndarray
    kbt: np.ndarray
    kmat: np.ndarray
    rhat: np.ndarray
    cross_r: np.ndarray
    Qflat: np.ndarray
    P_stack: np.ndarray
    P_block: np.ndarray
    G: int


def _segment_constants(sec: RodSections, k: int) -> _SegmentConstants:
    EI, GJ, EA, GA = sec.stiffness[k]
    kse, kbt = np.array([GA, GA, EA]), np.array([EI, EI, GJ])
    r = sec.groups[k]
    rhat = _hat(r)
    G = r.shape[0]
    Q = np.zeros((G, 6, 6))
    Q[:, :3, :3] = np.eye(3)
    Q[:, :3, 3:] = -rhat
    Q[:, 3:, :3] = rhat
    Q[:, 3:, 3:] = -rhat @ rhat
    cross_r = (-rhat).transpose(2, 0, 1).reshape(3, 3 * G)  # u @ cross_r = u x r_g, stacked
    P = np.concatenate([np.broadcast_to(np.eye(3), (G, 3, 3)), rhat], axis=1)  # z_g = P_g t_g
    # x (K, 3G) @ P_stack: the sum over g of P_g x_g, or (blockwise) each P_g x_g
    P_stack = P.transpose(0, 2, 1).reshape(3 * G, 6)
    P_block = np.zeros((3 * G, 6 * G))
    for g in range(G):
        P_block[3 * g:3 * g + 3, 6 * g:6 * g + 6] = P[g].T
    return _SegmentConstants(kse, kbt, np.diag(np.concatenate([kse, kbt])), rhat, cross_r,
                             Q.reshape(G, 36), P_stack, P_block, G)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _tendon_terms(e: np.ndarray, u: np.ndarray, T: np.ndarray, c: _SegmentConstants):
    """q_g, |q_g|, t_g, c_g = T_g / |q_g|, z_g = [t_g; r_g x t_g] and the matrix M (K, 6, 6).

    ``M = K + sum c_g Q_g - sum c_g z_g z_g^T`` is both the ODE's matrix and
    the derivative of the section's total wrench ``[K_se e + sum T_g t_g;
    K_bt u + sum T_g r_g x t_g]`` with respect to (e, u) (the junction's Newton step).
    """
    K = e.shape[0]
    G = c.G
    v = e + (0.0, 0.0, 1.0)
    q = v[:, None, :] + (u @ c.cross_r).reshape(K, G, 3)
    nq = np.sqrt(np.einsum("kgi,kgi->kg", q, q))
    t = q / nq[..., None]
    cg = T / nq
    z = (t.reshape(K, 3 * G) @ c.P_block).reshape(K, G, 6)        # [t; r x t] per group
    M = (cg @ c.Qflat).reshape(K, 6, 6)
    cz = z * cg[..., None]
    M -= (cz[:, :, :, None] * z[:, :, None, :]).sum(axis=1)
    M += c.kmat
    return q, nq, t, cg, z, M


def _derivative(y: np.ndarray, T: np.ndarray, c: _SegmentConstants, f_ext: np.ndarray | None) -> np.ndarray:
    """dy/ds for K states y (K, 19 + G) under group tensions T (K, G)."""
    K = y.shape[0]
    G = c.G
    R = y[:, 3:12].reshape(K, 3, 3)
    e = y[:, 12:15]
    u = y[:, 15:18]
    v = e + (0.0, 0.0, 1.0)
    uhat = (u @ _HAT).reshape(K, 3, 3)
    q, nq, t, cg, z, M = _tendon_terms(e, u, T, c)
    u0, u1, u2 = u[:, 0:1], u[:, 1:2], u[:, 2:3]
    q0, q1, q2 = q[..., 0], q[..., 1], q[..., 2]
    w = np.stack([u1 * q2 - u2 * q1, u2 * q0 - u0 * q2, u0 * q1 - u1 * q0], axis=-1)  # u x q_g
    a_g = cg[..., None] * (w - t * np.einsum("kgi,kgi->kg", t, w)[..., None])
    rhs = -(a_g.reshape(K, 3 * G) @ c.P_stack)                    # -[a; b]
    n_b = e * c.kse
    vhat = uhat.copy()
    vhat.reshape(K, 9)[:] = v @ _HAT
    rhs[:, :3] -= np.einsum("kij,kj->ki", uhat, n_b)
    rhs[:, 3:] -= np.einsum("kij,kj->ki", uhat, u * c.kbt) + np.einsum("kij,kj->ki", vhat, n_b)
    if f_ext is not None:
        rhs[:, :3] -= np.einsum("kji,j->ki", R, f_ext)
    dy = np.empty_like(y)
    dy[:, 0:3] = np.einsum("kij,kj->ki", R, v)
    dy[:, 3:12] = (R @ uhat).reshape(K, 9)
    dy[:, 12:18] = np.linalg.solve(M, rhs[..., None])[..., 0]
    dy[:, THETA] = np.sqrt(u[:, 0] ** 2 + u[:, 1] ** 2)            # the wrapped bending angle (capstan)
    dy[:, PATHS:] = nq
    return dy


class Shot(NamedTuple):
    """One shooting pass of K trajectories.

    ``wrench`` (K, 6): the tip wrench W in {b1} (about the distal disk centre)
    that this base state holds; ``disk_positions`` (K, n, 3) and
    ``disk_rotations`` (K, n, 3, 3) the end disks in {b1}; ``q`` (K, 3n);
    ``ok`` (K,) False where the pass left the model's range or went non-finite;
    ``path`` (K, M, 12) p and R rows at every step (with ``record``).
    """

    wrench: np.ndarray
    disk_positions: np.ndarray
    disk_rotations: np.ndarray
    q: np.ndarray
    ok: np.ndarray
    path: np.ndarray | None


def _disk_side_wrench(e, u, kse, kbt, dN, offsets):
    """Body wrench of the rod on the distal side of a disk, first estimate: the distal strains taken
    equal to the proximal ones in the backbone tangents.

    ``dN`` (K, 3n) = N_i- - N_i+ of every backbone at the disk (its whole tension where it ends there),
    ``offsets`` (3n, 3): ``[K_se e; K_bt u] + sum dN_i [t_i; r_i x t_i]`` with the proximal tangents.
    With no friction only the ending backbones have dN != 0: the junction rule of the first revision.
    """
    v = e + (0.0, 0.0, 1.0)
    q = v[:, None, :] + _cross(u[:, None, :], offsets[None])
    t = q / np.linalg.norm(q, axis=-1, keepdims=True)
    Tt = dN[..., None] * t
    n_b = e * kse + Tt.sum(axis=1)
    m_b = u * kbt + _cross(offsets[None], Tt).sum(axis=1)
    return n_b, m_b


def _section_wrench(e, u, T, c: _SegmentConstants):
    """Total body wrench of a section (rod + backbones) and its derivative M (K, 6, 6) in (e, u)."""
    _, _, _, _, z, M = _tendon_terms(e, u, T, c)
    F = np.concatenate([e * c.kse, u * c.kbt], axis=1) + np.einsum("kg,kgi->ki", T, z)
    return F, M


def kink_junction(e, u, T_prox, T_dist, c_prox: _SegmentConstants, c_dist: _SegmentConstants,
                  x0: np.ndarray, iterations: int) -> np.ndarray:
    """Distal strains [e+; u+] (K, 6) at a disk where every crossing backbone loads the disk.

    Solves ``F_dist(e+, u+) = F_prox(e-, u-)`` (the total wrench of rod and
    backbones, continuous across a disk that carries no external load: the
    rule n(L-) = n(L+) + sum F_i, F_i = N_i+ t_i+ - N_i- t_i-, of
    docs/cosserat.md) by ``iterations`` Newton steps from ``x0``.
    """
    target, _ = _section_wrench(e, u, T_prox, c_prox)
    x = x0
    for _ in range(iterations):
        F, M = _section_wrench(x[:, :3], x[:, 3:], T_dist, c_dist)
        x = x - np.linalg.solve(M, (F - target)[..., None])[..., 0]
    return x


@contextlib.contextmanager
def first_revision_junctions():
    """Within the block, the first revision's junction rule (no kink loads): a starting point only.

    The estimate restarts a failed cold solve from the solution of this rule
    (module state: one solve at a time per process, as the model runs).
    """
    global KINK_LOADS
    was, KINK_LOADS = KINK_LOADS, False
    try:
        yield
    finally:
        KINK_LOADS = was


def friction_factors(sec: RodSections, sliding: np.ndarray | None, T_all: np.ndarray,
                     theta: np.ndarray) -> np.ndarray | None:
    """Capstan factors exp(-s sgn(N) mu Theta) (K, 3n) at a wrapped angle theta (K,), None without friction."""
    if sliding is None:
        return None
    return np.exp(-(sliding * np.sign(T_all)) * (sec.friction * theta[:, None]))


def friction_active(sec: RodSections, sliding) -> bool:
    """True when the capstan friction changes anything: mu > 0 and some backbone slides."""
    return sliding is not None and sec.friction > 0.0 and bool(np.any(np.asarray(sliding) != 0.0))


def shoot(sec: RodSections, tau: np.ndarray, base: np.ndarray, steps: int = DEFAULT_STEPS,
          record: bool = False, sliding: np.ndarray | None = None) -> Shot:
    """Integrate from the base internal wrench ``base`` (K, 6) = [n(0); m(0)] under tau (K, 3n).

    ``sliding`` (K, 3n) in {-1, 0, +1} or None: each backbone's sliding
    direction (+1 toward the base), for the capstan friction of the disks
    (mu = ``sec.friction``); None, all zero or mu = 0: no friction (the same
    pass as without it).
    """
    fric = friction_active(sec, sliding)
    sl = np.ascontiguousarray(np.broadcast_to(np.asarray(sliding, float), np.shape(tau))) if fric else None
    if not record and jit_enabled():
        mod = _JIT[0]
        T_all = np.ascontiguousarray(-np.asarray(tau, float))
        W, P, Rs, q, ok = mod.shoot_kernel(*mod.pack_sections(sec), T_all,
                                           np.ascontiguousarray(base, dtype=float), int(steps),
                                           sec.friction if fric else 0.0,
                                           sl if fric else np.zeros((1, 1)), KINK_NEWTON_STEPS if KINK_LOADS else 0)
        return Shot(W, P, Rs, q, ok, None)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        return _shoot(sec, tau, base, steps, record, sl)


def _shoot(sec: RodSections, tau: np.ndarray, base: np.ndarray, steps: int, record: bool,
           sliding: np.ndarray | None = None) -> Shot:
    K = base.shape[0]
    n = sec.n
    T_all = -np.asarray(tau, float)  # tension, pull-positive, at the base (the load cells)
    consts = [_segment_constants(sec, k) for k in range(n)]
    y = np.zeros((K, PATHS + consts[0].G))
    y[:, 3:12] = np.eye(3).reshape(9)
    y[:, 12:15] = base[:, :3] / consts[0].kse
    y[:, 15:18] = base[:, 3:] / consts[0].kbt
    P = np.empty((K, n, 3))
    Rs = np.empty((K, n, 3, 3))
    q = np.zeros((K, 3 * n))
    ok = np.ones(K, bool)
    path = [y[:, :12].copy()] if record else None
    W = None
    N_seg = T_all.copy()  # every backbone's tension in the current segment (0 once it ended)
    newton = KINK_NEWTON_STEPS if KINK_LOADS else 0
    for k in range(n):
        c = consts[k]
        T = N_seg @ sec.members[k]
        L = float(sec.lengths[k])
        h = L / steps
        f_ext = sec.gamma[k] * sec.gravity if sec.gamma[k] != 0.0 and np.any(sec.gravity) else None
        for _ in range(steps):
            k1 = _derivative(y, T, c, f_ext)
            k2 = _derivative(y + (0.5 * h) * k1, T, c, f_ext)
            k3 = _derivative(y + (0.5 * h) * k2, T, c, f_ext)
            k4 = _derivative(y + h * k3, T, c, f_ext)
            y = y + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
            if record:
                path.append(y[:, :12].copy())
        P[:, k] = y[:, 0:3]
        R = y[:, 3:12].reshape(K, 3, 3)
        Rs[:, k] = R
        e, u = y[:, 12:15], y[:, 15:18]
        ok &= (np.abs(e).max(axis=1) < MAX_STRAIN) & (np.linalg.norm(u, axis=1) * L < MAX_BEND_PER_SEGMENT)
        q += y[:, PATHS:] @ sec.members[k].T - L * sec.members[k].sum(axis=1)
        # tensions distal of the disk: the backbones of segments <= k end here; the others keep their
        # base tension times the capstan factor of the angle wrapped so far
        factor = friction_factors(sec, sliding, T_all, y[:, THETA])
        N_next = T_all.copy() if factor is None else T_all * factor
        N_next[:, :3 * (k + 1)] = 0.0
        n_b, m_b = _disk_side_wrench(e, u, c.kse, c.kbt, N_seg - N_next, sec.offsets)
        if k + 1 < n:
            nxt = consts[k + 1]
            y2 = np.zeros((K, PATHS + nxt.G))
            y2[:, :12] = y[:, :12]
            y2[:, THETA] = y[:, THETA]
            x = np.concatenate([n_b / nxt.kse, m_b / nxt.kbt], axis=1)
            if newton:
                x = kink_junction(e, u, T, N_next @ sec.members[k + 1], c, nxt, x, newton)
            y2[:, 12:18] = x
            y = y2
            N_seg = N_next
        else:
            W = np.concatenate([np.einsum("kij,kj->ki", R, n_b), np.einsum("kij,kj->ki", R, m_b)], axis=1)
    ok &= np.isfinite(W).all(axis=1) & np.isfinite(q).all(axis=1)
    return Shot(W, P, Rs, q, ok, np.stack(path, axis=1) if record else None)
