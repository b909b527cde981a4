"""The dynamics and the arm linearisation with the robot's physical parameters as CasADi symbols.

Robots that share a structure (the number of links) share one derivation: the vehicle's
mass, inertia and mount, each link's length, mass, inertia and centre of mass, the payload,
gravity and the nominal joint angles are entries of one parameter vector ``p`` (named by the
robot file's key paths, :data:`ParametricModel.names`), and the terms of Eqs. 2-7 come from
the same construction as :func:`linmodel.derive` (:func:`linmodel.dynamics.lagrangian_terms`).
:attr:`ParametricModel.arm_fn` is the arm linearisation of :func:`linmodel.linearise` (Eqs.
8-14, vehicle motion prescribed) about the vehicle at rest and the arm at ``nominal.joints``
as one ``casadi.Function`` of ``p``; :meth:`ParametricModel.arm_batch` evaluates it for a batch
of robots in one ``Function.map`` call.

The suspension (stiffness, damping) does not enter the arm rows with the vehicle motion
prescribed, so it is not a parameter here.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Sequence

import casadi as ca
import numpy as np

from .description import Robot
from .dynamics import N_VEHICLE, lagrangian_terms, velocity_term
from .linearise import arm_jacobian_terms
from .parametric_dynamics import symbolic_bodies

__all__ = ["ParametricModel", "parametric_model", "ARM_TERMS"]

#: The outputs of :attr:`ParametricModel.arm_fn`, as :class:`linmodel.Linearisation` names them.
ARM_TERMS = ("arm_A", "arm_B", "arm_C", "arm_D", "gravity_joints", "gravity_vehicle",
             "velocity_coupling", "F_v", "tau_e")


def _names(n: int) -> tuple[str, ...]:
    names = ["vehicle.mass", "vehicle.inertia", "vehicle.mount[0]", "vehicle.mount[1]"]
    for i in range(n):
        names += [f"links[{i}].{k}" for k in ("length", "mass", "inertia", "com")]
    names += ["payload.mass", "world.gravity"] + [f"nominal.joints[{i}]" for i in range(n)]
    return tuple(names)


@dataclass(frozen=True, eq=False)
class ParametricModel:
    """The derivation of every ``n``-link robot at once (module docstring).

    Attributes
    ----------
    n : number of links.
    names : the parameter vector's entries, by robot-file key path.
    HCG_fn : ``HCG(q, qd, p) -> (H, C qd, G)`` (casadi.Function).
    arm_fn : ``arm(p) -> ARM_TERMS`` (casadi.Function): the prescribed-vehicle linearisation at
        the rest pose ``q_e = [0, 0, 0, nominal.joints]``, ``qd_e = 0``.
    """

    n: int
    names: tuple[str, ...]
    HCG_fn: ca.Function
    arm_fn: ca.Function

    def parameters(self, robot: Robot) -> np.ndarray:
        """The parameter vector of ``robot`` (same structure: ``robot.n == self.n``)."""
        if robot.n != self.n:
            raise ValueError(f"robot has {robot.n} links, the model {self.n}")
        v = robot.vehicle
        p = [v.mass, v.inertia, v.mount[0], v.mount[1]]
        for link in robot.links:
            p += [link.length, link.mass, link.inertia, link.com]
        p += [robot.payload.mass, robot.world.gravity] + list(robot.nominal_joints)
        return np.asarray(p, dtype=float)

    def arm_batch(self, P: np.ndarray) -> dict[str, np.ndarray]:
        """:attr:`arm_fn` for the rows of ``P`` (N x len(names)) in one ``Function.map`` call.

        Returns each of :data:`ARM_TERMS` stacked over the batch, shape (N, rows, cols).
        """
        P = np.atleast_2d(np.asarray(P, dtype=float))
        outs = _mapped(self, P.shape[0])(P.T)
        result = {}
        for name, sparsity, out in zip(ARM_TERMS, self._shapes, outs):
            r, c = sparsity
            result[name] = np.asarray(out.full()).reshape(r, P.shape[0], c).transpose(1, 0, 2)
        return result

    @property
    def _shapes(self) -> list[tuple[int, int]]:
        return [(self.arm_fn.size1_out(k), self.arm_fn.size2_out(k)) for k in range(self.arm_fn.n_out())]


@lru_cache(maxsize=32)
def _mapped(model: ParametricModel, count: int) -> ca.Function:
    # One mapped Function per batch size and process (the sweep's batches share a size).
    return model.arm_fn.map(count)


def _arm_function(n: int, names: Sequence[str]) -> tuple[ca.Function, ca.Function]:
    nq = n + N_VEHICLE
    p = ca.SX.sym("p", len(names))
    at = {name: p[k] for k, name in enumerate(names)}
    q, qd = ca.SX.sym("q", nq), ca.SX.sym("qd", nq)
    vehicle, links = symbolic_bodies(at, n)
    bodies, H, G, _, Hqd, _, tip, _ = lagrangian_terms(q, qd, vehicle, links, at["payload.mass"], at["world.gravity"])
    Cqd = velocity_term(q, qd, bodies)                                   # as Dynamics.HCG_fn
    hcg = ca.Function("HCG_p", [q, qd, p], [H, Cqd, G], ["q", "qd", "p"], ["H", "Cqd", "G"])
    tip_fn = ca.Function("tip_p", [q, p], [tip])
    x_arm, u_arm, terms = arm_jacobian_terms(lambda qq, qqd: hcg(qq, qqd, p), lambda qq: tip_fn(qq, p), n)
    jac = ca.Function("arm_lin_p", [x_arm, u_arm, p], terms)
    joints = ca.vertcat(*[at[f"nominal.joints[{i}]"] for i in range(n)])
    q_e = ca.vertcat(ca.DM.zeros(N_VEHICLE), joints)
    H_e, Cqd_e, G_e = hcg(q_e, ca.DM.zeros(nq), p)
    tau_e = Cqd_e[N_VEHICLE:] + G_e[N_VEHICLE:]
    x0 = ca.vertcat(joints, ca.DM.zeros(n))
    u0 = ca.vertcat(tau_e, ca.DM.zeros(3 * N_VEHICLE))
    outs = list(jac(x0, u0, p)) + [H_e[N_VEHICLE:, :N_VEHICLE], tau_e]
    return hcg, ca.Function("arm_p", [p], outs, ["p"], list(ARM_TERMS))


@lru_cache(maxsize=8)
def parametric_model(n: int) -> ParametricModel:
    """The parametric derivation of ``n``-link robots, built once per process (cached)."""
    names = _names(n)
    hcg, arm = _arm_function(n, names)
    return ParametricModel(n=n, names=names, HCG_fn=hcg, arm_fn=arm)
