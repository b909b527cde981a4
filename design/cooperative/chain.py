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
of the whole chain with the torques held (zero-order hold). Each robot's controller is the
package's sampled joint controller (``design.blocks.ddc``: joint PID of Table 1 with the
derivative filtered, gravity compensation at the measured attitude, the reaction-aware DDC of
Eqs. 15-16 on a free vehicle, torque limits) plus the master/slave terms of Fig. 12 (the master
tracks joint set points with the expected wrench fed forward, the slave controls its wrist force).
Sensors per robot as ``design.simulation`` (accelerometer/gyro noise, Tustin low-pass, whole-sample
delay, encoder quantisation) plus a wrist F/T channel (Tustin low-pass at ``ft_bandwidth_hz``, the
same delay, idealised as measured in world axes: the rotation by the measured angles is taken as
exact).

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
from linmodel import N_VEHICLE, CompileError, Layout, compile_function, compiler_available
from linmodel.discrete import rk4_step, tustin_derivative, tustin_lowpass
from linmodel.frames import cross2, rotation, unit
from linmodel.latency import lowpass_lag_s, reaction_latency_s

from ..blocks.ddc import ddc_torque, external_acceleration, predicted_reaction
from ..blocks.sensors import thv_ddot_filter

__all__ = ["ChainModel", "build_chain", "PARAM_LAYOUT", "Y_LAYOUT"]

_VEL_LEAK_S = 100.0
_NCH = 4          # accel x, accel y, gyro rate, attitude

#: Run-time parameters of one planner interval: the master's joint set points and their rate, the
#: slave's damping reference, the master's expected wrench and the slave's force set point (world),
#: the interval's start time, DDC on (1) or off (0), ideal sensors (1) or not (0).
PARAM_LAYOUT = Layout([("thdA", 3), ("thd_rateA", 3), ("thd_rateB", 3), ("FffA", 3), ("FdB", 3),
                       ("t0", 1), ("ddc", 1), ("ideal", 1)])

#: Outputs per step, sampled at the control instants.
Y_LAYOUT = Layout([("t", 1), ("qA", 6), ("qdA", 6), ("qB", 6), ("qdB", 6), ("seg", 3), ("segd", 3),
                   ("tauA", 3), ("tauB", 3), ("wA", 3), ("wB", 3), ("wmA", 3), ("wmB", 3),
                   ("contact", 3), ("fmax", 1), ("npen", 1), ("segdd", 3), ("tipA", 3), ("tipB", 3)])


def _plant_layout(nq: int) -> Layout:
    """Both robots' coordinates and velocities, then the segment's centre pose and its velocity."""
    return Layout([("qA", nq), ("qdA", nq), ("qB", nq), ("qdB", nq), ("seg", 3), ("segd", 3)])


def _controller_layout(Dn: int, n_est: int) -> Layout:
    """One robot's controller state: PID integrals (``z``, force ``zf``), filtered joint rates ``w``
    and previous encoder angles ``thp``; the motion sensors' low-pass (``lpy``, ``lpu``) and delay
    line ``buf``, previous gyro ``gyp``, leaky velocity ``vel``; the held torque ``taup``; the wrist
    F/T low-pass (``fty``, ``ftu``) and delay ``ftbuf``; the predicted reaction (``tly``, ``tlu``,
    ``tbuf``); the angular-acceleration tracking filter ``est`` (absent without it)."""
    parts = [("z", 3), ("w", 3), ("thp", 3), ("lpy", _NCH), ("lpu", _NCH), ("buf", _NCH * Dn),
             ("gyp", 1), ("vel", 2), ("taup", 3), ("fty", 3), ("ftu", 3), ("ftbuf", 3 * Dn), ("zf", 3),
             ("tly", 6), ("tlu", 3), ("tbuf", 3 * Dn)]
    return Layout(parts + ([("est", n_est)] if n_est else []))


@dataclass
class ChainModel:
    """The compiled step and what is needed to drive it (see :func:`build_chain`).

    ``state``: the step state ``X``'s layout (``plant``, the master's controller ``ctrlA``, the
    slave's ``ctrlB``); ``plant``: the plant state's; ``cstate``: one robot's controller state's;
    ``dt``: the control period [s]; ``jit``: whether the step runs compiled C."""

    step: ca.Function
    dt: float
    jit: bool
    state: Layout
    plant: Layout
    cstate: Layout
    est_filter: tuple | None = None   # design.blocks.sensors.thv_ddot_filter (NumPy), None: plain difference
    maps: dict = dataclasses.field(default_factory=dict)

    def mapaccum(self, N: int) -> ca.Function:
        """The step accumulated over ``N`` samples (cached)."""
        if N not in self.maps:
            self.maps[N] = self.step.mapaccum("coop_sim", N, [0], [0])
        return self.maps[N]


def _to_own(wr, mirrored: bool):
    """A world wrench in the robot's own frame (the mirror reverses x and rotations)."""
    return ca.vertcat(-wr[0], wr[1], -wr[2]) if mirrored else wr


def _sel(ideal, true, meas):
    """The true value with ideal sensors (``ideal`` = 1), the measured one otherwise."""
    return ideal * true + (1 - ideal) * meas


def _delay(buf, y, width: int, Dn: int):
    """A whole-sample delay line of ``Dn`` samples of ``width`` channels (oldest first): (out, next)."""
    if Dn > 0:
        return buf[:width], ca.vertcat(buf[width:], y)
    return y, ca.SX(0, 1)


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
    """One robot's sampled controller (module docstring), as CasADi expressions of one sample."""

    def __init__(self, robot: linmodel.Robot, dyn: linmodel.Dynamics, T: float, Dn: int, ft_bandwidth_hz: float):
        n, nq = robot.n, robot.n + N_VEHICLE
        self.robot, self.dyn, self.T, self.Dn, self.nq, self.arm = robot, dyn, T, Dn, nq, slice(N_VEHICLE, nq)
        c, sens = robot.controller, robot.sensors
        self.kp, self.kd, self.ki = (ca.DM(v) for v in (c.kp, c.kd, c.ki))
        self.kfp, self.kfi = ca.DM(c.kfp), ca.DM(c.kfi)
        self.tauf = c.derivative_filter_s
        lim = robot.actuators.torque_limit
        self.lim = ca.DM(lim if lim is not None else [1e12] * n)
        self.enc = 2 * math.pi / 2 ** sens.encoder_bits
        tau_acc, tau_gyr = lowpass_lag_s(sens.accel_bandwidth_hz), lowpass_lag_s(sens.gyro_bandwidth_hz)
        self.a_lp, self.b_lp = tustin_lowpass(ca.DM([tau_acc, tau_acc, tau_gyr, tau_gyr]), T)
        self.a_ft, self.b_ft = tustin_lowpass(lowpass_lag_s(ft_bandwidth_hz), T)
        real = dataclasses.replace(sens, ideal=False)
        self.lead = ca.DM(reaction_latency_s(real, T) / T)
        # the angular-acceleration tracking filter (design.blocks.sensors.thv_ddot_filter; bypassed when ideal)
        self.est_np = thv_ddot_filter(real, T)
        self.est = None if self.est_np is None else tuple(ca.DM(m) for m in self.est_np)
        self.layout = _controller_layout(Dn, 0 if self.est_np is None else self.est_np[0].shape[0])

    def _vehicle_sensors(self, cs, q, qd, qdd, nz, ideal, nxt):
        """Accelerometer, gyro, attitude (own frame axes; gravity removed: idealised): the measured
        vehicle acceleration and velocity, and the attitude."""
        T, sens = self.T, self.robot.sensors
        u = ca.vertcat(qdd[0] + nz[0] + sens.accel_bias, qdd[1] + nz[1] + sens.accel_bias,
                       qd[2] + nz[2] + sens.gyro_bias, q[2])
        y = self.a_lp * cs["lpy"] + self.b_lp * (u + cs["lpu"])
        out, nxt["buf"] = _delay(cs["buf"], y, _NCH, self.Dn)
        thdd_m = (out[2] - cs["gyp"]) / T
        vel_m = math.exp(-T / _VEL_LEAK_S) * cs["vel"] + T * out[:2]
        acc_s, gyro_s, pitch_s = _sel(ideal, qdd[:2], out[:2]), _sel(ideal, qd[2], out[2]), _sel(ideal, q[2], out[3])
        dd_m = ca.vertcat(acc_s, _sel(ideal, qdd[2], thdd_m))
        d_m = ca.vertcat(_sel(ideal, qd[:2], vel_m), gyro_s)
        nxt.update(lpy=y, lpu=u, gyp=out[2], vel=vel_m)
        return dd_m, d_m, pitch_s

    def _wrist(self, cs, wr_own, ideal, nxt):
        """The wrist F/T reading (own frame)."""
        fy = self.a_ft * cs["fty"] + self.b_ft * (wr_own + cs["ftu"])
        fout, nxt["ftbuf"] = _delay(cs["ftbuf"], fy, 3, self.Dn)
        nxt.update(fty=fy, ftu=wr_own)
        return _sel(ideal, wr_own, fout)

    def _joints(self, cs, q, ideal, nxt):
        """Encoder angles (quantised) and their filtered derivative."""
        T, tauf = self.T, self.tauf
        th = q[self.arm]
        theta_m = _sel(ideal, th, self.enc * ca.floor(th / self.enc + 0.5))
        a_f, b_f = tustin_derivative(tauf, T)
        wv = a_f * cs["w"] + b_f * (theta_m - cs["thp"])
        nxt.update(w=wv, thp=theta_m)
        return theta_m, wv

    def _external_acceleration(self, cs, Hq, dd_m, ideal, nxt):
        """The reaction-aware DDC's estimate of the vehicle's external acceleration (Eqs. 15-16 on a
        free vehicle, ``design.blocks.ddc``): the own-torque reaction ``B tau_prev`` predicted
        through the sensor chain and removed, the rest predicted over the sensor latency. Returns
        ``(a_hat, B)``."""
        Bm = linmodel.reaction_matrix(Hq)
        # ``tly`` holds the prediction's low-pass output and the previous external acceleration with
        # its sign reversed: at rest (dd = 0) both equal ``B tau_prev``, which is how the initial state is set
        ut, yt, tout, nxt["tbuf"] = predicted_reaction(Bm, cs["taup"], cs["tly"][:3], cs["tlu"], cs["tbuf"],
                                                       self.a_lp[:3], self.b_lp[:3])
        a_m, a_hat = external_acceleration(dd_m, _sel(ideal, ut, tout), -cs["tly"][3:], (1 - ideal) * self.lead)
        if self.est is not None:
            Ae, Be, Ce, De = self.est
            y_est = Ce @ cs["est"] + De * a_hat[2]
            nxt["est"] = Ae @ cs["est"] + Be * a_hat[2]
            a_hat = ca.vertcat(a_hat[:2], _sel(ideal, a_hat[2], y_est))
        nxt.update(tly=ca.vertcat(yt, -a_m), tlu=ut)
        return a_hat, Bm

    def __call__(self, cs, q, qd, qdd, wr_own, nz, role: str, p: dict, t):
        """One sample: ``(tau, next controller state, measured wrench (own frame))``. ``cs``: the
        state by :attr:`layout` name; ``qdd``, ``wr_own``: the plant's at the sample; ``nz``: the
        motion sensors' noise; ``role``: "master" (position) or "slave" (force); ``p``: the
        parameters by :data:`PARAM_LAYOUT` name."""
        arm, dyn, T, ideal, nxt = self.arm, self.dyn, self.T, p["ideal"], {}
        dd_m, d_m, pitch_s = self._vehicle_sensors(cs, q, qd, qdd, nz, ideal, nxt)
        wm = self._wrist(cs, wr_own, ideal, nxt)
        theta_m, wv = self._joints(cs, q, ideal, nxt)
        qhat = ca.vertcat(0.0, 0.0, pitch_s, theta_m)
        qdhat = ca.vertcat(d_m, wv)
        Gc = dyn.G_fn(qhat)[arm]
        fv = dyn.C_fn(qhat, qdhat)[arm, :N_VEHICLE]
        Hq = dyn.H_fn(qhat)
        a_hat, Bm = self._external_acceleration(cs, Hq, dd_m, ideal, nxt)
        Jt = dyn.J_fn(qhat)[:, arm].T
        if role == "master":
            thd = p["thdA"] + p["thd_rateA"] * (t - p["t0"])
            e = thd - theta_m
            nxt["z"], nxt["zf"] = cs["z"] + T * e, cs["zf"]
            tau = (self.kp * e + self.ki * nxt["z"] - self.kd * (wv - p["thd_rateA"]) + Gc
                   - Jt @ _to_own(p["FffA"], False))
        else:
            Fd = _to_own(p["FdB"], True)
            ef = Jt @ (Fd - wm)
            nxt["zf"], nxt["z"] = cs["zf"] + T * ef, cs["z"]
            tau = -Jt @ Fd - self.kfp * ef - self.kfi * nxt["zf"] - self.kd * (wv - p["thd_rateB"]) + Gc
        # the current torque's reaction is added back algebraically (B)
        tau = ddc_torque(tau, Hq[arm, :N_VEHICLE], a_hat, fv @ d_m, B=Bm, on=p["ddc"])
        nxt["taup"] = tau = ca.fmin(ca.fmax(tau, -self.lim), self.lim)
        return tau, self.layout.join(**nxt), wm


def build_chain(robot: linmodel.Robot, geo: dict, substeps: int = 2, jit: bool | None = None) -> ChainModel:
    """Build the step ``(X, t, noise[6], P) -> (X_next, Y)`` of the two-robot closed chain.

    ``geo``: plain floats of the scene (``design.cooperative.Scene.chain_geometry``):
    base_distance, segment mass/inertia/length/width, grasp points (segment frame from the centre)
    and angle offsets, grasp gains, slot geometry (mouth centre, slant, width, depth), contact
    stiffness/damping/friction, F/T bandwidth. ``X`` by :attr:`ChainModel.state`, ``noise`` the
    motion sensors' (master's three, slave's three), ``P`` by :data:`PARAM_LAYOUT`, ``Y`` by
    :data:`Y_LAYOUT`. ``jit``: compile to C (None: when a compiler works).
    """
    dyn = linmodel.derive(robot)
    n, nq = robot.n, robot.n + N_VEHICLE
    if n != 3:
        raise ValueError(f"the cooperative scene needs 3-link arms (task space x, y, angle) (got {n} links)")
    T = 1.0 / robot.controller.sample_rate_hz
    Dn = int(round(robot.sensors.delay_s / T))
    plant = _Plant(dyn, nq, robot.world.gravity, geo)
    ctrl = _Controller(robot, dyn, T, Dn, geo["ft_bandwidth_hz"])
    state = Layout([("plant", plant.layout.size), ("ctrlA", ctrl.layout.size), ("ctrlB", ctrl.layout.size)])
    X = ca.SX.sym("X", state.size)
    t = ca.SX.sym("t")
    noise = ca.SX.sym("noise", 6)
    P = ca.SX.sym("P", PARAM_LAYOUT.size)
    p = PARAM_LAYOUT.split(P)
    xs = state.split(X)
    x, s = xs["plant"], plant.layout.split(xs["plant"])
    cA, cB = ctrl.layout.split(xs["ctrlA"]), ctrl.layout.split(xs["ctrlB"])
    _, aux0 = plant.rhs(x, cA["taup"], cB["taup"])
    tauA, nA, wmA = ctrl(cA, s["qA"], s["qdA"], aux0["qddA"], _to_own(aux0["wA"], False), noise[:3], "master", p, t)
    tauB, nB, wmB = ctrl(cB, s["qB"], s["qdB"], aux0["qddB"], _to_own(aux0["wB"], True), noise[3:], "slave", p, t)
    h = T / substeps
    for _ in range(substeps):
        x, _ = rk4_step(lambda _t, xi: plant.rhs(xi, tauA, tauB), 0.0, x, h)
    X_next = state.join(plant=x, ctrlA=nA, ctrlB=nB)
    Y = Y_LAYOUT.join(t=t, **{k: s[k] for k in ("qA", "qdA", "qB", "qdB", "seg", "segd")},
                      tauA=tauA, tauB=tauB, wA=aux0["wA"], wB=aux0["wB"],
                      wmA=_to_own(wmA, False), wmB=_to_own(wmB, True), contact=aux0["Fc"], fmax=aux0["fmax"],
                      npen=aux0["nact"], segdd=aux0["segdd"], tipA=aux0["tipA"], tipB=aux0["tipB"])
    step, use_jit = _compile(ca.Function("coop_step", [X, t, noise, P], [X_next, Y],
                                         ["X", "t", "noise", "P"], ["X_next", "Y"]), jit)
    return ChainModel(step=step, dt=T, jit=use_jit, state=state, plant=plant.layout, cstate=ctrl.layout,
                      est_filter=ctrl.est_np)


def _compile(step: ca.Function, jit: bool | None) -> tuple[ca.Function, bool]:
    """The step compiled to C (``jit`` None: when a compiler works), or as is when that fails."""
    use_jit = compiler_available() if jit is None else jit
    if use_jit:
        try:
            return compile_function(step, ("-O1",), enabled=True), True
        except CompileError:  # no working compiler: the SX virtual machine
            pass
    return step, False
