"""Cold starts of a rod estimate and the choice between their solutions (issue 27's branch check).

The rod's inverse is not unique: at fixed tau the map W -> psi has folds
(det dpsi/dW changes sign inside the load range), and about one line in
five of exact rod data (300 loaded poses of the Table II robot, 0.05-0.45 N,
<= 3 mN m) has two or more wrenches whose tilts match psi to 1e-10 rad,
all stable equilibria (det dW/db > 0, as for the unloaded rod).  psi
(two angles per end disk) does not see the disks' twist; the solutions
differ mostly in it.  From q (3n joint values, 6 unknowns) the fit is over-
determined and the trouble is local minima of the least squares instead.

A cold estimate (no warm start) therefore solves every sample from
COLD_STARTS starts:

* ``unloaded``: the unloaded rod under tau (the single start before);
* ``force``: the best pure-force fit (the ``force`` prior, Levenberg-Marquardt
  from the unloaded rod), then all six unknowns from there;
* ``torsion+`` / ``torsion-``: the rod under tau and a tip moment of
  +-TORSION_START about the unloaded tip axis (the direction psi sees least),

and keeps, per sample, among the converged solutions whose residual is
within ``tie`` of the best one (psi: RESIDUAL_TIE rad; q: Q_RESIDUAL_TIE m),
the one with the least moment |M| about the reference point: with q the
global least-squares minimum (ties aside), with psi the least-moment exact
solution (a tip contact loads the rod with a force; the twist that an extra
moment buys is what psi does not measure).  ``ambiguous`` marks samples with
two or more such solutions farther apart than DISTINCT (scaled wrench, N;
moments divided by the robot's length); ``alternative`` is the runner-up.
This is a rule, not a proof: on the branch check it picks the applied wrench
in 300 of 300 lines (seed 27) and 293 of 300 (seed 28); an ``ambiguous``
sample's answer is one of two (or more) wrenches the data cannot tell apart.

**Along a stream** a sample starts from the solution before it, predicted
along the branch by the secant of the two solutions before it
(:func:`secant_start`).  Where two branches of exact solutions cross (psi
cannot tell them apart: the ambiguity above), a start at the previous
solution can land on the other branch and the stream then follows it
continuously (on the rod-made 1 kHz sweep of ``bench/bench_rod_continuation.py``,
sampled every 10 ms at 32 steps, 410 of 1000 samples ended 0.1-4.4 N from the
applied wrench, all exact for psi; with the secant none was off by 10 mN).
A predictor along the tangent is what continuation methods use to stay on
a branch through a transversal crossing.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from contwrench_ros.models.cosserat.section import RodSections
from contwrench_ros.models.cosserat.shooting import scales, solve_base

__all__ = ["COLD_STARTS", "TORSION_START", "RESIDUAL_TIE", "Q_RESIDUAL_TIE", "FORCE_FIT_ITERATIONS", "DISTINCT",
           "SECANT_LIMIT", "start_bases", "choose", "secant_start"]

COLD_STARTS = ("unloaded", "force", "torsion+", "torsion-")  # () or ("unloaded",): the single start
TORSION_START = 3e-3   # N m: tip moment of the torsion starts (the largest moment of sim.rod_lab's loads; not tuned)
RESIDUAL_TIE = 1e-8    # rad: solutions this close to the best residual (psi) count as exact ties
Q_RESIDUAL_TIE = 1e-9  # m: the same from joint values
FORCE_FIT_ITERATIONS = 10  # Levenberg-Marquardt iterations of the pure-force fit (a start: 40 found the same
#                            solutions on both seeds of the branch check, 30 % slower from psi)
DISTINCT = 1e-3        # scaled wrench distance (N) beyond which two solutions are different wrenches
SECANT_LIMIT = 2.0     # largest |alpha| of the secant predictor (a step at most twice the last one)


def start_bases(sec: RodSections, tau: np.ndarray, unloaded, force_fit: Callable[[], tuple] | None,
                steps: int, sliding: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Base wrenches (N, 6) of the starts after ``unloaded`` in COLD_STARTS.

    ``unloaded``: the :class:`~.shooting.BaseSolve` of the rod under tau at W = 0 (its tip axis orients
    the torsion starts); ``force_fit()``: the ``force``-prior solve (``solve_inverse(..., final=False)``),
    whose last base is the start (its rows whose passes left the range fall back to the unloaded base).
    """
    out: dict[str, np.ndarray] = {}
    b0 = unloaded.base
    for name in COLD_STARTS:
        if name == "unloaded":
            continue
        if name == "force":
            if force_fit is None:
                continue
            fit = force_fit()
            b = np.asarray(fit[7], float)
            out[name] = np.where(np.isfinite(b).all(axis=1, keepdims=True), b, b0)
        elif name in ("torsion+", "torsion-"):
            sign = 1.0 if name.endswith("+") else -1.0
            W = np.zeros((tau.shape[0], 6))
            W[:, 3:] = sign * TORSION_START * unloaded.shot.disk_rotations[:, -1, :, 2]
            sol = solve_base(sec, tau, W, b0, steps, sliding=sliding)
            out[name] = np.where(sol.converged[:, None], sol.base, b0)
        else:
            raise ValueError(f"COLD_STARTS: unknown start {name!r}; known: unloaded, force, torsion+, torsion-")
    return out


def choose(candidates: list[tuple], sec: RodSections, use_q: bool):
    """Per sample, the index of the candidate kept, ``ambiguous`` (N,) and the runner-up's wrench (N, 6).

    ``candidates``: results of :func:`~.inverse.solve_inverse` (``final=True``) for the same rows from
    different starts (field 0 the wrench about the reference point, 4 the residual, 5 converged).
    """
    W = np.stack([c[0] for c in candidates], axis=1)            # (N, C, 6)
    res = np.stack([np.where(c[5], c[4], np.inf) for c in candidates], axis=1)
    N = res.shape[0]
    best = res.min(axis=1)
    tie = Q_RESIDUAL_TIE if use_q else RESIDUAL_TIE
    exact = np.isfinite(res) & (res <= best[:, None] + tie)
    moment = np.where(exact, np.linalg.norm(W[..., 3:], axis=2), np.inf)
    pick = np.argmin(moment, axis=1)
    pick = np.where(np.isfinite(best), pick, 0)                 # none converged: the unloaded start's failure
    s = scales(sec)
    rows = np.arange(N)
    far = np.linalg.norm((W - W[rows, pick][:, None]) * s, axis=2) > DISTINCT
    other = exact & far
    ambiguous = other.any(axis=1)
    second = np.argmin(np.where(other, moment, np.inf), axis=1)
    alternative = np.where(ambiguous[:, None], W[rows, second], 0.0)
    return pick, ambiguous, alternative


def secant_start(b1: np.ndarray, b0: np.ndarray, x2: np.ndarray, x1: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """Base wrenches (N, 6) to start samples x2 (N, m) from, given the solutions b1 at x1 and b0 at x0 before.

    ``b1 + alpha (b1 - b0)`` with ``alpha = (x2 - x1) . (x1 - x0) / |x1 - x0|^2`` (the new step's share of
    the last one, clipped to +-SECANT_LIMIT; 0 where x1 = x0, a hold).  x are a sample's measured values
    ([tau, w] with the end-disk tilts w, not psi, whose directions wrap by 2 pi; or [tau, q]).  Example: evenly spaced samples along a line (x0 = 0, x1 = 1, x2 = 2) give
    alpha = 1, the linear extrapolation ``2 b1 - b0``; a hold (x2 = x1) gives b1.
    """
    u = np.asarray(x1, float) - np.asarray(x0, float)
    v = np.asarray(x2, float) - np.asarray(x1, float)
    uu = np.einsum("ij,ij->i", u, u)
    alpha = np.where(uu > 0.0, np.einsum("ij,ij->i", u, v) / np.where(uu > 0.0, uu, 1.0), 0.0)
    alpha = np.clip(alpha, -SECANT_LIMIT, SECANT_LIMIT)
    return np.asarray(b1, float) + alpha[:, None] * (np.asarray(b1, float) - np.asarray(b0, float))
