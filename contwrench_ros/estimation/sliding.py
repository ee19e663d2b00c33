"""Each backbone's sliding direction from the history of its joint value q and its line's stretch (issue 28).

Friction in the spacer disks (capstan law, docs/cosserat.md) acts against a
backbone's sliding, so a model with friction needs to know which way each
backbone last slid:

* ``+1``: the backbone slides toward the base (its path shortening, pulled in);
* ``-1``: it slides away from the base (its path lengthening, pushed out);
* ``0``: unknown, before its first move beyond the thresholds (no friction is
  assumed on it: the middle of the hysteresis band).

The backbone's path length is ``q_path = q - c tau`` (the encoder's q less
the actuation line's stretch c tau, tau the corrected joint force).  The two
parts are measured very differently: an encoder is a few micrometres noisy
(5 um on the lab robot), the stretch is the load cell's 3 mN noise times c
(0.1 um at 4e-5 m/N).  When the actuators hold their encoders still while a
load comes on, the path moves only by -c dtau, often by 10-30 um, well
inside the encoder's noise threshold.  So the rule has two channels:

1. **The held encoder value** ``h``: q through a dead band of half-width
   ``threshold`` (the play, or backlash, operator
   ``h <- min(max(h, q - threshold), q + threshold)``, from the first q).
   While the encoder only jitters, h stays put; while it moves, h follows it
   ``threshold`` behind.  A reversal of q counts in h once it exceeds
   ``2 threshold``.  While the encoder stands still, its noise still pushes
   h now and then (a new noise extreme: a creep of up to two sigmas in the
   direction of the last move, which would hide a path's retreat under
   load); so a push smaller than ``creep`` does not count in the path, up
   to ``creep`` in all since the last push of at least ``creep`` (a slow
   move, all its pushes small, loses ``creep`` of its length, no more).
2. **The estimated path** ``p = h - i - s`` with i the pushes not counted
   (channel 1) and ``s = c tau`` the stretch
   (:func:`line_stretch`; zero when q comes from a configuration, e.g.
   constant curvature's q(psi), or there is no compliance).  Its noise at a
   still encoder is the stretch's, so its hysteresis ``path_threshold`` can
   be small.

The direction is the sign of the last change of p larger than
``path_threshold``, counted from the turning point: each backbone keeps an
anchor, its first p while the direction is unknown, then the extreme of p in
the current direction (the largest p while it rises, the smallest while it
falls); the direction becomes (or stays) known when p leaves the anchor by
more than ``path_threshold`` (``|p - anchor| > path_threshold`` while unknown;
``p < anchor - path_threshold`` while rising, ``p > anchor + path_threshold``
while falling): then the direction turns and the anchor is that p.  A
backbone that stands still, or whose encoder jitters inside the dead band,
keeps its direction: the hysteresis band of friction.

:class:`SlidingTracker` applies the rule sample by sample (the
``wrench_estimator`` node, ``contwrench estimate --stream``);
:func:`sliding_series` gives the same signs for a whole series (N, 3n) at
once (``contwrench process``, the calibration), continuing from a tracker's
state; a test holds the two equal sample for sample.  :func:`path_sliding`
is the entry for a time-ordered recording of encoder q and raw joint forces.
No rclpy here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["DEFAULT_SLIDING_THRESHOLD", "DEFAULT_PATH_THRESHOLD", "DEFAULT_CREEP", "SlidingState",
           "SlidingTracker", "sliding_series", "held_encoder_series", "line_stretch", "path_sliding", "unknown_rows"]

#: Default dead band of the encoder channel [m]: the held encoder value moves once q leaves it by more than
#: 20 um (four times a lab robot's 5 um encoder noise; its noise then moves it almost never, a 40 um swing).
DEFAULT_SLIDING_THRESHOLD = 2e-5
#: Default hysteresis of the estimated path [m]: 10 um, far above the stretch's noise (3 mN * 4e-5 m/N = 0.1 um)
#: and what is left of the held encoder value's creep after the creep allowance below.  Chosen on the issue-28
#: lab data (seed 1, docs/models.md) among 5-15 um: 5 um turns backbones that the load moved by a few um inside
#: the band, 15 um misses turns (note: that data's simulated plant turns at 10 um of true path change).
DEFAULT_PATH_THRESHOLD = 1e-5
#: Default creep allowance of the encoder channel [m]: pushes of the held value below 10 um (two sigmas of a lab
#: encoder) count as noise, up to 10 um in all since the last larger push (chosen on the same data among 0, 10,
#: 15 and 20 um: larger allowances lose the short moves of some backbones).
DEFAULT_CREEP = 1e-5


@dataclass
class SlidingState:
    """Each backbone's direction (3n,) in {-1, 0, +1}, its path anchor (3n,) [m], its held encoder value
    (3n,) [m] (anchors and held values NaN before any q), and the creep bookkeeping (3n,) [m]: the running sum
    of the small pushes, that sum at the last large push, and the small pushes not counted before it."""

    sign: np.ndarray
    anchor: np.ndarray
    held: np.ndarray
    small_sum: np.ndarray
    small_start: np.ndarray
    ignored: np.ndarray

    @classmethod
    def start(cls, n_joints: int) -> "SlidingState":
        z = np.zeros(n_joints)
        return cls(np.zeros(n_joints, np.int8), np.full(n_joints, np.nan), np.full(n_joints, np.nan),
                   z.copy(), z.copy(), z.copy())

    def copy(self) -> "SlidingState":
        return SlidingState(*(np.array(v, copy=True) for v in (self.sign, self.anchor, self.held,
                                                                 self.small_sum, self.small_start,
                                                                 self.ignored)))


def _threshold(threshold: float, name: str = "sliding_threshold") -> float:
    threshold = float(threshold)
    if not (np.isfinite(threshold) and threshold >= 0.0):
        raise ValueError(f"{name}: must be finite and >= 0 m, got {threshold}")
    return threshold


class SlidingTracker:
    """The sliding direction of every backbone, updated one sample (q, stretch) at a time (module docstring).

    ``threshold``: the encoder channel's dead band [m]; ``path_threshold``: the estimated path's hysteresis
    [m]; ``creep``: the encoder channel's creep allowance [m].  One sample costs a few microseconds (plain
    floats: the node calls it per sample); :meth:`series` takes many rows at once, vectorized, with the same
    result.
    """

    def __init__(self, n_joints: int, threshold: float = DEFAULT_SLIDING_THRESHOLD,
                 path_threshold: float = DEFAULT_PATH_THRESHOLD, creep: float = DEFAULT_CREEP) -> None:
        self.threshold = _threshold(threshold)
        self.path_threshold = _threshold(path_threshold, "sliding_path_threshold")
        self.creep = _threshold(creep, "sliding_creep")
        self.state = SlidingState.start(int(n_joints))

    @property
    def state(self) -> SlidingState:
        """A copy of the directions, anchors and held encoder values."""
        return SlidingState(np.array(self._sign, np.int8), *(np.array(v, float) for v in (
            self._anchor, self._held, self._small_sum, self._small_start, self._ignored)))

    @state.setter
    def state(self, state: SlidingState) -> None:
        self._sign = [int(v) for v in state.sign]
        self._anchor, self._held, self._small_sum, self._small_start, self._ignored = (
            [float(v) for v in a] for a in (state.anchor, state.held, state.small_sum, state.small_start,
                                           state.ignored))

    def update(self, q, stretch=None) -> np.ndarray:
        """The directions (3n,) int8 after the encoder values ``q`` (3n,) [m] and the lines' stretch
        ``stretch`` (3n,) [m] (c tau, :func:`line_stretch`; None: zero).  A non-finite q changes nothing;
        a non-finite stretch moves the held encoder value only."""
        values = q.tolist() if isinstance(q, np.ndarray) else [float(v) for v in q]
        sign, anchor, held = self._sign, self._anchor, self._held
        if len(values) != len(sign):
            raise ValueError(f"q: expected {len(sign)} values, got {len(values)}")
        if stretch is None:
            stretches = [0.0] * len(values)
        else:
            stretches = stretch.tolist() if isinstance(stretch, np.ndarray) else [float(v) for v in stretch]
            if len(stretches) != len(sign):
                raise ValueError(f"stretch: expected {len(sign)} values, got {len(stretches)}")
        d, t, c = self.threshold, self.path_threshold, self.creep
        total, start, ignored = self._small_sum, self._small_start, self._ignored
        for j, x in enumerate(values):
            if not math.isfinite(x):
                continue
            h0 = held[j]
            h = x if h0 != h0 else min(max(h0, x - d), x + d)   # the dead band (NaN: the first q)
            u = 0.0 if h0 != h0 else h - h0
            held[j] = h
            if abs(u) >= c and u != 0.0:   # a clear push: it counts, and so does all creep from now on
                ignored[j] += min(max(total[j] - start[j], -c), c)
                start[j] = total[j]
            else:
                total[j] += u
            p = (h - (ignored[j] + min(max(total[j] - start[j], -c), c))) - stretches[j]
            if not math.isfinite(p):
                continue
            s, a = sign[j], anchor[j]
            if a != a:  # NaN: the first path is the anchor
                a = p
            if s == 0:
                if abs(p - a) > t:
                    s, a = (-1 if p > a else 1), p
            elif s == -1:  # rising: the anchor is the largest p since the turn
                a = max(a, p)
                if p < a - t:
                    s, a = 1, p
            else:  # falling: the smallest
                a = min(a, p)
                if p > a + t:
                    s, a = -1, p
            sign[j], anchor[j] = s, a
        return np.array(sign, np.int8)

    def series(self, Q, stretch=None) -> np.ndarray:
        """The directions (N, 3n) of the rows of ``Q`` (N, 3n) and ``stretch`` (N, 3n or None), continuing
        this tracker (vectorized)."""
        signs, self.state = sliding_series(Q, self.threshold, self.state, stretch=stretch,
                                           path_threshold=self.path_threshold, creep=self.creep)
        return signs


def _series(Q, name: str) -> np.ndarray:
    Q = np.asarray(Q, float)
    if Q.ndim != 2:
        raise ValueError(f"{name}: expected a series (N, 3n), got shape {Q.shape}")
    return Q


def held_encoder_series(Q, threshold: float = DEFAULT_SLIDING_THRESHOLD, held=None) -> np.ndarray:
    """The held encoder values (N, 3n) of a series ``Q`` (N, 3n) [m] through the dead band ``threshold``
    (the module docstring, channel 1), from the held values ``held`` (3n,) (None or NaN: the first finite
    q); NaN where q is not finite or before a backbone's first q."""
    d = _threshold(threshold)
    Q = _series(Q, "q")
    h0 = np.full(Q.shape[1], np.nan) if held is None else np.asarray(held, float)
    return np.stack([_play(Q[:, j], d, float(h0[j])) for j in range(Q.shape[1])], axis=1) if Q.shape[1] else \
        np.zeros(Q.shape)


def _play(q: np.ndarray, d: float, h: float) -> np.ndarray:
    """One backbone's held values along ``q`` (N,) from ``h``, in numpy blocks from one reversal of the
    pushing to the next (running extremes by ``maximum.accumulate``)."""
    N = q.shape[0]
    out = np.full(N, np.nan)
    i, block, up = 0, 64, True
    while i < N:
        seg = q[i:i + block]
        ok = np.isfinite(seg)
        if h != h:  # no q yet: the first finite one is held
            first = np.flatnonzero(ok)
            if first.size == 0:
                i += seg.size
                continue
            i += int(first[0])
            h = float(q[i])
            continue
        if up:   # h only pushed up so far: the running largest q - d; a q below h - d pushes it down
            cand = np.maximum.accumulate(np.maximum(np.where(ok, seg - d, -np.inf), h))   # NaN q: holds h
            hit = np.flatnonzero(ok & (seg + d < cand))
        else:
            cand = np.minimum.accumulate(np.minimum(np.where(ok, seg + d, np.inf), h))
            hit = np.flatnonzero(ok & (seg - d > cand))
        if hit.size == 0:
            out[i:i + seg.size] = cand
            h = float(cand[-1])
            i += seg.size
            block = min(block * 2, 1 << 16)
            continue
        k = int(hit[0])
        out[i:i + k] = cand[:k]
        h = float(seg[k] + d) if up else float(seg[k] - d)
        out[i + k] = h
        up = not up
        i += k + 1
        block = 64
    out[~np.isfinite(q)] = np.nan
    return out


def sliding_series(Q, threshold: float = DEFAULT_SLIDING_THRESHOLD, state: SlidingState | None = None, *,
                   stretch=None, path_threshold: float = DEFAULT_PATH_THRESHOLD, creep: float = DEFAULT_CREEP
                   ) -> tuple[np.ndarray, SlidingState]:
    """The directions (N, 3n) int8 of a series of encoder values ``Q`` (N, 3n) [m] with the lines' stretch
    ``stretch`` (N, 3n) [m] (None: zero), and the state after it.

    The same signs as :meth:`SlidingTracker.update` fed row by row from
    ``state`` (a fresh start when None); a non-finite q changes nothing.
    Vectorized: each backbone's held encoder value (:func:`held_encoder_series`),
    then its path's directions, are scanned in numpy blocks from one turn to
    the next, so the cost grows with the number of turns, not with Python
    steps per sample.
    """
    t = _threshold(path_threshold, "sliding_path_threshold")
    c = _threshold(creep, "sliding_creep")
    Q = _series(Q, "q")
    N, m = Q.shape
    state = SlidingState.start(m) if state is None else state.copy()
    H = held_encoder_series(Q, threshold, state.held)
    if stretch is not None:
        stretch = _series(stretch, "stretch")
        if stretch.shape != Q.shape:
            raise ValueError(f"stretch: expected shape {Q.shape} (as q), got {stretch.shape}")
    P = H - _ignored_pushes(H, state, c)
    if stretch is not None:
        P = P - stretch
    out = np.zeros((N, m), np.int8)
    for j in range(m):
        out[:, j], state.sign[j], state.anchor[j] = _scan(P[:, j], t, int(state.sign[j]), float(state.anchor[j]))
    return out, state


def _ignored_pushes(H: np.ndarray, state: SlidingState, c: float) -> np.ndarray:
    """The pushes of the held values ``H`` (N, 3n) not counted in the path (the creep allowance ``c``, module
    docstring), per sample (N, 3n), with the arithmetic of :meth:`SlidingTracker.update`; ``state`` (held,
    creep bookkeeping) is moved to the end of the series."""
    N, m = H.shape
    out = np.zeros((N, m))
    rows = np.arange(N)
    for j in range(m):
        h = H[:, j]
        finite = np.isfinite(h)
        if not finite.any():
            continue
        idx = np.maximum.accumulate(np.where(finite, rows, -1))        # the last finite row so far
        filled = np.where(idx >= 0, h[np.maximum(idx, 0)], np.nan)      # held values carried over NaN rows
        before = np.concatenate([[state.held[j]], filled[:-1]])
        u = np.where(np.isnan(before) | np.isnan(filled), 0.0, filled - before)
        clear = (np.abs(u) >= c) & (u != 0.0)
        total = np.add.accumulate(np.concatenate([[state.small_sum[j]], np.where(clear, 0.0, u)]))[1:]
        # the sum at the last clear push (the running sum does not change there)
        last = np.maximum.accumulate(np.where(clear, rows, -1))
        start = np.where(last >= 0, total[np.maximum(last, 0)], state.small_start[j])
        events = np.flatnonzero(clear)
        if events.size:
            start_before = np.concatenate([[state.small_start[j]], total[events[:-1]]])
            steps = np.clip(total[events] - start_before, -c, c)
            done = np.add.accumulate(np.concatenate([[state.ignored[j]], steps]))[1:]
            ignored = np.where(last >= 0, done[np.maximum(np.searchsorted(events, last), 0)], state.ignored[j])
        else:
            ignored = np.full(N, state.ignored[j])
        out[:, j] = ignored + np.clip(total - start, -c, c)
        state.held[j], state.small_sum[j] = filled[-1], total[-1]
        state.small_start[j], state.ignored[j] = start[-1], ignored[-1]
    return out


def _scan(q: np.ndarray, t: float, s: int, a: float) -> tuple[np.ndarray, int, float]:
    """One backbone's directions along its estimated path ``q`` (N,) from direction ``s`` and anchor ``a``
    (hysteresis ``t``; non-finite entries change nothing); the end state."""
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


def line_stretch(robot, tau) -> np.ndarray:
    """The actuation lines' stretch c tau (.., 3n) [m] of raw joint forces ``tau`` (.., 3n) [N]: the
    description's ``actuation_compliance`` times the corrected joint forces (load-cell offsets and gains
    applied); zeros without compliance.  ``q - line_stretch`` is the path length change
    (:meth:`contwrench_ros.core.robot.Robot.path_joint_values`)."""
    tau = np.asarray(tau, float)
    if not robot.has_actuation_compliance:
        return np.zeros(tau.shape)
    return np.asarray(robot.actuation_compliance, float) * np.asarray(robot.corrected_joint_forces(tau), float)


def path_sliding(robot, q, tau, threshold: float = DEFAULT_SLIDING_THRESHOLD,
                 path_threshold: float = DEFAULT_PATH_THRESHOLD, creep: float = DEFAULT_CREEP) -> np.ndarray:
    """Sliding directions (N, 3n) float of a time-ordered recording of encoder values q and raw joint forces
    tau (N, 3n): the two-channel rule of the module docstring, the encoder through the dead band
    ``threshold``, the stretch :func:`line_stretch` of ``robot`` (a
    :class:`contwrench_ros.core.robot.Robot`) taken off, the path's hysteresis ``path_threshold``."""
    q, tau = np.asarray(q, float), np.asarray(tau, float)
    if q.shape != tau.shape:
        raise ValueError(f"q and tau: expected the same shape (N, 3n), got {q.shape} and {tau.shape}")
    return sliding_series(q, threshold, stretch=line_stretch(robot, tau),
                          path_threshold=path_threshold, creep=creep)[0].astype(float)


def unknown_rows(signs) -> np.ndarray:
    """(N,) True where some backbone's direction is still unknown (0) in ``signs`` (N, 3n)."""
    return (np.asarray(signs).reshape(-1, np.shape(signs)[-1]) == 0).any(axis=1)
