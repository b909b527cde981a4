"""Planar frames: the one rotation matrix, unit vector and 2-D cross product of the package.

Each function works on floats (returns NumPy) and on CasADi symbols (returns CasADi), so
the symbolic dynamics, the controllers and the numeric geometry share one definition.
Angles in radians, counter-clockwise positive (world x horizontal, y up).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

__all__ = ["rotation", "unit", "cross2"]

_SYMBOLIC = (ca.SX, ca.MX, ca.DM)


def rotation(angle):
    """``R(a) = [[cos a, -sin a], [sin a, cos a]]``: vectors of a frame rotated by ``a`` into its parent."""
    if isinstance(angle, _SYMBOLIC):
        c, s = ca.cos(angle), ca.sin(angle)
        return ca.vertcat(ca.horzcat(c, -s), ca.horzcat(s, c))
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def unit(angle):
    """``[cos a, sin a]``: the unit vector at angle ``a`` from the x axis (column for CasADi)."""
    if isinstance(angle, _SYMBOLIC):
        return ca.vertcat(ca.cos(angle), ca.sin(angle))
    return np.array([math.cos(angle), math.sin(angle)])


def cross2(a, b):
    """``a_x b_y - a_y b_x``: the z component of the cross product of two planar vectors."""
    return a[0] * b[1] - a[1] * b[0]
