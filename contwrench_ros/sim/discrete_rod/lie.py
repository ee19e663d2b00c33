"""SE(3) helpers of the discrete rod: hat maps, the exponential and its right Jacobian (vectorized).

Twists are ``x = (v, w)`` (translation first).  A constant-strain element of
length h with strains ``xi = (v, u)`` moves its frame by ``exp(h xi)``:
``R = exp(h u^)`` (Rodrigues) and ``p = V(h u) h v`` with
``V(a) = I + (1 - cos|a|)/|a|^2 a^ + (|a| - sin|a|)/|a|^3 a^2``.

The right Jacobian ``J_r(x) = sum_k (-1)^k ad_x^k / (k + 1)!`` gives the
body twist of the end frame of an element when its strain changes:
``exp(x + dx) = exp(x) exp(J_r(x) dx)`` to first order.  The elements are
short (``|h u|`` is a few hundredths of a radian), so the series converges
fast; it is summed to ``SERIES_TERMS`` terms (the remainder is far below
rounding for ``|h u| < 0.5``, which :func:`series_ok` checks).
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["hat", "so3_exp", "se3_exp", "ad", "right_jacobian", "right_jacobian_transpose_derivative",
           "series_ok", "SERIES_TERMS"]

SERIES_TERMS = 12
SERIES_LIMIT = 0.5  # rad: the largest |h u| of an element the series is summed for


def hat(a: np.ndarray) -> np.ndarray:
    """Skew matrices (.., 3, 3) with ``hat(a) b = a x b``."""
    out = np.zeros(a.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -a[..., 2], a[..., 1], -a[..., 0]
    out[..., 1, 0], out[..., 2, 0], out[..., 2, 1] = a[..., 2], -a[..., 1], a[..., 0]
    return out


def _coefficients(theta: np.ndarray):
    """(sin t)/t, (1 - cos t)/t^2, (t - sin t)/t^3, with their Taylor series near 0."""
    t2 = theta * theta
    small = theta < 1e-3
    ts = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, np.sin(ts) / ts)
    b = np.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, (1.0 - np.cos(ts)) / (ts * ts))
    c = np.where(small, 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0, (ts - np.sin(ts)) / (ts ** 3))
    return a, b, c


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrices exp(w^) (.., 3, 3) of rotation vectors w (.., 3)."""
    theta = np.linalg.norm(w, axis=-1)
    a, b, _ = _coefficients(theta)
    W = hat(w)
    return np.eye(3) + a[..., None, None] * W + b[..., None, None] * (W @ W)


def se3_exp(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R (.., 3, 3), p (.., 3)) of twists x = (v, w) (.., 6)."""
    v, w = x[..., :3], x[..., 3:]
    theta = np.linalg.norm(w, axis=-1)
    a, b, c = _coefficients(theta)
    W = hat(w)
    W2 = W @ W
    R = np.eye(3) + a[..., None, None] * W + b[..., None, None] * W2
    V = np.eye(3) + b[..., None, None] * W + c[..., None, None] * W2
    return R, np.einsum("...ij,...j->...i", V, v)


def ad(x: np.ndarray) -> np.ndarray:
    """The adjoint ad_x (.., 6, 6) = [[w^, v^], [0, w^]] of twists x = (v, w)."""
    out = np.zeros(x.shape[:-1] + (6, 6))
    W = hat(x[..., 3:])
    out[..., :3, :3] = W
    out[..., :3, 3:] = hat(x[..., :3])
    out[..., 3:, 3:] = W
    return out


def series_ok(x: np.ndarray) -> bool:
    """True when every twist's rotation part is small enough for the series of :func:`right_jacobian`."""
    return bool(np.all(np.linalg.norm(x[..., 3:], axis=-1) < SERIES_LIMIT))


def right_jacobian(x: np.ndarray) -> np.ndarray:
    """J_r(x) (.., 6, 6) of twists x (.., 6): ``exp(x + dx) = exp(x) exp(J_r dx)`` to first order."""
    A = -ad(x)
    term = np.broadcast_to(np.eye(6), A.shape).copy()
    out = term.copy()
    for k in range(1, SERIES_TERMS):
        term = term @ A / (k + 1)
        out += term
    return out


def _coad_of(y: np.ndarray) -> np.ndarray:
    """Lambda(y) (.., 6, 6) with ``ad_x^T y = Lambda(y) x`` for wrenches y = (f, m): [[0, f^], [f^, m^]]."""
    out = np.zeros(y.shape[:-1] + (6, 6))
    F = hat(y[..., :3])
    out[..., :3, 3:] = F
    out[..., 3:, :3] = F
    out[..., 3:, 3:] = hat(y[..., 3:])
    return out


def right_jacobian_transpose_derivative(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(J_r(x)^T y (.., 6), its derivative in x (.., 6, 6)) for twists x and wrenches y (.., 6).

    ``J_r(x)^T y = sum_k c_k (ad_x^T)^k y`` with ``c_k = (-1)^k / (k + 1)!``;
    with ``y_k = (ad_x^T)^k y`` the derivative follows the recursion
    ``dy_k/dx = ad_x^T dy_{k-1}/dx + Lambda(y_{k-1})``.
    """
    AT = np.swapaxes(ad(x), -1, -2)
    yk = y.copy()
    dyk = np.zeros(y.shape + (6,))
    value = y.copy()
    deriv = np.zeros_like(dyk)
    for k in range(1, SERIES_TERMS):
        dyk = AT @ dyk + _coad_of(yk)
        yk = np.einsum("...ij,...j->...i", AT, yk)
        ck = (-1.0) ** k / math.factorial(k + 1)
        value += ck * yk
        deriv += ck * dyk
    return value, deriv
