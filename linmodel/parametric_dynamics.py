"""Eq. 2's dynamics with the robot's physical numbers as a run-time vector ``g`` (CasADi symbols).

:class:`linmodel.Dynamics` builds the numbers of one robot into its expressions; here the same
construction (:func:`linmodel.dynamics.lagrangian_terms`, :func:`linmodel.dynamics.
suspension_terms`) takes them from a vector ``g`` (:func:`geometry_names`: the vehicle's mass,
inertia and mount, each link's length, mass, inertia and centre of mass, gravity, and the
suspension's planar 3x3 stiffness and damping of Eq. 1), so that every robot with the same number
of links shares one derivation, and the closed loop built on it one set of Functions. The payload
stays a build-time number (a certificate's loop combines a 0 kg and a 1 kg model, affine in the
tip's point mass).

:meth:`ParametricDynamics.bind` gives the view the simulator's plant and controller are built
from: the Functions of ``(q, qd)`` of :class:`linmodel.Dynamics`, evaluated at ``g`` (an SX slice
of the loop's parameter vector).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from .description import Robot
from .dynamics import N_VEHICLE, lagrangian_terms, suspension_terms, velocity_term

__all__ = ["geometry_names", "geometry_vector", "ParametricDynamics", "BoundDynamics", "parametric_dynamics",
           "symbolic_bodies"]

_MATRIX = [(i, j) for j in range(3) for i in range(3)]   # column-major, as CasADi reshapes


def geometry_names(n: int) -> tuple[str, ...]:
    """The entries of ``g`` for ``n`` links, by robot-file key path (the suspension's matrices by
    ``suspension.K[i,j]``, ``suspension.D[i,j]`` on ``(x_v, y_v, theta_v)``, column-major)."""
    names = ["vehicle.mass", "vehicle.inertia", "vehicle.mount[0]", "vehicle.mount[1]"]
    for i in range(n):
        names += [f"links[{i}].{k}" for k in ("length", "mass", "inertia", "com")]
    names += ["world.gravity"]
    names += [f"suspension.{m}[{i},{j}]" for m in ("K", "D") for i, j in _MATRIX]
    return tuple(names)


def geometry_vector(robot: Robot) -> np.ndarray:
    """``g`` of ``robot`` (:func:`geometry_names`; SI units)."""
    v = robot.vehicle
    g = [v.mass, v.inertia, v.mount[0], v.mount[1]]
    for link in robot.links:
        g += [link.length, link.mass, link.inertia, link.com]
    g += [robot.world.gravity]
    K, D = v.planar_matrices()
    g += [K[i, j] for i, j in _MATRIX] + [D[i, j] for i, j in _MATRIX]
    return np.asarray(g, dtype=float)


@dataclass(frozen=True, eq=False)
class ParametricDynamics:
    """Eq. 2 of every ``n``-link robot carrying ``payload_mass`` [kg] at the tip: Functions of
    ``(q, [qd,] g)`` with the outputs of :class:`linmodel.Dynamics`' of the same names, and
    ``constants_fn(g) -> (M_without_payload [kg], gravity [m/s^2], K, D)``."""

    n: int
    payload_mass: float
    names: tuple[str, ...]
    H_fn: ca.Function
    C_fn: ca.Function
    G_fn: ca.Function
    tip_fn: ca.Function
    J_fn: ca.Function
    HCG_fn: ca.Function
    energy_fn: ca.Function
    constants_fn: ca.Function

    @property
    def nq(self) -> int:
        return self.n + N_VEHICLE

    def bind(self, geometry) -> "BoundDynamics":
        """The dynamics at ``geometry`` (SX or numbers, ``len(names)``)."""
        if geometry is None:
            raise ValueError("the parametric dynamics needs the geometry vector (the loop's P['geometry'])")
        return BoundDynamics(self, geometry)


class BoundDynamics:
    """:class:`ParametricDynamics` at one ``g``: ``H_fn(q)``, ``C_fn(q, qd)``, ``G_fn(q)``,
    ``tip_fn(q)``, ``J_fn(q)``, ``HCG_fn(q, qd)``, ``energy_fn(q, qd)`` as :class:`linmodel.
    Dynamics` has them (called with SX, they give expressions in ``g``); ``mass_without_payload``
    [kg], ``gravity`` [m/s^2], ``K``, ``D`` (3x3)."""

    def __init__(self, model: ParametricDynamics, geometry):
        self.model, self.geometry = model, geometry
        self.n, self.nq = model.n, model.nq
        self.mass_without_payload, self.gravity, self.K, self.D = model.constants_fn(geometry)

    def bind(self, geometry=None) -> "BoundDynamics":
        return self

    def H_fn(self, q):
        return self.model.H_fn(q, self.geometry)

    def C_fn(self, q, qd):
        return self.model.C_fn(q, qd, self.geometry)

    def G_fn(self, q):
        return self.model.G_fn(q, self.geometry)

    def tip_fn(self, q):
        return self.model.tip_fn(q, self.geometry)

    def J_fn(self, q):
        return self.model.J_fn(q, self.geometry)

    def HCG_fn(self, q, qd):
        return self.model.HCG_fn(q, qd, self.geometry)

    def energy_fn(self, q, qd):
        return self.model.energy_fn(q, qd, self.geometry)


def symbolic_bodies(at: dict, n: int) -> tuple[tuple, list[tuple]]:
    """``(vehicle, links)`` of :func:`linmodel.dynamics.lagrangian_terms` from the symbols ``at``
    named by robot-file key path (``vehicle.mass``, ``links[i].length``, ...)."""
    links = [tuple(at[f"links[{i}].{k}"] for k in ("length", "mass", "inertia", "com")) for i in range(n)]
    mount = ca.vertcat(at["vehicle.mount[0]"], at["vehicle.mount[1]"])
    return (at["vehicle.mass"], at["vehicle.inertia"], mount), links


@lru_cache(maxsize=16)
def parametric_dynamics(n: int, payload_mass: float) -> ParametricDynamics:
    """The dynamics of ``n``-link robots with ``payload_mass`` [kg] and ``g`` symbolic, built once
    per process (cached)."""
    names = geometry_names(n)
    nq = n + N_VEHICLE
    g = ca.SX.sym("g", len(names))
    at = {name: g[k] for k, name in enumerate(names)}
    q, qd = ca.SX.sym("q", nq), ca.SX.sym("qd", nq)
    vehicle, links = symbolic_bodies(at, n)
    _, H, G, Vg, Hqd, C, tip, phi = lagrangian_terms(q, qd, vehicle, links, float(payload_mass), at["world.gravity"])
    K = ca.reshape(ca.vertcat(*[at[f"suspension.K[{i},{j}]"] for i, j in _MATRIX]), 3, 3)
    D = ca.reshape(ca.vertcat(*[at[f"suspension.D[{i},{j}]"] for i, j in _MATRIX]), 3, 3)
    mass = at["vehicle.mass"] + sum(link[1] for link in links)
    _, J, T, V = suspension_terms(q, qd, Hqd, Vg, tip, phi, K, D, (mass + float(payload_mass)) * at["world.gravity"])
    fn = ca.Function
    return ParametricDynamics(
        n=n, payload_mass=float(payload_mass), names=names,
        H_fn=fn("H_g", [q, g], [H]), C_fn=fn("C_g", [q, qd, g], [C]), G_fn=fn("G_g", [q, g], [G]),
        tip_fn=fn("tip_g", [q, g], [tip]), J_fn=fn("J_g", [q, g], [J]),
        HCG_fn=fn("HCG_g", [q, qd, g], [H, velocity_term(q, qd, Hqd), G]),
        energy_fn=fn("energy_g", [q, qd, g], [T, V]),
        constants_fn=fn("constants_g", [g], [mass, at["world.gravity"], K, D]))
