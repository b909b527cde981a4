"""The zero-moment point of the whole system in the planar model (paper Eq. 20).

The ground is the line ``y = y_g = -vehicle.cg_height`` (world frame). The
only external actions on the robot are gravity, the force ``F = [F_x, F_y]`` and moment
``M_z`` acting *on* the robot at the tip (the package's ``tip_force`` convention), and
the ground's reaction through the suspension. The zero-moment point is the point
``p = (x_p, y_g)`` about which the ground reaction has no moment. Balancing the rate of
change of the total angular momentum about ``p`` (every body ``i``: mass ``m_i`` at
``r_i = (x_i, y_i)``, inertia ``I_i`` about its centre of mass, absolute angle
``phi_i``) against the external moments gives, with ``g`` the gravity magnitude,

.. math::

    x_p = \\frac{\\sum_i m_i (\\ddot y_i + g) x_i - \\sum_i m_i (y_i - y_g) \\ddot x_i
               + \\sum_i I_i \\ddot\\phi_i - x_S F_y + (y_S - y_g) F_x - M_z}
              {\\sum_i m_i (\\ddot y_i + g) - F_y}

with ``(x_S, y_S)`` the tip. This is the paper's Eq. 20 in the x-y plane (its z up is
our y; its ``M_y`` about the paper's y axis is ``-M_z`` about ours, since x cross z = -y)
with the rotational terms ``I_i phi_ddot_i`` that the paper's point-mass sum leaves
out. The denominator is the vertical ground reaction; the ZMP exists only while it is
positive (``zmp`` returns ``nan`` otherwise).

Both numerator and denominator are affine in the accelerations at a given state:
``num = a + b . qdd``, ``den = c + d . qdd`` (:func:`zmp_affine`), which is what makes
the tip-over filter (:mod:`design.zmp.filter`) a QP.

The footprint: ``vehicle.footprint = [x_rear, x_front]`` is given in the vehicle frame,
which coincides with the world frame at rest (CG at the world origin). The contact
patches sit on the ground and do not move with the suspension's deflection (the body
moves on its springs, the tyres stay put), so the footprint in the world frame is the
same interval: :func:`footprint_world`.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import Sequence

import casadi as ca
import numpy as np

import linmodel
from linmodel.dynamics import tip_wrench
from linmodel.parametric_dynamics import BoundFunction

__all__ = ["ZmpFunctions", "zero_moment_point", "zmp_affine", "zmp_functions", "footprint_world", "ground_height"]


@dataclass(frozen=True)
class ZmpFunctions:
    """The CasADi functions of one Dynamics' zero-moment point (built once, cached). Built on a
    :class:`linmodel.parametric_dynamics.SymbolicDynamics` they are its bound Functions (results
    in its parameters) and ``y_ground`` is a symbol.

    Attributes
    ----------
    zmp_fn : ``(q, qd, qdd, F3) -> (x_zmp, num, den)``; ``F3 = [F_x, F_y, M_z]`` on the robot at
        the tip (world frame). ``x_zmp = num / den`` [m, world x on the ground line].
    affine_fn : ``(q, qd, F3) -> (a, b, c, d)`` with ``num = a + b qdd`` [N m] and
        ``den = c + d qdd`` [N]; ``b``, ``d`` are 1 x nq rows.
    y_ground : the ground line's world y [m] (``-vehicle.cg_height``).
    """

    zmp_fn: ca.Function
    affine_fn: ca.Function
    y_ground: float


_CACHE: "weakref.WeakKeyDictionary[linmodel.Dynamics, ZmpFunctions]" = weakref.WeakKeyDictionary()


def ground_height(robot: linmodel.Robot) -> float:
    """World y of the ground line [m]: ``-vehicle.cg_height``."""
    return -float(robot.vehicle.cg_height)


def footprint_world(robot: linmodel.Robot) -> tuple[float, float]:
    """The footprint ``[x_rear, x_front]`` in the world frame [m] (contact patches fixed on the ground)."""
    rear, front = robot.vehicle.footprint
    return float(rear), float(front)


def _build(dyn: linmodel.Dynamics) -> ZmpFunctions:
    q, qd = dyn.q, dyn.qd
    nq = dyn.nq
    qdd = ca.SX.sym("qdd", nq)
    F = ca.SX.sym("F", 3)
    # Numbers, or symbols of a linmodel.SymbolicDynamics (its Functions then take its parameters).
    g = dyn.value("world.gravity")
    yg = -dyn.value("vehicle.cg_height")
    num = 0
    den = 0
    for b in dyn.bodies:
        r = b.com
        v = ca.jtimes(r, q, qd)
        acc = ca.jtimes(r, q, qdd) + ca.jtimes(v, q, qd)
        w = ca.jtimes(b.angle, q, qd)
        alpha = ca.jtimes(b.angle, q, qdd) + ca.jtimes(w, q, qd)
        num += b.mass * (acc[1] + g) * r[0] - b.mass * (r[1] - yg) * acc[0] + b.inertia * alpha
        den += b.mass * (acc[1] + g)
    tip = dyn.tip_fn(q)
    num += -tip[0] * F[1] + (tip[1] - yg) * F[0] - F[2]
    den += -F[1]
    x = num / den
    zmp_fn = dyn.function("zero_moment_point", [q, qd, qdd, F], [x, num, den], ["q", "qd", "qdd", "F"], ["x", "num", "den"])
    bn = ca.jacobian(num, qdd)
    bd = ca.jacobian(den, qdd)
    zero = ca.SX.zeros(nq)
    an = ca.substitute(num, qdd, zero)
    ad = ca.substitute(den, qdd, zero)
    affine_fn = dyn.function("zmp_affine", [q, qd, F], [an, bn, ad, bd], ["q", "qd", "F"], ["a", "b", "c", "d"])
    return ZmpFunctions(zmp_fn, affine_fn, yg)


def zmp_functions(dynamics) -> ZmpFunctions:
    """The ZMP's CasADi functions for ``dynamics`` (a :class:`linmodel.Dynamics` or a symbolic one,
    the vehicle's ``cg_height`` among its parameters), built on first use and cached per model; for
    a robot's view of a symbolic model (:func:`design.zmp.shared_zmp_dynamics`), the model's
    Functions at the robot's numbers."""
    model = getattr(dynamics, "symbolic", None)
    if model is not None:    # a robot's view of a shared model: the model's Functions at its numbers
        fns = zmp_functions(model)
        return ZmpFunctions(BoundFunction(fns.zmp_fn.fn, dynamics.values), BoundFunction(fns.affine_fn.fn, dynamics.values),
                            ground_height(dynamics.robot))
    fns = _CACHE.get(dynamics)
    if fns is None:
        fns = _CACHE[dynamics] = _build(dynamics)
    return fns


def _coordinates(dynamics: linmodel.Dynamics, **vectors: Sequence[float]) -> list[np.ndarray]:
    """The named vectors as float arrays, each of all nq coordinates, or ValueError naming the one that is not."""
    out = []
    for name, value in vectors.items():
        v = np.asarray(value, dtype=float).ravel()
        if v.size != dynamics.nq:
            raise ValueError(f"{name} must have nq = {dynamics.nq} entries (the vehicle's 3 and one per joint; "
                             f"got {v.size})")
        out.append(v)
    return out


def zero_moment_point(dynamics: linmodel.Dynamics, q: Sequence[float], qd: Sequence[float], qdd: Sequence[float],
        tip_force: Sequence[float] | None = None) -> float:
    """World x of the zero-moment point on the ground line ``y = -vehicle.cg_height`` (Eq. 20).

    Parameters
    ----------
    dynamics : from :func:`linmodel.derive`.
    q, qd, qdd : coordinates, velocities and accelerations of all nq coordinates (vehicle and joints).
    tip_force : force acting *on* the robot at the tip, world frame, ``[F_x, F_y]`` [N] or
        ``[F_x, F_y, M_z]`` [N, N, N m]; None for none.

    Raises ValueError when q, qd or qdd does not have nq entries.

    Returns
    -------
    x_zmp [m]; ``nan`` when the vertical ground reaction (the denominator) is not positive
    (the vehicle would lift off: no zero-moment point exists).
    """
    q, qd, qdd = _coordinates(dynamics, q=q, qd=qd, qdd=qdd)
    fns = zmp_functions(dynamics)
    x, _, den = fns.zmp_fn(q, qd, qdd, tip_wrench(tip_force))
    return float(x) if float(den) > 0 else float("nan")


def zmp_affine(dynamics: linmodel.Dynamics, q: Sequence[float], qd: Sequence[float],
               tip_force: Sequence[float] | None = None) -> tuple[float, np.ndarray, float, np.ndarray]:
    """The ZMP's numerator and denominator as affine functions of qdd at a state (Eq. 20).

    Returns ``(a, b, c, d)`` with ``num = a + b @ qdd`` [N m], ``den = c + d @ qdd`` [N]
    (``b``, ``d`` of length nq), so ``x_zmp = num / den``.
    """
    q, qd = _coordinates(dynamics, q=q, qd=qd)
    a, b, c, d = zmp_functions(dynamics).affine_fn(q, qd, tip_wrench(tip_force))
    return float(a), b.full().ravel(), float(c), d.full().ravel()
