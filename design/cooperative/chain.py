"""The closed chain of the cooperative insertion as one compiled CasADi step (Eq. 2 twice + a rigid segment).

Bodies (all planar, world x horizontal, y up: the package's conventions):

- robot A (the master) at the world origin, its own frame = the world frame;
- robot B (the slave) *mirrored*, facing A: its own frame has x pointing to world -x, its
  vehicle CG at world ``(base_distance, 0)``. A point ``(x, y)`` of B's frame is the world point
  ``(d - x, y)``; an angle ``phi`` of B's frame is ``pi - phi`` in the world; a world wrench
  ``(F_x, F_y, M)`` is ``(-F_x, F_y, -M)`` in B's frame (the mirror reverses rotations);
- each robot: the full Eq. 2 with its suspension, ``linmodel.derive(robot).fd_fn`` with
  ``tip_force`` = the grasp wrench acting on that robot (the package's sign: force *on* the robot);
- the segment: a rigid body (mass m, inertia I about its centre of mass at mid-length), state
  ``(x, y, theta)`` of its centre, ``theta`` the angle of its long axis from world vertical (CCW,
  ``design.contact``'s convention: axis ``(-sin theta, cos theta)``);
- two grasps, spring-dampers in force and moment between each arm's tip (pose: tip position and
  last-link angle) and a point of the segment fixed in it (wrist force/torque sensors measure them);
- the stage: a rectangular slot (``design.contact.SiteGeometry``: width W, depth D, slant alpha),
  penalty contact (stiffness, damping, regularised Coulomb friction) at four candidate points:
  the segment's two end corners against the stage (top surface, walls, floor) and the slot's two
  mouth edges against the segment's faces (end face, sides).

The step (one ``casadi.Function``): both robots' sampled controllers, then classical RK4 sub-steps
of the whole chain with the torques held (zero-order hold). Each robot's joint controller is the
package's one sampled controller, :func:`design.simulation.controller.sampled_step` of a
free-vehicle :class:`~design.simulation.controller.ControllerModel` (the one the single-robot
simulator's ``PeriodMap.controller_step`` is built from: encoder quantisation, the sensors'
Tustin low-passes and delay, attitude predictor, angular-acceleration estimator, joint PID of
Table 1 with the derivative filtered, gravity compensation at the measured attitude, the
reaction-aware DDC of Eqs. 15-16, torque limits), every option from its run-time parameter vector
(``PA``, ``PB``). The master/slave terms of Fig. 12 enter as its feed-forward torque ``tau_ff``
(before the DDC's solve and the limits), through the Jacobian at the pose the controller measures:
the master tracks joint set points (``ref``) with the set points' rate in the derivative term and
the expected wrench fed forward; the slave has no position loop (``ref`` = its measured angles)
and controls its wrist force (PI per joint, Table 1's kfp, kfi). The sensors read the vehicle's
acceleration, rate and attitude in the robot's own axes (gravity removed: idealised; no roll); the
wrist F/T channel is the same Tustin low-pass (at ``ft_bandwidth_hz``) and delay line, idealised as
measured in world axes (the rotation by the measured angles is taken as exact).

Stacked vectors are named :class:`linmodel.Layout` s: the run-time parameters
(:data:`PARAM_LAYOUT`), the outputs (:data:`Y_LAYOUT`), and in :class:`ChainModel` the plant state,
one robot's controller state and the whole step state.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import casadi as ca

import linmodel
from linmodel import N_VEHICLE, CompileError, Layout, compiler_available
from linmodel.compile import Stepper, compile_stepper
from linmodel.discrete import backward_euler_integral, rk4_step, tustin_lowpass
from linmodel.frames import cross2, rotation, unit
from linmodel.latency import lowpass_lag_s
from linmodel.step_limit import check_rk4_step

from ..blocks.sensors import thv_ddot_filter
from ..simulation.controller import (ControllerModel, delay_line, measured_pose, measurement_layout,
                                     sampled_layout, sampled_measurements, sampled_step, select, sensor_readings)
from ..simulation.parameters import parameter_layout
from ..simulation.plant import VehicleSignals

__all__ = ["ChainModel", "build_chain", "PARAM_LAYOUT", "Y_LAYOUT"]

#: Run-time parameters of one planner interval: the master's joint set points and their rate, the
#: slave's damping reference, the master's expected wrench and the slave's force set point (world),
#: the interval's start time; each robot's controller parameters ``PA``, ``PB``
#: (:func:`design.simulation.parameters.parameter_layout`: gains, DDC mode, ideal sensors, encoder
#: step, attitude predictor, ...; their set-point ``thd`` is not read).
PARAM_LAYOUT = Layout([("thdA", 3), ("thd_rateA", 3), ("thd_rateB", 3), ("FffA", 3), ("FdB", 3),
                       ("t0", 1), ("PA", parameter_layout(3).size), ("PB", parameter_layout(3).size)])

#: Outputs per step, sampled at the control instants.
Y_LAYOUT = Layout([("t", 1), ("qA", 6), ("qdA", 6), ("qB", 6), ("qdB", 6), ("seg", 3), ("segd", 3),
                   ("tauA", 3), ("tauB", 3), ("wA", 3), ("wB", 3), ("wmA", 3), ("wmB", 3),
                   ("contact", 3), ("fmax", 1), ("npen", 1), ("segdd", 3), ("tipA", 3), ("tipB", 3),
                   ("mA", measurement_layout(3).size), ("mB", measurement_layout(3).size)])


def _plant_layout(nq: int) -> Layout:
    """Both robots' coordinates and velocities, then the segment's centre pose and its velocity."""
    return Layout([("qA", nq), ("qdA", nq), ("qB", nq), ("qdB", nq), ("seg", 3), ("segd", 3)])


@dataclass
class ChainModel:
    """The compiled step and what is needed to drive it (see :func:`build_chain`).

    ``state``: the step state ``X``'s layout (``plant``, the master's controller ``ctrlA``, the
    slave's ``ctrlB``); ``plant``: the plant state's; ``cstate``: one robot's controller state's
    (``joint``: the joint controller's, laid out by :attr:`joint`; the wrist F/T low-pass ``fty``,
    ``ftu`` and delay ``ftbuf``; the slave's force integral ``zf``); ``controller``: the joint
    controller's model; ``dt``: the control period [s]; ``jit``: whether the step runs compiled C."""

    step: ca.Function
    dt: float
    jit: bool
    state: Layout
    plant: Layout
    cstate: Layout
    joint: Layout
    controller: ControllerModel
    est_filter: tuple | None = None   # design.blocks.sensors.thv_ddot_filter (NumPy), None: plain difference
    controllers: dict = dataclasses.field(default_factory=dict)   # role -> Function (_controller_functions)
    parts: tuple = ()   # (plant, controller, substeps) the step was built of (design.cooperative.chain_loop)
    maps: dict = dataclasses.field(default_factory=dict)
    stepper: Stepper | None = None   # the compiled loop over samples (linmodel.compile.compile_stepper)

    def mapaccum(self, N: int) -> ca.Function:
        """The step accumulated over ``N`` samples (cached)."""
        if N not in self.maps:
            self.maps[N] = self.step.mapaccum("coop_sim", N, [0], [0])
        return self.maps[N]


def _to_own(wr, mirrored: bool):
    """A world wrench in the robot's own frame (the mirror reverses x and rotations)."""
    return ca.vertcat(-wr[0], wr[1], -wr[2]) if mirrored else wr


class _Plant:
    """The chain's continuous dynamics ``xdot = f(x, tauA, tauB)`` (module docstring)."""

    def __init__(self, dyn: linmodel.Dynamics, nq: int, g: float, geo: dict):
        self.dyn, self.nq, self.arm, self.g = dyn, nq, slice(N_VEHICLE, nq), g
        self.layout = _plant_layout(nq)
        self.d_base = geo["base_distance"]
        self.m_s, self.I_s = geo["mass"], geo["inertia"]
        self.L, self.w = geo["length"], geo["width"]
        self.rA, self.rB = ca.DM(geo["grasp_A"]), ca.DM(geo["grasp_B"])  # grasp points, segment frame
        self.dA, self.dB = geo["offset_A"], geo["offset_B"]              # tip world angle = psi_seg - offset
        self.Kg, self.Dg, self.Kr, self.Dr = geo["grasp_k"], geo["grasp_d"], geo["grasp_kr"], geo["grasp_dr"]
        self.O = ca.DM([geo["site_x"], geo["site_y"]])
        alpha = geo["slant"]
        self.W, self.Dep = geo["slot_width"], geo["slot_depth"]
        self.kc, self.cc, self.mu, self.veps = geo["contact_k"], geo["contact_d"], geo["friction"], 1e-3
        self.xs_ax = ca.DM(unit(alpha))
        self.ys_ax = ca.DM([-math.sin(alpha), math.cos(alpha)])

    def tip_world(self, q, qd, mirrored: bool):
        """Tip position, last-link angle, tip velocity and angular rate, in world terms."""
        pos = self.dyn.tip_fn(q)
        J = self.dyn.J_fn(q)
        phi = q[2] + ca.sum1(q[self.arm])
        v = J @ qd
        if mirrored:
            return ca.vertcat(self.d_base - pos[0], pos[1]), math.pi - phi, ca.vertcat(-v[0], v[1]), -v[2]
        return pos, phi, v[:2], v[2]

    def grasp(self, seg, segd, tip, phi, vtip, om, r_o, off):
        """Wrench on the segment (force, moment about its centre) and on the robot (world)."""
        R = rotation(seg[2])
        rw = R @ r_o
        gp = seg[:2] + rw
        gv = segd[:2] + segd[2] * ca.vertcat(-rw[1], rw[0])
        F = -self.Kg * (gp - tip) - self.Dg * (gv - vtip)                # on the segment
        psi = seg[2] + math.pi / 2
        M = -self.Kr * (psi - off - phi) - self.Dr * (segd[2] - om)       # on the segment
        return F, M + cross2(rw, F), ca.vertcat(-F, -M)

    def _corner_contacts(self, end, xo) -> list:
        """The segment's end corners (BL, BR) against the stage: top surface, walls, floor."""
        O, W, Dep, xs_ax, ys_ax = self.O, self.W, self.Dep, self.xs_ax, self.ys_ax
        inf, out = 1e3, []
        for sx in (-1.0, 1.0):
            pt = end + sx * (self.w / 2) * xo
            rel = pt - O
            b, a = ca.dot(rel, xs_ax), ca.dot(rel, ys_ax)
            in_side = ca.logic_and(a < 0, ca.fabs(b) > W / 2)
            in_floor = a < -Dep
            p_top = ca.if_else(in_side, -a, inf)
            p_wall = ca.if_else(in_side, ca.fabs(b) - W / 2, inf)
            p_floor = ca.if_else(in_floor, -Dep - a, inf)
            pen = ca.fmin(p_top, ca.fmin(p_wall, p_floor))
            n_wall = -ca.sign(b) * xs_ax
            nrm = ca.if_else(p_wall < ca.fmin(p_top, p_floor), n_wall, ys_ax)
            out.append((pt, pen, nrm, pen < inf / 2))
        return out

    def _edge_contacts(self, end, xo, yo) -> list:
        """The slot's mouth edges (ML, MR) against the segment's faces: end face, sides. The force on
        the segment acts at the segment's material point coinciding with the edge."""
        w, out = self.w, []
        for sx in (-1.0, 1.0):
            V = self.O + sx * (self.W / 2) * self.xs_ax
            rel = V - end
            u, v = ca.dot(rel, xo), ca.dot(rel, yo)
            inside = ca.logic_and(ca.logic_and(ca.fabs(u) < w / 2, v > 0), v < self.L)
            p_side = w / 2 - ca.fabs(u)
            p_end = v
            side = p_side < p_end
            pen = ca.if_else(side, p_side, p_end)
            nrm = ca.if_else(side, -ca.sign(u) * xo, yo)
            out.append((V, pen, nrm, inside))
        return out

    def contacts(self, seg, segd):
        """Penalty contact of the segment with the stage: force on it, moment about its centre,
        the largest single contact force, the number of active contacts."""
        R = rotation(seg[2])
        xo, yo = R[:, 0], R[:, 1]
        end = seg[:2] - (self.L / 2) * yo
        Ftot, Mtot, fmax, nact = ca.SX.zeros(2), 0, 0, 0
        for pt, pen, nrm, active in self._corner_contacts(end, xo) + self._edge_contacts(end, xo, yo):
            r = pt - seg[:2]
            vp = segd[:2] + segd[2] * ca.vertcat(-r[1], r[0])
            fn = ca.fmax(0, self.kc * pen - self.cc * ca.dot(vp, nrm))
            tng = ca.vertcat(-nrm[1], nrm[0])
            ft = -self.mu * fn * ca.tanh(ca.dot(vp, tng) / self.veps)
            f = ca.if_else(active, fn * nrm + ft * tng, ca.SX.zeros(2))
            Ftot = Ftot + f
            Mtot = Mtot + cross2(r, f)
            fmax = ca.fmax(fmax, ca.norm_2(f))
            nact = nact + ca.if_else(active, 1, 0)
        return Ftot, Mtot, fmax, nact

    def rhs(self, x, tauA, tauB):
        """``(xdot, aux)``: the plant state's derivative and the wrenches, contact and tips (named)."""
        s = self.layout.split(x)
        seg, segd = s["seg"], s["segd"]
        tA, pA, vA, oA = self.tip_world(s["qA"], s["qdA"], False)
        tB, pB, vB, oB = self.tip_world(s["qB"], s["qdB"], True)
        FsA, MsA, wA = self.grasp(seg, segd, tA, pA, vA, oA, self.rA, self.dA)
        FsB, MsB, wB = self.grasp(seg, segd, tB, pB, vB, oB, self.rB, self.dB)
        Fc, Mc, fmax, nact = self.contacts(seg, segd)
        zv = ca.SX.zeros(N_VEHICLE)
        qddA = self.dyn.fd_fn(s["qA"], s["qdA"], ca.vertcat(zv, tauA), _to_own(wA, False))
        qddB = self.dyn.fd_fn(s["qB"], s["qdB"], ca.vertcat(zv, tauB), _to_own(wB, True))
        acc = ca.vertcat((FsA + FsB + Fc) / self.m_s + ca.DM([0.0, -self.g]), (MsA + MsB + Mc) / self.I_s)
        # each part's derivative in that part's place
        xdot = self.layout.join(qA=s["qdA"], qdA=qddA, qB=s["qdB"], qdB=qddB, seg=segd, segd=acc)
        aux = {"wA": wA, "wB": wB, "Fc": ca.vertcat(Fc, Mc), "fmax": fmax, "nact": nact,
               "qddA": qddA, "qddB": qddB, "segdd": acc,
               "tipA": ca.vertcat(tA, pA), "tipB": ca.vertcat(tB, pB)}
        return xdot, aux


class _Controller:
    """One robot's sampled controller: the package's one joint controller
    (:func:`design.simulation.controller.sampled_step` of a free-vehicle
    :class:`~design.simulation.controller.ControllerModel`, its options from the run-time parameter
    vector :func:`design.simulation.parameters.parameter_layout`) with the master/slave terms of
    Fig. 12 fed forward as ``tau_ff`` (before the DDC and the limits), and the wrist F/T channel."""

    def __init__(self, robot: linmodel.Robot, dyn: linmodel.Dynamics, T: float, Dn: int, ft_bandwidth_hz: float):
        self.robot, self.dyn, self.T, self.arm = robot, dyn, T, slice(N_VEHICLE, N_VEHICLE + robot.n)
        c = robot.controller
        self.kfp, self.kfi = ca.DM(c.kfp), ca.DM(c.kfi)
        self.a_ft, self.b_ft = tustin_lowpass(lowpass_lag_s(ft_bandwidth_hz), T)
        real = dataclasses.replace(robot.sensors, ideal=False)
        # the angular-acceleration tracking filter, built for real sensors (bypassed when ideal)
        self.est_np = thv_ddot_filter(real, T) if real.thv_ddot_estimator == "tracking" else None
        self.model = ControllerModel(
            dyn=dyn, dyn0=linmodel.derive(robot.with_payload(0.0)), dyn1=linmodel.derive(robot.with_payload(1.0)),
            free=True, estimator=None if self.est_np is None else tuple(ca.DM(m) for m in self.est_np),
            T=T, delay=Dn)
        self.joint = sampled_layout(self.model)
        self.parameters = parameter_layout(robot.n)
        self.measurement = measurement_layout(robot.n)
        self.layout = Layout([("joint", self.joint.size), ("fty", 3), ("ftu", 3), ("ftbuf", 3 * Dn), ("zf", 3)])

    def readings(self, q, qd, qdd, nz, p: dict) -> ca.SX:
        """What the sensors read (:func:`design.simulation.controller.measurement_layout`): the
        vehicle's acceleration, rate and attitude in its own axes (gravity removed: idealised), no
        roll, the joint angles."""
        sig = VehicleSignals(accel=qdd[:2], rate=qd[2], pitch=q[2], roll=ca.SX(0), ang_accel=qdd[2],
                             velocity=qd[:2])
        return sensor_readings(sig, q[self.arm], p, nz)

    def wrist(self, cs: dict, wr_own, p: dict, nxt: dict):
        """The wrist F/T reading (own frame): Tustin low-pass, the motion sensors' delay."""
        fy = self.a_ft * cs["fty"] + self.b_ft * (wr_own + cs["ftu"])
        fout, nxt["ftbuf"] = delay_line(cs["ftbuf"], fy)
        nxt.update(fty=fy, ftu=wr_own)
        return select(p, wr_own, fout)

    def terms(self, cs: dict, m, wr_own, role: str, p: dict, pc: dict, t) -> tuple:
        """The master/slave terms of Fig. 12 around the joint controller at one sample: ``(ref,
        tau_ff, next, wm)``, the joint set-point, the feed-forward torque, the wrist channel's and
        force integral's next state by name, the measured wrench (own frame). Arguments as
        :meth:`__call__`."""
        T, nxt = self.T, {}
        c, ms = self.joint.split(cs["joint"]), self.measurement.split(m)
        wm = self.wrist(cs, wr_own, p, nxt)
        # the terms act through the Jacobian at the pose the controller measures
        meas = sampled_measurements(self.model, p, c, ms)[0]
        Jt = self.dyn.J_fn(measured_pose(p, meas.theta, meas.pitch))[:, self.arm].T
        if role == "master":
            ref = pc["thdA"] + pc["thd_rateA"] * (t - pc["t0"])
            nxt["zf"] = cs["zf"]
            tau_ff = p["kd"] * pc["thd_rateA"] - Jt @ _to_own(pc["FffA"], False)
        else:
            Fd = _to_own(pc["FdB"], True)
            ef = Jt @ (Fd - wm)
            nxt["zf"] = backward_euler_integral(cs["zf"], ef, T)
            ref = meas.theta   # no position loop: zero error, the integral stays at zero
            tau_ff = -Jt @ Fd - self.kfp * ef - self.kfi * nxt["zf"] + p["kd"] * pc["thd_rateB"]
        return ref, tau_ff, nxt, wm

    def __call__(self, cs: dict, m, wr_own, role: str, p: dict, pc: dict, t) -> tuple:
        """One sample: ``(tau, next state, measured wrench (own frame))``. ``cs``: the state by
        :attr:`layout` name; ``m``: the readings (:meth:`readings`); ``wr_own``: the grasp wrench
        on the robot (own frame); ``role``: "master" (position) or "slave" (force); ``p``: the
        robot's controller parameters by name; ``pc``: the chain's by :data:`PARAM_LAYOUT` name."""
        ref, tau_ff, nxt, wm = self.terms(cs, m, wr_own, role, p, pc, t)
        c, ms = self.joint.split(cs["joint"]), self.measurement.split(m)
        tau, _, c_next = sampled_step(self.model, p, c, ms, ref, tau_ff)
        return tau, self.layout.join(joint=self.joint.join(**c_next), **nxt), wm


@dataclass
class SampleSymbols:
    """The step's symbolic inputs and what the sensors read at the sample (:func:`sample_symbols`):
    ``X``, ``t``, ``noise``, ``P`` (``pc`` by :data:`PARAM_LAYOUT` name, ``pA``, ``pB`` each robot's
    controller parameters by name); the plant state ``x`` (``s`` by name), the controller states
    ``cA``, ``cB`` by name, the plant's auxiliary outputs ``aux`` under the held torques, the
    readings ``mA``, ``mB`` and the grasp wrenches on the robots in their own frames ``wrA``, ``wrB``."""

    X: ca.SX
    t: ca.SX
    noise: ca.SX
    P: ca.SX
    pc: dict
    pA: dict
    pB: dict
    x: ca.SX
    s: dict
    cA: dict
    cB: dict
    aux: dict
    mA: ca.SX
    mB: ca.SX
    wrA: ca.SX
    wrB: ca.SX


def sample_symbols(plant: "_Plant", ctrl: "_Controller", state: Layout) -> SampleSymbols:
    """The step's inputs as symbols and the sensors' readings at the sample (the plant under the
    torques held over the last period)."""
    X, t, noise, P = ca.SX.sym("X", state.size), ca.SX.sym("t"), ca.SX.sym("noise", 6), ca.SX.sym("P", PARAM_LAYOUT.size)
    pc = PARAM_LAYOUT.split(P)
    pA, pB = ctrl.parameters.split(pc["PA"]), ctrl.parameters.split(pc["PB"])
    xs = state.split(X)
    x, s = xs["plant"], plant.layout.split(xs["plant"])
    cA, cB = ctrl.layout.split(xs["ctrlA"]), ctrl.layout.split(xs["ctrlB"])
    taup = {k: ctrl.joint.split(c["joint"])["taup"] for k, c in (("A", cA), ("B", cB))}
    _, aux = plant.rhs(x, taup["A"], taup["B"])
    mA = ctrl.readings(s["qA"], s["qdA"], aux["qddA"], noise[:3], pA)
    mB = ctrl.readings(s["qB"], s["qdB"], aux["qddB"], noise[3:], pB)
    return SampleSymbols(X=X, t=t, noise=noise, P=P, pc=pc, pA=pA, pB=pB, x=x, s=s, cA=cA, cB=cB, aux=aux,
                         mA=mA, mB=mB, wrA=_to_own(aux["wA"], False), wrB=_to_own(aux["wB"], True))


def advance(plant: "_Plant", x, tauA, tauB, T: float, substeps: int):
    """The plant state after one period under the held torques (classical RK4 sub-steps)."""
    h = T / substeps
    for _ in range(substeps):
        x, _ = rk4_step(lambda _t, xi: plant.rhs(xi, tauA, tauB), 0.0, x, h)
    return x


def sample_outputs(sy: SampleSymbols, tauA, tauB, wmA, wmB) -> ca.SX:
    """The step's outputs (:data:`Y_LAYOUT`) at the sample; ``wmA``, ``wmB`` the measured wrenches
    (own frames)."""
    s, aux = sy.s, sy.aux
    return Y_LAYOUT.join(t=sy.t, **{k: s[k] for k in ("qA", "qdA", "qB", "qdB", "seg", "segd")},
                         tauA=tauA, tauB=tauB, wA=aux["wA"], wB=aux["wB"],
                         wmA=_to_own(wmA, False), wmB=_to_own(wmB, True), contact=aux["Fc"], fmax=aux["fmax"],
                         npen=aux["nact"], segdd=aux["segdd"], tipA=aux["tipA"], tipB=aux["tipB"],
                         mA=sy.mA, mB=sy.mB)


def build_chain(robot: linmodel.Robot, geo: dict, substeps: int = 2, jit: bool | None = None) -> ChainModel:
    """Build the step ``(X, t, noise[6], P) -> (X_next, Y)`` of the two-robot closed chain.

    ``geo``: plain floats of the scene (``design.cooperative.Scene.chain_geometry``):
    base_distance, segment mass/inertia/length/width, grasp points (segment frame from the centre)
    and angle offsets, grasp gains, slot geometry (mouth centre, slant, width, depth), contact
    stiffness/damping/friction, F/T bandwidth. ``X`` by :attr:`ChainModel.state`, ``noise`` the
    motion sensors' (master's three, slave's three), ``P`` by :data:`PARAM_LAYOUT`, ``Y`` by
    :data:`Y_LAYOUT`. ``jit``: compile to C (None: when a compiler works). A suspension the RK4
    sub-steps cannot resolve is refused (:func:`linmodel.step_limit.check_rk4_step`: RobotConfigError).
    """
    dyn = linmodel.derive(robot)
    n, nq = robot.n, robot.n + N_VEHICLE
    if n != 3:
        raise ValueError(f"the cooperative scene needs 3-link arms (task space x, y, angle) (got {n} links)")
    check_rk4_step(dyn, substeps, "[run] substeps")
    T = 1.0 / robot.controller.sample_rate_hz
    Dn = int(round(robot.sensors.delay_s / T))
    plant = _Plant(dyn, nq, robot.world.gravity, geo)
    ctrl = _Controller(robot, dyn, T, Dn, geo["ft_bandwidth_hz"])
    state = Layout([("plant", plant.layout.size), ("ctrlA", ctrl.layout.size), ("ctrlB", ctrl.layout.size)])
    sy = sample_symbols(plant, ctrl, state)
    tauA, nA, wmA = ctrl(sy.cA, sy.mA, sy.wrA, "master", sy.pA, sy.pc, sy.t)
    tauB, nB, wmB = ctrl(sy.cB, sy.mB, sy.wrB, "slave", sy.pB, sy.pc, sy.t)
    X_next = state.join(plant=advance(plant, sy.x, tauA, tauB, T, substeps), ctrlA=nA, ctrlB=nB)
    X, t, noise, P = sy.X, sy.t, sy.noise, sy.P
    Y = sample_outputs(sy, tauA, tauB, wmA, wmB)
    # common subexpressions once (the controller's sensor chain is read twice: for the Jacobian of
    # the master/slave terms and inside the joint controller; the dynamics at shared poses)
    step, stepper = _compile(ca.Function("coop_step", [X, t, noise, P], [X_next, Y],
                                         ["X", "t", "noise", "P"], ["X_next", "Y"], {"cse": True}), jit)
    return ChainModel(step=step, dt=T, jit=stepper is not None, state=state, plant=plant.layout, cstate=ctrl.layout,
                      joint=ctrl.joint, controller=ctrl.model, est_filter=ctrl.est_np,
                      controllers=_controller_functions(ctrl), parts=(plant, ctrl, substeps), stepper=stepper)


def _controller_functions(ctrl: "_Controller") -> dict:
    """Each role's controller sample as a Function ``(cs, m, wrench, PR, P, t) -> (tau, cs_next,
    wm)`` (the one the step inlines): ``cs`` by :attr:`ChainModel.cstate`, ``m`` the readings, the
    grasp wrench on the robot (own frame), ``PR`` the robot's controller parameters, ``P`` by
    :data:`PARAM_LAYOUT` (its ``PA``, ``PB`` not read)."""
    cs, m = ca.SX.sym("cs", ctrl.layout.size), ca.SX.sym("m", ctrl.measurement.size)
    wr, PR = ca.SX.sym("wrench", 3), ca.SX.sym("PR", ctrl.parameters.size)
    P, t = ca.SX.sym("P", PARAM_LAYOUT.size), ca.SX.sym("t")
    out = {}
    for role in ("master", "slave"):
        tau, nxt, wm = ctrl(ctrl.layout.split(cs), m, wr, role, ctrl.parameters.split(PR), PARAM_LAYOUT.split(P), t)
        out[role] = ca.Function(f"coop_{role}_controller", [cs, m, wr, PR, P, t], [tau, nxt, wm],
                                ["cs", "m", "wrench", "PR", "P", "t"], ["tau", "cs_next", "wm"])
    return out


def _compile(step: ca.Function, jit: bool | None) -> tuple[ca.Function, Stepper | None]:
    """The step compiled to C with its loop over samples (the time and noise per sample, the
    parameters fixed; ``jit`` None: when a compiler works), or ``(step, None)`` as is when that fails."""
    use_jit = compiler_available() if jit is None else jit
    if use_jit:
        try:
            return compile_stepper(step, (True, True, False), enabled=True)
        except CompileError:  # no working compiler: the SX virtual machine
            pass
    return step, None
