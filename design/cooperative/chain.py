"""The closed chain of the cooperative insertion as one compiled CasADi step (Eq. 2 twice + a rigid segment).

Bodies (all planar, world x horizontal, y up, DESIGN.md):

- robot A (the master) at the world origin, its own frame = the world frame;
- robot B (the slave) *mirrored*, facing A: its own frame has x pointing to world -x, its
  vehicle CG at world ``(base_distance, 0)``. A point ``(x, y)`` of B's frame is the world point
  ``(d - x, y)``; an angle ``phi`` of B's frame is ``pi - phi`` in the world; a world wrench
  ``(F_x, F_y, M)`` is ``(-F_x, F_y, -M)`` in B's frame (the mirror reverses rotations);
- each robot: the full Eq. 2 with its suspension, ``linmodel.derive(robot).fd_fn`` with
  ``tip_force`` = the grasp wrench acting on that robot (DESIGN.md's sign: force *on* the robot);
- the segment: a rigid body (mass m, inertia I about its centre of mass at mid-length), state
  ``(x, y, theta)`` of its centre, ``theta`` the angle of its long axis from world vertical (CCW,
  ``design.contact``'s convention: axis ``(-sin theta, cos theta)``);
- two grasps, spring-dampers in force and moment between each arm's tip (pose: tip position and
  last-link angle) and a point of the segment fixed in it (wrist force/torque sensors measure them);
- the stage: a rectangular slot (``design.contact.SiteGeometry``: width W, depth D, slant alpha),
  penalty contact (stiffness, damping, regularised Coulomb friction) at four candidate points:
  the segment's two end corners against the stage (top surface, walls, floor) and the slot's two
  mouth edges against the segment's faces (end face, sides).

The step (one ``casadi.Function``): both robots' sampled controllers (``design.cooperative``'s law:
``notes/controller_spec.md`` per robot, plus the master/slave terms of Fig. 12), then classical RK4
sub-steps of the whole chain with the torques held (zero-order hold). Sensors per robot as
``design.simulation`` (accelerometer/gyro noise, Tustin low-pass, whole-sample delay, encoder
quantisation) plus a wrist F/T channel (Tustin low-pass at ``ft_bandwidth_hz``, the same delay,
idealised as measured in world axes: the rotation by the measured angles is taken as exact).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

import linmodel
from linmodel import N_VEHICLE
from linmodel import CompileError, compile_function, compiler_available

from ..blocks.sensors import thv_ddot_filter
split_state = lambda v, sizes: linmodel.Layout(sizes).split(v)  # noqa: E731  named slices of a stacked state
from ..blocks.ddc import ddc_torque, external_acceleration, predicted_reaction, reaction_latency_s

__all__ = ["ChainModel", "build_chain", "PARAM_LAYOUT", "Y_LAYOUT"]

_VEL_LEAK_S = 100.0
_NCH = 4          # accel x, accel y, gyro rate, attitude

#: Run-time parameters of one planner interval (per robot r in "A", "B").
PARAM_LAYOUT = [("thdA", 3), ("thd_rateA", 3), ("thd_rateB", 3), ("FffA", 3), ("FdB", 3),
                ("t0", 1), ("ddc", 1), ("ideal", 1)]

#: Outputs per step (names and sizes), sampled at the control instants.
Y_LAYOUT = [("t", 1), ("qA", 6), ("qdA", 6), ("qB", 6), ("qdB", 6), ("seg", 3), ("segd", 3),
            ("tauA", 3), ("tauB", 3), ("wA", 3), ("wB", 3), ("wmA", 3), ("wmB", 3),
            ("contact", 3), ("fmax", 1), ("npen", 1), ("segdd", 3), ("tipA", 3), ("tipB", 3)]


def _rot(a):
    return ca.vertcat(ca.horzcat(ca.cos(a), -ca.sin(a)), ca.horzcat(ca.sin(a), ca.cos(a)))


def _cross(a, b):
    return a[0] * b[1] - a[1] * b[0]


def _tustin(tau, T):
    return (2 * tau - T) / (2 * tau + T), T / (2 * tau + T)


@dataclass
class ChainModel:
    """The compiled step and what is needed to drive it (see :func:`build_chain`)."""

    step: ca.Function
    nX: int
    nplant: int
    nY: int
    dt: float
    jit: bool
    cstate: list
    maps: dict
    est_filter: tuple | None = None   # design.sensors.thv_ddot_filter (NumPy), None: plain difference

    def mapaccum(self, N: int) -> ca.Function:
        if N not in self.maps:
            self.maps[N] = self.step.mapaccum("coop_sim", N, [0], [0])
        return self.maps[N]


def build_chain(robot: linmodel.Robot, geo: dict, substeps: int = 2, jit: bool | None = None) -> ChainModel:
    """Build the step ``(X, t, noise[6], P) -> (X_next, Y)`` of the two-robot closed chain.

    ``geo``: plain floats of the scene (``design.cooperative.CooperativeScenario.chain_geometry``):
    base_distance, segment mass/inertia/length/width, grasp points (segment frame from the centre)
    and angle offsets, grasp gains, slot geometry (mouth centre, slant, width, depth), contact
    stiffness/damping/friction, F/T bandwidth.
    """
    dyn = linmodel.derive(robot)
    n, nq = robot.n, robot.n + N_VEHICLE
    if n != 3:
        raise ValueError(f"the cooperative scene needs 3-link arms (task space x, y, angle) (got {n} links)")
    arm = slice(N_VEHICLE, nq)
    T = 1.0 / robot.controller.sample_rate_hz
    h = T / substeps
    Dn = int(round(robot.sensors.delay_s / T))
    g = robot.world.gravity
    c = robot.controller
    kp, kd, ki = (ca.DM(v) for v in (c.kp, c.kd, c.ki))
    kfp, kfi = ca.DM(c.kfp), ca.DM(c.kfi)
    tauf = c.derivative_filter_s
    lim = ca.DM(robot.actuators.torque_limit if robot.actuators.torque_limit is not None else [1e12] * n)
    enc = 2 * math.pi / 2 ** robot.sensors.encoder_bits
    d_base = geo["base_distance"]
    m_s, I_s = geo["mass"], geo["inertia"]
    L, w = geo["length"], geo["width"]
    rA, rB = ca.DM(geo["grasp_A"]), ca.DM(geo["grasp_B"])     # grasp points, segment frame from the centre
    dA, dB = geo["offset_A"], geo["offset_B"]                 # tip world angle = psi_seg - offset
    Kg, Dg, Kr, Dr = geo["grasp_k"], geo["grasp_d"], geo["grasp_kr"], geo["grasp_dr"]
    O = ca.DM([geo["site_x"], geo["site_y"]])
    alpha, W, Dep = geo["slant"], geo["slot_width"], geo["slot_depth"]
    kc, cc, mu, veps = geo["contact_k"], geo["contact_d"], geo["friction"], 1e-3
    xs_ax = ca.DM([math.cos(alpha), math.sin(alpha)])
    ys_ax = ca.DM([-math.sin(alpha), math.cos(alpha)])

    npar = sum(s for _, s in PARAM_LAYOUT)
    P = ca.SX.sym("P", npar)
    p, i = {}, 0
    for name, size in PARAM_LAYOUT:
        p[name] = P[i:i + size]
        i += size

    # ---- kinematics of one robot, in world terms -------------------------------------------
    def tip_world(q, qd, mirrored):
        pos = dyn.tip_fn(q)
        J = dyn.J_fn(q)
        phi = q[2] + ca.sum1(q[arm])
        v = J @ qd
        if mirrored:
            return ca.vertcat(d_base - pos[0], pos[1]), math.pi - phi, ca.vertcat(-v[0], v[1]), -v[2]
        return pos, phi, v[:2], v[2]

    def to_own(wr, mirrored):
        return ca.vertcat(-wr[0], wr[1], -wr[2]) if mirrored else wr

    def grasp(seg, segd, tip, phi, vtip, om, r_o, off):
        """Wrench on the segment (force, moment about its centre) and on the robot (world)."""
        R = _rot(seg[2])
        rw = R @ r_o
        gp = seg[:2] + rw
        gv = segd[:2] + segd[2] * ca.vertcat(-rw[1], rw[0])
        F = -Kg * (gp - tip) - Dg * (gv - vtip)                     # on the segment
        psi = seg[2] + math.pi / 2
        M = -Kr * (psi - off - phi) - Dr * (segd[2] - om)            # on the segment
        return F, M + _cross(rw, F), ca.vertcat(-F, -M)

    def contacts(seg, segd):
        """Penalty contact of the segment with the stage: force on it, moment about its centre,
        the largest single contact force, the number of active contacts."""
        R = _rot(seg[2])
        xo, yo = R[:, 0], R[:, 1]
        end = seg[:2] - (L / 2) * yo
        Ftot, Mtot, fmax, nact = ca.SX.zeros(2), 0, 0, 0

        def add(pt, pen, nrm, active):
            nonlocal Ftot, Mtot, fmax, nact
            r = pt - seg[:2]
            vp = segd[:2] + segd[2] * ca.vertcat(-r[1], r[0])
            fn = ca.fmax(0, kc * pen - cc * ca.dot(vp, nrm))
            tng = ca.vertcat(-nrm[1], nrm[0])
            ft = -mu * fn * ca.tanh(ca.dot(vp, tng) / veps)
            f = ca.if_else(active, fn * nrm + ft * tng, ca.SX.zeros(2))
            Ftot = Ftot + f
            Mtot = Mtot + _cross(r, f)
            fmax = ca.fmax(fmax, ca.norm_2(f))
            nact = nact + ca.if_else(active, 1, 0)

        inf = 1e3
        for sx in (-1.0, 1.0):                         # end corners BL, BR against the stage
            pt = end + sx * (w / 2) * xo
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
            add(pt, pen, nrm, pen < inf / 2)
        for sx in (-1.0, 1.0):                         # mouth edges ML, MR against the segment
            V = O + sx * (W / 2) * xs_ax
            rel = V - end
            u, v = ca.dot(rel, xo), ca.dot(rel, yo)
            inside = ca.logic_and(ca.logic_and(ca.fabs(u) < w / 2, v > 0), v < L)
            p_side = w / 2 - ca.fabs(u)
            p_end = v
            side = p_side < p_end
            pen = ca.if_else(side, p_side, p_end)
            nrm = ca.if_else(side, -ca.sign(u) * xo, yo)
            # the force on the segment acts at the segment's material point coinciding with V
            add(V, pen, nrm, inside)
        return Ftot, Mtot, fmax, nact

    def rhs(X, tauA, tauB):
        xA, xB, xs = X[:2 * nq], X[2 * nq:4 * nq], X[4 * nq:]
        qA, qdA, qB, qdB = xA[:nq], xA[nq:], xB[:nq], xB[nq:]
        seg, segd = xs[:3], xs[3:]
        tA, pA, vA, oA = tip_world(qA, qdA, False)
        tB, pB, vB, oB = tip_world(qB, qdB, True)
        FsA, MsA, wA = grasp(seg, segd, tA, pA, vA, oA, rA, dA)
        FsB, MsB, wB = grasp(seg, segd, tB, pB, vB, oB, rB, dB)
        Fc, Mc, fmax, nact = contacts(seg, segd)
        qddA = dyn.fd_fn(qA, qdA, ca.vertcat(ca.SX.zeros(N_VEHICLE), tauA), to_own(wA, False))
        qddB = dyn.fd_fn(qB, qdB, ca.vertcat(ca.SX.zeros(N_VEHICLE), tauB), to_own(wB, True))
        acc = ca.vertcat((FsA + FsB + Fc) / m_s + ca.DM([0.0, -g]), (MsA + MsB + Mc) / I_s)
        xdot = ca.vertcat(qdA, qddA, qdB, qddB, segd, acc)
        aux = {"wA": wA, "wB": wB, "Fc": ca.vertcat(Fc, Mc), "fmax": fmax, "nact": nact,
               "qddA": qddA, "qddB": qddB, "segdd": acc,
               "tipA": ca.vertcat(tA, pA), "tipB": ca.vertcat(tB, pB)}
        return xdot, aux

    # ---- controller state per robot -------------------------------------------------------
    sizes = [("z", 3), ("w", 3), ("thp", 3), ("lpy", _NCH), ("lpu", _NCH), ("buf", _NCH * Dn),
             ("gyp", 1), ("vel", 2), ("taup", 3), ("fty", 3), ("ftu", 3), ("ftbuf", 3 * Dn), ("zf", 3),
             ("tly", 6), ("tlu", 3), ("tbuf", 3 * Dn)]
    # the angular-acceleration tracking filter (design.sensors.thv_ddot_filter; bypassed when ideal)
    est = est_np = thv_ddot_filter(dataclasses.replace(robot.sensors, ideal=False), T)
    if est is not None:
        sizes.append(("est", est[0].shape[0]))
        est = tuple(ca.DM(m) for m in est)
    nc = sum(s for _, s in sizes)
    nplant = 4 * nq + 6
    X = ca.SX.sym("X", nplant + 2 * nc)
    t = ca.SX.sym("t")
    noise = ca.SX.sym("noise", 6)
    x = X[:nplant]

    cA, cB = split_state(X[nplant:nplant + nc], sizes), split_state(X[nplant + nc:], sizes)
    _, aux0 = rhs(x, cA["taup"], cB["taup"])
    ideal = p["ideal"]
    sel = lambda true, meas: ideal * true + (1 - ideal) * meas  # noqa: E731
    tau_acc = 1 / (2 * math.pi * robot.sensors.accel_bandwidth_hz)
    tau_gyr = 1 / (2 * math.pi * robot.sensors.gyro_bandwidth_hz)
    tau_ch = ca.DM([tau_acc, tau_acc, tau_gyr, tau_gyr])
    a_lp, b_lp = _tustin(tau_ch, T)
    a_ft, b_ft = _tustin(1 / (2 * math.pi * geo["ft_bandwidth_hz"]), T)
    lead = ca.DM(reaction_latency_s(dataclasses.replace(robot.sensors, ideal=False), T) / T)

    def controller(cs, q, qd, qdd, wr_own, nz, role):
        """One robot's sampled controller; returns (tau, next controller state, measured wrench)."""
        # vehicle-motion sensors (accelerations in the robot's own frame axes; gravity removed: idealised)
        u = ca.vertcat(qdd[0] + nz[0] + robot.sensors.accel_bias, qdd[1] + nz[1] + robot.sensors.accel_bias,
                       qd[2] + nz[2] + robot.sensors.gyro_bias, q[2])
        y = a_lp * cs["lpy"] + b_lp * (u + cs["lpu"])
        if Dn > 0:
            out, buf_next = cs["buf"][:_NCH], ca.vertcat(cs["buf"][_NCH:], y)
        else:
            out, buf_next = y, ca.SX(0, 1)
        thdd_m = (out[2] - cs["gyp"]) / T
        vel_m = math.exp(-T / _VEL_LEAK_S) * cs["vel"] + T * out[:2]
        acc_s, gyro_s, pitch_s = sel(qdd[:2], out[:2]), sel(qd[2], out[2]), sel(q[2], out[3])
        dd_m = ca.vertcat(acc_s, sel(qdd[2], thdd_m))
        d_m = ca.vertcat(sel(qd[:2], vel_m), gyro_s)
        # wrist F/T
        fy = a_ft * cs["fty"] + b_ft * (wr_own + cs["ftu"])
        if Dn > 0:
            fout, fbuf_next = cs["ftbuf"][:3], ca.vertcat(cs["ftbuf"][3:], fy)
        else:
            fout, fbuf_next = fy, ca.SX(0, 1)
        wm = sel(wr_own, fout)
        # encoders, PID states
        th = q[arm]
        theta_m = sel(th, enc * ca.floor(th / enc + 0.5))
        a_f = (2 * tauf - T) / (2 * tauf + T)
        wv = a_f * cs["w"] + 2.0 / (2 * tauf + T) * (theta_m - cs["thp"])
        qhat = ca.vertcat(0.0, 0.0, pitch_s, theta_m)
        qdhat = ca.vertcat(d_m, wv)
        Gc = dyn.G_fn(qhat)[arm]
        fv = dyn.C_fn(qhat, qdhat)[arm, :N_VEHICLE]
        # The package's reaction-aware DDC on a free vehicle (design.blocks.ddc, "DDC on a free
        # vehicle"): the own-torque reaction B tau_prev predicted through the sensor chain and removed,
        # the external acceleration predicted over the sensor latency, the current torque's reaction
        # added back algebraically.
        Hq = dyn.H_fn(qhat)
        Fv = Hq[arm, :N_VEHICLE]
        Bm = ca.solve(Hq, ca.DM.eye(nq)[:, arm])[:N_VEHICLE, :]
        # ``tly`` holds the prediction's low-pass output and the previous external acceleration with
        # its sign reversed: at rest (dd = 0) both equal ``B tau_prev``, which is how the initial state is set
        ut, yt, tout, tbuf_next = predicted_reaction(Bm, cs["taup"], cs["tly"][:3], cs["tlu"], cs["tbuf"],
                                                     a_lp[:3], b_lp[:3])
        a_m, a_hat = external_acceleration(dd_m, sel(ut, tout), -cs["tly"][3:], (1 - ideal) * lead)
        est_next = ca.SX(0, 1)
        if est is not None:
            Ae, Be, Ce, De = est
            y_est = Ce @ cs["est"] + De * a_hat[2]
            est_next = Ae @ cs["est"] + Be * a_hat[2]
            a_hat = ca.vertcat(a_hat[:2], sel(a_hat[2], y_est))
        Jt = dyn.J_fn(qhat)[:, arm].T
        if role == "master":
            thd = p["thdA"] + p["thd_rateA"] * (t - p["t0"])
            e = thd - theta_m
            z = cs["z"] + T * e
            zf = cs["zf"]
            tau = kp * e + ki * z - kd * (wv - p["thd_rateA"]) + Gc - Jt @ to_own(p["FffA"], False)
        else:
            Fd = to_own(p["FdB"], True)
            ef = Jt @ (Fd - wm)
            zf = cs["zf"] + T * ef
            z = cs["z"]
            tau = -Jt @ Fd - kfp * ef - kfi * zf - kd * (wv - p["thd_rateB"]) + Gc
        tau = ddc_torque(tau, Fv, a_hat, fv @ d_m, B=Bm, on=p["ddc"])
        tau = ca.fmin(ca.fmax(tau, -lim), lim)
        nxt = ca.vertcat(z, wv, theta_m, y, u, buf_next, out[2], vel_m, tau, fy, wr_own, fbuf_next, zf,
                         yt, -a_m, ut, tbuf_next, est_next)
        return tau, nxt, wm

    qA, qdA = x[:nq], x[nq:2 * nq]
    qB, qdB = x[2 * nq:3 * nq], x[3 * nq:4 * nq]
    tauA, nA, wmA = controller(cA, qA, qdA, aux0["qddA"], to_own(aux0["wA"], False), noise[:3], "master")
    tauB, nB, wmB = controller(cB, qB, qdB, aux0["qddB"], to_own(aux0["wB"], True), noise[3:], "slave")
    xs = x
    for _ in range(substeps):
        k1, _ = rhs(xs, tauA, tauB)
        k2, _ = rhs(xs + h / 2 * k1, tauA, tauB)
        k3, _ = rhs(xs + h / 2 * k2, tauA, tauB)
        k4, _ = rhs(xs + h * k3, tauA, tauB)
        xs = xs + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    X_next = ca.vertcat(xs, nA, nB)
    Y = ca.vertcat(t, x[:4 * nq], x[4 * nq:4 * nq + 3], x[4 * nq + 3:], tauA, tauB, aux0["wA"], aux0["wB"],
                   to_own(wmA, False), to_own(wmB, True), aux0["Fc"], aux0["fmax"], aux0["nact"],
                   aux0["segdd"], aux0["tipA"], aux0["tipB"])
    args = [X, t, noise, P]
    names = (["X", "t", "noise", "P"], ["X_next", "Y"])
    step = ca.Function("coop_step", args, [X_next, Y], *names)
    use_jit = compiler_available() if jit is None else jit
    if use_jit:
        try:
            step = compile_function(step, ("-O1",), enabled=True)  # cached library, not in the cwd
        except CompileError:  # no working compiler: the SX virtual machine
            use_jit = False
    return ChainModel(step=step, nX=X.numel(), nplant=nplant, nY=Y.numel(), dt=T, jit=use_jit,
                      cstate=sizes, maps={}, est_filter=est_np)
