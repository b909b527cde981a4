"""The sampled closed loop's equilibrium: a fixed point ``d = F(d)`` of the period map by Newton's method.

``F`` is one control period of the sampled loop (paper Eqs. 2, 16) at zero noise and tip force,
over the dynamic state ``d = (x, c)`` (plant and controller; not the energy integrals). Newton's
step ``d <- d + (I - A)^+ (F(d) - d)``, ``A = dF/dd`` the exact period-map Jacobian
(:meth:`design.simulation.Simulator.period_jacobian`), ``^+`` the least-squares solution (the
pseudo-inverse), so that a singular ``I - A`` (an integral without gain, ``ki = 0``: the integral
is then free) still gives the minimum-norm step. Batched over points.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

__all__ = ["Equilibrium", "newton_fixed_point"]

#: Singular values of ``I - A`` below this fraction of the largest are treated as zero.
RCOND = 1e-12
#: A point is given up after this many successive Newton steps that left its residual above
#: ``STALL_RATIO`` times what it was (Newton near a fixed point, even a singular one, does better).
STALL_STEPS = 4
STALL_RATIO = 0.99


@dataclass
class Equilibrium:
    """Fixed points of the period map at ``K`` points.

    ``X`` (nX, K) the closed-loop states (:attr:`design.simulation.Simulator.state`, the energy
    integrals restarted there); ``residual`` (K,) ``max |F(d) - d|`` at ``X`` in the state's units;
    ``converged`` (K,) residual within the tolerance; ``iterations`` Newton steps taken;
    ``jacobian``: what the caller's Jacobian function returned at each point's last Newton step
    (at an iterate within that step, at most the tolerance, of ``X``), or None.
    """

    X: np.ndarray
    residual: np.ndarray
    converged: np.ndarray
    iterations: int
    jacobian: object = None


def newton_fixed_point(step: Callable[[np.ndarray, np.ndarray], np.ndarray],
                       jacobian: Callable[[np.ndarray, np.ndarray], np.ndarray], X0: np.ndarray, nd: int,
                       tol: float, max_iter: int, no_fixed_point: np.ndarray | None = None,
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Newton on ``d = F(d)`` over the leading ``nd`` entries of the states ``X0`` (nX, K).

    ``step(X, k)`` the period map of the states ``X`` (nX, len(k)) of the points ``k``;
    ``jacobian(X, k)`` its Jacobian (len(k), nd, nd) in the leading ``nd`` entries (the others do
    not act on them). A step that increases ``|F(d) - d|`` is halved (up to :data:`HALVINGS`
    times). A point has converged when its Newton step and its residual are both within ``tol``
    (the residual alone would not bound the error where ``I - A`` is ill-conditioned, e.g. a small
    ``ki``); converged points are no longer moved, nor are points whose residual has not fallen
    by :data:`STALL_RATIO` in :data:`STALL_STEPS` successive steps (no fixed point near them:
    a held pose beyond the torque limits, say; they are returned unconverged). ``no_fixed_point``
    (K,) marks points known to have none (the caller's reason): their Jacobian is evaluated once,
    at ``X0`` (the caller's linearisation there), and they are neither moved nor iterated. Returns
    ``(X, residual max |F(d) - d| (K,), converged (K,), steps)``.
    """
    X = np.array(X0, dtype=float)
    eye = np.eye(nd)
    r = step(X, np.arange(X.shape[1]))[:nd] - X[:nd]
    moved = np.full(X.shape[1], np.inf)
    stalled = np.zeros(X.shape[1], dtype=int)
    skip = np.zeros(X.shape[1], dtype=bool) if no_fixed_point is None else np.asarray(no_fixed_point, dtype=bool)
    it = 0
    while it < max_iter:
        k = np.flatnonzero(_unconverged(r, moved, tol) & (stalled < STALL_STEPS))
        if k.size == 0:
            break
        before = np.max(np.abs(r[:, k]), axis=0)
        M = eye - jacobian(X[:, k], k)
        delta = np.zeros((nd, k.size))
        go = ~skip[k]            # a point without a fixed point is linearised, not solved for
        delta[:, go] = _newton_step(M[go], r[:, k[go]])
        X[:, k], r[:, k] = _damped(step, X[:, k], r[:, k], delta, k, nd, tol)
        moved[k] = np.max(np.abs(delta), axis=0)
        stalled[k] = np.where(skip[k], STALL_STEPS,
                              np.where(np.max(np.abs(r[:, k]), axis=0) > STALL_RATIO * before, stalled[k] + 1, 0))
        it += 1
    residual = np.max(np.abs(r), axis=0)
    return X, residual, ~_unconverged(r, moved, tol), it


def _newton_step(M: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``M^+ r`` per point (M (K, nd, nd), r (nd, K)): LU where ``M`` is well conditioned, the
    least-squares (pseudo-inverse) solution at the points where it is not (a full SVD of every
    point costs seconds on a many-link arm, where most points are regular)."""
    well = np.linalg.cond(M) < 1.0 / RCOND
    out = np.empty_like(r)
    if well.any():
        out[:, well] = np.linalg.solve(M[well], r[:, well].T[:, :, None])[:, :, 0].T
    if not well.all():
        out[:, ~well] = np.einsum("kij,jk->ik", np.linalg.pinv(M[~well], rcond=RCOND), r[:, ~well])
    return out


#: How many times a Newton step is halved at most.
HALVINGS = 8


def _unconverged(r: np.ndarray, moved: np.ndarray, tol: float) -> np.ndarray:
    return (np.max(np.abs(r), axis=0) > tol) | (moved > tol)


def _damped(step, X: np.ndarray, r: np.ndarray, delta: np.ndarray, k: np.ndarray, nd: int,
            tol: float) -> tuple[np.ndarray, np.ndarray]:
    """``X + lam delta`` (leading ``nd`` entries) and its residual, ``lam`` halved per point while
    the residual grows (above ``tol``)."""
    lam = np.ones(X.shape[1])
    bound = np.maximum(np.max(np.abs(r), axis=0), tol)
    for _ in range(HALVINGS + 1):
        trial = X.copy()
        trial[:nd] += lam * delta
        r_trial = step(trial, k)[:nd] - trial[:nd]
        worse = np.max(np.abs(r_trial), axis=0) > bound
        if not worse.any():
            break
        lam[worse] /= 2
    return trial, r_trial
