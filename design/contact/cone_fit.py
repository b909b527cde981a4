"""Friction-cone fits: the chi-square misfit of a wrench by nonnegative combinations of
friction-cone edge forces (NNLS), the inner loop of :func:`design.contact.estimate_contact`.

A contact's cone (half-angle ``atan mu``) is spanned by its normal rotated by
``±atan mu``; a wrench ``w = (F_x, F_y, M)`` (moment about the sensor point) is
fitted by ``A x`` with ``x >= 0``, the columns of ``A`` the edges' wrenches
``(e_x, e_y, (p - s) x e)`` scaled by the sensor's standard deviations.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from scipy.optimize import nnls

from linmodel.frames import cross2, rotation

__all__: list[str] = []  # private helpers of the estimator (and its benchmark)

try:  # the routine behind scipy.optimize.nnls (scipy >= 1.15), called without the wrapper
    from scipy.optimize._slsqplib import nnls as _nnls_core
except ImportError:  # pragma: no cover
    _nnls_core = None


def _edges(n: np.ndarray, half: float) -> list[np.ndarray]:
    """The two edges of the friction cone of half-angle ``half`` (rad) about the unit normal ``n``."""
    return [rotation(half) @ n, rotation(-half) @ n]


def _edge_pair(n: np.ndarray, rots: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_edges` with the two rotations ``(rotation(half), rotation(-half))`` made once by the caller."""
    return rots[0] @ n, rots[1] @ n


def _nnls_rnorm(A: np.ndarray, b: np.ndarray) -> float:
    """``scipy.optimize.nnls(A, b)[1]`` without the wrapper's per-call checks (inputs are
    finite float64 built here); the same Lawson-Hanson routine, so the same bits."""
    if _nnls_core is None:  # pragma: no cover - scipy without the private routine
        return float(nnls(A, b)[1])
    x, rnorm, info = _nnls_core(A, b, 3 * A.shape[1])
    if info == 3:  # pragma: no cover
        raise RuntimeError("Maximum number of iterations reached.")
    return float(rnorm)


def _fit_cone_arms(wn: np.ndarray, sig_col: np.ndarray, arms: Sequence[np.ndarray],
                   edges: Sequence[tuple[np.ndarray, np.ndarray]]) -> float:
    """Chi-square misfit of ``w`` by nonnegative combinations of each contact's two cone-edge
    forces, given ``wn = w / sig``, ``sig_col = sig[:, None]``, the moment arms ``p - s`` of
    the contacts (``s`` the sensor point) and each contact's cone edges."""
    k = 2 * len(arms)
    A = np.empty((3, k))
    j = 0
    for r, (e1, e2) in zip(arms, edges):
        for e in (e1, e2):
            A[0, j] = e[0]
            A[1, j] = e[1]
            A[2, j] = cross2(r, e)
            j += 1
    r = _nnls_rnorm(A / sig_col, wn)
    return float(r * r)


def _fit_cones(wn: np.ndarray, sig_col: np.ndarray, arms: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """:func:`_fit_cone_arms` for many hypotheses at once: ``arms`` (N, c, 2) the moment
    arms of each hypothesis' c contacts, ``edges`` (N, c, 2, 2) (or broadcastable) their
    two cone edges; the matrices built elementwise at once (the same arithmetic), one
    NNLS each."""
    m, nc = arms.shape[0], arms.shape[1]
    edges = np.broadcast_to(edges, (m, nc, 2, 2))
    A = np.empty((m, 3, 2 * nc))
    for i in range(nc):
        r = arms[:, i]
        for k in range(2):
            e = edges[:, i, k]
            j = 2 * i + k
            A[:, 0, j] = e[:, 0]
            A[:, 1, j] = e[:, 1]
            A[:, 2, j] = cross2(r.T, e.T)  # row by row: r[:, 0] e[:, 1] - r[:, 1] e[:, 0]
    A /= sig_col
    out = np.empty(m)
    if _nnls_core is None:  # pragma: no cover
        for k in range(m):
            rn = _nnls_rnorm(A[k], wn)
            out[k] = rn * rn
        return out
    core, maxiter = _nnls_core, 3 * A.shape[2]
    for k in range(m):
        _, rn, info = core(A[k], wn, maxiter)
        if info == 3:  # pragma: no cover
            raise RuntimeError("Maximum number of iterations reached.")
        out[k] = rn * rn
    return out


def _fit_cones_arms(wn: np.ndarray, sig_col: np.ndarray, arms1: np.ndarray, arms2: np.ndarray,
                    edges: Sequence[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """:func:`_fit_cones` for two contacts with fixed cone edges at many pairs of moment
    arms (``arms1``, ``arms2``: (N, 2))."""
    return _fit_cones(wn, sig_col, np.stack([arms1, arms2], axis=1), np.array(edges, dtype=float)[None])

