"""Every K-th sample with the rod, the rest by the state continuation (issue 25; ``process --stride K``).

A long recording estimated with the rod costs one rod solve per sample.
:func:`strided_rod_estimate` solves only every K-th usable sample (a stream:
each warm-started from the one K samples before) with its sensitivity G,
and gives each sample in between the rod's answer continued from the
newest anchor before it, exactly as the estimator's ``wrench_corrected``
does online (:class:`~contwrench_ros.online.rod_continuation.StateContinuation`:
``W_rod(x0) + G (x - x0)`` within the trusted radius, the step cut at the
radius beyond it, flagged anchors not used).  Rows that are anchors keep the
rod's own estimate; a continued row takes chi, rank, cond and residual of
its anchor.  Rows before the first valid anchor, or whose anchor was
rejected with no earlier one, get ``valid`` False and a reason.

**Between two anchors (offline).**  A recording is known as a whole, so a
row k between two accepted anchors a and b (at most 2K rows apart) is
continued from both: each gives its second-order answer at x_k,
``W_i + G_i dx_i + 0.5 alpha_i (G_o - G_i) dx_i`` (the curvature along the
segment between them, H u ~ G_b - G_a with u = x_b - x_a, as
:class:`~contwrench_ros.online.rod_continuation.StateContinuation` does
along the last motion; ``alpha_i = (u . dx_i) / (u . u)`` in the norm of G's
force columns, clipped to [-1, 1]), and the two are weighed by inverse
distance, ``(d_b W_a + d_a W_b) / (d_a + d_b)`` (served ``between``).  Each
answer's error is of third order in its distance, and the nearer anchor is
at most half the way; on ``bags/sweep`` at K = 10 this took the median
difference from the full rod estimates from 1.2 mN (one-sided, online) to
0.09 mN (docs/performance.md, issue 25).
"""
from __future__ import annotations

from collections import Counter

import numpy as np

from contwrench_ros.estimation.estimator import DEFAULT_MAX_CHI, amplification_rule, as_sliding
from contwrench_ros.core.robot import Robot
from contwrench_ros.models.base import WrenchEstimate
from contwrench_ros.online.rod_continuation import StateContinuation, anchor_state, curvature_term, state_of

__all__ = ["strided_rod_estimate"]


def strided_rod_estimate(robot: Robot, psi: np.ndarray, tau: np.ndarray, stride: int, *,
                         prior: str = "min_norm", tool_offset=None, direction=None,
                         max_chi: float = DEFAULT_MAX_CHI, continuation: dict | None = None,
                         sliding=None) -> tuple[WrenchEstimate, dict]:
    """(estimate of every row of psi (N, 2n), tau (N, 3n), the counts) with rod solves at every stride-th row.

    ``sliding`` (N, 3n): the rows' sliding directions; the anchors' go to a rod that models friction.
    The counts: ``rod_solves``, ``served`` ({anchor, state, extrapolated,
    time}) and ``flagged`` ({chi, jump}).
    """
    from contwrench_ros.models.cosserat import MODEL

    if not isinstance(stride, (int, np.integer)) or stride < 1:
        raise ValueError(f"stride: expected a positive integer, got {stride!r}")
    rod = robot.replace(model="cosserat")
    psi = np.asarray(psi, float).reshape(-1, robot.n_config)
    tau = np.asarray(tau, float).reshape(-1, robot.n_joints)
    N = psi.shape[0]
    anchors = np.arange(0, N, int(stride))
    # one process: the helpers of a large batch do not send G back
    more = {}
    if sliding is not None and MODEL.provides("friction"):
        more["sliding"] = as_sliding(robot, sliding, (N,))[anchors]
    est = MODEL.estimate(rod, psi[anchors], tau[anchors], prior=prior, tool_offset=tool_offset,
                         direction=direction, parallel=False, **more)
    est = amplification_rule(est, rod, psi[anchors], max_chi)  # issue 23: rank and chi, as every estimate
    G = est.wrench_sensitivity
    out = {"wrench": np.zeros((N, 6)), "chi": np.zeros(N), "rank": np.zeros(N, np.int64),
           "cond": np.full(N, 1e16), "residual": np.zeros(N), "valid": np.zeros(N, bool),
           "reason": np.full(N, "", dtype=object)}
    served, flagged = Counter(), Counter()
    cont = StateContinuation(**{"max_chi": max_chi, **(continuation or {})})
    zero = np.zeros(6)
    latest = -1  # the newest anchor the continuation serves from
    accepted: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []  # (row, x, G_x, W) of the anchors served from
    how_of = np.full(N, "", dtype=object)
    for a, row in enumerate(anchors):
        stop = min(row + int(stride), N)
        if est.valid[a]:
            x, G_x = anchor_state(psi[row], tau[row], G[a])
            flag = cont.add(int(row), x, est.wrench[a], zero, G_x, float(est.chi[a]))
            if flag:
                flagged[flag] += 1
            else:
                latest = a
                accepted.append((int(row), x, G_x, est.wrench[a]))
            for key in out:
                out[key][row] = getattr(est, key)[a]
            served["anchor"] += 1
        else:
            out["reason"][row] = est.reason[a]
        for k in range(row + 1, stop):
            if latest < 0:
                out["reason"][k] = "stride: no valid rod estimate before this sample to continue"
                continue
            if not (np.isfinite(psi[k]).all() and np.isfinite(tau[k]).all()):
                out["reason"][k] = "input: psi or tau is not finite"
                continue
            dW, how = cont.correct(k, state_of(psi[k], tau[k]), zero)
            how_of[k] = how
            out["wrench"][k] = dW
            out["valid"][k] = True
            for key in ("chi", "rank", "cond", "residual"):
                out[key][k] = getattr(est, key)[latest]
    for (ra, xa, Ga, Wa), (rb, xb, Gb, Wb) in zip(accepted, accepted[1:]):
        if rb - ra > 2 * int(stride):
            continue
        for k in range(ra + 1, rb):
            if how_of[k] in ("state", "extrapolated"):
                out["wrench"][k] = _between(state_of(psi[k], tau[k]), (xa, Ga, Wa), (xb, Gb, Wb))
                how_of[k] = "between"
    served.update(str(h) for h in how_of if h)
    result = WrenchEstimate(**out, prior=prior, model="cosserat")
    return result, {"rod_solves": int(anchors.size), "served": dict(served), "flagged": dict(flagged)}


def _second_order(x: np.ndarray, near: tuple, far: tuple) -> tuple[np.ndarray, float]:
    """(the anchor ``near``'s second-order answer at x, its distance |x - x_near|): the curvature along
    the segment to the anchor ``far`` (H u ~ G_far - G_near), both anchors (x, G_x, W)."""
    x0, G0, W0 = near
    x1, G1, _ = far
    scale = np.linalg.norm(G0[:3], axis=0)
    dx = x - x0
    return W0 + G0 @ dx + curvature_term(x0, G0, x1, G1, scale, dx), float(np.linalg.norm(scale * dx))


def _between(x: np.ndarray, a: tuple, b: tuple) -> np.ndarray:
    """The answer at x from the anchors a and b on either side: their second-order answers weighed by
    inverse distance (the nearer counts more; at an anchor, that anchor's own)."""
    Wa, da = _second_order(x, a, b)
    Wb, db = _second_order(x, b, a)
    if da + db <= 0.0:
        return Wa
    return (db * Wa + da * Wb) / (da + db)
