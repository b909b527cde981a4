"""The passivity property behind Eq. 17's Lyapunov argument: ``Hdot - 2 C`` is skew-symmetric."""

from __future__ import annotations

import numpy as np

import linmodel

__all__ = ["skew_symmetry_residual"]


def skew_symmetry_residual(dynamics: linmodel.Dynamics, q: np.ndarray, qd: np.ndarray,
                           eps: float = 1e-6) -> float:
    """``|N + N^T|_max / |N|_max`` with ``N = Hdot - 2 C(q, qd)``, ``Hdot`` by central difference along ``qd``.

    Zero (to rounding and the difference's ``eps^2`` error) when ``C`` comes from the Christoffel
    symbols of the first kind, as in ``linmodel.derive``; the paper's printed Eq. 4 would not pass.
    ``q`` [m, rad], ``qd`` [m/s, rad/s]; ``eps`` [s], the difference step along ``qd``.
    """
    Hdot = (dynamics.H(q + eps * qd) - dynamics.H(q - eps * qd)) / (2 * eps)
    N = Hdot - 2 * dynamics.C(q, qd)
    return float(np.abs(N + N.T).max() / max(np.abs(N).max(), 1e-300))
