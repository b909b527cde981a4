"""The simulated plant: the nonlinear Eq. 2 of :func:`linmodel.derive`, on a prescribed or a free vehicle.

- ``"prescribed"`` (Table 2): the vehicle coordinates ``d(t) = [x_v, y_v, theta_v](t)`` follow the
  motion and the arm rows of Eq. 2 are integrated,
  ``H_M thdd = tau - F_v(q) dd - (C(q, qd) qd)_arm - s(t) G_arm(q) + (J^T F)_arm``;
- ``"free"``: the whole of Eq. 2 with the suspension ``S``.

``s(t) = cos(roll(t))`` scales the in-plane gravity (:mod:`design.simulation.motion`). Along with
the state derivative the plant returns the power entering ``E = T + s V_g`` (+ the suspension's
spring energy on a free vehicle), so that an energy balance checks the integration: the work of the
joint torques, the tip force, the vehicle drive (prescribed), the suspension damping (free) and the
time-varying gravity. The torque is held over a control period and integrated by classical RK4
sub-steps (:func:`linmodel.discrete.rk4_step`), the power by the same stages.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

import linmodel
from linmodel import N_VEHICLE, Layout
from linmodel.discrete import rk4_step, rk4_weighted
from linmodel.frames import rotation
from linmodel.parametric_dynamics import ParametricDynamics

#: The vehicle's coordinates (and their rates, accelerations, generalised forces): planar
#: position of the CG [m] and rotation [rad].
VEHICLE = Layout([("xy", 2), ("theta", 1)])


def plant_parameters(p: dict) -> ca.SX:
    """The plant's run-time parameters ``pm`` from the split parameter vector ``p``: the base
    motion's (:data:`design.simulation.motion.MOTION`), the payload mass [kg], then the robot's
    physical numbers where they are parameters too (``p["geometry"]``,
    :func:`linmodel.parametric_dynamics.geometry_names`)."""
    return ca.vertcat(p["motion"], p["payload"], *([p["geometry"]] if "geometry" in p else []))


@dataclass
class VehicleSignals:
    """The true vehicle motion that the vehicle-motion sensors see, at one instant (SX).

    ``accel`` [m/s^2] (2,), ``rate`` [rad/s], ``pitch`` and ``roll`` [rad], ``ang_accel``
    [rad/s^2], ``velocity`` [m/s] (2,), world axes.
    """

    accel: ca.SX
    rate: ca.SX
    pitch: ca.SX
    roll: ca.SX
    ang_accel: ca.SX
    velocity: ca.SX


class Plant:
    """Eq. 2 of one robot as CasADi expressions; ``free`` selects the vehicle mode.

    The state ``x`` is laid out as :attr:`state` (``q``, ``qd``), the coordinates as
    :attr:`coords` (``vehicle``, ``arm``). ``motion_fn`` is the prescribed motion's Function
    (:func:`design.simulation.motion.motion_function`); ``pm`` the plant's parameters
    (:func:`plant_parameters`: the motion's, then the payload mass).

    ``payload_affine = (dyn0, dyn1)``, the robot's dynamics with a 0 kg and a 1 kg payload, makes
    the payload mass ``m`` a run-time parameter: the payload is a point mass at the tip, so ``H``,
    ``C qd``, ``G`` and the energies are exactly ``X0 + m (X1 - X0)`` (one compiled loop for every
    payload of a certificate's grid). Otherwise ``dyn`` (the robot's own payload) is used and the
    payload parameter is ignored. Where those two are :class:`linmodel.parametric_dynamics.
    ParametricDynamics`, the robot's physical numbers (masses, lengths, mount, gravity, suspension)
    are the run-time ``pm["geometry"]`` as well: one build for every robot with ``n`` links.
    """

    def __init__(self, robot: linmodel.Robot, dyn: linmodel.Dynamics, free: bool, motion_fn: ca.Function,
                 payload_affine: tuple[linmodel.Dynamics, linmodel.Dynamics] | None = None):
        self.free, self.motion_fn, self.affine = free, motion_fn, payload_affine
        n, nq = robot.n, robot.n + N_VEHICLE
        self.n, self.nq = n, nq
        self.state = Layout([("q", nq), ("qd", nq)])
        self.coords = Layout([("vehicle", N_VEHICLE), ("arm", n)])
        self.geometric = payload_affine is not None and isinstance(payload_affine[0], ParametricDynamics)
        geometry = [("geometry", len(payload_affine[0].names))] if self.geometric else []
        self.parameters = Layout([("motion", motion_fn.numel_in(1)), ("payload", 1), *geometry])
        # the tip's kinematics do not depend on the payload: the 0 kg model where numbers are parameters
        self.dyn = payload_affine[0] if self.geometric else dyn
        self.g = robot.world.gravity
        self.M_without_payload = robot.total_mass - robot.payload.mass
        self.Mg = robot.total_mass * robot.world.gravity
        self.K, self.Dm = (ca.DM(m) for m in robot.vehicle.planar_matrices())

    def _motion(self, t, pm) -> list:
        return self.motion_fn(t, self.parameters.split(pm)["motion"])

    def _bound(self, d, pm):
        """``d`` at the run-time geometry in ``pm`` (a numeric model: itself)."""
        return d.bind(self.parameters.split(pm)["geometry"]) if self.geometric else d

    def _suspension(self, pm) -> tuple:
        """``(K, D)`` the planar suspension stiffness and damping (Eq. 1)."""
        if not self.geometric:
            return self.K, self.Dm
        b = self._bound(self.affine[0], pm)
        return b.K, b.D

    def _weight(self, pm):
        """``M g`` [N], the whole robot's weight."""
        if self.affine is None:
            return self.Mg
        m = self.parameters.split(pm)["payload"]
        if not self.geometric:
            return (self.M_without_payload + m) * self.g
        b = self._bound(self.affine[0], pm)
        return (b.mass_without_payload + m) * b.gravity

    def _hcg(self, q, qd, pm) -> tuple:
        """``(H, C qd, G)`` of Eq. 2 at the plant's payload."""
        return self._at_payload("HCG_fn", q, qd, pm)

    def _energies(self, q, qd, pm) -> tuple:
        """``(T, V)`` [J] at the plant's payload."""
        return self._at_payload("energy_fn", q, qd, pm)

    def _at_payload(self, name: str, q, qd, pm) -> tuple:
        """The outputs of ``dyn.<name>(q, qd)``: the robot's own, or ``X0 + m (X1 - X0)`` of the
        0 kg and 1 kg models at the run-time payload ``m`` (affine in the tip's point mass)."""
        if self.affine is None:
            return getattr(self.dyn, name)(q, qd)
        m = self.parameters.split(pm)["payload"]
        a, b = (getattr(self._bound(d, pm), name)(q, qd) for d in self.affine)
        return tuple(x0 + m * (x1 - x0) for x0, x1 in zip(a, b))

    def split(self, x) -> tuple:
        """``(q_vehicle, theta, qd_vehicle, theta_dot)`` of a plant state ``x``."""
        s = self.state.split(x)
        q, qd = self.coords.split(s["q"]), self.coords.split(s["qd"])
        return q["vehicle"], q["arm"], qd["vehicle"], qd["arm"]

    def joints(self, x) -> ca.SX:
        """The joint angles ``theta`` [rad] of a plant state."""
        return self.split(x)[1]

    def coordinates(self, t, x, pm) -> tuple[ca.SX, ca.SX]:
        """``(q, qd)``; on a prescribed vehicle its coordinates are the motion's at ``t``."""
        return self._coordinates(x, self._motion(t, pm))

    def _coordinates(self, x, motion: list) -> tuple[ca.SX, ca.SX]:
        """:meth:`coordinates` with the motion's outputs at ``t`` already evaluated."""
        qv, th, qdv, thd = self.split(x)
        if not self.free:
            qv, qdv = motion[0], motion[1]
        return ca.vertcat(qv, th), ca.vertcat(qdv, thd)

    def pin(self, t, x, pm) -> ca.SX:
        """``x`` with a prescribed vehicle's part set to the motion at ``t`` (free: ``x``)."""
        if self.free:
            return x
        q, qd = self.coordinates(t, x, pm)
        return self.state.join(q=q, qd=qd)

    def _gravity_potential(self, q, V, Mg, K):
        """``V_g`` [J]: the potential ``V`` without the suspension spring ``K``, plus ``M g y_v`` (zero at rest)."""
        qv = self.coords.split(q)["vehicle"]
        spring = 0.5 * ca.dot(qv, K @ qv)
        return V - spring + Mg * VEHICLE.split(qv)["xy"][1], spring

    def rhs(self, t, x, tau, F3, pm) -> tuple[ca.SX, ca.SX, ca.SX]:
        """``(xdot, power, qdd)``: Eq. 2 under the joint torque ``tau`` [N m] and the tip force
        ``F3`` (world, on the robot) [N, N m]; ``power`` [W] enters ``E`` (module docstring)."""
        (K, Dm), Mg = self._suspension(pm), self._weight(pm)
        arm = self.coords.slices["arm"]
        motion = self._motion(t, pm)
        q, qd = self._coordinates(x, motion)
        _, qdv, qddv, r, rd = motion
        s, sdot = ca.cos(r), -ca.sin(r) * rd
        H, Cqd, G = self._hcg(q, qd, pm)
        JF = self._bound(self.dyn, pm).J_fn(q).T @ F3
        Vg, _ = self._gravity_potential(q, self._energies(q, qd, pm)[1], Mg, K)
        if not self.free:
            rhs = tau - H[arm, :N_VEHICLE] @ qddv - Cqd[arm] - s * G[arm] + JF[arm]
            qdd = ca.vertcat(qddv, ca.solve(H[arm, arm], rhs))
            Qv = self.coords.split(H @ qdd + Cqd + s * G)["vehicle"]
            power = ca.dot(qd[arm], tau + JF[arm]) + ca.dot(qdv, Qv) + sdot * Vg
        else:
            qv, qdv = self.coords.split(q)["vehicle"], self.coords.split(qd)["vehicle"]
            S = -K @ qv - Dm @ qdv + s * ca.vertcat(0.0, Mg, 0.0)
            Q = ca.vertcat(S, tau) + JF - Cqd - s * G
            qdd = ca.solve(H, Q)
            y_v = VEHICLE.split(qv)["xy"][1]
            power = (ca.dot(qd[arm], tau) + ca.dot(qd, JF) - ca.dot(qdv, Dm @ qdv)
                     + sdot * (Vg - Mg * y_v))
        return ca.vertcat(qd, qdd), power, qdd

    def energy(self, t, x, pm) -> ca.SX:
        """``E = T + s V_g`` [J] (+ the suspension spring, with gravity's share of ``M g y_v``
        taken back out, on a free vehicle)."""
        parts = self.state.split(x)
        q, qd = parts["q"], parts["qd"]
        s = ca.cos(self._motion(t, pm)[3])
        T_kin, V = self._energies(q, qd, pm)
        Mg = self._weight(pm)
        Vg, spring = self._gravity_potential(q, V, Mg, self._suspension(pm)[0])
        if not self.free:
            return T_kin + s * Vg
        y_v = VEHICLE.split(self.coords.split(q)["vehicle"])["xy"][1]
        return T_kin + s * Vg + spring - s * Mg * y_v

    def vehicle_signals(self, t, x, tau_prev, F3, pm) -> VehicleSignals:
        """The true vehicle motion at ``t``: the prescribed motion, or a free vehicle's under the
        torque ``tau_prev`` [N m] (the one held over the last period, or zero)."""
        if not self.free:
            qv, qdv, qddv, r, _ = self._motion(t, pm)
        else:
            qv, _, qdv, _ = self.split(x)
            r = self._motion(t, pm)[3]
            qddv = self.coords.split(self.rhs(t, x, tau_prev, F3, pm)[2])["vehicle"]
        a, v, qs = VEHICLE.split(qddv), VEHICLE.split(qdv), VEHICLE.split(qv)
        return VehicleSignals(accel=a["xy"], rate=v["theta"], pitch=qs["theta"], roll=r, ang_accel=a["theta"],
                              velocity=v["xy"])

    def hold(self, t, x, tau, F3, pm, h: float, substeps: int) -> tuple[ca.SX, ca.SX]:
        """The state after ``substeps`` RK4 steps of ``h`` [s] under the held ``tau``, and the
        power [W] at every stage (four a sub-step, in order) for :func:`work_integrals`."""
        xs, powers = x, []
        for i in range(substeps):
            xs, outs = rk4_step(lambda ti, xi: self.rhs(ti, xi, tau, F3, pm), t + i * h, xs, h)
            powers += [out[1] for out in outs]
        return xs, ca.vertcat(*powers)

    def hold_jacobian(self, t, x, tau, F3, pm, h: float, substeps: int) -> ca.SX:
        """``d x_next / d (x, tau)`` (nx, nx + n) of :meth:`hold` then :meth:`pin` at ``t + h substeps``.

        The same RK4 sub-steps applied to Eq. 2 together with its variational equation
        ``S' = f_x S + [0, f_tau]``, ``S(t) = [I, 0]``, ``f_x``, ``f_tau`` the CasADi Jacobians of
        :meth:`rhs`: a Runge-Kutta step of the variational equation is the exact derivative of the
        step, and costs about half of differentiating the unrolled sub-steps.
        """
        nx, n = self.state.size, self.n
        ti, xi, ui = ca.SX.sym("t"), ca.SX.sym("x", nx), ca.SX.sym("tau", n)
        Fi, pmi = ca.SX.sym("F", F3.numel()), ca.SX.sym("pm", pm.numel())
        f = self.rhs(ti, xi, ui, Fi, pmi)[0]
        f_jac = ca.Function("rhs_jacobian", [ti, xi, ui, Fi, pmi], [f, ca.jacobian(f, ca.vertcat(xi, ui))])

        def variational(tk, Z):
            xk, S = Z[:nx], ca.reshape(Z[nx:], nx, nx + n)
            fk, J = f_jac(tk, xk, tau, F3, pm)
            return ca.vertcat(fk, ca.vec(J[:, :nx] @ S + ca.horzcat(ca.SX.zeros(nx, nx), J[:, nx:])))

        Z = ca.vertcat(x, ca.vec(ca.horzcat(ca.SX.eye(nx), ca.SX.zeros(nx, n))))
        for i in range(substeps):
            Z, _ = rk4_step(variational, t + i * h, Z, h)
        pinned = ca.jacobian(self.pin(ti, xi, pmi), xi)   # the prescribed vehicle's rows: zero
        pin_jac = ca.Function("pin_jacobian", [ti, xi, pmi], [pinned])(t + h * substeps, Z[:nx], pm)
        return pin_jac @ ca.reshape(Z[nx:], nx, nx + n)

    def outputs(self, t, x, pm, tau, sat, dE, W) -> ca.SX:
        """One column of the run's outputs (:meth:`output_layout`)."""
        q, qd = self.coordinates(t, x, pm)
        qs = VEHICLE.split(self.coords.split(q)["vehicle"])
        tip = self._bound(self.dyn, pm).tip_fn(q)
        rel_v = rotation(qs["theta"]).T @ (tip - qs["xy"])
        return self.output_layout().join(t=t, q=q, qd=qd, tau=tau, tip=tip, tip_rel=rel_v, tip_world=tip,
                                         saturated=sat, dE=dE, W=W)

    def output_layout(self) -> Layout:
        """Outputs per control step: ``t``; ``q``, ``qd``; ``tau`` applied [N m]; the tip in the
        world [m], relative to the CG in the vehicle frame [m], in the world again [m]; any joint at
        its limit (0/1); ``dE = E - E0`` and the work ``W`` [J]."""
        nq, n = self.nq, self.n
        return Layout([("t", 1), ("q", nq), ("qd", nq), ("tau", n), ("tip", 2), ("tip_rel", 2),
                       ("tip_world", 2), ("saturated", 1), ("dE", 1), ("W", 1)])


def work_integrals(powers, h: float, W, absP) -> tuple[ca.SX, ca.SX]:
    """The work ``W`` [J] and the integral of ``|power|`` [J] carried on over RK4 sub-steps of
    ``h`` [s] by the stage powers of :meth:`Plant.hold` (the same weights as the state)."""
    for i in range(powers.numel() // 4):
        p1, p2, p3, p4 = (powers[4 * i + j] for j in range(4))
        W = W + rk4_weighted((p1, p2, p3, p4), h)
        absP = absP + rk4_weighted((ca.fabs(p1), ca.fabs(p2), ca.fabs(p3), ca.fabs(p4)), h)
    return W, absP
