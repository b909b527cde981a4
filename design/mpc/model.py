r"""The MPC's prediction model: the arm about an operating point, sampled exactly at the control period.

**Prescribed vehicle** (Table 2, :func:`arm_model`). The simulator's own plant step
(:attr:`design.simulation.Simulator.plant_step`: RK4 sub-steps of Eq. 2 under the torque held over
the period ``T``) is differentiated with CasADi at the operating point ``(theta_op, 0)`` and the
torque that holds it, ``tau_op = G_arm(q_op)``: its arm rows and columns are the sampled model
``(theta, theta_dot)_{k+1} = A_p (theta, theta_dot)_k + B_p tau_k`` (exact for the simulated plant to
first order). The controller adds the gravity compensation at the measured pose,
``tau = s_hat G_arm(qhat) + u`` (Eq. 16's term, :func:`design.simulation.controller.gravity_torque`),
so the model's input is ``u`` and its joint-angle columns gain ``B_p dG_arm/dtheta``. The vehicle's
motion enters the arm rows of Eq. 2 as the torque ``-F_v(q) dd`` (``F_v = H[arm, vehicle]``, Eq. 3):
``E = -B_p F_v(q_op)`` on the vehicle's accelerations ``dd = [x_v'', y_v'', theta_v'']`` held over
the period; the velocity terms of the arm rows, ``-(C(q, qd) qd)_arm`` with the vehicle's velocity
(DDC's ``f_v d``; at 100 Hz in Table 2 the vehicle's rate reaches 22 rad/s), enter as a torque:
``d = [dd, f_v d]`` (3 + n), ``E = -B_p [F_v(q_op), I]``. An integral of the joint error is appended (offset-free tracking under the model's
errors)::

    x = [e, theta_dot, z],  e = theta - theta_ref [rad],  z_{k+1} = z_k + T e_k [rad s].

The tip error in the vehicle frame (the Table 2 error) is ``C_tip e``, ``C_tip = d tip / d theta``
at ``theta_op`` (the tip relative to the vehicle CG, vehicle axes: :attr:`linmodel.Dynamics.tip_fn`
with the vehicle at rest). The soft rows are the joint rates (their limits).

**Scaling.** The QP works in scaled units: angles in mrad, rates in rad/s, integrals in mrad s,
torques in units of their limits (:func:`torque_scale`: of the largest gravity torque a joint can
carry where the robot file gives no limit), so that every entry of the model is of order one
(OSQP's convergence depends on it). :class:`ScaledModel` holds the scales and converts.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

import linmodel
from linmodel import N_VEHICLE

from ..simulation.controller import gravity_torque
from ..simulation.parameters import UNLIMITED_TORQUE
from .problem import LinearModel

__all__ = ["ScaledModel", "arm_model", "operating_point", "torque_scale"]


@dataclass
class ScaledModel:
    """A :class:`~design.mpc.problem.LinearModel` in scaled units and what it was built from.

    ``model`` in scaled units: ``x = x_phys / sx``, ``u = u_phys / su``, soft rows ``/ sg``;
    ``C_tip`` (2, nx) the tip error [m] of a *physical* state; ``theta_op`` [rad], ``tau_op``
    [N m]; ``T`` [s]."""

    model: LinearModel
    sx: np.ndarray
    su: np.ndarray
    sg: np.ndarray
    C_tip: np.ndarray
    theta_op: np.ndarray
    tau_op: np.ndarray
    T: float

    def physical(self) -> LinearModel:
        """The same model in SI units (for margins and reports)."""
        m, Sx, Su = self.model, np.diag(self.sx), np.diag(self.su)
        Sxi = np.diag(1 / self.sx)
        return LinearModel(A=Sx @ m.A @ Sxi, B=Sx @ m.B @ np.diag(1 / self.su), E=Sx @ m.E, f=Sx @ m.f,
                           Gx=np.diag(self.sg) @ m.Gx @ Sxi, Gu=np.diag(self.sg) @ m.Gu @ np.diag(1 / self.su),
                           names=m.names)


def scale(A, B, E, f, Gx, Gu, sx, su, sg, names=()) -> LinearModel:
    """``x = x_phys / sx``, ``u = u_phys / su``, rows ``/ sg`` (``d`` unscaled)."""
    Sxi, Sgi = np.diag(1 / sx), np.diag(1 / sg)
    return LinearModel(A=Sxi @ A @ np.diag(sx), B=Sxi @ B @ np.diag(su), E=Sxi @ E, f=Sxi @ f,
                       Gx=Sgi @ Gx @ np.diag(sx), Gu=Sgi @ Gu @ np.diag(su), names=tuple(names))


def operating_point(sim, theta_op: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The plant state at rest at ``theta_op`` (vehicle at rest) and the torque that holds it
    ``G_arm(q_op)`` [N m]."""
    n, nq = sim.n, sim.nq
    q = np.concatenate([np.zeros(N_VEHICLE), theta_op])
    tau = np.asarray(sim.dyn.G_fn(q)).ravel()[N_VEHICLE:]
    return np.concatenate([q, np.zeros(nq)]), tau


_JACOBIANS: dict[int, tuple] = {}


def _jacobians(sim) -> tuple[ca.Function, ca.Function]:
    """``(x, tau, P) -> d x_next / d (x, tau)`` of the simulator's ``plant_step`` at ``t = 0``, zero
    tip force, and ``(theta, P) -> (dG_arm/dtheta, d tip/d theta)`` (the gravity compensation's at
    zero attitude; the tip with the vehicle at rest): built once per simulator (an operating-point
    refresh only evaluates them)."""
    hit = _JACOBIANS.get(id(sim))
    if hit is None or hit[0] is not sim:
        x, tau = ca.SX.sym("x", 2 * sim.nq), ca.SX.sym("tau", sim.n)
        P, th = ca.SX.sym("P", sim.parameters.size), ca.SX.sym("th", sim.n)
        xn = sim.plant_step(x, tau, 0.0, ca.DM.zeros(3), P)[0]
        plant = ca.Function("mpc_plant_jacobian", [x, tau, P], [ca.jacobian(xn, ca.vertcat(x, tau))])
        G = gravity_torque(sim.model, sim.parameters.split(P), th, 0.0, 0.0)
        tip = sim.dyn.tip_fn(ca.vertcat(0, 0, 0, th))
        arm = ca.Function("mpc_arm_jacobians", [th, P], [ca.jacobian(G, th), ca.jacobian(tip, th)])
        hit = _JACOBIANS[id(sim)] = (sim, plant, arm)
    return hit[1], hit[2]


def torque_scale(robot: linmodel.Robot, limit) -> np.ndarray:
    """The MPC's unit of torque per joint [N m]: its scaled inputs are torques in this unit and its
    torque weights are per unit squared. The torque limit ``limit`` (per joint) where it binds; where
    it does not (None, not finite, or :data:`~design.simulation.parameters.UNLIMITED_TORQUE` and
    above: a robot file without ``[actuators] torque_limit``) the largest gravity torque the joint
    can carry, ``g (sum_j m_j d_ij + m_payload d_i,tip)`` with the links outboard of joint ``i``
    and the payload held horizontal (``d`` their centres' and the tip's distances from the joint):
    of the order of the torques the arm works with, where a never-binding limit would make every
    torque weight vanish and the scaled input matrix 10^12 times too large."""
    links, g = robot.links, robot.world.gravity
    stretched = np.zeros(robot.n)
    for i in range(robot.n):
        reach = 0.0
        for link in links[i:]:
            stretched[i] += link.mass * (reach + link.com * link.length)
            reach += link.length
        stretched[i] += robot.payload.mass * reach
    stretched = np.maximum(g * stretched, 1.0)
    lim = np.full(robot.n, np.inf) if limit is None else np.asarray(limit, dtype=float).ravel()
    binds = np.isfinite(lim) & (lim < UNLIMITED_TORQUE)
    return np.where(binds, lim, stretched)


def arm_model(sim, P: np.ndarray, theta_op: np.ndarray, torque_limit: np.ndarray,
              rate_limit: np.ndarray | None, angle_scale: float = 1e-3) -> ScaledModel:
    """The prescribed-vehicle arm model of the module docstring for the simulator ``sim`` (sampled,
    ``vehicle="prescribed"``) under parameters ``P`` (its motion's amplitude zero: the rest), at the
    joint angles ``theta_op`` [rad]; ``torque_limit`` [N m] (its :func:`torque_scale`) and
    ``rate_limit`` [rad/s] scale the input and the soft rows (None: no rate rows); ``angle_scale``
    [rad] the angles."""
    n, nq, T = sim.n, sim.nq, sim.dt
    theta_op = np.asarray(theta_op, dtype=float)
    x_op, tau_op = operating_point(sim, theta_op)
    plant_jac, arm_jac = _jacobians(sim)
    P = np.asarray(P, dtype=float).ravel()
    J = np.asarray(plant_jac(x_op, tau_op, P))
    arm = np.r_[N_VEHICLE:nq, nq + N_VEHICLE:2 * nq]
    Ap, Bp = J[np.ix_(arm, arm)], J[arm, 2 * nq:]
    Kg, tip_j = (np.asarray(v) for v in arm_jac(theta_op, P))
    Ap = Ap.copy()
    Ap[:, :n] += Bp @ Kg
    q_op = x_op[:nq]
    Fv = np.asarray(sim.dyn.H_fn(q_op))[N_VEHICLE:, :N_VEHICLE]
    A = np.zeros((3 * n, 3 * n))
    A[:2 * n, :2 * n] = Ap
    A[2 * n:, :n] = T * np.eye(n)
    A[2 * n:, 2 * n:] = np.eye(n)
    B = np.vstack([Bp, np.zeros((n, n))])
    E = np.vstack([np.hstack([-Bp @ Fv, -Bp]), np.zeros((n, N_VEHICLE + n))])
    ns = 0 if rate_limit is None else n
    Gx = np.zeros((ns, 3 * n))
    Gx[:, n:2 * n] = np.eye(n)[:ns]
    sx = np.concatenate([np.full(n, angle_scale), np.ones(n), np.full(n, angle_scale)])
    su = torque_scale(sim.robot, torque_limit)
    sg = np.ones(0) if rate_limit is None else np.asarray(rate_limit, dtype=float) * np.ones(n)
    names = [f"e{i + 1}" for i in range(n)] + [f"theta{i + 1}_dot" for i in range(n)] + [f"z{i + 1}" for i in range(n)]
    model = scale(A, B, E, np.zeros(3 * n), Gx, np.zeros((ns, n)), sx, su, sg, names)
    C_tip = np.zeros((2, 3 * n))
    C_tip[:, :n] = tip_j[:2]
    return ScaledModel(model=model, sx=sx, su=su, sg=sg, C_tip=C_tip, theta_op=theta_op, tau_op=tau_op, T=T)
