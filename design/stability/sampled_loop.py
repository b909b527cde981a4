"""The sampled joint loop actually used, linearised and assembled in NumPy over a grid.

Two loops, both sampled at ``robot.controller.sample_rate_hz`` with a zero-order hold
(``notes/controller_spec.md``):

``prescribed``
    The arm with the vehicle motion *prescribed* (Table 2's experiment). Continuous
    plant, deviations about ``q = [0, 0, 0, theta]`` at rest:
    ``H_M dtheta_dd + dG_arm/dtheta dtheta = dtau``. The vehicle motion and therefore the
    sensor blocks and the DDC feed-forward are *outside* this loop: they filter an
    exogenous signal (their poles, the sensor low-passes and delays, are stable by
    construction and do not depend on the pose), so the loop's states are
    ``[dtheta, dtheta_dot, z, p]``.

``coupled``
    The free, compliant vehicle (Eq. 2 with the suspension) about its equilibrium
    (:func:`design.stability_grid.evaluate_grid`): ``H dq_dd + (dG/dq + K) dq + D dq_d =
    [0; dtau]``, with the controller of :mod:`design.simulation` (``vehicle="free"``)
    linearised sample by sample (:func:`coupled_loop`: the same integral and Tustin derivative
    filter, Tustin sensor low-passes, whole-sample delay registers, backward-differenced gyro,
    attitude predictor, and the DDC law of :mod:`design.controllers`). A test checks its
    eigenvalues against the finite-difference period map of the nonlinear simulator.

Controller of the *prescribed* loop (per joint; the ZOH equivalent of
:func:`design.controllers.pid_block`, as issue 3's linear work discretised):
``z_{k+1} = z_k - Ts dtheta_k`` (integral of ``e = -dtheta``),
``p_{k+1} = a p_k + (1 - a) dtheta_k``, ``a = exp(-Ts / tau_f)`` (the derivative filter),
``dtau_k = -Kp dtheta_k + Ki z_k - Kd (dtheta_k - p_k) / tau_f + dG_arm^model/dtheta dtheta_k``.
The vehicle motion, the sensors and the DDC are outside this loop.

Why DDC on a free vehicle needs care (:mod:`design.controllers`, "DDC on a free vehicle"):
the naive law feeds ``F_v dd_meas`` into the torque, and the torque's reaction accelerates the
vehicle by ``(H^-1)_va tau``. Per sample the loop maps the measured acceleration to itself
through ``-F_v (H^-1)_va``, whose eigenvalues are ``lambda / (1 - lambda)`` with ``lambda`` those
of ``H_vv^-1 F_v^T H_M^-1 F_v`` (in [0, 1) since H > 0). An arm heavy relative to the vehicle
(``lambda`` near 1) makes this gain exceed 1 and any measurement delay then makes the loop
diverge (:func:`ddc_loop_gain`). The package's reaction-aware law removes that loop; the
coupled certificate is computed for it (``LoopOptions.ddc``), the naive law's loop is
reported for information.

All assembly is vectorised over a leading axis of N grid points: ZOH by
``scipy.linalg.expm`` of stacked block matrices, closed-loop matrices by ``matmul``,
eigenvalues by ``numpy.linalg.eigvals`` on the stack.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.linalg as sla

import linmodel
from linmodel.dynamics import N_VEHICLE

from linmodel.linearise import VEHICLE_DDOT

from ..blocks.ddc import ddc_mode, external_acceleration, reaction_aware_gains, reaction_latency_s
from ..blocks.sensors import attitude_latency_s, thv_ddot_filter
from .grid import GridData

__all__ = ["LoopOptions", "SampledLoop", "prescribed_loop", "coupled_loop", "zoh",
           "closed_loop_matrix", "broken_loop", "ddc_loop_gain"]


@dataclass(frozen=True)
class LoopOptions:
    """What the linear loop contains.

    Attributes
    ----------
    ddc : DDC in the coupled loop: True or ``"reaction"`` (the package's reaction-aware DDC,
        :mod:`design.controllers`), ``"naive"`` (Eq. 16 with the measured acceleration as it is),
        False or ``"off"``.
    model_payload : payload mass [kg] of the controller's internal model (DDC and gravity
        compensation); None = the true payload at each grid point (exact model).
    gravity : ``"measured"`` (Eq. 16's G at the measured attitude) or ``"nominal"``.
    ideal_sensors : None = ``robot.sensors.ideal``.
    kp, kd, ki : gain overrides (per joint); None = ``robot.controller``.
    """

    ddc: bool | str = True
    model_payload: float | None = None
    gravity: Literal["measured", "nominal"] = "measured"
    ideal_sensors: bool | None = None
    kp: tuple[float, ...] | None = None
    kd: tuple[float, ...] | None = None
    ki: tuple[float, ...] | None = None
    same_sample: bool = False


@dataclass(frozen=True, eq=False)
class SampledLoop:
    """A sampled loop in the form used for closing and for breaking it (stacked over N).

    Plant (ZOH): ``x+ = Ad x + Bd u_p``; controller/register states ``c+ = Fx x + Fc c + Fu u_p``;
    controller output ``u = Mx x + Mc c + Mu u_p`` (``Mu`` nonzero only with ideal
    sensors); closed loop ``u_p = u``. ``states`` names the columns of ``[x, c]``.
    ``Mx_inner`` is the part of ``Mx`` (gravity compensation) that stays closed on every
    joint when one loop is broken for its margins (:func:`broken_loop`).
    """

    Ad: np.ndarray
    Bd: np.ndarray
    Fx: np.ndarray
    Fc: np.ndarray
    Fu: np.ndarray
    Mx: np.ndarray
    Mc: np.ndarray
    Mu: np.ndarray
    Ts: float
    states: tuple[str, ...]
    kind: str
    continuous_A: np.ndarray
    Mx_inner: np.ndarray | None = None

    @property
    def A(self) -> np.ndarray:
        """Closed-loop transition matrices (N, nx + nc, nx + nc)."""
        return closed_loop_matrix(self)


def zoh(A: np.ndarray, B: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation of stacked ``(A, B)`` (N, n, n), (N, n, m): exact
    (``expm([[A, B], [0, 0]] Ts)``)."""
    N, n, _ = A.shape
    m = B.shape[2]
    M = np.zeros((N, n + m, n + m))
    M[:, :n, :n], M[:, :n, n:] = A * Ts, B * Ts
    E = sla.expm(M)
    return E[:, :n, :n], E[:, :n, n:]


def closed_loop_matrix(loop: SampledLoop) -> np.ndarray:
    """``[[Ad, 0], [Fx, Fc]] + [[Bd], [Fu]] (I - Mu)^-1 [Mx, Mc]`` for every grid point."""
    N, nx, _ = loop.Ad.shape
    nc = loop.Fc.shape[1]
    m = loop.Bd.shape[2]
    W = np.linalg.solve(np.eye(m) - loop.Mu, np.concatenate([loop.Mx, loop.Mc], axis=2))
    top = np.concatenate([loop.Ad, np.zeros((N, nx, nc))], axis=2)
    bot = np.concatenate([loop.Fx, loop.Fc], axis=2)
    return np.concatenate([top, bot], axis=1) + np.concatenate([loop.Bd, loop.Fu], axis=1) @ W


def broken_loop(loop: SampledLoop, k: int, joint: int) -> tuple[np.ndarray, ...]:
    """Loop transfer of ``joint`` broken at the plant's torque input, at grid point ``k``.

    Returns ``(A, B, C, D)`` of ``L = -u_joint / v`` (negative-feedback convention of
    ``control.stability_margins``): the plant gets ``v`` on that input, the other joints'
    loops (and DDC) stay closed. The loop is opened at the PID's output: gravity
    compensation (``loop.Mx_inner``) stays closed on every joint, so the plant seen by the
    PID is the gravity-compensated arm (opened before it, the loop would be open-loop
    unstable wherever gravity destabilises the arm, and the margins ambiguous).
    """
    Ad, Bd, Fx, Fc, Fu = loop.Ad[k], loop.Bd[k], loop.Fx[k], loop.Fc[k], loop.Fu[k]
    Mx, Mc, Mu = loop.Mx[k], loop.Mc[k], loop.Mu[k]
    m = Bd.shape[1]
    if loop.Mx_inner is not None:          # gravity compensation stays closed: part of the plant
        Gi = loop.Mx_inner[k]
        Mx = Mx - Gi
        Ad = Ad + Bd @ Gi
        Fx = Fx + Fu @ Gi
    e = np.zeros((m, 1))
    e[joint] = 1.0
    S = np.eye(m) - e @ e.T                  # u_p = S u + e v
    Minv = np.linalg.inv(np.eye(m) - Mu @ S)
    Wx, Wc, Wv = Minv @ Mx, Minv @ Mc, Minv @ Mu @ e   # u = Wx x + Wc c + Wv v
    Bp = np.vstack([Bd, Fu])
    A = np.block([[Ad, np.zeros((Ad.shape[0], Fc.shape[1]))], [Fx, Fc]]) + Bp @ S @ np.hstack([Wx, Wc])
    B = Bp @ (S @ Wv + e)
    C = -np.hstack([Wx, Wc])[joint:joint + 1]
    D = -Wv[joint:joint + 1]
    return A, B, C, D


def _gains(robot: linmodel.Robot, opts: LoopOptions) -> tuple[np.ndarray, ...]:
    c = robot.controller
    kp = np.asarray(opts.kp if opts.kp is not None else c.kp, float)
    kd = np.asarray(opts.kd if opts.kd is not None else c.kd, float)
    ki = np.asarray(opts.ki if opts.ki is not None else c.ki, float)
    return kp, kd, ki, float(c.derivative_filter_s), 1.0 / float(c.sample_rate_hz)


def _model_pieces(robot: linmodel.Robot, data: GridData, opts: LoopOptions, where: str
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(H, dG/dq) of the controller's internal model at the grid points."""
    if opts.model_payload is None:
        return (data.H_rest, data.dG_rest) if where == "rest" else (data.H_eq, data.dG_eq)
    from .grid import _pieces
    dyn = linmodel.derive(robot.with_payload(float(opts.model_payload)))
    q = np.zeros((data.grid.size, robot.n + N_VEHICLE))
    q[:, N_VEHICLE:] = data.grid.joints
    if where != "rest":
        q = data.q_eq
    H, dG, _ = _pieces(dyn, q)
    return H, dG


def _controller(n: int, kp, kd, ki, tf, Ts, N: int):
    """PID pieces acting on dtheta: z, p updates and the torque from (dtheta, z, p)."""
    a = np.exp(-Ts / tf)
    Fzp_th = np.vstack([-Ts * np.eye(n), (1 - a) * np.eye(n)])          # (2n, n) from dtheta
    Fzp_c = np.block([[np.eye(n), np.zeros((n, n))], [np.zeros((n, n)), a * np.eye(n)]])
    U_th = -np.diag(kp) - np.diag(kd) / tf                                # torque from dtheta
    U_c = np.hstack([np.diag(ki), np.diag(kd) / tf])                      # torque from z, p
    return Fzp_th, Fzp_c, np.broadcast_to(U_th, (N, n, n)).copy(), U_c


def prescribed_loop(robot: linmodel.Robot, data: GridData, opts: LoopOptions = LoopOptions()
                    ) -> SampledLoop:
    """The sampled PID + gravity compensation loop of the arm with prescribed vehicle motion.

    Continuous plant per grid point: ``x = [dtheta, dtheta_dot]``,
    ``xdot = [[0, I], [-H_M^-1 dG_arm/dtheta, 0]] x + [0; H_M^-1] dtau``.
    """
    n, nv = robot.n, N_VEHICLE
    N = data.grid.size
    kp, kd, ki, tf, Ts = _gains(robot, opts)
    HM = data.H_rest[:, nv:, nv:]
    Gth = data.dG_rest[:, nv:, nv:]
    _, dGm = _model_pieces(robot, data, opts, "rest")
    Gth_m = dGm[:, nv:, nv:]
    HMinv = np.linalg.inv(HM)
    A = np.zeros((N, 2 * n, 2 * n))
    A[:, :n, n:] = np.eye(n)
    A[:, n:, :n] = -HMinv @ Gth
    B = np.zeros((N, 2 * n, n))
    B[:, n:, :] = HMinv
    Ad, Bd = zoh(A, B, Ts)
    Fzp_th, Fzp_c, U_th, U_c = _controller(n, kp, kd, ki, tf, Ts, N)
    Sth = np.hstack([np.eye(n), np.zeros((n, n))])
    Fx = np.broadcast_to(Fzp_th @ Sth, (N, 2 * n, 2 * n)).copy()
    Fc = np.broadcast_to(Fzp_c, (N, 2 * n, 2 * n)).copy()
    Fu = np.zeros((N, 2 * n, n))
    Mx = (U_th + Gth_m) @ Sth
    Mc = np.broadcast_to(U_c, (N, n, 2 * n)).copy()
    Mu = np.zeros((N, n, n))
    names = ([f"theta{i + 1}" for i in range(n)] + [f"theta{i + 1}_dot" for i in range(n)]
             + [f"theta{i + 1}_int" for i in range(n)] + [f"theta{i + 1}_filt" for i in range(n)])
    return SampledLoop(Ad, Bd, Fx, Fc, Fu, Mx, Mc, Mu, Ts, tuple(names), "prescribed", A,
                       Gth_m @ Sth)


def _reaction_jacobian(robot: linmodel.Robot, data: GridData, opts: LoopOptions) -> np.ndarray:
    """``d(B(q) tau_eq)/dq`` at the free equilibrium (N, 3, nq): the model's reaction matrix moves
    with the measured pose while it multiplies the (large) equilibrium torque ``tau_eq = G_arm(q_eq)``."""
    import casadi as ca
    n, nv = robot.n, N_VEHICLE
    nq = n + nv
    N = data.grid.size
    out = np.zeros((N, nv, nq))
    P = data.grid.poses.shape[0]
    E = ca.DM.eye(nq)[:, nv:]
    for j, m in enumerate(data.grid.payloads):
        sl = slice(j * P, (j + 1) * P)
        dyn_true = linmodel.derive(robot.with_payload(float(m)))
        mm = float(m) if opts.model_payload is None else float(opts.model_payload)
        dyn_m = linmodel.derive(robot.with_payload(mm))
        q, tq = ca.SX.sym("q", nq), ca.SX.sym("tau", n)
        Bt = ca.solve(dyn_m.H_fn(q), E)[:nv, :] @ tq
        f = ca.Function("dBtau", [q, tq], [ca.densify(ca.jacobian(Bt, q))]).map(P)
        gq = ca.Function("Garm", [q], [dyn_true.G_fn(q)[nv:]]).map(P)
        qe = data.q_eq[sl].T
        tau_eq = gq(qe)
        J = np.asarray(f(qe, tau_eq).full()).reshape(nv, P, nq).transpose(1, 0, 2)
        out[sl] = J
    return out


def coupled_loop(robot: linmodel.Robot, data: GridData, opts: LoopOptions = LoopOptions()
                 ) -> SampledLoop:
    """The sampled loop on the free compliant vehicle, with sensors and DDC: the linearisation of
    :mod:`design.simulation`'s sampled controller (``vehicle="free"``), sample by sample.

    Plant (ZOH): ``x = [dq, dq_dot]``, ``M = H(q_eq)``,
    ``dq_dd = M^-1 ([0; dtau] - (dG/dq + K) dq - D dq_dot)``. Controller states, as the simulator
    keeps them: the integral ``z`` (backward Euler, ``z_k = z_{k-1} + T e_k``), the Tustin
    derivative filter ``w`` and the previous angle, the Tustin low-passes of the four channels
    (accelerometer x, y on the acceleration under the torque held from the last sample; gyro rate;
    attitude) and their inputs, ``round(delay_s / T)`` whole-sample registers, the previous
    delayed rate (angular acceleration = its backward difference), the previous torque, and for the
    reaction-aware DDC the prediction chain ``B tau_prev`` (the same low-passes and registers).
    The attitude is advanced by ``design.sensors.attitude_latency_s``. DDC per ``opts.ddc``
    (:func:`design.controllers.ddc_torque`): ``"reaction"`` adds the algebraic term
    ``F_v B dtau`` (``Mu``) and the pose-dependence of ``B`` times the equilibrium torque;
    ``"naive"`` feeds ``F_v dd_meas``; ``"off"`` none. Ideal sensors: the true acceleration under the
    held torque (``same_sample=True``: under the new one, an algebraic loop), no filter, no delay.
    """
    n, nv = robot.n, N_VEHICLE
    nq = n + nv
    N = data.grid.size
    kp, kd, ki, tf, Ts = _gains(robot, opts)
    sens = robot.sensors
    ideal = sens.ideal if opts.ideal_sensors is None else bool(opts.ideal_sensors)
    mode = ddc_mode(opts.ddc)
    on, aware = float(mode != "off"), float(mode in ("reaction", "reaction_lagged"))
    M = data.H_eq
    Minv = np.linalg.inv(M)
    Kt = data.dG_eq.copy()
    Kt[:, :nv, :nv] += data.K
    Dt = np.zeros((nq, nq))
    Dt[:nv, :nv] = data.D
    E = np.zeros((nq, n))
    E[nv:, :] = np.eye(n)
    acc_x = np.concatenate([-Minv @ Kt, -Minv @ Dt], axis=2)              # (N, nq, 2nq)
    acc_u = Minv @ E                                                      # (N, nq, n)
    nx = 2 * nq
    A = np.zeros((N, nx, nx))
    A[:, :nq, nq:] = np.eye(nq)
    A[:, nq:, :] = acc_x
    Bc = np.zeros((N, nx, n))
    Bc[:, nq:, :] = acc_u
    Ad, Bd = zoh(A, Bc, Ts)

    Hm, dGm = _model_pieces(robot, data, opts, "eq")
    Fv_m, B_m, _ = reaction_aware_gains(Hm)
    Gth = data.dG_eq[:, nv:, nv:]                 # gravity compensation: the true model (spec)
    Gv = data.dG_eq[:, nv:, 2] if opts.gravity == "measured" else np.zeros((N, n))
    if ideal:
        D, tlat, a_lp, b_lp = 0, 0.0, None, None
    else:
        D = int(round(sens.delay_s / Ts))
        tlat = attitude_latency_s(dataclasses.replace(sens, ideal=False))
        tau_ch = np.array([1 / (2 * np.pi * sens.accel_bandwidth_hz)] * 2 + [1 / (2 * np.pi * sens.gyro_bandwidth_hz)] * 2)
        a_lp, b_lp = (2 * tau_ch - Ts) / (2 * tau_ch + Ts), Ts / (2 * tau_ch + Ts)
    hold = not (ideal and opts.same_sample)
    pred = aware > 0 and not ideal

    # controller state layout
    layout = [("z", n), ("w", n), ("thp", n)]
    if not ideal:
        layout += [("lpy", 4), ("lpu", 4), ("buf", 4 * D), ("gyp", 1)]
    if hold:
        layout += [("taup", n)]
    if pred:
        layout += [("tly", nv), ("tlu", nv), ("tbuf", nv * D), ("aep", nv)]
    # the angular-acceleration tracking filter on the fed-forward acceleration (design.sensors)
    est = thv_ddot_filter(sens, Ts) if (on and not ideal) else None
    if est is not None:
        layout += [("est", est[0].shape[0])]
    off, k = {}, nx
    for name, size in layout:
        off[name] = slice(k, k + size)
        k += size
    nc = k - nx
    ntot = nx + nc + n
    U = slice(nx + nc, ntot)
    X = slice(0, nx)

    def sig(rows):
        return np.zeros((N, rows, ntot))

    def unit(sl, rows=None):
        s = sig(sl.stop - sl.start)
        s[:, :, sl] = np.eye(sl.stop - sl.start)
        return s

    th = sig(n)
    th[:, :, nv:nq] = np.eye(n)
    taup = unit(off["taup"]) if hold else unit(U)            # the torque the accelerometer sees
    # raw channels: accel x, y (under the held torque), gyro rate, attitude
    acc = sig(nq)
    acc[:, :, X] = acc_x
    acc = acc + np.einsum("kij,kjl->kil", acc_u, taup)
    raw = sig(4)
    raw[:, :2] = acc[:, :2]
    raw[:, 2, nq + 2] = 1.0
    raw[:, 3, 2] = 1.0
    nxt = {}
    if ideal:
        dd_m = acc[:, :nv]
        pitch = raw[:, 3:4]
    else:
        y = a_lp[None, :, None] * unit(off["lpy"]) + b_lp[None, :, None] * (raw + unit(off["lpu"]))
        nxt["lpy"], nxt["lpu"] = y, raw
        if D > 0:
            bf = off["buf"]
            out = unit(slice(bf.start, bf.start + 4))
            nxt["buf"] = np.concatenate([unit(slice(bf.start + 4, bf.stop)), y], axis=1)
        else:
            out = y
        nxt["gyp"] = out[:, 2:3]
        thdd = (out[:, 2:3] - unit(off["gyp"])) / Ts
        dd_m = np.concatenate([out[:, :2], thdd], axis=1)
        pitch = out[:, 3:4] + tlat * out[:, 2:3]
    # PID (the simulator's discretisation) + gravity compensation
    z = unit(off["z"]) - Ts * th
    a_f = (2 * tf - Ts) / (2 * tf + Ts)
    w = a_f * unit(off["w"]) + 2.0 / (2 * tf + Ts) * (th - unit(off["thp"]))
    nxt["z"], nxt["w"], nxt["thp"] = z, w, th
    tau_rest = (-kp[None, :, None] * th + ki[None, :, None] * z - kd[None, :, None] * w
                + np.einsum("kij,kjl->kil", Gth, th) + Gv[:, :, None] * pitch)
    if hold:
        nxt["taup"] = unit(U)
    def filtered(acc):
        """The tracking filter on the angular component (the simulator's ``estimate``)."""
        if est is None:
            return acc
        Ae, Be, Ce, De = est
        u = acc[:, 2:3]
        xe = unit(off["est"])
        nxt["est"] = np.einsum("ij,kjl->kil", Ae, xe) + Be[None] * u
        y = np.einsum("ij,kjl->kil", Ce, xe) + De[None] * u
        return np.concatenate([acc[:, :2], y], axis=1)

    # DDC
    tau = tau_rest
    if on:
        a_ext = dd_m
        if aware:
            # the model's B moves with the measured pose, multiplying the equilibrium torque
            Jb = _reaction_jacobian(robot, data, opts)                         # (N, 3, nq)
            dqhat = sig(nq)
            dqhat[:, 2:3] = pitch if opts.gravity == "measured" else 0.0
            dqhat[:, nv:] = th
            dB_tau = np.einsum("kij,kjl->kil", Jb, dqhat)                     # d(B(qhat)) tau_eq
            ut = np.einsum("kij,kjl->kil", B_m, taup) + dB_tau
            if ideal:
                seen = ut
            else:
                yt = a_lp[None, :3, None] * unit(off["tly"]) + b_lp[None, :3, None] * (ut + unit(off["tlu"]))
                nxt["tly"], nxt["tlu"] = yt, ut
                if D > 0:
                    tb = off["tbuf"]
                    seen = unit(slice(tb.start, tb.start + nv))
                    nxt["tbuf"] = np.concatenate([unit(slice(tb.start + nv, tb.stop)), yt], axis=1)
                else:
                    seen = yt
            if pred:
                lead = (reaction_latency_s(dataclasses.replace(sens, ideal=False), Ts) / Ts if mode == "reaction"
                        else np.zeros(nv))
                a_m, a_hat = external_acceleration(dd_m, seen, unit(off["aep"]), lead[None, :, None])
                nxt["aep"] = a_m
            else:
                a_hat = dd_m - seen
            # algebraic current-torque term: F_v (B dtau + dB tau_eq)
            cur = np.einsum("kij,kjl->kil", B_m, unit(U)) + dB_tau
            a_ext = filtered(a_hat) + cur
        else:
            a_ext = filtered(a_ext)
        tau = tau + np.einsum("kij,kjl->kil", Fv_m, a_ext)
    Fall = np.concatenate([nxt[name] for name, _ in layout], axis=1)        # (N, nc, ntot)
    Fx, Fc, Fu = Fall[:, :, X], Fall[:, :, nx:nx + nc], Fall[:, :, U]
    Mx, Mc, Mu = tau[:, :, X], tau[:, :, nx:nx + nc], tau[:, :, U]
    coords = ["x_v", "y_v", "theta_v"] + [f"theta{i + 1}" for i in range(n)]
    chan = ("xv_ddot", "yv_ddot", "thv_dot", "theta_v")
    labels = {"z": [f"theta{i + 1}_int" for i in range(n)], "w": [f"theta{i + 1}_filt" for i in range(n)],
              "thp": [f"theta{i + 1}_prev" for i in range(n)], "lpy": [f"{c}_lp" for c in chan],
              "lpu": [f"{c}_raw_prev" for c in chan],
              "buf": [f"{c}_meas_z{j + 1}" for j in range(D) for c in chan], "gyp": ["thv_dot_meas_prev"],
              "taup": [f"tau{i + 1}_prev" for i in range(n)],
              "tly": [f"reaction_{c}_lp" for c in VEHICLE_DDOT], "tlu": [f"reaction_{c}_prev" for c in VEHICLE_DDOT],
              "tbuf": [f"reaction_{c}_z{j + 1}" for j in range(D) for c in VEHICLE_DDOT],
              "aep": [f"{c}_ext_prev" for c in VEHICLE_DDOT],
              "est": [f"thv_ddot_est{j + 1}" for j in range(0 if est is None else est[0].shape[0])]}
    names = coords + [f"{c}_dot" for c in coords] + [s for name, _ in layout for s in labels[name]]
    return SampledLoop(Ad, Bd, Fx, Fc, Fu, Mx, Mc, Mu, Ts, tuple(names), f"coupled ({mode} DDC)", A)


def ddc_loop_gain(data: GridData, model_H: np.ndarray | None = None) -> np.ndarray:
    """Spectral radius of the per-sample DDC self-loop ``-F_v^model (H^-1)_va`` at every grid point.

    ``H`` is the true inertia at the free vehicle's equilibrium (``data.H_eq``) and
    ``F_v^model = model_H[:, 3:, :3]`` (default the true model). With an exact model the
    eigenvalues are ``lambda / (1 - lambda)``, ``lambda = eig(H_vv^-1 F_v^T H_M^-1 F_v)``.
    Above 1, the DDC loop through the vehicle's reaction amplifies itself every sample: a
    delayed (causal) measurement of the acceleration makes the coupled loop diverge.
    """
    nv = N_VEHICLE
    H = data.H_eq
    Hm = H if model_H is None else model_H
    Hinv = np.linalg.inv(H)
    G = -Hm[:, nv:, :nv] @ Hinv[:, :nv, nv:]
    return np.abs(np.linalg.eigvals(G)).max(axis=1)
