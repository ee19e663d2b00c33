"""The rod's wrench sensitivity to its inputs, G = dW/dx at a solution, x = (tau, psi) (issue 25).

At a converged estimate the Gauss-Newton step of :mod:`.inverse` is zero:
``x_p = X (w*(psi) - w(b, tau) + S W)`` with ``X = (S P)^+`` (truncated at
rcond), ``W_disk = P x_p`` and ``W_ref = T^-1 W_disk``.  Differentiating
that fixed point (the implicit-function theorem on the tilt residual
``w*(psi) - w(b, tau) = 0``, exact for the square n = 3 solve, the
Gauss-Newton first-order map for least squares) with S, P and T held at the
solution::

    dW_ref/dx = T^-1 P X (dw*/dx - dw/dx|_W)

* ``dw*/dpsi`` is the analytic Jacobian of the target tilts
  ``w_t = phi_t [cos delta_t, -sin delta_t]`` (phi_t = pi/2 - theta_t,
  block-diagonal per segment, :func:`tilt_jacobian`), ``dw*/dtau = 0``;
* ``dw/dtau|_W = dw/dtau - S dW/dtau`` (at fixed b, then moved back to fixed
  W through S = dw/dW) comes from the 3n tau columns the final pass already
  integrates for chi (the Frobenius norm of the tau block of G is chi, (23)).

So G costs no trajectory beyond those chi needs.  The tool offset's tip
rotation is held fixed (T's own change with x is of second order in the
offset); ``test/models/test_rod_sensitivity.py`` checks G against central
differences of full estimates.  Columns are ordered as x = [tau (3n), psi (2n)].
"""
from __future__ import annotations

import numpy as np

__all__ = ["tilt_jacobian", "wrench_sensitivity"]


def tilt_jacobian(psi: np.ndarray) -> np.ndarray:
    """dw*/dpsi (N, 2n, 2n) of the target tilts at configurations psi (N, 2n) (block-diagonal)."""
    N, m = psi.shape
    phi = np.pi / 2 - psi[:, 0::2]
    c, s = np.cos(psi[:, 1::2]), np.sin(psi[:, 1::2])
    J = np.zeros((N, m, m))
    t = np.arange(0, m, 2)
    J[:, t, t] = -c          # d(phi cos d)/d theta
    J[:, t, t + 1] = -phi * s  # d(phi cos d)/d delta
    J[:, t + 1, t] = s       # d(-phi sin d)/d theta
    J[:, t + 1, t + 1] = -phi * c
    return J


def wrench_sensitivity(T: np.ndarray, P: np.ndarray, X: np.ndarray, dw_dtau_W: np.ndarray,
                       psi: np.ndarray) -> np.ndarray:
    """G = dW_ref/d[tau, psi] (N, 6, 3n + 2n) at converged estimates.

    ``T`` (N, 6, 6) the reference map (W_disk = T W_ref), ``P`` (N, 6, k) the
    prior map, ``X`` (N, k, 2n) the truncated pseudo-inverse of ``S P``,
    ``dw_dtau_W`` (N, 2n, 3n) the tilts' change with tau at fixed W.
    """
    dw_dx = np.concatenate([-dw_dtau_W, tilt_jacobian(psi)], axis=2)
    return np.linalg.solve(T, P @ (X @ dw_dx))
