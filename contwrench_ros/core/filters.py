"""The first-order low-pass both online filters use (the estimator's ``wrench_filtered``, the haptic bridge)."""
from __future__ import annotations

import math

__all__ = ["first_order_alpha"]


def first_order_alpha(cutoff_hz: float, dt: float) -> float:
    """Smoothing factor of a discretised first-order low-pass filter.

    ``y += alpha (x - y)`` with ``alpha = 1 - exp(-2 pi f_c dt)`` (computed as
    ``-expm1(-2 pi f_c dt)``, exact for small steps) is the exact step response of
    ``tau dy/dt = x - y`` (``tau = 1/(2 pi f_c)``) for an input held over ``dt``,
    so it is right for any tick interval. ``cutoff_hz = 0`` disables the filter
    (alpha = 1); ``dt <= 0`` leaves the state (alpha = 0).

    Example: ``first_order_alpha(20.0, 0.001)`` = 0.1180 (20 Hz at 1 kHz).
    """
    if cutoff_hz <= 0.0:
        return 1.0
    if dt <= 0.0:
        return 0.0
    return -math.expm1(-2.0 * math.pi * cutoff_hz * dt)
