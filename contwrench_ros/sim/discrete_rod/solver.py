"""Newton solves of the discrete rod's stationarity: the pose problem and the held problem.

* pose: given the backbone forces tau (and a tip wrench, default zero),
  find the strains (and so the frames and q);
* held: given the joint values q_held the actuators hold and the tip
  wrench W, find the strains and tau (the Lagrange multipliers).

Newton on the KKT system of :func:`.equilibrium.assemble` with its analytic
Jacobian (solved sparse, :mod:`.linear`), a
backtracking line search on the scaled residual, and a cap on each step's
change of bending per element.  Converged when the scaled residual is below
``TOL`` (or when no step improves a residual below ``FLOOR``, the
rounding floor of the sums): forces over ``F0 = max(1 N, |tau|, |f|, |m| / L)``, moments over
``F0 L`` (L the robot's length) and, for the held problem, q over L.  A
start that fails is repeated by continuation in the loads (fractions
``CONTINUATION``).  A solve that does not converge says so (``converged``
False and a ``reason``); nothing returns NaN.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from contwrench_ros.sim.discrete_rod.description import DiscreteRodData
from contwrench_ros.sim.discrete_rod.equilibrium import XI0, assemble
from contwrench_ros.sim.discrete_rod.lie import SERIES_LIMIT
from contwrench_ros.sim.discrete_rod.linear import newton_step

__all__ = ["Solve", "newton", "solve_with_continuation", "TOL", "FLOOR", "MAX_ITERATIONS"]

TOL = 1e-11
FLOOR = 1e-10  # a line search that cannot improve a residual below this has hit rounding: converged
MAX_ITERATIONS = 60
MAX_TURN = 0.2          # rad: the largest change of h |u| of an element per Newton step
CONTINUATION = (0.25, 0.5, 0.75, 1.0)


@dataclass
class Solve:
    """One Newton solve: strains (K, 6), tau (3n,), scaled residual, iterations, converged, reason."""

    xi: np.ndarray
    tau: np.ndarray
    residual: float
    iterations: int
    converged: bool
    reason: str = ""


def _scales(data: DiscreteRodData, tau: np.ndarray, wrench: np.ndarray, held: bool) -> np.ndarray:
    L = data.length
    F0 = max(1.0, float(np.abs(tau).max(initial=0.0)), float(np.linalg.norm(wrench[:3])),
             float(np.linalg.norm(wrench[3:])) / L)
    rows = np.tile(np.array([F0] * 3 + [F0 * L] * 3), data.K)
    if held:
        rows = np.concatenate([rows, np.full(data.offsets.shape[0], L)])
    return 1.0 / rows


def newton(data: DiscreteRodData, xi: np.ndarray, tau: np.ndarray, wrench: np.ndarray,
           q_held: np.ndarray | None = None, tol: float = TOL, max_iterations: int = MAX_ITERATIONS,
           compliance: np.ndarray | None = None) -> Solve:
    """Newton from (xi, tau); with ``q_held`` tau is unknown too (the held problem; ``compliance``: the
    actuation lines' stretch per newton, :func:`.equilibrium.assemble`)."""
    held = q_held is not None
    K, m = data.K, data.offsets.shape[0]
    xi, tau = np.array(xi, float), np.array(tau, float)

    def unpack(x):
        return (x[:6 * K].reshape(K, 6), x[6 * K:]) if held else (x.reshape(K, 6), tau)

    x = np.concatenate([xi.ravel(), tau]) if held else xi.ravel().copy()
    scale = _scales(data, tau, wrench, held)
    best = np.inf
    for it in range(max_iterations + 1):
        xi_, tau_ = unpack(x)
        r, J, _ = assemble(data, xi_, tau_, wrench, q_held, compliance=compliance)
        if held:
            scale = _scales(data, tau_, wrench, held)
        norm = float(np.abs(r * scale).max()) if np.isfinite(r).all() else np.inf
        best = min(best, norm)
        if norm < tol:
            return Solve(xi_.copy(), tau_.copy(), norm, it, True)
        if it == max_iterations or not np.isfinite(norm):
            break
        try:
            dx = newton_step(J, r)
        except RuntimeError as exc:  # SuperLU: singular
            return Solve(xi_.copy(), tau_.copy(), norm, it, False, f"singular Jacobian ({exc})")
        if not np.isfinite(dx).all():
            return Solve(xi_.copy(), tau_.copy(), norm, it, False, "singular Jacobian")
        turn = float(np.abs(dx[:6 * K].reshape(K, 6)[:, 3:] * data.h[:, None]).max())
        step = min(1.0, MAX_TURN / turn) if turn > 0 else 1.0
        merit = np.linalg.norm(r * scale)
        for _ in range(30):
            trial = x + step * dx
            xt, tt = unpack(trial)
            if np.all(np.linalg.norm(xt[:, 3:] * data.h[:, None], axis=1) < SERIES_LIMIT):
                rt = assemble(data, xt, tt, wrench, q_held, jacobian=False, compliance=compliance)[0]
                sc = _scales(data, tt, wrench, held) if held else scale
                if np.isfinite(rt).all() and np.linalg.norm(rt * sc) < (1.0 - 1e-4 * step) * merit:
                    break
            step *= 0.5
        else:
            if norm < FLOOR:
                return Solve(xi_.copy(), tau_.copy(), norm, it, True)
            return Solve(xi_.copy(), tau_.copy(), norm, it, False, "line search failed")
        x = trial
    xi_, tau_ = unpack(x)
    return Solve(xi_.copy(), tau_.copy(), best, max_iterations, False,
                 f"did not converge in {max_iterations} Newton steps (residual {best:.3g})")


def solve_with_continuation(data: DiscreteRodData, tau: np.ndarray, wrench: np.ndarray,
                            q_held: np.ndarray | None = None, start: Solve | None = None,
                            compliance: np.ndarray | None = None) -> Solve:
    """Newton from ``start`` (default: the straight rod at tau); if that fails, by continuation.

    Pose problem: tau and the wrench scaled by the fractions of
    ``CONTINUATION``.  Held problem: the wrench scaled from the start (which
    should hold q_held at zero load, e.g. the pose solution).
    """
    xi0 = np.tile(XI0, (data.K, 1)) if start is None else start.xi
    tau0 = np.asarray(tau, float) if start is None else start.tau
    sol = newton(data, xi0, tau0, wrench, q_held, compliance=compliance)
    if sol.converged:
        return sol
    if q_held is None:   # the pose problem: from the straight rod, tau and the wrench scaled up
        cur = Solve(np.tile(XI0, (data.K, 1)), np.asarray(tau, float), np.inf, 0, True)
    else:                # the held problem: from the start, the wrench scaled up
        cur = Solve(xi0, tau0, np.inf, 0, True)
    total = 0
    for frac in CONTINUATION:
        if q_held is None:
            step = newton(data, cur.xi, frac * np.asarray(tau, float), frac * wrench)
        else:
            step = newton(data, cur.xi, cur.tau, frac * wrench, q_held, compliance=compliance)
        total += step.iterations
        if not step.converged:
            step.reason = f"continuation at {frac:g} of the load: {step.reason}"
            return step
        cur = step
    cur.iterations = total
    return cur

