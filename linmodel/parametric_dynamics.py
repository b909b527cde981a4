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
from .dynamics import N_VEHICLE, lagrangian_terms, rest_state, robot_value, suspension_terms, velocity_term

__all__ = ["geometry_names", "geometry_vector", "ParametricDynamics", "BoundDynamics", "parametric_dynamics",
           "symbolic_bodies", "SymbolicDynamics", "VariantDynamics", "symbolic_dynamics", "BoundFunction",
           "shared_parts", "parameter_inputs"]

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


def _suspension_matrices(at: dict) -> tuple[ca.SX, ca.SX]:
    """The planar 3x3 stiffness and damping of Eq. 1 from the symbols ``suspension.K[i,j]``,
    ``suspension.D[i,j]`` of ``at`` (column-major)."""
    return tuple(ca.reshape(ca.vertcat(*[at[f"suspension.{m}[{i},{j}]"] for i, j in _MATRIX]), 3, 3)
                 for m in ("K", "D"))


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
    bodies, H, G, Vg, Hqd, C, tip, phi = lagrangian_terms(q, qd, vehicle, links, float(payload_mass),
                                                          at["world.gravity"])
    K, D = _suspension_matrices(at)
    mass = at["vehicle.mass"] + sum(link[1] for link in links)
    _, J, T, V = suspension_terms(q, qd, Hqd, Vg, tip, phi, K, D, (mass + float(payload_mass)) * at["world.gravity"])
    fn = ca.Function
    return ParametricDynamics(
        n=n, payload_mass=float(payload_mass), names=names,
        H_fn=fn("H_g", [q, g], [H]), C_fn=fn("C_g", [q, qd, g], [C]), G_fn=fn("G_g", [q, g], [G]),
        tip_fn=fn("tip_g", [q, g], [tip]), J_fn=fn("J_g", [q, g], [J]),
        HCG_fn=fn("HCG_g", [q, qd, g], [H, velocity_term(q, qd, bodies), G]),
        energy_fn=fn("energy_g", [q, qd, g], [T, V]),
        constants_fn=fn("constants_g", [g], [mass, at["world.gravity"], K, D]))


class BoundFunction:
    """A Function whose last input is the parameter vector, called with the others only (symbolic:
    the result is an expression in the parameters)."""

    def __init__(self, fn: ca.Function, parameters):
        self.fn, self.parameters = fn, parameters

    def __call__(self, *args):
        return self.fn(*args, self.parameters)


class SymbolicDynamics:
    """Eq. 2 of every ``n``-link robot with its numbers as one symbol vector ``parameters``: the
    geometry of :func:`geometry_names`, the payload's mass, and the robot-file key paths ``extra``
    (numbers that analyses built on the model use: ``"vehicle.cg_height"``, ...).

    It has :class:`linmodel.Dynamics`' symbolic interface: ``q``, ``qd``, ``bodies``, ``H_fn``,
    ``C_fn``, ``G_fn``, ``S_fn``, ``tip_fn``, ``J_fn``, ``HCG_fn``, ``fd_fn`` called with the same
    arguments (their results are expressions in ``parameters``), ``value(key)`` (the symbol of a
    key) and ``function(...)`` (a Function of expressions built on it, the parameters bound). A
    Function built on it and evaluated numerically takes ``values(robot)`` as its last input;
    :meth:`at` is the numeric view of one robot. One build serves every robot of the structure.
    """

    robot = None

    def __init__(self, n: int, extra: tuple[str, ...] = ()):
        self.n, self.nq = n, n + N_VEHICLE
        self.names = geometry_names(n) + ("payload.mass",) + tuple(extra)
        self._geometry = len(geometry_names(n))
        p = self.parameters = ca.SX.sym("p", len(self.names))
        self._at = at = {name: p[k] for k, name in enumerate(self.names)}
        q, qd = self.q, self.qd = ca.SX.sym("q", self.nq), ca.SX.sym("qd", self.nq)
        vehicle, links = symbolic_bodies(at, n)
        g = at["world.gravity"]
        # The payload's mass is a symbol: its body is always there (a 0 kg value leaves it inert).
        bodies, H, G, Vg, Hqd, C, tip, phi = lagrangian_terms(q, qd, vehicle, links, at["payload.mass"], g)
        self.bodies = tuple(bodies)
        K, D = _suspension_matrices(at)
        self.total_mass = at["vehicle.mass"] + sum(link[1] for link in links) + at["payload.mass"]
        S, J, _, _ = suspension_terms(q, qd, Hqd, Vg, tip, phi, K, D, self.total_mass * g)
        Q, F = ca.SX.sym("Q", self.nq), ca.SX.sym("F", 3)
        Cqd = velocity_term(q, qd, bodies)
        qdd = ca.solve(H, Q + S + J.T @ F - Cqd - G)
        f = self.function
        self.H_fn, self.C_fn, self.G_fn = f("H_p", [q], [H]), f("C_p", [q, qd], [C]), f("G_p", [q], [G])
        self.S_fn, self.tip_fn, self.J_fn = f("S_p", [q, qd], [S]), f("tip_p", [q], [tip]), f("J_p", [q], [J])
        self.HCG_fn = f("HCG_p", [q, qd], [H, Cqd, G])
        self.fd_fn = f("forward_dynamics_p", [q, qd, Q, F], [qdd])

    def value(self, key: str) -> ca.SX:
        """The symbol of a robot-file key path among ``names``."""
        try:
            return self._at[key]
        except KeyError:
            raise KeyError(f"{key}: not a parameter of this symbolic model (it has {', '.join(self.names)})") \
                from None

    def function(self, name: str, inputs: list, outputs: list, names_in: list[str] | None = None,
                 names_out: list[str] | None = None) -> BoundFunction:
        """A Function of expressions built on this model, ``parameters`` its last input, called with
        the others only (it adds the symbols)."""
        inputs = list(inputs) + [self.parameters]
        fn = (ca.Function(name, inputs, outputs) if names_in is None
              else ca.Function(name, inputs, outputs, list(names_in) + ["p"], names_out))
        return BoundFunction(fn, self.parameters)

    def values(self, robot: Robot) -> np.ndarray:
        """The numbers of ``robot`` in the order of ``names`` (SI units)."""
        if robot.n != self.n:
            raise ValueError(f"the symbolic model has {self.n} links; the robot has {robot.n}")
        extra = [robot_value(robot, key) for key in self.names[self._geometry:]]
        return np.concatenate([geometry_vector(robot), extra])

    def at(self, robot: Robot) -> "VariantDynamics":
        """The numeric view of ``robot`` (no derivation of its own)."""
        return VariantDynamics(self, robot)


class VariantDynamics:
    """One robot through a :class:`SymbolicDynamics`: the numeric interface of :class:`linmodel.
    Dynamics` (``H``, ``G``, ``tip``, ``rest_state``, ``K_suspension``, ``D_suspension``, ``H_fn``,
    ``G_fn``, ``tip_fn``, ``S_fn``, ``J_fn``, ``fd_fn`` evaluated at the robot's numbers), and
    ``symbolic`` and ``values`` for the Functions built on the shared model."""

    def __init__(self, symbolic: SymbolicDynamics, robot: Robot):
        self.symbolic, self.robot = symbolic, robot
        self.n, self.nq = symbolic.n, symbolic.nq
        self.values = symbolic.values(robot)
        self.K_suspension, self.D_suspension = robot.vehicle.planar_matrices()
        for name in ("H_fn", "C_fn", "G_fn", "S_fn", "tip_fn", "J_fn", "HCG_fn", "fd_fn"):
            setattr(self, name, BoundFunction(getattr(symbolic, name).fn, self.values))

    def H(self, q) -> np.ndarray:
        return self.H_fn(q).full()

    def G(self, q) -> np.ndarray:
        return self.G_fn(q).full().ravel()

    def tip(self, q) -> np.ndarray:
        return self.tip_fn(q).full().ravel()

    def value(self, key: str) -> float:
        return robot_value(self.robot, key)

    def rest_state(self, joints=None) -> np.ndarray:
        """q with the vehicle at rest and the arm at ``joints`` (default: nominal)."""
        return rest_state(self.robot, joints)


@lru_cache(maxsize=16)
def symbolic_dynamics(n: int, extra: tuple[str, ...] = ()) -> SymbolicDynamics:
    """The :class:`SymbolicDynamics` of ``n`` links with the key paths ``extra``, built once per
    process (cached)."""
    return SymbolicDynamics(n, tuple(extra))


def shared_parts(dyn) -> tuple:
    """``(model, values)`` for Functions built once per model: a :class:`linmodel.Dynamics` gives
    ``(dyn, ())``; a :class:`VariantDynamics` its symbolic model and ``(the robot's values,)`` (the
    last arguments of a call of a Function built with :func:`parameter_inputs`)."""
    model = getattr(dyn, "symbolic", None)
    return (dyn, ()) if model is None else (model, (dyn.values,))


def parameter_inputs(model) -> list:
    """The last inputs of a Function built on ``model``: ``[model.parameters]`` for a symbolic model,
    none for a :class:`linmodel.Dynamics` (its numbers are built in)."""
    return [model.parameters] if model.parameters.numel() else []
