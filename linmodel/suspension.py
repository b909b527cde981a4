"""Suspension reduction (paper Eq. 1): tyre and suspension elements -> stiffness at the CG.

Each element n sits at ``r_n`` from the vehicle CG (axes x forward, y up, z
lateral). Tyre and suspension act in series per axis. A small rigid motion of
the vehicle, translation ``t`` and rotation ``w`` about the CG, displaces the
element by ``u_n = t + w x r_n = T_n [t; w]`` with ``T_n = [I, -[r_n]x]``, so its
energy is ``1/2 u_n^T K_n u_n`` and the 6x6 stiffness at the CG is exactly

    K_cg = sum_n T_n^T K_n T_n,       K_n = diag(k_x, k_y, k_z)_n.

Relation to the paper's printed Eq. 1: its translational rows
``K^{x,y,z} = sum_n (1/K_susp + 1/K_wheel)^-1`` are the diagonal translational
blocks of ``K_cg`` (sum of series springs). Its rotational rows divide moment
arms by ``atan(dy/dz)`` and mix a length ``l_n`` whose definition is not given;
they are not dimensionally consistent as printed. The exact small-rotation
result they approximate is, e.g. for rotation about z,
``K^{theta_z} = sum_n (k_x,n dy_n^2 + k_y,n dx_n^2)`` (the diagonal of the
rotational block of ``K_cg``), plus the translation-rotation coupling terms
that vanish for layouts symmetric about the CG. We use the exact form.

Damping: each axis is a tyre (k_w, c_w) in series with a suspension (k_s, c_s),
both Kelvin-Voigt. The series impedance ``Z = Z_w Z_s / (Z_w + Z_s)``,
``Z = k + j w c``, expanded to first order in frequency gives the series
stiffness and ``c = (c_s k_w^2 + c_w k_s^2) / (k_s + k_w)^2``, exact at low
frequency and equal to ``c_s`` for a rigid tyre; the damping matrix at the CG is
then moved like the stiffness.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .description import Wheel

__all__ = ["series_element", "element_transform", "cg_matrices", "planar_suspension", "PLANAR_AXES"]

#: Indices of the planar (x, y, theta_z) coordinates in the 6-vector [x, y, z, wx, wy, wz].
PLANAR_AXES = (0, 1, 5)


def series_element(k_tyre: np.ndarray, c_tyre: np.ndarray, k_susp: np.ndarray,
                   c_susp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis stiffness [N/m] and damping [N s/m] of a tyre in series with a suspension."""
    kw, cw, ks, cs = (np.asarray(v, dtype=float) for v in (k_tyre, c_tyre, k_susp, c_susp))
    k = kw * ks / (kw + ks)
    c = (cs * kw**2 + cw * ks**2) / (kw + ks) ** 2
    return k, c


def element_transform(position: np.ndarray) -> np.ndarray:
    """3x6 map from a CG motion [t; w] to the element's displacement t + w x r."""
    x, y, z = np.asarray(position, dtype=float)
    skew = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])  # [r]x, so w x r = -[r]x w
    return np.hstack([np.eye(3), -skew])


def cg_matrices(wheels: Iterable["Wheel"]) -> tuple[np.ndarray, np.ndarray]:
    """Exact 6x6 stiffness and damping at the CG, coordinates [x, y, z, theta_x, theta_y, theta_z]."""
    K = np.zeros((6, 6))
    D = np.zeros((6, 6))
    for w in wheels:
        k, c = series_element(w.tyre_stiffness, w.tyre_damping, w.suspension_stiffness, w.suspension_damping)
        T = element_transform(w.position)
        K += T.T @ np.diag(k) @ T
        D += T.T @ np.diag(c) @ T
    return K, D


def planar_suspension(wheels: Iterable["Wheel"]) -> tuple[np.ndarray, np.ndarray]:
    """The planar (x, y, theta_z) 3x3 blocks of :func:`cg_matrices`."""
    K, D = cg_matrices(wheels)
    ix = np.ix_(PLANAR_AXES, PLANAR_AXES)
    return K[ix], D[ix]
