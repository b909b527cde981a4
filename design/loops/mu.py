"""Bounds of the structured singular value ``mu`` for diagonal complex perturbations.

``mu(M) = 1 / min{ max_i |delta_i| : det(I - M diag(delta)) = 0 }`` (Doyle, 1982). Upper bound:
``min_D sigma_max(D M D^-1)`` over positive diagonal ``D`` (convex in ``log D``); lower bound:
``max_Q rho(M Q)`` over unitary diagonal ``Q`` (equal to ``mu`` at its global maximum), which
also yields a destabilising perturbation. For three blocks or fewer the upper bound is ``mu``.
Used by :mod:`design.loops.disk_margins` for the multi-loop disk margin.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import minimize

__all__ = ["mu_upper", "mu_lower", "mu_bounds", "mu_upper_osborne", "osborne_scalings"]


def _osborne(M: np.ndarray, sweeps: int = 50) -> np.ndarray:
    """Diagonal scaling ``d`` balancing ``|M|``'s rows and columns (Osborne's iteration)."""
    A = np.abs(M)
    n = A.shape[0]
    d = np.ones(n)
    for _ in range(sweeps):
        change = 0.0
        for i in range(n):
            r = sum(A[i, j] * d[i] / d[j] for j in range(n) if j != i)
            c = sum(A[j, i] * d[j] / d[i] for j in range(n) if j != i)
            if r > 0 and c > 0:
                f = math.sqrt(c / r)
                d[i] *= f
                change = max(change, abs(f - 1))
        if change < 1e-12:
            break
    return d / d[0]


def osborne_scalings(Ms: np.ndarray, sweeps: int = 50) -> np.ndarray:
    """:func:`_osborne` of each matrix of a stack (K, n, n) at once: (K, n), ``d[:, 0] = 1``.

    Each matrix is swept on its own (Gauss-Seidel over ``i``, stopping once its largest change in
    a sweep is below 1e-12), its arithmetic in the same order: the same ``d`` bit for bit as one
    matrix at a time, in a few NumPy operations per sweep instead of Python's per entry."""
    A = np.abs(Ms)
    K, n = A.shape[0], A.shape[1]
    d = np.ones((K, n))
    active = np.ones(K, dtype=bool)
    for _ in range(sweeps):
        change = np.zeros(K)
        for i in range(n):
            r, c = np.zeros(K), np.zeros(K)
            for j in range(n):
                if j != i:
                    r = r + A[:, i, j] * d[:, i] / d[:, j]
                    c = c + A[:, j, i] * d[:, j] / d[:, i]
            move = active & (r > 0) & (c > 0)
            f = np.sqrt(np.divide(c, r, out=np.ones(K), where=move))
            d[:, i] = np.where(move, d[:, i] * f, d[:, i])
            change = np.maximum(change, np.where(move, np.abs(f - 1), 0.0))
        active &= ~(change < 1e-12)
        if not active.any():
            break
    return d / d[:, :1]


def mu_upper_osborne(Ms: np.ndarray) -> np.ndarray:
    """(K,) ``mu_upper(M, refine=False)[0]`` of each matrix of a stack (K, n, n): ``sigma_max``
    under Osborne's scaling, the same numbers, the matrices balanced and decomposed together."""
    Ms = np.asarray(Ms)
    if Ms.shape[0] == 0:
        return np.zeros(0)
    if Ms.shape[1] == 1:                # a scalar's abs (NumPy's array abs may differ by an ulp)
        return np.array([abs(m) for m in Ms[:, 0, 0]], dtype=float)
    x = np.log(np.maximum(osborne_scalings(Ms), 1e-150))[:, 1:]
    d = np.exp(np.concatenate([np.zeros((Ms.shape[0], 1)), x], axis=1))
    return np.linalg.svd(d[:, :, None] * Ms / d[:, None, :], compute_uv=False)[:, 0].astype(float)


def _smax(M: np.ndarray, x: np.ndarray) -> float:
    d = np.exp(np.concatenate([[0.0], x]))
    return float(np.linalg.svd(d[:, None] * M / d[None, :], compute_uv=False)[0])


def _log_smax_grad(M: np.ndarray, x: np.ndarray) -> tuple[float, np.ndarray]:
    """``log sigma_max(D M D^-1)`` and its gradient in ``x = log d[1:]``: ``|u_i|^2 - |v_i|^2``
    (``u``, ``v`` the top singular vectors; exact where ``sigma_max`` is simple)."""
    d = np.exp(np.concatenate([[0.0], x]))
    U, s, Vh = np.linalg.svd(d[:, None] * M / d[None, :])
    if s[0] <= 0:
        return -700.0, np.zeros_like(x)
    g = np.abs(U[:, 0]) ** 2 - np.abs(Vh[0]) ** 2
    return float(np.log(s[0])), g[1:]


def mu_upper(M: np.ndarray, refine: bool = True, d0: np.ndarray | None = None,
             polish: bool = True) -> tuple[float, np.ndarray]:
    """Upper bound of ``mu(M)`` (diagonal complex structure): ``min_D sigma_max(D M D^-1)``.

    Osborne's scaling (or ``d0``, e.g. the scaling at a nearby frequency, if it is better),
    then (``refine``) BFGS and (``polish``) Nelder-Mead over ``log D`` (the function is convex
    there). Any ``D`` gives a valid bound. Returns the bound and ``d`` (``d[0] = 1``).
    """
    n = M.shape[0]
    if n == 1:
        return float(abs(M[0, 0])), np.ones(1)
    x0 = np.log(np.maximum(_osborne(M), 1e-150))[1:]
    f0 = _smax(M, x0)
    if d0 is not None:
        x1 = np.log(np.asarray(d0, float) / d0[0])[1:]
        if _smax(M, x1) < f0:
            x0, f0 = x1, _smax(M, x1)
    if refine and f0 > 0:
        # BFGS on the smooth part, then Nelder-Mead from there for the kink where the top
        # singular value is repeated (typical at the optimum)
        r = minimize(lambda x: _log_smax_grad(M, x), x0, jac=True, method="BFGS", options={"gtol": 1e-12})
        if _smax(M, r.x) < f0:
            x0, f0 = r.x, _smax(M, r.x)
        if not polish:
            return f0, np.exp(np.concatenate([[0.0], x0]))
        simplex = x0 + np.vstack([np.zeros(n - 1), 1e-3 * np.eye(n - 1)])
        r = minimize(lambda x: _smax(M, x), x0, method="Nelder-Mead",
                     options={"xatol": 1e-11, "fatol": 1e-15 * f0, "maxiter": 200 * n, "initial_simplex": simplex})
        if r.fun < f0:
            x0, f0 = r.x, float(r.fun)
    return f0, np.exp(np.concatenate([[0.0], x0]))


def _rho(M: np.ndarray, th: np.ndarray) -> float:
    q = np.exp(1j * np.concatenate([[0.0], th]))
    return float(np.abs(np.linalg.eigvals(M * q[None, :])).max())


def mu_lower(M: np.ndarray, d: np.ndarray | None = None) -> tuple[float, np.ndarray]:
    """Lower bound of ``mu(M)`` and a destabilising ``Delta`` (diagonal, ``|delta_i| = 1/bound``,
    ``det(I - M Delta) = 0``).

    ``max_Q rho(M Q)`` over unitary diagonal ``Q`` (equal to ``mu`` at its global maximum),
    searched by Nelder-Mead over the phases from the D-scaled singular vectors (``d`` from
    :func:`mu_upper`: at a tight bound ``Q = diag(x_i / y_i)`` with ``x = D^-1 v``,
    ``y = D^-1 u``) and from ``Q = I``. ``Delta = Q / lambda``, ``lambda`` the eigenvalue of
    ``M Q`` of largest modulus.
    """
    n = M.shape[0]
    if n == 1:
        m = complex(M[0, 0])
        return abs(m), np.array([1 / m if m != 0 else 0.0], complex)
    if d is None:
        d = mu_upper(M)[1]
    U, s, Vh = np.linalg.svd(d[:, None] * M / d[None, :])
    x, y = Vh[0].conj() / d, U[:, 0] / d
    starts = [np.angle(x / np.where(np.abs(y) > 0, y, 1.0)), np.zeros(n)]
    best, th_best = -1.0, None
    for q0 in starts:
        th0 = (q0 - q0[0])[1:]
        r = minimize(lambda th: -_rho(M, th), th0, method="Nelder-Mead",
                     options={"xatol": 1e-12, "fatol": 1e-15 * max(s[0], 1e-300), "maxiter": 600 * n})
        th = r.x if -r.fun >= _rho(M, th0) else th0
        val = _rho(M, th)
        if val > best:
            best, th_best = val, th
    q = np.exp(1j * np.concatenate([[0.0], th_best]))
    ev = np.linalg.eigvals(M * q[None, :])
    lam = ev[np.argmax(np.abs(ev))]
    return float(abs(lam)), (q / lam if lam != 0 else np.zeros(n, complex))


def mu_bounds(M: np.ndarray) -> tuple[float, float, np.ndarray]:
    """``(lower, upper, Delta)``: the bounds of ``mu(M)`` and the lower bound's destabilising ``Delta``."""
    up, d = mu_upper(M)
    lo, delta = mu_lower(M, d)
    return lo, up, delta
