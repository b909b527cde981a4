"""The package's discrete-time elements, each defined once: Tustin coefficients, RK4 step.

Controllers, simulators and certificates build their sampled blocks from these, so a
filter or an integrator means the same thing wherever it appears.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

__all__ = ["MAX_SUBSTEPS", "tustin_lowpass", "tustin_derivative", "backward_euler_integral", "bilinear_to_continuous",
           "rk4_step", "rk4_weighted"]


#: RK4 sub-steps per control period at most: every sub-step is unrolled into the compiled step,
#: so its size (and build time) grows with them.
MAX_SUBSTEPS = 64


def tustin_lowpass(tau: float, T: float) -> tuple[float, float]:
    """Coefficients ``(a, b)`` of the Tustin (bilinear) first-order low-pass ``1 / (tau s + 1)``
    sampled at period ``T`` [s]: ``y_k = a y_{k-1} + b (u_k + u_{k-1})``,
    ``a = (2 tau - T) / (2 tau + T)``, ``b = T / (2 tau + T)``. Works on CasADi symbols too."""
    return (2 * tau - T) / (2 * tau + T), T / (2 * tau + T)


def tustin_derivative(tau: float, T: float) -> tuple[float, float]:
    """Coefficients ``(a, b)`` of the Tustin (bilinear) filtered derivative ``s / (tau s + 1)``
    sampled at period ``T`` [s]: ``w_k = a w_{k-1} + b (u_k - u_{k-1})``,
    ``a = (2 tau - T) / (2 tau + T)``, ``b = 2 / (2 tau + T)`` [1/s]. Works on CasADi symbols too."""
    return tustin_lowpass(tau, T)[0], 2.0 / (2 * tau + T)


def backward_euler_integral(z, e, T: float):
    """The sampled integral of ``e`` over period ``T`` [s], backward Euler: ``z_k = z_{k-1} + T e_k``
    (``1 / s`` as ``T z / (z - 1)``: the sample just taken counts). Works on CasADi symbols too."""
    return z + T * e


def bilinear_to_continuous(A: np.ndarray, Ts: float) -> np.ndarray:
    """The inverse bilinear (Tustin) map ``(2/Ts)(A - I)(A + I)^-1`` of stacked (..., n, n)
    discrete matrices: a discrete matrix with eigenvalues inside the unit circle maps to a
    Hurwitz one, and a quadratic Lyapunov function of one is one of the other."""
    n = A.shape[-1]
    I = np.eye(n)
    # (A - I)(A + I)^-1 = ((A + I)^-T (A - I)^T)^T
    X = np.linalg.solve(np.swapaxes(A + I, -1, -2), np.swapaxes(A - I, -1, -2))
    return (2.0 / Ts) * np.swapaxes(X, -1, -2)


def rk4_step(f: Callable, t, x, h):
    """One classical Runge-Kutta step of ``xdot = f(t, x)`` over ``h``.

    ``f`` may return ``xdot`` or a tuple ``(xdot, *extras)``. Returns ``(x_next, outs)`` with
    ``outs`` the four stage evaluations as ``f`` returned them (for quantities, such as power,
    that are integrated by the same stages). NumPy or CasADi alike.
    """
    outs = []

    def stage(ti, xi):
        out = f(ti, xi)
        outs.append(out)
        return out[0] if isinstance(out, tuple) else out

    k1 = stage(t, x)
    k2 = stage(t + h / 2, x + h / 2 * k1)
    k3 = stage(t + h / 2, x + h / 2 * k2)
    k4 = stage(t + h, x + h * k3)
    return x + rk4_weighted((k1, k2, k3, k4), h), outs


def rk4_weighted(stages, h):
    """``h / 6 (v1 + 2 v2 + 2 v3 + v4)``: RK4's weighted sum of four stage values, for the state
    and for any quantity (work, power) integrated by the same stages."""
    v1, v2, v3, v4 = stages
    return h / 6 * (v1 + 2 * v2 + 2 * v3 + v4)
