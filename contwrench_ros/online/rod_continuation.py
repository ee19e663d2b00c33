"""The rod correction between two rod solves, continued in the state (issue 25).

The rod (:mod:`contwrench_ros.models.cosserat`) answers about 100 samples a
second; the constant-curvature (CC) stream runs at 1 kHz.  Each rod answer
at a sample x0 = [tau0, w0] is an *anchor*: the rod's wrench W_rod(x0)
and its sensitivity G = dW_rod/dx at x0 (the implicit-function theorem on
the rod's tilt residual, :mod:`contwrench_ros.models.cosserat.sensitivity`).
A sample x gets the rod's first-order answer there, published as the CC
wrench plus a correction (so that the tare of ``wrench`` applies)::

    dW(x) = W_rod(x0) + G (x - x0) - W_cc(x),   W_corrected = W_cc,tared(x) + dW(x)

This is the issue's ``W_cc(x) + dW(x0) + (G - dW_cc/dx)(x - x0)`` without
CC's own second-order remainder ``W_cc(x) - W_cc(x0) - dW_cc/dx (x - x0)``:
on rod-made data CC is far from linear where its chi is large (the remainder
reached 100 N over 6 samples of a slow sweep where the rod's own stayed below
1 mN, ``test/online/test_rod_continuation.py``), so the rod's answer is
continued by itself and no CC gradient is needed.

**The state's coordinates.**  x = [tau, w] with w the end-disk tilts
``w_t = phi_t [cos delta_t, -sin delta_t]`` (phi_t = pi/2 - theta_t, the
coordinates of the rod's inverse, :mod:`contwrench_ros.models.cosserat.inverse`),
not psi itself: where a segment is nearly straight its bending direction
delta swings by up to pi over a few samples while the rod hardly changes, so
W is far from linear in delta (on the 1 kHz sweep a segment passing within
0.2 degrees of straight gave 89 mN at a first-order step of 0.28 N in psi),
while it is smooth in w, which does not wrap either.  The rod gives G in
[tau, psi] columns; :func:`anchor_state` turns its psi columns into w columns
(``G_w = G_psi (dw/dpsi)^-1``, finite at phi -> 0 because the delta column
of G_psi vanishes like phi).

**Along the motion, second order.**  With two anchors (x_prev, G_prev)
and (x0, G0), ``G0 - G_prev ~ H u`` for u = x0 - x_prev (H the rod's
second derivative), so the curvature term along the last motion is
``0.5 alpha (G0 - G_prev) dx`` with ``alpha = (u . dx) / (u . u)`` in the
norm below (clipped to [-1, 1]); it is exact for dx along u and costs no
solve.  On the 1 kHz sweep it cut the median error from 0.45 to 0.11 mN
(``bench/bench_rod_continuation.py``).

**Where the continued answer is trusted.**  Its error is of second order (or
higher), ``e(x) ~ kappa |x - x0|^2`` in the norm ``|dx| = |s * dx|`` where
``s_i`` is the force size of column i of G (N per unit of x_i: the norm is
the first-order change of the rod's force).  Each new anchor x1 measures
kappa: the continued answer's error at x1 is
``e1 = |W_rod(x1) - continued(x1)|`` (force), so
``kappa = (e1 - NOISE_FORCE) / |x1 - x0|^2``.  The trusted radius is
``r = sqrt(trust_force / max kappa)`` over the last CURVATURE_MEMORY pairs:
within r the first-order answer is used as is (``state``); beyond it the
first-order step stops growing at r (``W_rod(x0) + G (x - x0) r / |x - x0|``)
and the sample is counted ``extrapolated``: its error is not known to stay
below ``trust_force``, but it never grows faster than the rod's first-order
change itself.  Until two anchors have given a kappa, r = 0 (W_rod(x0)).

**Flagged answers.**  A rod answer at chi above ``max_chi`` (the tau
sensitivity is so large that the answer is mostly noise amplification), or
more than ``jump_force`` from the anchor's first-order prediction (a
different branch of the rod's solutions, or a sample the rod solved badly),
is not used: it is counted by flag and kept as a candidate; the next answer
that agrees with the candidate rather than with the anchor confirms it (the
robot did move there).

Without a sensitivity (an answer without G) the continuation in time
serves: ``dW = W_rod - W_cc`` of the two newest anchors continued linearly
in the stamp, for at most one anchor interval (``time``).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np


__all__ = ["Anchor", "StateContinuation", "state_of", "anchor_state", "tilts", "curvature_term", "MAX_CHI",
           "TRUST_FORCE", "JUMP_FORCE", "NOISE_FORCE", "CURVATURE_MEMORY", "SERVED"]

MAX_CHI = 100.0  # until the estimator's max_chi (issue 23) is passed in: rod answers above are flagged
# N: the error the trusted radius allows (how its choice moves the tail: docs/performance.md, issue 25)
TRUST_FORCE = 5e-3
JUMP_FORCE = 0.5  # N: a rod answer this far from the anchor's prediction is flagged
NOISE_FORCE = 1e-5  # N: the rod solver's own scatter, not counted as curvature
CURVATURE_MEMORY = 2  # anchor pairs whose largest kappa sets the trusted radius (a longer memory keeps a
# radius shrunk by one sharp turn for many anchors after it, and the capped step then errs instead)
SCALE_FLOOR = 1e-9  # N per unit of x: a column of G_rod below this does not count in |dx|
PHI_FLOOR = 1e-12  # rad: |phi| below this is taken as this in the tilt columns (the delta column is ~0 there)
SERVED = ("state", "extrapolated", "time")


def tilts(psi: np.ndarray) -> np.ndarray:
    """End-disk tilts w (2n,) of psi (2n,): ``w_t = phi_t [cos delta_t, -sin delta_t]``, phi_t = pi/2 - theta_t.

    Example: psi = [pi/2 - 0.1, 0] (one segment bent 0.1 rad towards x) gives w = [0.1, 0].
    """
    psi = np.asarray(psi, float).reshape(-1)
    phi = np.pi / 2 - psi[0::2]
    w = np.empty_like(psi)
    w[0::2] = phi * np.cos(psi[1::2])
    w[1::2] = -phi * np.sin(psi[1::2])
    return w


def state_of(psi: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """x = [tau (3n), w (2n)]: the joint forces and the end-disk tilts of psi, the state G is linear in."""
    return np.concatenate([np.asarray(tau, float).reshape(-1), tilts(psi)])


def anchor_state(psi: np.ndarray, tau: np.ndarray, G: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    """(x, G_x): the state of a rod answer and its sensitivity G = dW/d[tau, psi] (6, 5n) in x's columns.

    The tau columns stay; the psi columns become tilt columns, ``G_w = G_psi J^-1`` with
    J = dw/dpsi block-diagonal, per segment ``J^-1 = [[-c, s], [-s/phi, -c/phi]]``
    (rows theta, delta; c, s of delta).
    """
    x = state_of(psi, tau)
    if G is None:
        return x, None
    G = np.asarray(G, float)
    psi = np.asarray(psi, float).reshape(-1)
    m = psi.size
    n3 = G.shape[-1] - m
    phi = np.pi / 2 - psi[0::2]
    phi = np.where(np.abs(phi) >= PHI_FLOOR, phi, np.copysign(PHI_FLOOR, phi))
    c, s = np.cos(psi[1::2]), np.sin(psi[1::2])
    g_theta, g_delta = G[:, n3::2], G[:, n3 + 1::2]
    G_x = G.copy()
    G_x[:, n3::2] = -c * g_theta - (s / phi) * g_delta
    G_x[:, n3 + 1::2] = s * g_theta - (c / phi) * g_delta
    return x, G_x


def curvature_term(x0: np.ndarray, G0: np.ndarray, x1: np.ndarray, G1: np.ndarray, scale: np.ndarray,
                   dx: np.ndarray) -> np.ndarray:
    """The second-order term at x0 + dx from the anchors (x0, G0) and (x1, G1): ``0.5 alpha (G1 - G0) dx``.

    Along u = x1 - x0, ``H u ~ G1 - G0`` (H the rod's second derivative), so
    ``H[dx, dx] ~ alpha (G1 - G0) dx`` with ``alpha = (u . dx) / (u . u)`` in the
    norm ``|scale * .|``, clipped to [-1, 1]; exact for dx along u.  Zero when x1 = x0.
    """
    u = scale * (x1 - x0)
    uu = float(u @ u)
    if uu <= 0.0:
        return np.zeros(G0.shape[0])
    alpha = float(np.clip(u @ (scale * dx) / uu, -1.0, 1.0))
    return 0.5 * alpha * ((G1 - G0) @ dx)


@dataclass(frozen=True)
class Anchor:
    """One rod answer the stream is continued from (x = [tau, psi], stamp in ns)."""

    stamp: int
    x: np.ndarray | None
    wrench: np.ndarray  # (6,) W_rod at x
    dW: np.ndarray  # (6,) W_rod - W_cc at x (the continuation in time)
    G: np.ndarray | None  # (6, m) dW_rod/dx at x; None: no sensitivity (time continuation)
    scale: np.ndarray | None  # (m,) force size of G's columns [N per unit of x_i]

    def step(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x, float) - self.x

    def distance(self, x: np.ndarray) -> float:
        return float(np.linalg.norm(self.scale * self.step(x)))

    def predict(self, x: np.ndarray) -> np.ndarray:
        """The rod's first-order answer at x."""
        return self.wrench + self.G @ self.step(x)


class StateContinuation:
    """The anchors of one stream and the correction of every sample (no rclpy, no clock of its own)."""

    def __init__(self, *, trust_force: float = TRUST_FORCE, jump_force: float = JUMP_FORCE,
                 max_chi: float = MAX_CHI, timeout_ns: int | None = None, max_gap_ns: int | None = None,
                 second_order: bool = True) -> None:
        self.second_order = second_order  # add the curvature along the last motion (two anchors' G)
        self.trust_force = float(trust_force)
        self.jump_force = float(jump_force)
        self.max_chi = float(max_chi)
        self.timeout_ns = timeout_ns  # a sample further than this from the anchor's stamp: not corrected
        self.max_gap_ns = max_gap_ns  # two anchors further apart than this give no rate in time
        self.anchor: Anchor | None = None
        self.previous: Anchor | None = None
        self.candidate: Anchor | None = None
        self._kappa: deque[float] = deque(maxlen=CURVATURE_MEMORY)
        self.last_error = math.nan  # the continued answer's error at the newest anchor [N]
        self.largest_error = 0.0
        self.reach = 0.0  # |x - x0| / trusted radius of the last corrected sample (0 in time, inf before a radius)

    @property
    def radius(self) -> float:
        """The trusted |x - x0| (N of first-order force change); 0 until a kappa is known."""
        if not self._kappa:
            return 0.0
        kappa = max(self._kappa)
        return math.inf if kappa <= 0.0 else math.sqrt(self.trust_force / kappa)

    def add(self, stamp: int, x: np.ndarray | None, W_rod: np.ndarray, W_cc: np.ndarray,
            G: np.ndarray | None = None, chi: float = math.nan) -> str:
        """Take one rod answer: '' when it became the anchor, else its flag ('chi' or 'jump').

        x and G share their columns: for the rod's answer, :func:`anchor_state` of its psi, tau and
        sensitivity.
        """
        W_rod = np.asarray(W_rod, float)
        scale = None
        usable = G is not None and x is not None and np.isfinite(G).all()
        if usable:
            G = np.asarray(G, float)
            x = np.asarray(x, float)
            scale = np.linalg.norm(G[:3], axis=0)
            scale = np.where(scale > SCALE_FLOOR, scale, 0.0)
        new = Anchor(int(stamp), x, W_rod, W_rod - np.asarray(W_cc, float), G if usable else None, scale)
        if math.isfinite(chi) and chi > self.max_chi:
            return "chi"
        if self.anchor is not None and self.anchor.G is not None and usable:
            error = float(np.linalg.norm((W_rod - self._continued(self.anchor, self.previous,
                                                                  self.anchor.step(x)))[:3]))
            if error > self.jump_force:
                if self.candidate is not None and self.candidate.G is not None and \
                        np.linalg.norm((W_rod - self.candidate.predict(x))[:3]) <= self.jump_force:
                    self._kappa.clear()  # confirmed: the stream moves to the candidate's branch
                    self.anchor, self.candidate = self.candidate, None
                else:
                    self.candidate = new
                    return "jump"
            else:
                self.last_error = error
                self.largest_error = max(self.largest_error, error)
                d = self.anchor.distance(x)
                if d > 0.0:
                    self._kappa.append(max(error - NOISE_FORCE, 0.0) / (d * d))
        self.candidate = None
        gap_ok = self.anchor is not None and (self.max_gap_ns is None or stamp - self.anchor.stamp <= self.max_gap_ns)
        self.previous = self.anchor if gap_ok else None
        self.anchor = new
        return ""

    def _continued(self, a: Anchor, p: Anchor | None, dx: np.ndarray) -> np.ndarray:
        """W_rod(x0) + G dx, plus (``second_order``) the curvature along the last motion from two anchors' G."""
        W = a.wrench + a.G @ dx
        if self.second_order and p is not None and p.G is not None and p.x is not None:
            W = W + curvature_term(a.x, a.G, p.x, p.G, a.scale, dx)
        return W

    def correct(self, stamp: int, x: np.ndarray | None, W_cc: np.ndarray | None = None
                ) -> tuple[np.ndarray | None, str]:
        """(dW, how) for a sample x whose raw CC wrench is W_cc: how is one of SERVED, or 'stale' / 'none'
        with dW None.  ``W_cc + dW`` is the continued rod answer."""
        a = self.anchor
        self.reach = 0.0
        if a is None:
            return None, "none"
        ahead = int(stamp) - a.stamp
        if self.timeout_ns is not None and abs(ahead) > self.timeout_ns:
            return None, "stale"
        if a.G is not None and x is not None and W_cc is not None:
            dx = a.step(np.asarray(x, float))
            d = float(np.linalg.norm(a.scale * dx))
            r = self.radius
            self.reach = d / r if r > 0.0 else (math.inf if d > 0.0 else 0.0)
            if d > r:
                return a.wrench + a.G @ dx * (r / d) - W_cc, "extrapolated"
            return self._continued(a, self.previous, dx) - W_cc, "state"
        dW = a.dW
        p = self.previous
        if p is not None and 0 < ahead and a.stamp > p.stamp:
            span = a.stamp - p.stamp
            dW = dW + (a.dW - p.dW) * (min(ahead, span) / span)
        return dW, "time"
