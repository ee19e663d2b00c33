"""Each backbone's sliding direction from the history of its joint value q (issue 28).

Friction in the spacer disks (capstan law, docs/cosserat.md) acts against a
backbone's sliding, so a model with friction needs to know which way each
backbone last slid.  Where it is measured: from the history of q (the path
length change, actuation compliance compensated), one backbone at a time,
with a hysteresis of ``threshold`` metres:

* ``+1``: the backbone slides toward the base (its q decreasing, pulled in);
* ``-1``: it slides away from the base (q increasing, pushed out);
* ``0``: unknown, before its first move larger than the threshold (no
  friction is assumed on it: the middle of the hysteresis band).

The rule: the direction is the sign of the last change of q larger than
``threshold``, counted from the turning point.  Concretely, each backbone
keeps an anchor: its first q while the direction is unknown, then the extreme
of q in the current direction (the largest q while it rises, the smallest
while it falls).  The direction becomes (or stays) known when q leaves the
anchor by more than ``threshold`` (``|q - anchor| > threshold`` while
unknown; ``q < anchor - threshold`` while rising, ``q > anchor + threshold``
while falling): then the direction turns and the anchor is that q.  A
backbone that stands still, or jitters by less than the threshold (encoder
noise), keeps its direction: the hysteresis band of friction.

:class:`SlidingTracker` applies the rule sample by sample (the
``wrench_estimator`` node, ``contwrench estimate --stream``);
:func:`sliding_series` gives the same signs for a whole series (N, 3n) at
once (``contwrench process``), continuing from a tracker's state; a test
holds the two equal sample for sample.  No rclpy here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["DEFAULT_SLIDING_THRESHOLD", "SlidingState", "SlidingTracker", "sliding_series", "path_sliding",
           "unknown_rows"]

#: Default hysteresis [m]: a move of 20 um of q counts as sliding; encoder noise below it does not turn the
#: direction (four times a lab robot's 5 um encoder noise: with 2 um the direction turns on noise). On the
#: issue-28 lab data the exact model from q gets 35.6 mN at 20 um against 48.8 mN at 30 um (docs/models.md).
DEFAULT_SLIDING_THRESHOLD = 2e-5


@dataclass
class SlidingState:
    """Each backbone's direction (3n,) in {-1, 0, +1} and its anchor q (3n,) [m]; anchors NaN before any q."""

    sign: np.ndarray
    anchor: np.ndarray

    @classmethod
    def start(cls, n_joints: int) -> "SlidingState":
        return cls(np.zeros(n_joints, np.int8), np.full(n_joints, np.nan))

    def copy(self) -> "SlidingState":
        return SlidingState(self.sign.copy(), self.anchor.copy())


def _threshold(threshold: float) -> float:
    threshold = float(threshold)
    if not (np.isfinite(threshold) and threshold >= 0.0):
        raise ValueError(f"sliding_threshold: must be finite and >= 0 m, got {threshold}")
    return threshold


class SlidingTracker:
    """The sliding direction of every backbone, updated one sample of q (3n,) at a time (module docstring).

    One sample costs a few microseconds (plain floats: the node calls it per sample); :meth:`series`
    takes many rows at once, vectorized, with the same result.
    """

    def __init__(self, n_joints: int, threshold: float = DEFAULT_SLIDING_THRESHOLD) -> None:
        self.threshold = _threshold(threshold)
        self._sign = [0] * int(n_joints)
        self._anchor = [math.nan] * int(n_joints)

    @property
    def state(self) -> SlidingState:
        """A copy of the directions and anchors."""
        return SlidingState(np.array(self._sign, np.int8), np.array(self._anchor, float))

    @state.setter
    def state(self, state: SlidingState) -> None:
        self._sign = [int(v) for v in state.sign]
        self._anchor = [float(v) for v in state.anchor]

    def update(self, q) -> np.ndarray:
        """The directions (3n,) int8 after the joint values ``q`` (3n,) [m]; a non-finite q changes nothing."""
        values = q.tolist() if isinstance(q, np.ndarray) else [float(v) for v in q]
        sign, anchor, t = self._sign, self._anchor, self.threshold
        if len(values) != len(sign):
            raise ValueError(f"q: expected {len(sign)} values, got {len(values)}")
        for j, x in enumerate(values):
            if not math.isfinite(x):
                continue
            s, a = sign[j], anchor[j]
            if a != a:  # NaN: the first q is the anchor
                a = x
            if s == 0:
                if abs(x - a) > t:
                    s, a = (-1 if x > a else 1), x
            elif s == -1:  # rising: the anchor is the largest q since the turn
                a = max(a, x)
                if x < a - t:
                    s, a = 1, x
            else:  # falling: the smallest
                a = min(a, x)
                if x > a + t:
                    s, a = -1, x
            sign[j], anchor[j] = s, a
        return np.array(sign, np.int8)

    def series(self, Q) -> np.ndarray:
        """The directions (N, 3n) of the rows of ``Q`` (N, 3n), continuing this tracker (vectorized)."""
        signs, self.state = sliding_series(Q, self.threshold, self.state)
        return signs


def sliding_series(Q, threshold: float = DEFAULT_SLIDING_THRESHOLD,
                   state: SlidingState | None = None) -> tuple[np.ndarray, SlidingState]:
    """The directions (N, 3n) int8 of a series of joint values ``Q`` (N, 3n) [m], and the state after it.

    The same signs as :meth:`SlidingTracker.update` fed row by row from
    ``state`` (a fresh start when None); non-finite entries change nothing.
    Vectorized: each backbone is scanned in numpy blocks from one turn of
    its direction to the next (running extremes by ``maximum.accumulate``),
    so the cost grows with the number of turns, not with Python steps per
    sample.
    """
    t = _threshold(threshold)
    Q = np.asarray(Q, float)
    if Q.ndim != 2:
        raise ValueError(f"q: expected a series (N, 3n), got shape {Q.shape}")
    N, m = Q.shape
    state = SlidingState.start(m) if state is None else state.copy()
    out = np.zeros((N, m), np.int8)
    for j in range(m):
        out[:, j], state.sign[j], state.anchor[j] = _scan(Q[:, j], t, int(state.sign[j]), float(state.anchor[j]))
    return out, state


def _scan(q: np.ndarray, t: float, s: int, a: float) -> tuple[np.ndarray, int, float]:
    """One backbone's directions along ``q`` (N,) from direction ``s`` and anchor ``a``; the end state."""
    N = q.shape[0]
    out = np.empty(N, np.int8)
    i, block = 0, 64
    while i < N:
        seg = q[i:i + block]
        ok = np.isfinite(seg)
        if np.isnan(a):  # no q yet: the first finite one is the anchor
            first = np.flatnonzero(ok)
            if first.size == 0:
                out[i:i + seg.size] = s
                i += seg.size
                continue
            a = float(seg[first[0]])
        if s == 0:
            hit = np.flatnonzero(ok & (np.abs(seg - a) > t))
        else:  # the running extreme in the current direction, from the anchor (NaN rows keep it)
            held = np.where(ok, seg, a)
            ext = np.maximum.accumulate(np.maximum(held, a)) if s == -1 else \
                np.minimum.accumulate(np.minimum(held, a))
            hit = np.flatnonzero(ok & ((seg < ext - t) if s == -1 else (seg > ext + t)))
        if hit.size == 0:
            out[i:i + seg.size] = s
            if s != 0:
                a = float(ext[-1])
            i += seg.size
            block = min(block * 2, 1 << 16)  # long still or monotone stretches: bigger blocks
            continue
        k = int(hit[0])
        out[i:i + k] = s
        s = -1 if seg[k] > (a if s == 0 else ext[k]) else 1
        a = float(seg[k])
        out[i + k] = s
        i += k + 1
        block = 64
    return out, s, a


def path_sliding(robot, q, tau, threshold: float = DEFAULT_SLIDING_THRESHOLD) -> np.ndarray:
    """Sliding directions (N, 3n) float of a time-ordered recording of encoder values q and joint forces tau
    (N, 3n), from the history of the path lengths ``robot.path_joint_values(q, corrected tau)`` (the
    actuation compliance taken off; ``robot``: a :class:`contwrench_ros.core.robot.Robot`)."""
    q, tau = np.asarray(q, float), np.asarray(tau, float)
    return sliding_series(robot.path_joint_values(q, robot.corrected_joint_forces(tau)), threshold)[0].astype(float)


def unknown_rows(signs) -> np.ndarray:
    """(N,) True where some backbone's direction is still unknown (0) in ``signs`` (N, 3n)."""
    return (np.asarray(signs).reshape(-1, np.shape(signs)[-1]) == 0).any(axis=1)
