"""Coordinates in which the robust LMI is well conditioned (:mod:`design.stability.lmi`, step 2).

``x = W z`` with ``W`` the real modal basis (unit columns) of the centre vertex' Tustin
matrix ``T`` (fallback: ``W = P0^-1/2`` from ``control.lyap``), then a diagonal balancing
in powers of 2 (:func:`balance`): the centre loop is block diagonal, the integral modes
decouple from the fast ones, and the sought ``P`` has a condition number ~10 instead of ~1e7.
"""

from __future__ import annotations

import control as ct
import numpy as np

__all__ = ["modal_coordinates", "balance"]


def _scaling(Tc: np.ndarray) -> np.ndarray:
    """S = P0^-1/2 with ``Tc^T P0 + P0 Tc = -I`` (``control.lyap(Tc.T, I)``: python-control's
    ``lyap(A, Q)`` solves ``A X + X A^T + Q = 0``); identity if Tc is not Hurwitz."""
    n = Tc.shape[0]
    if np.linalg.eigvals(Tc).real.max() >= 0:
        return np.eye(n)
    P0 = ct.lyap(Tc.T, np.eye(n))
    P0 = 0.5 * (P0 + P0.T)
    w, V = np.linalg.eigh(P0)
    if w.min() <= 0:
        return np.eye(n)
    return V @ np.diag(w ** -0.5) @ V.T


def modal_coordinates(T: np.ndarray, max_condition: float = 1e8) -> np.ndarray:
    """Real modal basis ``W`` of ``T`` (n, n): ``W^-1 T W`` block diagonal (1x1 real, 2x2
    ``[[a, b], [-b, a]]`` complex pairs), columns of unit length, slowest modes first.
    Falls back to :func:`_scaling` when ``T`` is (nearly) defective (``cond W > max_condition``)."""
    return _modal(T, max_condition)[0]


def _modal(T: np.ndarray, max_condition: float = 1e8) -> tuple[np.ndarray, list[int]]:
    """:func:`modal_coordinates` and the sizes of its diagonal blocks (1 or 2; ``[n]`` for the
    fallback)."""
    n = T.shape[0]
    lam, V = np.linalg.eig(T)
    order = np.lexsort((lam.imag, -lam.real))
    lam, V = lam[order], V[:, order]
    cols, blocks, i = [], [], 0
    scale = max(1.0, float(np.abs(lam).max()))
    while i < lam.size:
        if abs(lam[i].imag) > 1e-12 * scale and i + 1 < lam.size:
            cols += [V[:, i].real, V[:, i].imag]
            blocks.append(2)
            i += 2                                   # its conjugate is next (lexsort on imag)
        else:
            cols.append(V[:, i].real)
            blocks.append(1)
            i += 1
    W = np.column_stack(cols)
    W = W / np.linalg.norm(W, axis=0)
    if not np.all(np.isfinite(W)) or np.linalg.cond(W) > max_condition:
        return _scaling(T), [n]
    return W, blocks


def balance(T: np.ndarray, blocks: list[int] | None = None) -> np.ndarray:
    """Diagonal scaling ``d`` (powers of 2, so exact) that balances the stack ``T`` (N, n, n):
    ``D^-1 T_k D`` with ``D = diag(d)`` has rows and columns of similar size
    (``scipy.linalg.matrix_balance`` of ``sum_k |T_k|``). Within each diagonal block of
    ``blocks`` one common scale (geometric mean), so a block-diagonal matrix stays so and
    its 2x2 rotation blocks stay normal."""
    import scipy.linalg as sla
    n = T.shape[-1]
    M = np.abs(T).sum(axis=0)
    _, (d, _) = sla.matrix_balance(M, permute=False, separate=True)
    e = np.log2(d)
    i = 0
    for b in (blocks or [1] * n):
        e[i:i + b] = np.round(e[i:i + b].mean())
        i += b
    return 2.0 ** e


def lmi_coordinates(T: np.ndarray, centre: int, coordinates: str) -> np.ndarray:
    """The change ``x = W z`` in which the LMI is posed (module docstring, step 2)."""
    n = T.shape[-1]
    if coordinates == "modal":
        W, blocks = _modal(T[centre])
        Tz = np.linalg.solve(W, T @ W)
        W = W * balance(Tz, blocks)                          # W D
    elif coordinates == "lyap":
        W = _scaling(T[centre])
    elif coordinates == "none":
        W = np.eye(n)
    else:
        raise ValueError(f"coordinates must be 'modal', 'lyap' or 'none' (got {coordinates!r})")
    return W if np.all(np.isfinite(W)) else np.eye(n)
