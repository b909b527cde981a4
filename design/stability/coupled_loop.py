"""The sampled joint loop on the free compliant vehicle, linearised sample by sample.

The free vehicle (Eq. 2 with the suspension) about its equilibrium
(:func:`design.stability.grid.evaluate_grid`): ``H dq_dd + (dG/dq + K) dq + D dq_d =
[0; dtau]``, with the controller of :mod:`design.simulation` (``vehicle="free"``)
linearised sample by sample: the same integral and Tustin derivative filter, Tustin sensor
low-passes, whole-sample delay registers, backward-differenced gyro, attitude predictor,
and the DDC laws of :mod:`design.blocks.ddc`. A test checks its eigenvalues against
the finite-difference period map of the nonlinear simulator.

Why DDC on a free vehicle needs care: the naive law feeds ``F_v dd_meas`` into the torque,
and the torque's reaction accelerates the vehicle by ``(H^-1)_va tau``. Per sample the loop
maps the measured acceleration to itself through ``-F_v (H^-1)_va`` (its gain:
:func:`design.stability.sampled_loop.ddc_loop_gain`). The package's reaction-aware law
removes that loop; the coupled certificate is computed for it (``LoopOptions.ddc``), the
naive law's loop is reported for information.

Assembly: every signal of the controller is a linear map of ``w = [x, c, u]`` (plant
state, controller state, the torque of this sample), stacked over the N grid points as an
``(N, rows, len(w))`` array (:class:`_Signals`); the controller's next state and its torque
are read off as the blocks of :class:`design.stability.sampled_loop.SampledLoop`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

import linmodel
from linmodel.discrete import tustin_derivative, tustin_lowpass
from linmodel.dynamics import N_VEHICLE
from linmodel.latency import attitude_latency_s, lowpass_lag_s, reaction_latency_s
from linmodel.linearise import VEHICLE_DDOT

from ..blocks.ddc import ddc_mode, external_acceleration, reaction_aware_gains
from ..blocks.sensors import thv_ddot_filter
from .grid import GridData
from .sampled_loop import LoopOptions, SampledLoop, _gains, _model_pieces, zoh

__all__ = ["coupled_loop"]


def _einsum(M: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``M_k @ s_k`` for every grid point k."""
    return np.einsum("kij,kjl->kil", M, s)


@dataclass(frozen=True)
class _Plant:
    """The free vehicle and arm about equilibrium: continuous ``A`` (N, 2nq, 2nq), its ZOH
    ``Ad``, ``Bd``, and the accelerations ``dq_dd = acc_x x + acc_u dtau``."""

    A: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    acc_x: np.ndarray
    acc_u: np.ndarray


def _free_plant(data: GridData, n: int, Ts: float) -> _Plant:
    """``x = [dq, dq_dot]``, ``M = H(q_eq)``, ``dq_dd = M^-1 ([0; dtau] - (dG/dq + K) dq - D dq_dot)``."""
    nv = N_VEHICLE
    nq = n + nv
    N = data.grid.size
    Minv = np.linalg.inv(data.H_eq)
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
    return _Plant(A, Ad, Bd, acc_x, acc_u)


@dataclass(frozen=True)
class _Sensing:
    """The sensor chain as the simulator samples it.

    ideal : no filter, no delay; delay : whole-sample registers ``round(delay_s / T)``;
    attitude_lead : the attitude predictor's horizon [s]; a_lp, b_lp : Tustin low-pass
    coefficients of the channels accel x, accel y, gyro rate, attitude (None if ideal);
    hold : the accelerometer sees the torque held from the last sample (not the new one);
    predict : the reaction-aware DDC's prediction chain is present; est : the discrete
    angular-acceleration tracking filter ``(A, B, C, D)`` or None.
    """

    ideal: bool
    delay: int
    attitude_lead: float
    a_lp: np.ndarray | None
    b_lp: np.ndarray | None
    hold: bool
    predict: bool
    est: tuple | None


def _sensing(robot: linmodel.Robot, opts: LoopOptions, Ts: float, on: bool, aware: bool) -> _Sensing:
    sens = robot.sensors
    ideal = sens.ideal if opts.ideal_sensors is None else bool(opts.ideal_sensors)
    if ideal:
        D, tlat, a_lp, b_lp = 0, 0.0, None, None
    else:
        D = int(round(sens.delay_s / Ts))
        tlat = attitude_latency_s(dataclasses.replace(sens, ideal=False))
        tau_ch = np.array([lowpass_lag_s(sens.accel_bandwidth_hz)] * 2 + [lowpass_lag_s(sens.gyro_bandwidth_hz)] * 2)
        a_lp, b_lp = tustin_lowpass(tau_ch, Ts)
    # the angular-acceleration tracking filter on the fed-forward acceleration (design.blocks.sensors)
    est = thv_ddot_filter(sens, Ts) if (on and not ideal) else None
    return _Sensing(ideal, D, tlat, a_lp, b_lp, not (ideal and opts.same_sample), aware and not ideal, est)


def _controller_parts(n: int, se: _Sensing) -> list[tuple[str, int]]:
    """The controller state ``c`` part by part, in the simulator's order."""
    nv = N_VEHICLE
    parts = [("z", n), ("w", n), ("thp", n)]
    if not se.ideal:
        parts += [("lpy", 4), ("lpu", 4), ("buf", 4 * se.delay), ("gyp", 1)]
    if se.hold:
        parts += [("taup", n)]
    if se.predict:
        parts += [("tly", nv), ("tlu", nv), ("tbuf", nv * se.delay), ("aep", nv)]
    if se.est is not None:
        parts += [("est", se.est[0].shape[0])]
    return parts


@dataclass
class _Signals:
    """Linear maps of ``w = [x, c, u]`` stacked over N grid points, and the next controller
    state part by part (``nxt``) as the controller's update writes it."""

    N: int
    layout: linmodel.Layout
    nxt: dict = field(default_factory=dict)

    def zeros(self, rows: int) -> np.ndarray:
        return np.zeros((self.N, rows, self.layout.size))

    def unit(self, part: str | slice) -> np.ndarray:
        """The signal that reads ``part`` of ``w`` (a part's name or a slice of ``w``)."""
        sl = self.layout.slices[part] if isinstance(part, str) else part
        s = self.zeros(sl.stop - sl.start)
        s[:, :, sl] = np.eye(sl.stop - sl.start)
        return s


def _lowpass_and_delay(sg: _Signals, a, b, u: np.ndarray, y_part: str, u_part: str, buf_part: str,
                       delay: int) -> np.ndarray:
    """Tustin low-pass per channel (``y = a y_prev + b (u + u_prev)``), then ``delay``
    whole-sample registers; returns the delayed output."""
    k = u.shape[1]
    y = a[None, :, None] * sg.unit(y_part) + b[None, :, None] * (u + sg.unit(u_part))
    sg.nxt[y_part], sg.nxt[u_part] = y, u
    if delay == 0:
        sg.nxt[buf_part] = sg.zeros(0)
        return y
    bf = sg.layout.slices[buf_part]
    sg.nxt[buf_part] = np.concatenate([sg.unit(slice(bf.start + k, bf.stop)), y], axis=1)
    return sg.unit(slice(bf.start, bf.start + k))


def _measured(sg: _Signals, se: _Sensing, plant: _Plant, taup: np.ndarray, nq: int,
              Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """(the measured vehicle accelerations ``[x, y, theta]``, the attitude estimate) as signals.

    Raw channels: accelerometer x, y (the acceleration under the torque ``taup``), gyro rate,
    attitude; the angular acceleration is the backward difference of the delayed rate, the
    attitude is advanced by the chain's latency with the measured rate.
    """
    acc = sg.zeros(nq)
    acc[:, :, sg.layout.slices["x"]] = plant.acc_x
    acc = acc + _einsum(plant.acc_u, taup)
    raw = sg.zeros(4)
    raw[:, :2] = acc[:, :2]
    raw[:, 2, nq + 2] = 1.0
    raw[:, 3, 2] = 1.0
    if se.ideal:
        return acc[:, :N_VEHICLE], raw[:, 3:4]
    out = _lowpass_and_delay(sg, se.a_lp, se.b_lp, raw, "lpy", "lpu", "buf", se.delay)
    sg.nxt["gyp"] = out[:, 2:3]
    thdd = (out[:, 2:3] - sg.unit("gyp")) / Ts
    return np.concatenate([out[:, :2], thdd], axis=1), out[:, 3:4] + se.attitude_lead * out[:, 2:3]


def _pid_and_gravity(sg: _Signals, gains: tuple, th: np.ndarray, Gth: np.ndarray, Gv: np.ndarray,
                     pitch: np.ndarray) -> np.ndarray:
    """The simulator's PID (backward-Euler integral, Tustin derivative filter) plus gravity
    compensation ``dG/dtheta dtheta + dG/dtheta_v thv_hat`` [N m]."""
    kp, kd, ki, tf, Ts = gains
    z = sg.unit("z") - Ts * th
    a_f, b_f = tustin_derivative(tf, Ts)
    w = a_f * sg.unit("w") + b_f * (th - sg.unit("thp"))
    sg.nxt["z"], sg.nxt["w"], sg.nxt["thp"] = z, w, th
    return (-kp[None, :, None] * th + ki[None, :, None] * z - kd[None, :, None] * w
            + _einsum(Gth, th) + Gv[:, :, None] * pitch)


def _tracked(sg: _Signals, est: tuple | None, acc: np.ndarray) -> np.ndarray:
    """The tracking filter on the angular component (the simulator's ``estimate``)."""
    if est is None:
        return acc
    Ae, Be, Ce, De = est
    u = acc[:, 2:3]
    xe = sg.unit("est")
    sg.nxt["est"] = np.einsum("ij,kjl->kil", Ae, xe) + Be[None] * u
    y = np.einsum("ij,kjl->kil", Ce, xe) + De[None] * u
    return np.concatenate([acc[:, :2], y], axis=1)


def _reaction_jacobian(robot: linmodel.Robot, data: GridData, opts: LoopOptions) -> np.ndarray:
    """``d(B(q) tau_eq)/dq`` at the free equilibrium (N, 3, nq): the model's reaction matrix
    (:func:`linmodel.reaction_matrix`) moves with the measured pose while it multiplies the
    (large) equilibrium torque ``tau_eq = G_arm(q_eq)``."""
    n, nv = robot.n, N_VEHICLE
    nq = n + nv
    out = np.zeros((data.grid.size, nv, nq))
    P = data.grid.poses.shape[0]
    for j, m in enumerate(data.grid.payloads):
        sl = slice(j * P, (j + 1) * P)
        dyn_true = linmodel.derive(robot.with_payload(float(m)))
        mm = float(m) if opts.model_payload is None else float(opts.model_payload)
        dyn_m = linmodel.derive(robot.with_payload(mm))
        q, tq = ca.SX.sym("q", nq), ca.SX.sym("tau", n)
        Bt = linmodel.reaction_matrix(dyn_m.H_fn(q)) @ tq
        f = ca.Function("dBtau", [q, tq], [ca.densify(ca.jacobian(Bt, q))]).map(P)
        gq = ca.Function("Garm", [q], [dyn_true.G_fn(q)[nv:]]).map(P)
        qe = data.q_eq[sl].T
        tau_eq = gq(qe)
        out[sl] = np.asarray(f(qe, tau_eq).full()).reshape(nv, P, nq).transpose(1, 0, 2)
    return out


@dataclass(frozen=True)
class _DDCInputs:
    """What the reaction-aware DDC reads: the model's reaction matrix ``B`` (N, 3, n), the
    measured accelerations and attitude, the joint angles and the torque the sensors saw."""

    B: np.ndarray
    dd_meas: np.ndarray
    pitch: np.ndarray
    th: np.ndarray
    taup: np.ndarray


def _reaction_aware(robot: linmodel.Robot, data: GridData, opts: LoopOptions, sg: _Signals,
                    se: _Sensing, d: _DDCInputs, mode: str, Ts: float) -> np.ndarray:
    """The external acceleration the reaction-aware DDC feeds forward, plus the algebraic
    current-torque term ``B dtau + dB tau_eq`` (:func:`design.blocks.ddc.ddc_torque`)."""
    nv, nq = N_VEHICLE, robot.n + N_VEHICLE
    # the model's B moves with the measured pose, multiplying the equilibrium torque
    Jb = _reaction_jacobian(robot, data, opts)                         # (N, 3, nq)
    dqhat = sg.zeros(nq)
    dqhat[:, 2:3] = d.pitch if opts.gravity == "measured" else 0.0
    dqhat[:, nv:] = d.th
    dB_tau = _einsum(Jb, dqhat)                                        # d(B(qhat)) tau_eq
    ut = _einsum(d.B, d.taup) + dB_tau
    seen = ut if se.ideal else _lowpass_and_delay(sg, se.a_lp[:3], se.b_lp[:3], ut, "tly", "tlu", "tbuf",
                                                  se.delay)
    if se.predict:
        lead = (reaction_latency_s(dataclasses.replace(robot.sensors, ideal=False), Ts) / Ts
                if mode == "reaction" else np.zeros(nv))
        a_m, a_hat = external_acceleration(d.dd_meas, seen, sg.unit("aep"), lead[None, :, None])
        sg.nxt["aep"] = a_m
    else:
        a_hat = d.dd_meas - seen
    return _tracked(sg, se.est, a_hat) + (_einsum(d.B, sg.unit("u")) + dB_tau)


def _state_names(n: int, parts: list[tuple[str, int]], se: _Sensing) -> list[str]:
    coords = ["x_v", "y_v", "theta_v"] + [f"theta{i + 1}" for i in range(n)]
    chan = ("xv_ddot", "yv_ddot", "thv_dot", "theta_v")
    D = se.delay
    labels = {"z": [f"theta{i + 1}_int" for i in range(n)], "w": [f"theta{i + 1}_filt" for i in range(n)],
              "thp": [f"theta{i + 1}_prev" for i in range(n)], "lpy": [f"{c}_lp" for c in chan],
              "lpu": [f"{c}_raw_prev" for c in chan],
              "buf": [f"{c}_meas_z{j + 1}" for j in range(D) for c in chan], "gyp": ["thv_dot_meas_prev"],
              "taup": [f"tau{i + 1}_prev" for i in range(n)],
              "tly": [f"reaction_{c}_lp" for c in VEHICLE_DDOT], "tlu": [f"reaction_{c}_prev" for c in VEHICLE_DDOT],
              "tbuf": [f"reaction_{c}_z{j + 1}" for j in range(D) for c in VEHICLE_DDOT],
              "aep": [f"{c}_ext_prev" for c in VEHICLE_DDOT],
              "est": [f"thv_ddot_est{j + 1}" for j in range(0 if se.est is None else se.est[0].shape[0])]}
    return coords + [f"{c}_dot" for c in coords] + [s for name, _ in parts for s in labels[name]]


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
    The attitude is advanced by :func:`linmodel.latency.attitude_latency_s`. DDC per ``opts.ddc``
    (:func:`design.blocks.ddc.ddc_torque`): ``"reaction"`` adds the algebraic term
    ``F_v B dtau`` (``Mu``) and the pose-dependence of ``B`` times the equilibrium torque;
    ``"naive"`` feeds ``F_v dd_meas``; ``"off"`` none. Ideal sensors: the true acceleration under the
    held torque (``same_sample=True``: under the new one, an algebraic loop), no filter, no delay.
    """
    n, nv = robot.n, N_VEHICLE
    nq = n + nv
    N = data.grid.size
    gains = _gains(robot, opts)
    Ts = gains[4]
    mode = ddc_mode(opts.ddc)
    on, aware = mode != "off", mode in ("reaction", "reaction_lagged")
    plant = _free_plant(data, n, Ts)
    Hm, _ = _model_pieces(robot, data, opts, "eq")
    Fv_m, B_m, _ = reaction_aware_gains(Hm)
    Gth = data.dG_eq[:, nv:, nv:]                 # gravity compensation: the true model
    Gv = data.dG_eq[:, nv:, 2] if opts.gravity == "measured" else np.zeros((N, n))
    se = _sensing(robot, opts, Ts, on, aware)
    parts = _controller_parts(n, se)
    sg = _Signals(N, linmodel.Layout([("x", 2 * nq), *parts, ("u", n)]))
    th = sg.zeros(n)
    th[:, :, nv:nq] = np.eye(n)
    taup = sg.unit("taup") if se.hold else sg.unit("u")            # the torque the accelerometer sees
    dd_m, pitch = _measured(sg, se, plant, taup, nq, Ts)
    tau = _pid_and_gravity(sg, gains, th, Gth, Gv, pitch)
    if se.hold:
        sg.nxt["taup"] = sg.unit("u")
    if on:
        a_ext = (_reaction_aware(robot, data, opts, sg, se, _DDCInputs(B_m, dd_m, pitch, th, taup), mode, Ts)
                 if aware else _tracked(sg, se.est, dd_m))
        tau = tau + _einsum(Fv_m, a_ext)
    X, U = sg.layout.slices["x"], sg.layout.slices["u"]
    C = slice(X.stop, U.start)
    Fall = np.concatenate([sg.nxt[name] for name, _ in parts], axis=1)        # (N, nc, len(w))
    return SampledLoop(plant.Ad, plant.Bd, Fall[:, :, X], Fall[:, :, C], Fall[:, :, U],
                       tau[:, :, X], tau[:, :, C], tau[:, :, U], Ts, tuple(_state_names(n, parts, se)),
                       f"coupled ({mode} DDC)", plant.A)
