"""Stationarity of the discrete rod: residual and Jacobian of the KKT system (the variational form).

Unknowns: the strains ``xi_k = (v_k, u_k)`` of every element (constant on
the element) and, for the held problem, the backbone forces tau (the
Lagrange multipliers of ``q(xi) = q_held``).  Frames: ``g_0 = I``,
``g_{k+1} = g_k exp(h_k xi_k)`` (:mod:`.lie`).

Total potential of the rod and its actuators (tension ``T = -tau``: an
actuator holding tension T stores ``T q``)::

    Pi = sum_k h_k / 2 (xi_k - xi0)^T K_k (xi_k - xi0) + sum_j T_j q_j(xi),
    q_j = sum_{k crossed by j} h_k (|v_k + u_k x r_j| - 1)

(``xi0 = (e3, 0)``, ``K_k = diag(GA, GA, EA, EI, EI, GJ)``; the path
lengths are those of docs/cosserat.md, "Outputs").  The loads (the tip
wrench ``W = [f; m]`` on the last node, in {b1}, moment about the disk
centre, and gravity lumped on the nodes) do virtual work: changing
``xi_k`` by ``d xi`` moves frame k+1 and everything distal by the body twist
``eta = h_k J_r(h_k xi_k) d xi``, so their generalized force is
``h_k J_r^T w_{k+1}`` with ``w_a`` the wrench of the loads distal of node a
in frame a's coordinates, about its origin.  Stationarity, divided by h_k:

    F_k = K_k (xi_k - xi0) - sum_j tau_j c_jk P_j^T t_jk - J_r(h_k xi_k)^T w_{k+1} = 0,

``P_j = [I, -r_j^]`` (so ``P_j xi = v + u x r_j``), ``t_jk`` the unit
backbone tangent in element k, ``c_jk`` 1 where backbone j crosses element
k.  Kink loads at the disks, the ending backbones' point loads and the
junctions between sections are not written down: they are what this
stationarity means at the element boundaries.

The Jacobian is analytic: the element blocks (stiffness, the backbones'
``P^T (I - t t^T) P / |a|``, the derivative of ``J_r^T w`` by the series of
:func:`.lie.right_jacobian_transpose_derivative`) and the coupling between
elements through the loads, which is of rank 3 per pair (k, j):
``-J_r,k^T U_{k+1} A_j`` for j <= k (node k+1 and what is distal of it
turn with element j: ``U_a = [R_a^T S_a^; R_a^T (M_a^ + G_a)]``) and
``-J_r,k^T [0; R_{k+1}^T] C_j`` for j > k (the loads distal of element j
move: ``C_j = -S_{j+1}^ B_j + G_{j+1} A_j``), with ``S_a``, ``M_a`` the force
and the moment about p_a of the loads at the nodes n >= a, ``G_a = sum
[F_n]^[p_n - p_a]^`` and ``A_j``, ``B_j`` the spatial rotation and
translation of node j+1 per ``d xi_j``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from contwrench_ros.sim.discrete_rod.description import DiscreteRodData
from contwrench_ros.sim.discrete_rod.lie import hat, right_jacobian, right_jacobian_transpose_derivative, se3_exp

__all__ = ["Kinematics", "JacobianParts", "kinematics", "path_changes", "assemble", "XI0"]

XI0 = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])


@dataclass(frozen=True)
class Kinematics:
    """Node frames (K + 1) of strains xi (K, 6): ``R`` (K+1, 3, 3), ``p`` (K+1, 3); ``Jr`` (K, 6, 6)."""

    R: np.ndarray
    p: np.ndarray
    Jr: np.ndarray
    X: np.ndarray


@dataclass(frozen=True)
class JacobianParts:
    """The Jacobian of :func:`assemble` by its pieces (K elements, m = 3n backbones).

    ``D`` (K, 6, 6) the element blocks; the coupling ``-Y_k A_j`` (j <= k) and
    ``-Z_k C_j`` (j > k) with ``Y``, ``Z`` (K, 6, 3), ``A``, ``C`` (K, 3, 6);
    for the held problem ``tau_columns`` (m, K, 6) = dF_k/dtau_j,
    ``q_rows`` (m, K, 6) = dq_j/dxi_k and ``compliance`` (m,) = dq_j/dtau_j.
    """

    D: np.ndarray
    Y: np.ndarray
    A: np.ndarray
    Z: np.ndarray
    C: np.ndarray
    tau_columns: np.ndarray | None = None
    q_rows: np.ndarray | None = None
    compliance: np.ndarray | None = None

    def dense(self) -> np.ndarray:
        """The whole Jacobian as a dense matrix (6K (+ m) square)."""
        K = self.D.shape[0]
        lower = np.einsum("kac,jcd->kjad", self.Y, self.A)
        upper = np.einsum("kac,jcd->kjad", self.Z, self.C)
        tri = np.tril(np.ones((K, K), bool))
        blocks = -np.where(tri[:, :, None, None], lower, upper)
        idx = np.arange(K)
        blocks[idx, idx] += self.D
        n6 = 6 * K
        if self.tau_columns is None:
            return blocks.transpose(0, 2, 1, 3).reshape(n6, n6)
        m = self.tau_columns.shape[0]
        J = np.zeros((n6 + m, n6 + m))
        J[:n6, :n6] = blocks.transpose(0, 2, 1, 3).reshape(n6, n6)
        J[:n6, n6:] = self.tau_columns.transpose(1, 2, 0).reshape(n6, m)
        J[n6:, :n6] = self.q_rows.reshape(m, n6)
        J[n6:, n6:] = np.diag(self.compliance)
        return J


def kinematics(data: DiscreteRodData, xi: np.ndarray, jacobians: bool = True) -> Kinematics:
    """Frames by the exact exponential of every element, from the base frame (identity at the origin)."""
    X = data.h[:, None] * xi
    Rrel, prel = se3_exp(X)
    K = data.K
    R = np.empty((K + 1, 3, 3))
    p = np.empty((K + 1, 3))
    R[0], p[0] = np.eye(3), 0.0
    for k in range(K):
        p[k + 1] = p[k] + R[k] @ prel[k]
        R[k + 1] = R[k] @ Rrel[k]
    return Kinematics(R, p, right_jacobian(X) if jacobians else None, X)


def _tangents(data: DiscreteRodData, xi: np.ndarray):
    """a_jk = v_k + u_k x r_j (3n, K, 3) and |a_jk|."""
    a = xi[None, :, :3] + np.cross(xi[None, :, 3:], data.offsets[:, None, :])
    return a, np.linalg.norm(a, axis=-1)


def path_changes(data: DiscreteRodData, xi: np.ndarray) -> np.ndarray:
    """q (3n,): each backbone's path length minus its rest length [m]."""
    _, norm = _tangents(data, xi)
    return ((norm - 1.0) * data.h[None, :] * data.crosses).sum(axis=1)


def _projector(data: DiscreteRodData) -> np.ndarray:
    """P_j = [I, -r_j^] (3n, 3, 6)."""
    m = data.offsets.shape[0]
    P = np.zeros((m, 3, 6))
    P[:, :, :3] = np.eye(3)
    P[:, :, 3:] = -hat(data.offsets)
    return P


def assemble(data: DiscreteRodData, xi: np.ndarray, tau: np.ndarray, wrench: np.ndarray,
             q_held: np.ndarray | None = None, jacobian: bool = True, compliance: np.ndarray | None = None):
    """(residual, :class:`JacobianParts` or None, kinematics) of the stationarity (module docstring).

    Without ``q_held`` (the pose problem) the unknowns are xi (6K) and tau is
    given; with it (the held problem) they are [xi, tau] (6K + 3n) and the
    residual ends with ``q(xi) + c tau - q_held`` (3n, metres; c the
    actuation lines' ``compliance``, m/N, default 0: the encoders read the
    path plus the lines' stretch).
    """
    m = data.offsets.shape[0]
    kin = kinematics(data, xi)
    R, p, Jr = kin.R, kin.p, kin.Jr
    # loads on the nodes (spatial): gravity, the tip force; the tip moment apart
    F = data.node_forces.copy()
    F[-1] += wrench[:3]
    S = np.cumsum(F[::-1], axis=0)[::-1]
    Mp = np.cumsum(np.cross(p, F)[::-1], axis=0)[::-1]
    M = wrench[3:][None, :] + Mp - np.cross(p, S)
    Rt = np.swapaxes(R, 1, 2)
    w = np.concatenate([np.einsum("aji,aj->ai", R, S), np.einsum("aji,aj->ai", R, M)], axis=1)  # R^T S, R^T M
    a, norm = _tangents(data, xi)
    t = a / norm[..., None]
    P = _projector(data)
    c = data.crosses * tau[:, None]                                     # (3n, K) tau_j c_jk
    grad = np.einsum("jab,jka->jkb", P, t)                              # P_j^T t_jk (3n, K, 6)
    JrTw, dJrTw = right_jacobian_transpose_derivative(kin.X, w[1:])
    res = data.stiffness * (xi - XI0) - np.einsum("jk,jkb->kb", c, grad) - JrTw
    parts = [res.reshape(-1)]
    if q_held is not None:
        stretch = 0.0 if compliance is None else compliance * tau
        parts.append(path_changes(data, xi) + stretch - q_held)
    residual = np.concatenate(parts)
    if not jacobian:
        return residual, None, kin
    # coupling through the loads
    hJ = data.h[:, None, None] * Jr
    A = R[1:] @ hJ[:, 3:, :]                                            # (K, 3, 6)
    B = R[1:] @ hJ[:, :3, :]
    Pa = np.cumsum(np.einsum("ni,nj->nij", p, F)[::-1], axis=0)[::-1]  # sum_{n>=a} p_n F_n^T
    trace = np.trace(Pa, axis1=1, axis2=2) - np.einsum("ai,ai->a", p, S)
    G = Pa - np.einsum("ai,aj->aij", p, S) - trace[:, None, None] * np.eye(3)
    U = np.concatenate([Rt @ hat(S), Rt @ (hat(M) + G)], axis=1)        # (K+1, 6, 3)
    JrT = np.swapaxes(Jr, 1, 2)
    # element blocks
    Tperp = (np.eye(3) - t[..., :, None] * t[..., None, :]) / norm[..., None, None]   # (3n, K, 3, 3)
    H = np.einsum("jk,jai,jkab,jbd->kid", c, P, Tperp, P)
    D = np.eye(6) * data.stiffness[:, None, :] - H - data.h[:, None, None] * dJrTw
    held = q_held is not None
    parts = JacobianParts(
        D=D, Y=JrT @ U[1:], A=A, Z=JrT[:, :, 3:] @ Rt[1:], C=-hat(S[1:]) @ B + G[1:] @ A,
        tau_columns=-(data.crosses[:, :, None] * grad) if held else None,
        q_rows=(data.crosses[:, :, None] * data.h[None, :, None] * grad) if held else None,
        compliance=(np.zeros(m) if compliance is None else np.asarray(compliance, float)) if held else None)
    return residual, parts, kin
