"""Haptic feedback bridge: from an estimated tip wrench to a safe master command.

The estimator (Xu & Simaan 2010, eq. (16)-(17)) gives the wrench that the
environment applies to the distal end disk, in the robot base frame {b1}.
A teleoperation master (a haptic device in a surgeon's hand) must never get
that wrench as it is: it needs a change of frame, a scale, and hard limits,
and it must fall back to zero force whenever the estimate cannot be trusted.
The performance index chi of eq. (23) bounds the wrench error caused by
joint-force error (``||dW|| <= chi ||d tau||``, the last term of eq. (22)),
so a large chi is one of the reasons to stop force feedback.

This module is plain numpy; it holds the whole per-tick state machine so that
it can be tested without ROS. Time is always passed in explicitly (seconds,
any monotonic time base shared by the input stamps and ``now``).

Per output tick, the pipeline applied to the newest accepted sample is::

    rotate into the master frame -> deadband -> scale -> low-pass filter
    -> saturate (norm, direction kept) -> rate limit (norm of the change)

for force and torque separately. In a safe state the target is zero and the
filter is reset, so the output ramps down at the rate limit and reaches zero
within ``max_force / rate_limit_force`` (``max_torque / rate_limit_torque``).
Because the saturated target and the previous output both lie inside the
limit ball, every rate-limited step (a point on the segment between them)
lies inside it too: the output norm never exceeds the limits.

Uncertainty gate (optional, off by default: ``force_std_threshold = 0``).
The estimator can publish the 1-sigma of each wrench component
(``wrench_stddev``, :mod:`contwrench_ros.estimation.covariance`); the bridge takes the
force uncertainty ``s = |[s_fx, s_fy, s_fz]|`` (the RMS length of the force
error, sqrt of the trace of the force covariance), robot side, N.  With a
threshold set, ``s`` above it is a safe state (FORCE_UNCERTAIN), and a
missing, stale or invalid std is one too (STDDEV_MISSING), exactly like a
stale wrench: the hand would otherwise feel a force that may be wrong by
more than the threshold (typically near a singular pose or with a noisy load
cell), so the output ramps down at the rate limit.  With
``force_std_fade > 0`` the force target is attenuated linearly from full at
``threshold - fade`` to zero at the threshold, so the gate does not jerk
the hand; the torque follows the same factor (the same estimate).
"""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import NamedTuple, Sequence

import numpy as np

from contwrench_ros.core.filters import first_order_alpha

__all__ = [
    'BridgeConfig',
    'BridgeState',
    'HapticBridge',
    'HapticOutput',
    'InputVerdict',
    'apply_deadband',
    'first_order_alpha',
    'quaternion_to_matrix',
    'rate_limit',
    'saturate',
]

#: Components above this magnitude (N or N m, robot side) cannot come from a
#: working estimator; such a sample is treated like a non-finite one. It also
#: keeps every intermediate product far from floating-point overflow.
DEFAULT_MAX_INPUT_MAGNITUDE = 1.0e6

#: Tolerance on the norm of the rotation quaternion before it is normalised.
QUATERNION_NORM_TOLERANCE = 1.0e-3


class BridgeState(str, enum.Enum):
    """Why the bridge outputs what it outputs (the reason of a safe state)."""

    ACTIVE = 'active'
    DISABLED = 'disabled'               # clutch open (~/enable false)
    NO_INPUT = 'no_input'               # no valid sample received yet
    STALE_INPUT = 'stale_input'         # newest sample older than input_timeout
    INVALID_INPUT = 'invalid_input'     # newest sample was NaN/inf/implausible
    CHI_GATED = 'chi_gated'             # chi above chi_threshold
    CHI_MISSING = 'chi_missing'         # chi required but missing, stale or invalid
    FORCE_UNCERTAIN = 'force_uncertain'  # force std above force_std_threshold
    STDDEV_MISSING = 'stddev_missing'   # std gate on, but the std missing, stale or invalid

    @property
    def is_safe_state(self) -> bool:
        """True when the target is zero (everything but ACTIVE)."""
        return self is not BridgeState.ACTIVE


class InputVerdict(NamedTuple):
    """Result of offering one sample to the bridge."""

    accepted: bool
    reason: str  # 'ok' or the rejection reason (a key of rejection_counts)


class HapticOutput(NamedTuple):
    """One output tick: force (N) and torque (N m) in the master frame."""

    force: np.ndarray
    torque: np.ndarray
    state: BridgeState


def quaternion_to_matrix(quaternion_xyzw: Sequence[float]) -> np.ndarray:
    """Rotation matrix of a unit quaternion given as ``[x, y, z, w]``.

    The quaternion is validated: four finite numbers whose norm is within
    ``QUATERNION_NORM_TOLERANCE`` of 1 (so that ``[0, 0, 0.7071, 0.7071]`` is
    accepted); it is normalised before use. Raises ValueError otherwise.
    """
    q = np.asarray(quaternion_xyzw, dtype=float)
    if q.shape != (4,):
        raise ValueError(
            f'rotation must be a quaternion [x, y, z, w] of 4 numbers, got shape {q.shape}')
    if not np.all(np.isfinite(q)):
        raise ValueError(f'rotation quaternion must be finite, got {q.tolist()}')
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise ValueError(
            f'rotation quaternion must have unit norm (|q| = {norm:.6g}); '
            'it is [x, y, z, w], e.g. [0, 0, 0, 1] for the identity')
    x, y, z, w = q / norm
    return np.array([
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
        [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
        [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)],
    ])


def apply_deadband(vector: np.ndarray, deadband: float) -> np.ndarray:
    """Norm deadband without a step: ``v (|v| - d)/|v|`` for ``|v| > d``, else 0.

    The direction is kept and the output is continuous in the input, so a
    force that grows through the deadband does not produce a jerk.
    """
    norm = float(np.linalg.norm(vector))
    if norm <= deadband:
        return np.zeros(3)
    return vector * ((norm - deadband) / norm)


def saturate(vector: np.ndarray, limit: float) -> np.ndarray:
    """Scale ``vector`` down to norm ``limit`` if it is longer (direction kept)."""
    norm = float(np.linalg.norm(vector))
    if norm <= limit:
        return vector
    return vector * (limit / norm)


def rate_limit(previous: np.ndarray, target: np.ndarray, max_change: float) -> np.ndarray:
    """Move from ``previous`` towards ``target`` by at most ``max_change`` (norm)."""
    change = target - previous
    norm = float(np.linalg.norm(change))
    if norm <= max_change:
        return target.copy()
    if max_change <= 0.0:
        return previous.copy()
    return previous + change * (max_change / norm)


def _check_non_negative(name: str, value: float, *, positive: bool = False) -> float:
    value = float(value)
    if not math.isfinite(value) or value < 0.0 or (positive and value == 0.0):
        kind = 'positive' if positive else 'non-negative'
        raise ValueError(f'{name} must be a finite {kind} number, got {value!r}')
    return value


@dataclasses.dataclass(frozen=True)
class BridgeConfig:
    """Settings of the bridge (SI units; names match the ROS parameters).

    ``rotation`` is the quaternion ``[x, y, z, w]`` of ``master_R_base``: a
    vector ``v`` in the robot base frame {b1} is ``R v`` in the master frame.
    The deadbands act on the robot-side wrench (estimator noise floor), the
    limits and rate limits on the master-side output.
    """

    force_scale: float = 1.0
    torque_scale: float = 1.0
    max_force: float = 3.0
    max_torque: float = 0.1
    rate_limit_force: float = 30.0
    rate_limit_torque: float = 1.0
    deadband_force: float = 0.05
    deadband_torque: float = 0.001
    filter_cutoff: float = 30.0
    input_timeout: float = 0.1
    chi_threshold: float = 2.0
    use_performance_index: bool = True
    rotation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    start_enabled: bool = False
    max_input_magnitude: float = DEFAULT_MAX_INPUT_MAGNITUDE
    force_std_threshold: float = 0.0  # N, robot side; 0 = no uncertainty gate
    force_std_fade: float = 0.0       # N below the threshold over which the output fades out

    def __post_init__(self) -> None:
        for name in ('force_scale', 'torque_scale', 'deadband_force', 'deadband_torque',
                     'filter_cutoff', 'chi_threshold', 'force_std_threshold', 'force_std_fade'):
            _check_non_negative(name, getattr(self, name))
        if self.force_std_fade > self.force_std_threshold:
            raise ValueError(f'force_std_fade must not exceed force_std_threshold '
                             f'({self.force_std_fade!r} > {self.force_std_threshold!r})')
        for name in ('max_force', 'max_torque', 'rate_limit_force', 'rate_limit_torque',
                     'input_timeout', 'max_input_magnitude'):
            _check_non_negative(name, getattr(self, name), positive=True)
        object.__setattr__(self, 'rotation', tuple(float(v) for v in self.rotation))
        quaternion_to_matrix(self.rotation)  # validates

    @property
    def rotation_matrix(self) -> np.ndarray:
        """``master_R_base`` as a 3x3 matrix."""
        return quaternion_to_matrix(self.rotation)

    @property
    def ramp_time(self) -> float:
        """Longest time (s) the rate limit needs to take a saturated output to zero."""
        return max(self.max_force / self.rate_limit_force,
                   self.max_torque / self.rate_limit_torque)


class HapticBridge:
    """Per-tick state machine of the haptic bridge.

    Feed samples with :meth:`update_input` (and :meth:`update_chi` when chi
    comes separately), call :meth:`step` at the output rate, and open or close
    the clutch with :meth:`set_enabled`. Rejected samples are counted by
    reason in :attr:`rejection_counts`.
    """

    REJECTION_REASONS = ('non_finite', 'implausible', 'bad_shape', 'bad_stamp',
                         'out_of_order', 'future_stamp', 'chi_invalid', 'stddev_invalid')

    def __init__(self, config: BridgeConfig | None = None, *,
                 future_tolerance: float = 0.01) -> None:
        self.config = config if config is not None else BridgeConfig()
        self._rotation = self.config.rotation_matrix
        self.future_tolerance = _check_non_negative('future_tolerance', future_tolerance)
        self.enabled: bool = bool(self.config.start_enabled)
        self.rejection_counts: dict[str, int] = {r: 0 for r in self.REJECTION_REASONS}
        self.accepted_count = 0
        self.step_count = 0
        self.clock_jumps = 0
        self._sample_stamp: float | None = None
        self._sample_force = np.zeros(3)   # robot side, as received
        self._sample_torque = np.zeros(3)
        self._invalid_latched = False
        self._chi: float | None = None
        self._chi_stamp: float | None = None
        self._chi_invalid = False
        self._force_std: float | None = None
        self._std_stamp: float | None = None
        self._std_invalid = False
        self._filtered_force = np.zeros(3)  # master side, after scale
        self._filtered_torque = np.zeros(3)
        self._output_force = np.zeros(3)
        self._output_torque = np.zeros(3)
        self._last_step_time: float | None = None
        self.state = BridgeState.DISABLED if not self.enabled else BridgeState.NO_INPUT

    # ------------------------------------------------------------------ inputs
    def _reject(self, reason: str) -> InputVerdict:
        self.rejection_counts[reason] += 1
        return InputVerdict(False, reason)

    def update_input(self, stamp: float, force: Sequence[float], torque: Sequence[float],
                     chi: float | None = None, now: float | None = None) -> InputVerdict:
        """Offer one estimated wrench sample (robot base frame, N and N m).

        ``stamp`` is the sample time (s). A sample is rejected, counted, and
        not used when its stamp is not finite, not newer than the last
        accepted one (out of order or duplicate), or (when ``now`` is given)
        more than ``future_tolerance`` ahead of ``now``. A sample with NaN,
        inf or implausibly large components is rejected too and puts the
        bridge into the INVALID_INPUT safe state until a valid sample arrives.
        ``chi``, when given, is the sample's performance index (eq. 23).
        """
        try:
            f = np.asarray(force, dtype=float).reshape(3)
            t = np.asarray(torque, dtype=float).reshape(3)
        except (TypeError, ValueError):
            return self._reject('bad_shape')
        try:
            stamp = float(stamp)
        except (TypeError, ValueError):
            return self._reject('bad_stamp')
        if not math.isfinite(stamp):
            return self._reject('bad_stamp')
        if now is not None and stamp > float(now) + self.future_tolerance:
            return self._reject('future_stamp')
        if self._sample_stamp is not None and stamp <= self._sample_stamp:
            return self._reject('out_of_order')
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(t))):
            self._invalid_latched = True
            return self._reject('non_finite')
        limit = self.config.max_input_magnitude
        if np.any(np.abs(f) > limit) or np.any(np.abs(t) > limit):
            self._invalid_latched = True
            return self._reject('implausible')
        self._sample_stamp = stamp
        self._sample_force = f.copy()
        self._sample_torque = t.copy()
        self._invalid_latched = False
        self.accepted_count += 1
        if chi is not None:
            self.update_chi(stamp, chi)
        return InputVerdict(True, 'ok')

    def update_chi(self, stamp: float, chi: float) -> InputVerdict:
        """Offer the performance index chi (eq. 23) valid at ``stamp`` (s).

        A NaN, infinite or negative chi is rejected and gates the output
        (CHI_MISSING) until a valid chi arrives.
        """
        try:
            chi = float(chi)
            stamp = float(stamp)
        except (TypeError, ValueError):
            self._chi_invalid = True
            return self._reject('chi_invalid')
        if not (math.isfinite(chi) and chi >= 0.0 and math.isfinite(stamp)):
            self._chi_invalid = True
            return self._reject('chi_invalid')
        self._chi = chi
        self._chi_stamp = stamp
        self._chi_invalid = False
        return InputVerdict(True, 'ok')

    def update_stddev(self, stamp: float, force_std: Sequence[float]) -> InputVerdict:
        """Offer the 1-sigma of the force ``[s_fx, s_fy, s_fz]`` (N, robot side) valid at ``stamp`` (s).

        A std with NaN, inf, a negative or implausibly large component, or
        not three numbers, is rejected (``stddev_invalid``) and, with the
        gate on, holds the bridge in STDDEV_MISSING until a valid one arrives.
        """
        try:
            s = np.asarray(force_std, dtype=float).reshape(3)
            stamp = float(stamp)
        except (TypeError, ValueError):
            self._std_invalid = True
            return self._reject('stddev_invalid')
        if not (math.isfinite(stamp) and np.all(np.isfinite(s)) and np.all(s >= 0.0)
                and np.all(s <= self.config.max_input_magnitude)):
            self._std_invalid = True
            return self._reject('stddev_invalid')
        self._force_std = float(np.linalg.norm(s))
        self._std_stamp = stamp
        self._std_invalid = False
        return InputVerdict(True, 'ok')

    @property
    def force_std(self) -> float | None:
        """Latest valid force uncertainty ``|[s_fx, s_fy, s_fz]|`` (N), or None."""
        return self._force_std

    def uncertainty_factor(self) -> float:
        """Attenuation in [0, 1] from the force std (1 without the gate or below the fade band)."""
        cfg = self.config
        if cfg.force_std_threshold <= 0.0 or self._force_std is None:
            return 1.0
        if self._force_std > cfg.force_std_threshold:
            return 0.0
        if cfg.force_std_fade <= 0.0:
            return 1.0
        return min(1.0, (cfg.force_std_threshold - self._force_std) / cfg.force_std_fade)

    def set_enabled(self, enabled: bool) -> None:
        """Clutch: when disabled the output ramps to zero; when enabled it ramps in."""
        enabled = bool(enabled)
        if enabled and not self.enabled:
            self._filtered_force = np.zeros(3)
            self._filtered_torque = np.zeros(3)
        self.enabled = enabled

    def set_scales(self, force_scale: float | None = None,
                   torque_scale: float | None = None) -> None:
        """Change the scale factors live (the rate limit smooths the change)."""
        changes = {}
        if force_scale is not None:
            changes['force_scale'] = force_scale
        if torque_scale is not None:
            changes['torque_scale'] = torque_scale
        self.config = dataclasses.replace(self.config, **changes)

    # ----------------------------------------------------------------- queries
    @property
    def output(self) -> tuple[np.ndarray, np.ndarray]:
        """Last output (force, torque), master frame."""
        return self._output_force.copy(), self._output_torque.copy()

    @property
    def chi(self) -> float | None:
        """Latest valid chi, or None."""
        return self._chi

    def input_age(self, now: float) -> float | None:
        """Age (s) of the newest accepted sample at ``now``, or None if none yet."""
        if self._sample_stamp is None:
            return None
        return float(now) - self._sample_stamp

    def classify(self, now: float) -> BridgeState:
        """The state the bridge is in at ``now`` (without stepping)."""
        cfg = self.config
        if not self.enabled:
            return BridgeState.DISABLED
        if self._invalid_latched:
            return BridgeState.INVALID_INPUT
        if self._sample_stamp is None:
            return BridgeState.NO_INPUT
        if now - self._sample_stamp > cfg.input_timeout:
            return BridgeState.STALE_INPUT
        if cfg.use_performance_index:
            if (self._chi_invalid or self._chi_stamp is None
                    or now - self._chi_stamp > cfg.input_timeout):
                return BridgeState.CHI_MISSING
            if self._chi > cfg.chi_threshold:
                return BridgeState.CHI_GATED
        if cfg.force_std_threshold > 0.0:
            if (self._std_invalid or self._std_stamp is None
                    or now - self._std_stamp > cfg.input_timeout):
                return BridgeState.STDDEV_MISSING
            if self._force_std > cfg.force_std_threshold:
                return BridgeState.FORCE_UNCERTAIN
        return BridgeState.ACTIVE

    # -------------------------------------------------------------------- tick
    def step(self, now: float) -> HapticOutput:
        """Compute the output at time ``now`` (s) and remember it.

        ``dt`` is the time since the previous step; when it is not positive
        (first step, or a clock that went backwards) the output is held for
        this tick. A backwards jump also forgets the samples received so far
        (their stamps belong to the old time base), so the bridge enters
        NO_INPUT and ramps down until new samples arrive.
        """
        cfg = self.config
        now = float(now)
        if not math.isfinite(now):
            raise ValueError(f'now must be finite, got {now!r}')
        dt = 0.0 if self._last_step_time is None else now - self._last_step_time
        if dt < 0.0:
            # The clock went backwards (a simulated clock restarted, a bag
            # looped): samples stamped in the old time base mean nothing now.
            self.clock_jumps += 1
            self._sample_stamp = None
            self._chi_stamp = None
            self._chi = None
            self._std_stamp = None
            self._force_std = None
            dt = 0.0
        self._last_step_time = now
        state = self.classify(now)

        if state is BridgeState.ACTIVE:
            fade = self.uncertainty_factor()
            target_f = fade * cfg.force_scale * apply_deadband(
                self._rotation @ self._sample_force, cfg.deadband_force)
            target_t = fade * cfg.torque_scale * apply_deadband(
                self._rotation @ self._sample_torque, cfg.deadband_torque)
            alpha = first_order_alpha(cfg.filter_cutoff, dt)
            self._filtered_force = self._filtered_force + alpha * (target_f - self._filtered_force)
            self._filtered_torque = (self._filtered_torque
                                     + alpha * (target_t - self._filtered_torque))
            target_f = saturate(self._filtered_force, cfg.max_force)
            target_t = saturate(self._filtered_torque, cfg.max_torque)
        else:
            self._filtered_force = np.zeros(3)
            self._filtered_torque = np.zeros(3)
            target_f = np.zeros(3)
            target_t = np.zeros(3)

        force = rate_limit(self._output_force, target_f, cfg.rate_limit_force * dt)
        torque = rate_limit(self._output_torque, target_t, cfg.rate_limit_torque * dt)
        # Belt and braces: the arithmetic above cannot produce NaN from the
        # validated inputs, but a wrong force on a hand is worse than none.
        if not (np.all(np.isfinite(force)) and np.all(np.isfinite(torque))):
            force, torque = np.zeros(3), np.zeros(3)
            self._filtered_force = np.zeros(3)
            self._filtered_torque = np.zeros(3)
        self._output_force = force
        self._output_torque = torque
        self.state = state
        self.step_count += 1
        return HapticOutput(force.copy(), torque.copy(), state)
