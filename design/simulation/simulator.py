"""Nonlinear time-domain simulation under the sampled joint controller with DDC (paper Eqs. 2, 15, 16).

The plant is the full nonlinear model of :func:`linmodel.derive` (its ``HCG_fn``, ``J_fn``,
``energy_fn`` functions; no second copy of the dynamics). Two vehicle modes:

- ``"prescribed"`` (Table 2): ``d(t) = [x_v, y_v, theta_v](t)`` is imposed and the arm rows of
  Eq. 2 are integrated,
  ``H_M thdd = tau - F_v(q) dd - (C(q, qd) qd)_arm - s(t) G_arm(q) + (J^T F)_arm``;
- ``"free"``: the whole of Eq. 2 with the suspension ``S`` (cooperative task, coupled checks).

``s(t) = cos(roll(t))`` scales the in-plane gravity: the arm works in the vehicle's longitudinal
plane, the pitch is the in-plane rotation ``theta_v`` and the roll tilts that plane (the reading of
the paper's "roll 11 deg, pitch 2 deg" chosen for Table 2; ``roll = 0`` gives plain Eq. 2).

Controller (``notes/controller_spec.md``, Eq. 16 with the integral action of Table 1), per joint::

    tau = Kp e + Ki int(e) - Kd w + s_hat G_arm(qhat)
          + [DDC] F_v^model(qhat) dd_meas + f_v^model(qhat, qdhat) d_meas,
    e = theta_d - theta_meas,   w = s/(tau_f s + 1) theta_meas,
    qhat = [0, 0, thv_hat, theta_meas],   s_hat = cos(roll_hat),

clipped to ``robot.actuators.torque_limit``. ``f_v d`` is the vehicle-velocity columns of the arm
rows of ``C(qhat, qdhat)`` times the measured vehicle velocity. The DDC's model may carry another
payload mass (``model_payload_kg``); ``H`` and ``C`` are affine in the payload mass, so its ``F_v``
and ``f_v`` are evaluated exactly as ``X(0) + m (X(1) - X(0))`` from ``linmodel.derive`` of the robot
with a 0 kg and a 1 kg payload. Gravity compensation uses the robot's own (exact) model.

Sampled mode (default), at ``robot.controller.sample_rate_hz`` with zero-order hold:

- joint encoders quantised to ``2 pi / 2**encoder_bits`` (round to nearest);
- accelerometer (vehicle x, y acceleration, world axes, gravity removed: idealised), gyro
  (``thv_dot``) with white noise of the given one-sided density (per-sample standard deviation
  ``density * sqrt(fs / 2)``, drawn from a ``numpy.random.Generator``) and bias, then a first-order
  low-pass (Tustin) at ``accel_bandwidth_hz`` / ``gyro_bandwidth_hz``, then an exact whole-sample
  delay ``round(delay_s * fs)``;
- ``thv_ddot``: backward difference of the delayed, filtered gyro rate, then (``sensors.thv_ddot_estimator =
  "tracking"``, an option) the latency-compensated tracking filter of :mod:`design.sensors`
  (:func:`design.sensors.thv_ddot_filter`, Tustin at the sample rate; in the continuous mode its
  continuous form). On a free vehicle it filters the angular component of the reaction-aware law's
  external acceleration (the filter is linear, so that equals filtering the measurement and the
  predicted reaction alike), and its numerator replaces that component's first-order lead
  (:func:`design.controllers.reaction_latency_s` is 0 there); vehicle linear velocity: the
  delayed accelerometer integrated with a 100 s leak (so a bias does not grow without bound);
- attitude ``thv_hat`` and ``roll_hat``: the true angles through the gyro's low-pass and delay
  (an inclinometer/gyro fusion idealised), no noise; with ``sensors.attitude_prediction`` (issue 3's
  predictor, :func:`design.sensors.attitude_latency_s`) advanced by the chain's latency
  ``T_lat = delay + 1/(2 pi f_gyro)``: ``thv_hat = thv_meas + T_lat thv_dot_meas``, and likewise
  ``roll_hat`` with the roll rate taken as the difference of the roll channel (a roll gyro idealised);
- PID: backward-Euler integral, Tustin derivative filter; the torque computed from the samples at
  ``t_k`` is held over ``[t_k, t_k + T)`` (no extra computation delay beyond ``delay_s``).

Continuous mode (``sampled=False``): the controller acts at every integrator stage; the integral,
derivative filter and sensor low-passes are ODE states; the delay is a first-order Pade
approximation (as in the linear model); no noise and no encoder quantisation.

``ideal`` sensors bypass everything (true, instantaneous vehicle motion and joint angles).

Free vehicle: the accelerometer reads the vehicle acceleration under the torque held from the
previous sample (sampled mode) or under zero joint torque (continuous mode: the algebraic loop
``tau -> vehicle acceleration -> DDC -> tau`` is broken there). With the vehicle free, the
measured acceleration contains the vehicle's reaction to the arm's own torques, and the DDC law
matters (:mod:`design.controllers`, "DDC on a free vehicle"):

- ``ddc=True`` / ``"reaction"`` (default): the reaction-aware DDC,
  ``tau = (I - F_v B)^-1 (tau_rest + F_v (dd_meas - filtered(B tau_prev)) + f_v d_meas)`` with
  ``B = (H^-1)[vehicle, arm]`` of the DDC's model at the measured pose, the prediction
  ``B tau_prev`` through the same Tustin low-passes and whole-sample delay as the sensors
  (:func:`design.controllers.predicted_reaction`; with ideal sensors unfiltered). In the
  continuous mode the accelerometer already excludes the reaction, so only the algebraic term
  is applied. Stable on the paper's robot (``tests/test_coupled_ddc.py``).
- ``"naive"``: Eq. 16 as printed, ``tau_rest + F_v dd_meas + f_v d_meas``. For the paper's robot
  this sampled loop diverges (period-map eigenvalue about 2.8 near 240 Hz with the default
  sensors); kept to show it. Not available in the continuous free mode (no causal measurement
  of the torque's own reaction exists there).

With a prescribed vehicle the base's motion does not respond to the arm (``B = 0``) and both laws
are Eq. 16's; without DDC the free-vehicle loop is stable.

Integration: classical RK4 with ``substeps`` fixed steps per control period, the whole closed-loop
period (controller update + RK4 sub-steps) one CasADi ``Function``, run over chunks with
``mapaccum`` (jit-compiled with the system C compiler where one works, cached per robot and
structure; the SX virtual machine otherwise). Accuracy is stated by :func:`step_halving_error`
(the same run with twice the sub-steps) and checked along every run by an energy balance:
``E(t) - E(0) - W(t)``, with ``E = T + s V_g`` (+ suspension in the free mode) and ``W`` the work
of the joint torques, tip force, vehicle drive (prescribed), suspension damping (free) and the
time-varying gravity, integrated by the same RK4 stages (``SimulationResult.energy_residual``).
"""

from __future__ import annotations

import atexit
import dataclasses
import math
import threading
from dataclasses import dataclass, field
from typing import Callable, Sequence

import casadi as ca
import numpy as np

import linmodel
from linmodel import N_VEHICLE
from linmodel import CompileError, compile_function, compiler_available

from ..blocks.ddc import ddc_mode, ddc_torque, external_acceleration, predicted_reaction, reaction_latency_s
from ..blocks.sensors import attitude_latency_s, estimator_latency_s, thv_ddot_filter, tracking_filter

__all__ = ["BaseMotion", "SimulationOptions", "SimulationResult", "Simulator", "simulator", "simulate",
           "steady_amplitude", "step_halving_error", "jit_available"]

#: Channels of the vehicle-motion sensors: accel x, accel y, gyro rate, pitch (theta_v), roll.
_NCH = 5
_VEL_LEAK_S = 100.0
_UNLIMITED = 1e12


@dataclass(frozen=True)
class BaseMotion:
    """Prescribed sinusoidal vehicle motion (Table 2).

    ``theta_v = pitch sin(w t + phase)`` about ``centre`` (vehicle frame, from the CG, fixed in the
    world), plus translations ``x, y sin(w t + phase)``; ``roll = roll sin(w t + phase)`` scales the
    in-plane gravity by ``cos(roll)``. Angles in rad, lengths in m, frequency in Hz.
    """

    frequency_hz: float = 0.0
    pitch_rad: float = 0.0
    roll_rad: float = 0.0
    x_m: float = 0.0
    y_m: float = 0.0
    centre_m: tuple[float, float] = (0.0, 0.0)
    phase_rad: float = 0.0

    def vector(self) -> np.ndarray:
        return np.array([2 * np.pi * self.frequency_hz, self.pitch_rad, self.roll_rad, self.x_m, self.y_m,
                         self.centre_m[0], self.centre_m[1], self.phase_rad], dtype=float)

    @property
    def period_s(self) -> float:
        return 1.0 / self.frequency_hz if self.frequency_hz > 0 else math.inf


_N_MOTION = 8
_AMP_INDEX = [1, 2, 3, 4]   # pitch, roll, x, y within the motion vector


@dataclass(frozen=True)
class SimulationOptions:
    """Run-time settings of a simulation (none of these recompiles anything).

    ``ideal``: None = the robot file's ``sensors.ideal``. ``model_payload_kg``: the payload mass in
    the DDC's model (None = the robot's, an exact model). ``gravity_attitude``: ``"measured"``
    (qhat uses thv_hat and roll_hat) or ``"nominal"`` (thv_hat = 0, roll_hat = 0).
    ``attitude_prediction``: None = the robot file's ``sensors.attitude_prediction``.
    ``ddc``: True or ``"reaction"`` (the package's DDC: reaction-aware on a free vehicle), ``"naive"``
    (Eq. 16 with the measured acceleration as it is), False or ``"off"``.
    ``noise``, ``accel_noise``, ``gyro_noise``: scales of the robot file's noise densities (all, the
    accelerometer's, the gyro's; 0 = none). ``torque_limits``: apply
    ``robot.actuators.torque_limit``. ``quantise``: encoder quantisation.
    """

    ddc: bool | str = True
    ideal: bool | None = None
    model_payload_kg: float | None = None
    gravity_attitude: str = "measured"
    attitude_prediction: bool | None = None
    noise: float = 1.0
    accel_noise: float = 1.0
    gyro_noise: float = 1.0
    bias: bool = True
    torque_limits: bool = True
    quantise: bool = True
    setpoint: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        ddc_mode(self.ddc)   # validates: True/"reaction", "naive", False/"off"
        if self.gravity_attitude not in ("measured", "nominal"):
            raise ValueError(f"gravity_attitude must be 'measured' or 'nominal' (got {self.gravity_attitude!r})")
        for name in ("noise", "accel_noise", "gyro_noise"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0 (got {getattr(self, name)})")


@dataclass
class SimulationResult:
    """Arrays of one run, sampled at the control instants ``t_k`` (the state at ``t_k``, the torque
    held over ``[t_k, t_k + T)``).

    ``q``, ``qd``: (N, nq); ``tau``: (N, n) applied (after limits); ``tip``: (N, 2) world [m];
    ``error``: (N, 2) tip relative to the vehicle in the vehicle frame minus its nominal value [m];
    ``error_world``: (N, 2) tip world position minus its nominal world position [m];
    ``saturated``: (N,) bool, any joint at its limit; ``energy_residual``: (N,) ``E - E0 - W`` [J];
    ``energy_scale``: the integral of |power| plus max |E - E0| [J] (to make the residual relative).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    tip: np.ndarray
    error: np.ndarray
    error_world: np.ndarray
    saturated: np.ndarray
    energy_residual: np.ndarray
    energy_scale: float
    final_state: np.ndarray
    dt: float
    options: SimulationOptions
    motion: BaseMotion

    @property
    def relative_energy_residual(self) -> float:
        """max |E - E0 - W| / (integral of |power| + max |E - E0|): a dimensionless integrator check."""
        return float(np.max(np.abs(self.energy_residual)) / max(self.energy_scale, 1e-300))


def jit_available() -> bool:
    """True where CasADi's ``shell`` compiler (the system ``gcc``/``cc``) builds a function."""
    return compiler_available()


def _tustin_lp(tau, T):
    """Coefficients (a, b) of the Tustin first-order low-pass y_k = a y_{k-1} + b (u_k + u_{k-1})."""
    return (2 * tau - T) / (2 * tau + T), T / (2 * tau + T)



def split_state(v, sizes: Sequence[tuple[str, int]]) -> dict:
    """Named slices of a stacked state vector laid out as ``[(name, size), ...]`` (CasADi or NumPy)."""
    out, i = {}, 0
    for name, size in sizes:
        out[name] = v[i:i + size]
        i += size
    return out

class Simulator:
    """The compiled closed loop of one robot and one structure (vehicle mode, sampling, sub-steps).

    Build with :func:`simulator` (cached). ``run`` is cheap; everything that would change the
    compiled graph is fixed here: ``vehicle`` ("prescribed" or "free"), ``sampled``, ``substeps``,
    the sensor delay in whole samples, and ``chunk`` (steps per ``mapaccum`` call).
    """

    def __init__(self, robot: linmodel.Robot, vehicle: str = "prescribed", sampled: bool = True,
                 substeps: int = 2, chunk: int = 2000, jit: bool | None = None,
                 dynamics: linmodel.Dynamics | None = None):
        if vehicle not in ("prescribed", "free"):
            raise ValueError(f"vehicle must be 'prescribed' or 'free' (got {vehicle!r})")
        if substeps < 1:
            raise ValueError(f"substeps must be >= 1 (got {substeps})")
        self.robot, self.vehicle, self.sampled, self.substeps, self.chunk = robot, vehicle, sampled, substeps, chunk
        self.dyn = dynamics if dynamics is not None else linmodel.derive(robot)
        self._dyn0 = linmodel.derive(robot.with_payload(0.0))
        self._dyn1 = linmodel.derive(robot.with_payload(1.0))
        n, nq = robot.n, robot.n + N_VEHICLE
        self.n, self.nq = n, nq
        self.dt = 1.0 / robot.controller.sample_rate_hz
        self.delay_samples = int(round(robot.sensors.delay_s / self.dt)) if sampled else 0
        self.jit = jit_available() if jit is None else jit
        self._build()

    # -- parameters ------------------------------------------------------------------------------
    def _param_layout(self) -> list[tuple[str, int]]:
        n = self.n
        return [("motion", _N_MOTION), ("ddc", 1), ("aware", 1), ("lead", N_VEHICLE), ("ideal", 1), ("gatt", 1), ("m_model", 1), ("enc", 1),
                ("abias", 1), ("gbias", 1), ("tlim", n), ("thd", n), ("kp", n), ("kd", n), ("ki", n),
                ("tauf", 1), ("abw", 1), ("gbw", 1), ("tlat", 1)]

    def params(self, motion: BaseMotion, options: SimulationOptions) -> np.ndarray:
        """The run-time parameter vector for ``motion`` and ``options``."""
        r = self.robot
        ideal = r.sensors.ideal if options.ideal is None else options.ideal
        m_model = r.payload.mass if options.model_payload_kg is None else options.model_payload_kg
        lim = r.actuators.torque_limit
        tlim = np.full(self.n, _UNLIMITED) if (lim is None or not options.torque_limits) else np.array(lim)
        thd = r.nominal_joints if options.setpoint is None else np.asarray(options.setpoint, dtype=float)
        enc = 2 * np.pi / 2 ** r.sensors.encoder_bits if (options.quantise and self.sampled) else 0.0
        bias = 1.0 if options.bias else 0.0
        predict = r.sensors.attitude_prediction if options.attitude_prediction is None else options.attitude_prediction
        tlat = attitude_latency_s(dataclasses.replace(r.sensors, ideal=bool(ideal), attitude_prediction=predict))
        mode = ddc_mode(options.ddc)
        if mode == "naive" and self.vehicle == "free" and not self.sampled:
            raise ValueError("ddc='naive' needs the sampled mode on a free vehicle (the continuous mode has no "
                             "causal measurement of the torque's own reaction)")
        aware = mode in ("reaction", "reaction_lagged")
        lead = (reaction_latency_s(dataclasses.replace(r.sensors, ideal=bool(ideal)), self.dt) / self.dt
                if (mode == "reaction" and self.sampled) else np.zeros(N_VEHICLE))
        vals = {"motion": motion.vector(), "ddc": float(mode != "off"), "aware": float(aware), "lead": lead,
                "ideal": float(ideal),
                "gatt": 1.0 if options.gravity_attitude == "measured" else 0.0, "m_model": m_model,
                "enc": enc, "abias": bias * r.sensors.accel_bias, "gbias": bias * r.sensors.gyro_bias,
                "tlim": tlim, "thd": thd, "kp": r.controller.kp, "kd": r.controller.kd, "ki": r.controller.ki,
                "tauf": r.controller.derivative_filter_s, "abw": r.sensors.accel_bandwidth_hz,
                "gbw": r.sensors.gyro_bandwidth_hz, "tlat": tlat}
        return np.concatenate([np.atleast_1d(np.asarray(vals[k], dtype=float)) for k, _ in self._param_layout()])

    # -- symbolic building blocks --------------------------------------------------------------
    def _split_params(self, P):
        out, i = {}, 0
        for name, size in self._param_layout():
            out[name] = P[i:i + size]
            i += size
        return out

    @staticmethod
    def _motion(t, pm):
        """q_v, qd_v, qdd_v, roll(t) and d roll/dt for the sinusoidal motion (SX in t)."""
        w, pitch, roll, ax, ay, cx, cy, ph = (pm[i] for i in range(_N_MOTION))
        sn = ca.sin(w * t + ph)
        th = pitch * sn
        c = ca.vertcat(cx, cy)
        rot = ca.vertcat(ca.horzcat(ca.cos(th), -ca.sin(th)), ca.horzcat(ca.sin(th), ca.cos(th)))
        pos = c - rot @ c + ca.vertcat(ax, ay) * sn
        qv = ca.vertcat(pos, th)
        r = roll * sn
        qdv = ca.jacobian(qv, t)
        qddv = ca.jacobian(qdv, t)
        return qv, qdv, qddv, r, ca.jacobian(r, t)

    def _build(self) -> None:
        dyn, n, nq, T = self.dyn, self.n, self.nq, self.dt
        robot = self.robot
        arm = slice(N_VEHICLE, nq)
        Mg = robot.total_mass * robot.world.gravity
        K, Dm = (ca.DM(m) for m in robot.vehicle.planar_matrices())
        npar = sum(s for _, s in self._param_layout())
        P = ca.SX.sym("P", npar)
        p = self._split_params(P)

        # Motion as an SX function of t (derivatives by AD).
        ts = ca.SX.sym("t")
        pm = ca.SX.sym("pm", _N_MOTION)
        mot = ca.Function("motion", [ts, pm], list(self._motion(ts, pm)))

        def plant(t, x, tau, F3):
            """xdot of the plant and the power P entering E = T + s V_g (+ suspension)."""
            q, qd = x[:nq], x[nq:]
            qv, qdv, qddv, r, rd = mot(t, p["motion"])
            s, sdot = ca.cos(r), -ca.sin(r) * rd
            if self.vehicle == "prescribed":
                q = ca.vertcat(qv, q[arm])
                qd = ca.vertcat(qdv, qd[arm])
            H, Cqd, G = dyn.HCG_fn(q, qd)
            JF = dyn.J_fn(q).T @ F3
            T_kin, V = dyn.energy_fn(q, qd)
            Vg = V - 0.5 * ca.dot(q[:3], K @ q[:3]) + Mg * q[1]
            if self.vehicle == "prescribed":
                rhs = tau - H[arm, :N_VEHICLE] @ qddv - Cqd[arm] - s * G[arm] + JF[arm]
                qdd = ca.vertcat(qddv, ca.solve(H[arm, arm], rhs))
                Qv = (H @ qdd + Cqd + s * G)[:N_VEHICLE]
                power = ca.dot(qd[arm], tau + JF[arm]) + ca.dot(qdv, Qv) + sdot * Vg
            else:
                S = -K @ q[:3] - Dm @ qd[:3] + s * ca.DM([0.0, Mg, 0.0])
                Q = ca.vertcat(S, tau) + JF - Cqd - s * G
                qdd = ca.solve(H, Q)
                power = (ca.dot(qd[arm], tau) + ca.dot(qd, JF) - ca.dot(qd[:3], Dm @ qd[:3])
                         + sdot * (Vg - Mg * q[1]))
            return ca.vertcat(qd, qdd), power, qdd

        def energy(t, x):
            q, qd = x[:nq], x[nq:]
            _, _, _, r, _ = mot(t, p["motion"])
            s = ca.cos(r)
            T_kin, V = dyn.energy_fn(q, qd)
            spring = 0.5 * ca.dot(q[:3], K @ q[:3])
            Vg = V - spring + Mg * q[1]
            if self.vehicle == "prescribed":
                return T_kin + s * Vg
            return T_kin + s * Vg + spring - s * Mg * q[1]

        free = self.vehicle == "free"
        E_arm = ca.DM.eye(nq)[:, arm]

        def model_terms(qhat, qdhat, m):
            """F_v, f_v and (free vehicle) the reaction matrix B of the DDC's model at qhat."""
            H0, H1 = self._dyn0.H_fn(qhat), self._dyn1.H_fn(qhat)
            C0, C1 = self._dyn0.C_fn(qhat, qdhat), self._dyn1.C_fn(qhat, qdhat)
            Hm, Cm = H0 + m * (H1 - H0), C0 + m * (C1 - C0)
            B = ca.solve(Hm, E_arm)[:N_VEHICLE, :] if free else None
            return Hm[arm, :N_VEHICLE], Cm[arm, :N_VEHICLE], B

        def measured_qhat(theta_m, pitch_m):
            return ca.vertcat(0.0, 0.0, p["gatt"] * pitch_m, theta_m)

        def estimate(accel, est):
            """The angular acceleration through the tracking filter (ideal sensors: bypassed).
            Returns ``(accel, est_next)``: the next state (sampled) or its derivative (continuous)."""
            if est is None or self._est is None:
                return accel, ca.SX(0, 1)
            Ae, Be, Ce, De = self._est
            u = accel[2]
            y = Ce @ est + De * u
            return ca.vertcat(accel[:2], p["ideal"] * u + (1 - p["ideal"]) * y), Ae @ est + Be * u

        def law(theta_m, e, z, w, pitch_m, roll_m, dd_m, d_m, gyro_m, pred=None, est=None):
            """Eq. 16 with integral action, gravity compensation and DDC; then the torque limits.

            ``pred``: None (prescribed vehicle: ``B = 0``, naive = reaction-aware), ``"measured"``
            (continuous free vehicle: the measurement already excludes the reaction, only the
            algebraic term), or ``(cs, sel, a, b)`` (sampled free vehicle: the prediction
            ``B tau_prev`` through the sensor chain, :func:`design.controllers.predicted_reaction`).
            ``est``: the tracking filter's state (None: no filter).
            Returns ``(tau, sat, (u, y, buffer_next, a_m), est_next)`` of the prediction chain.
            """
            gatt = p["gatt"]
            qhat = measured_qhat(theta_m, pitch_m)
            s_hat = gatt * ca.cos(roll_m) + (1 - gatt)
            Gc = s_hat * dyn.G_fn(qhat)[arm]
            qdhat = ca.vertcat(d_m[:2], gyro_m, w)
            Fv, fv, B = model_terms(qhat, qdhat, p["m_model"])
            tau_rest = p["kp"] * e + p["ki"] * z - p["kd"] * w + Gc
            chain = (ca.SX.zeros(N_VEHICLE), ca.SX.zeros(N_VEHICLE), ca.SX.zeros(N_VEHICLE * D),
                     ca.SX.zeros(N_VEHICLE))
            accel = dd_m
            if pred is None:
                B = None
            elif not isinstance(pred, str):
                c_, sel_, a_, b_ = pred
                ut, yt, tout, tbuf_next = predicted_reaction(B, c_["taup"], c_["tly"], c_["tlu"], c_["tbuf"], a_, b_)
                a_m, a_hat = external_acceleration(dd_m, sel_(ut, tout), c_["aep"], p["lead"])
                accel = p["aware"] * a_hat + (1 - p["aware"]) * dd_m
                chain = (ut, yt, tbuf_next, a_m)
            accel, est_next = estimate(accel, est)
            tau = ddc_torque(tau_rest, Fv, accel, fv @ d_m, B=B, on=p["ddc"], aware=p["aware"])
            lim = p["tlim"]
            tau_c = ca.fmin(ca.fmax(tau, -lim), lim)
            sat = ca.mmax(ca.fabs(tau) >= lim)
            return tau_c, sat, chain, est_next

        def true_signals(t, x, tau_prev, F3):
            q, qd = x[:nq], x[nq:]
            qv, qdv, qddv, r, _ = mot(t, p["motion"])
            if self.vehicle == "prescribed":
                return qddv[:2], qdv[2], qv[2], r, qddv[2], qdv[:2]
            _, _, qdd = plant(t, x, tau_prev, F3)
            return qdd[:2], qd[2], q[2], r, qdd[2], qd[:2]

        def outputs(t, x, tau, sat, Ek, W):
            q, qd = x[:nq], x[nq:]
            if self.vehicle == "prescribed":
                qv, qdv, _, _, _ = mot(t, p["motion"])
                q = ca.vertcat(qv, q[arm])
                qd = ca.vertcat(qdv, qd[arm])
            tip = dyn.tip_fn(q)
            c, s_ = ca.cos(q[2]), ca.sin(q[2])
            rel = tip - q[:2]
            rel_v = ca.vertcat(c * rel[0] + s_ * rel[1], -s_ * rel[0] + c * rel[1])
            return ca.vertcat(t, q, qd, tau, tip, rel_v, tip, sat, Ek, W)

        x = ca.SX.sym("x", 2 * nq)
        t = ca.SX.sym("t")
        F3 = ca.SX.sym("F", 3)
        noise = ca.SX.sym("noise", 3)
        h = T / self.substeps
        D = self.delay_samples
        thd = p["thd"]
        # the angular-acceleration estimator (design.sensors: one definition), built for non-ideal
        # sensors and bypassed at run time when they are ideal
        sens_est = dataclasses.replace(robot.sensors, ideal=False)
        if robot.sensors.thv_ddot_estimator != "tracking":
            self._est = None
        elif self.sampled:
            self._est = tuple(ca.DM(m) for m in thv_ddot_filter(sens_est, T))
        else:
            self._est = tuple(ca.DM(m) for m in tracking_filter(sens_est.estimator_bandwidth_hz,
                                                                estimator_latency_s(sens_est)))
        ne = 0 if self._est is None else 3

        if self.sampled:
            # controller state: z, w, theta_prev, lp_y, lp_u, delay buffer, gyro_prev, vel, tau_prev, W, |P| int, E0
            sizes = [("z", n), ("w", n), ("thp", n), ("lpy", _NCH), ("lpu", _NCH), ("buf", _NCH * D),
                     ("gyp", 1), ("rlp", 1), ("vel", 2), ("taup", n),
                     # the reaction-aware DDC's prediction B tau_prev through the sensor chain
                     ("tly", N_VEHICLE), ("tlu", N_VEHICLE), ("tbuf", N_VEHICLE * D), ("aep", N_VEHICLE),
                     ("est", ne)]
        else:
            # z, xi (derivative filter), lp (5), pade (5)
            sizes = [("z", n), ("xi", n), ("lpy", _NCH), ("pade", _NCH if robot.sensors.delay_s > 0 else 0),
                     ("vel", 2), ("est", ne)]
        sizes += [("W", 1), ("absP", 1), ("E0", 1)]
        self._cstate = sizes
        nc = sum(s for _, s in sizes)
        xc = ca.SX.sym("xc", nc)

        def split(v):
            return split_state(v, sizes)

        cs = split(xc)
        taus_bw = 1.0 / (2 * np.pi * p["abw"]), 1.0 / (2 * np.pi * p["gbw"])
        tau_ch = ca.vertcat(taus_bw[0], taus_bw[0], taus_bw[1], taus_bw[1], taus_bw[1])
        ideal = p["ideal"]

        if self.sampled:
            acc, gyro, pitch, roll, thdd_true, vel_true = true_signals(t, x, cs["taup"], F3)
            u = ca.vertcat(acc + noise[:2] + p["abias"], gyro + noise[2] + p["gbias"], pitch, roll)
            a_lp, b_lp = _tustin_lp(tau_ch, T)
            y = a_lp * cs["lpy"] + b_lp * (u + cs["lpu"])
            if D > 0:
                buf = cs["buf"]
                out = buf[:_NCH]
                buf_next = ca.vertcat(buf[_NCH:], y)
            else:
                out, buf_next = y, ca.SX(0, 1)
            thdd_m = (out[2] - cs["gyp"]) / T
            leak = math.exp(-T / _VEL_LEAK_S)
            vel_m = leak * cs["vel"] + T * out[:2]
            sel = lambda true, meas: ideal * true + (1 - ideal) * meas  # noqa: E731
            acc_s, gyro_s = sel(acc, out[:2]), sel(gyro, out[2])
            roll_rate_m = (out[4] - cs["rlp"]) / T
            pitch_s = sel(pitch, out[3] + p["tlat"] * out[2])
            roll_s = sel(roll, out[4] + p["tlat"] * roll_rate_m)
            thdd_s, vel_s = sel(thdd_true, thdd_m), sel(vel_true, vel_m)
            theta = x[N_VEHICLE:nq]
            enc = p["enc"]
            quant = ca.if_else(enc > 0, enc * ca.floor(theta / ca.fmax(enc, 1e-300) + 0.5), theta)
            theta_m = sel(theta, quant)
            e = thd - theta_m
            z = cs["z"] + T * e
            a_f = (2 * p["tauf"] - T) / (2 * p["tauf"] + T)
            w = a_f * cs["w"] + 2.0 / (2 * p["tauf"] + T) * (theta_m - cs["thp"])
            dd_m = ca.vertcat(acc_s, thdd_s)
            d_m = ca.vertcat(vel_s, gyro_s)
            pred = (cs, sel, a_lp[:N_VEHICLE], b_lp[:N_VEHICLE]) if free else None
            tau, sat, (ut, yt, tbuf_next, a_m), est_next = law(theta_m, e, z, w, pitch_s, roll_s, dd_m, d_m, gyro_s,
                                                               pred, cs["est"])
            # plant over one period, torque held
            xs, W, absP = x, cs["W"], cs["absP"]
            Ek = energy(t, x)
            for i in range(self.substeps):
                ti = t + i * h
                k1, p1, _ = plant(ti, xs, tau, F3)
                k2, p2, _ = plant(ti + h / 2, xs + h / 2 * k1, tau, F3)
                k3, p3, _ = plant(ti + h / 2, xs + h / 2 * k2, tau, F3)
                k4, p4, _ = plant(ti + h, xs + h * k3, tau, F3)
                xs = xs + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
                W = W + h / 6 * (p1 + 2 * p2 + 2 * p3 + p4)
                absP = absP + h / 6 * (ca.fabs(p1) + 2 * ca.fabs(p2) + 2 * ca.fabs(p3) + ca.fabs(p4))
            if self.vehicle == "prescribed":
                qv, qdv, _, _, _ = mot(t + T, p["motion"])
                xs = ca.vertcat(qv, xs[N_VEHICLE:nq], qdv, xs[nq + N_VEHICLE:])
            xc_next = ca.vertcat(z, w, theta_m, y, u, buf_next, out[2], out[4], vel_m, tau, yt, ut, tbuf_next,
                                 a_m, est_next, W, absP, cs["E0"])
            y_out = outputs(t, x, tau, sat, Ek - cs["E0"], cs["W"])
            # initial controller state consistent with a plant at (t, x): filters at their steady state
            # (the held torque before the first sample is the gravity compensation: the accelerometer
            # and the reaction prediction start consistent with it)
            acc0, gyro0, pitch0, roll0, _, vel0 = acc, gyro, pitch, roll, thdd_true, vel_true
            tau0 = self._gravity_torque(quant, pitch0, roll0)
            acc0 = ca.substitute(acc0, cs["taup"], tau0)
            u0 = ca.vertcat(acc0 + p["abias"], gyro0 + p["gbias"], pitch0, roll0)
            est0 = ca.SX.zeros(ne)
            if free:
                ut0 = model_terms(measured_qhat(quant, pitch0), ca.SX.zeros(nq), p["m_model"])[2] @ tau0
            else:
                ut0 = ca.SX.zeros(N_VEHICLE)
            if free and ne:
                # the tracking filter at rest on the external acceleration's angular part, -(B tau)[2]
                Ae, Be = self._est[0], self._est[1]
                est0 = ca.solve(ca.DM.eye(ne) - Ae, Be) * (-ut0[2])
            xc0 = ca.vertcat(cs["z"], ca.SX.zeros(n), quant, u0, u0, ca.repmat(u0, D, 1), u0[2], u0[4],
                             vel0, tau0, ut0, ut0, ca.repmat(ut0, D, 1), ca.vertcat(u0[:2], 0.0) - ut0,
                             est0, 0.0, 0.0, Ek)
        else:
            # continuous closed loop: one RHS with the controller inside, RK4 over the whole state
            nx = 2 * nq
            W, absP = cs["W"], cs["absP"]

            def rhs(ti, xx, cc):
                c = split(cc)
                acc, gyro, pitch, roll, thdd_true, vel_true = true_signals(ti, xx, ca.SX.zeros(n), F3)
                u = ca.vertcat(acc + p["abias"], gyro + p["gbias"], pitch, roll)
                Dl = robot.sensors.delay_s
                if Dl > 0:
                    pade_dot = (u - c["pade"]) / (Dl / 2)
                    ud = 2 * c["pade"] - u
                else:
                    pade_dot, ud = ca.SX(0, 1), u
                lp_dot = (ud - c["lpy"]) / tau_ch
                yv = c["lpy"]
                sel = lambda true, meas: ideal * true + (1 - ideal) * meas  # noqa: E731
                theta = xx[N_VEHICLE:nq]
                e = thd - theta
                wv = (theta - c["xi"]) / p["tauf"]
                acc_s, gyro_s = sel(acc, yv[:2]), sel(gyro, yv[2])
                dd_m = ca.vertcat(acc_s, sel(thdd_true, lp_dot[2]))
                d_m = ca.vertcat(sel(vel_true, c["vel"]), gyro_s)
                pitch_s = sel(pitch, yv[3] + p["tlat"] * yv[2])
                roll_s = sel(roll, yv[4] + p["tlat"] * lp_dot[4])
                # free: the accelerometer here reads the zero-torque acceleration (only the algebraic term)
                tau, sat, _, est_dot = law(theta, e, c["z"], wv, pitch_s, roll_s, dd_m, d_m, gyro_s,
                                           "measured" if free else None, c["est"])
                xdot, pw, _ = plant(ti, xx, tau, F3)
                vel_dot = yv[:2] - c["vel"] / _VEL_LEAK_S
                cdot = ca.vertcat(e, wv, lp_dot, pade_dot, vel_dot, est_dot, pw, ca.fabs(pw), 0.0)
                return xdot, cdot, tau, sat

            _, _, tau, sat = rhs(t, x, xc)
            Ek = energy(t, x)
            xs, cc = x, xc
            for i in range(self.substeps):
                ti = t + i * h
                k1, c1, _, _ = rhs(ti, xs, cc)
                k2, c2, _, _ = rhs(ti + h / 2, xs + h / 2 * k1, cc + h / 2 * c1)
                k3, c3, _, _ = rhs(ti + h / 2, xs + h / 2 * k2, cc + h / 2 * c2)
                k4, c4, _, _ = rhs(ti + h, xs + h * k3, cc + h * c3)
                xs = xs + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
                cc = cc + h / 6 * (c1 + 2 * c2 + 2 * c3 + c4)
            if self.vehicle == "prescribed":
                qv, qdv, _, _, _ = mot(t + T, p["motion"])
                xs = ca.vertcat(qv, xs[N_VEHICLE:nq], qdv, xs[nq + N_VEHICLE:])
            xc_next = cc
            y_out = outputs(t, x, tau, sat, Ek - cs["E0"], cs["W"])
            acc0, gyro0, pitch0, roll0, _, vel0 = true_signals(t, x, ca.SX.zeros(n), F3)
            u0 = ca.vertcat(acc0 + p["abias"], gyro0 + p["gbias"], pitch0, roll0)
            theta0 = x[N_VEHICLE:nq]
            pade0 = u0 if robot.sensors.delay_s > 0 else ca.SX(0, 1)
            xc0 = ca.vertcat(cs["z"], theta0, u0, pade0, vel0, ca.SX.zeros(ne), 0.0, 0.0, Ek)

        X = ca.vertcat(x, xc)
        X_next = ca.vertcat(xs, xc_next)
        self.nX, self.nY = X.numel(), y_out.numel()
        self.step_fn = ca.Function("ddc_step", [X, t, noise, F3, P], [X_next, y_out],
                                   ["X", "t", "noise", "F", "P"], ["X_next", "Y"])
        # initial state: in the prescribed mode the vehicle part follows the motion at t; no tip force
        if self.vehicle == "prescribed":
            qv0, qdv0, _, _, _ = mot(t, p["motion"])
            x_fix = ca.vertcat(qv0, x[N_VEHICLE:nq], qdv0, x[nq + N_VEHICLE:])
        else:
            x_fix = x
        xc0 = ca.substitute(ca.substitute(xc0, x, x_fix), F3, ca.SX.zeros(3))
        self.init_fn = ca.Function("ddc_init", [x, xc, t, P], [ca.vertcat(x_fix, xc0)])
        if self.jit:
            try:
                self.step_fn_c = compile_function(self.step_fn, ("-O1",), enabled=True)
            except CompileError:  # no working compiler: the SX virtual machine
                self.jit = False
                self.step_fn_c = self.step_fn
        else:
            self.step_fn_c = self.step_fn
        self._maps: dict[int, ca.Function] = {}
        self._jac: tuple[ca.Function, ca.Function] | None = None
        self._A: dict[bytes, np.ndarray] = {}

    def _gravity_torque(self, theta_m, pitch, roll):
        """Gravity compensation at a measured pose (the held torque before the first sample)."""
        # used only for the first sample of the free mode's accelerometer; theta_m, pitch, roll SX
        arm = slice(N_VEHICLE, self.nq)
        return ca.cos(roll) * self.dyn.G_fn(ca.vertcat(0.0, 0.0, pitch, theta_m))[arm]

    def _map(self, N: int) -> ca.Function:
        if N not in self._maps:
            self._maps[N] = self.step_fn_c.mapaccum("ddc_sim", N, [0], [0])
        return self._maps[N]

    # -- state helpers ---------------------------------------------------------------------------
    def initial_state(self, motion: BaseMotion, options: SimulationOptions, q0: Sequence[float] | None = None,
                      qd0: Sequence[float] | None = None, z0: Sequence[float] | None = None,
                      t0: float = 0.0) -> np.ndarray:
        """The closed-loop state at rest (or at q0, qd0) with every filter at its steady state."""
        q = self.dyn.rest_state() if q0 is None else np.asarray(q0, dtype=float)
        qd = np.zeros(self.nq) if qd0 is None else np.asarray(qd0, dtype=float)
        xc = np.zeros(sum(s for _, s in self._cstate))
        if z0 is not None:
            xc[:self.n] = z0
        P = self.params(motion, options)
        return self.init_fn(np.concatenate([q, qd]), xc, t0, P).full().ravel()

    def periodic_start(self, motion: BaseMotion, options: SimulationOptions) -> np.ndarray:
        """Initial state on the periodic steady state of the closed loop linearised about rest.

        The period map ``X_{k+1} = F(X_k, t_k)`` is linearised (CasADi AD, encoder quantisation and
        noise off) about the equilibrium at zero amplitude: ``X_{k+1} = A X_k + Re(B e^{j w t_k})``.
        Its periodic solution ``X_k = Re(X_hat e^{j w t_k})``, ``X_hat = (e^{j w T} I - A)^-1 B``,
        started at ``t = 0`` removes the transients (the slow integral modes included) to first
        order in the amplitude; what remains is second order (e.g. the roll's cos term).
        """
        lin_opts = dataclasses.replace(options, quantise=False)
        rest = dataclasses.replace(motion, pitch_rad=0.0, roll_rad=0.0, x_m=0.0, y_m=0.0)
        X0 = self.initial_state(rest, lin_opts)
        P0 = self.params(rest, lin_opts)
        Pm = self.params(motion, lin_opts)
        jac_x, jac_p = self._period_jacobian()
        key = P0.tobytes()
        if key not in self._A:
            self._A[key] = jac_x(X0, 0.0, P0).full()
        A = self._A[key]
        dP = Pm - P0
        w = 2 * np.pi * motion.frequency_hz

        def b(tk):
            return jac_p(X0, tk, P0, dP).full().ravel()

        if w == 0:
            return X0
        B = b(0.0) - 1j * b(np.pi / (2 * w))
        Xhat = np.linalg.solve(np.exp(1j * w * self.dt) * np.eye(self.nX) - A, B)
        return self._reset_energy(X0 + Xhat.real, Pm)

    def _period_jacobian(self) -> tuple[ca.Function, ca.Function]:
        """dX_next/dX, and the directional derivative dX_next/dP . dP (one forward sweep)."""
        if self._jac is None:
            Xs = ca.SX.sym("X", self.nX)
            ts = ca.SX.sym("t")
            npar = self.params(BaseMotion(), SimulationOptions()).size
            Ps, dPs = ca.SX.sym("P", npar), ca.SX.sym("dP", npar)
            Xn, _ = self.step_fn(Xs, ts, ca.DM.zeros(3), ca.DM.zeros(3), Ps)
            self._jac = (ca.Function("period_map_jac_x", [Xs, ts, Ps], [ca.jacobian(Xn, Xs)]),
                         ca.Function("period_map_jac_p", [Xs, ts, Ps, dPs], [ca.jtimes(Xn, Ps, dPs)]))
        return self._jac

    def _reset_energy(self, X: np.ndarray, P: np.ndarray, t0: float = 0.0) -> np.ndarray:
        """Zero the work integrals and store E(t0, x) as E0 (the last three controller states)."""
        X = X.copy()
        xc0 = self.init_fn(X[:2 * self.nq], X[2 * self.nq:], t0, P).full().ravel()
        X[-3:] = [0.0, 0.0, xc0[-1]]
        return X

    # -- running ------------------------------------------------------------------------------
    def run(self, duration_s: float, motion: BaseMotion | None = None,
            options: SimulationOptions | None = None, rng: np.random.Generator | None = None,
            X0: np.ndarray | None = None,
            tip_force: Callable[[np.ndarray], np.ndarray] | np.ndarray | Sequence[float] | None = None
            ) -> SimulationResult:
        """Simulate ``duration_s`` seconds from ``X0`` (default: at rest, filters settled).

        ``tip_force``: force on the robot at the tip, world frame (DESIGN.md), ``[F_x, F_y(, M_z)]``
        constant, an (N, 2|3) array per control step, or a callable ``t -> (N, 2|3)``; held over
        each control period. ``rng`` draws the sensor noise (default ``default_rng(0)``).
        """
        motion = motion or BaseMotion()
        options = options or SimulationOptions()
        rng = rng if rng is not None else np.random.default_rng(0)
        N = int(round(duration_s / self.dt))
        t = np.arange(N) * self.dt
        P = self.params(motion, options)
        X = self.initial_state(motion, options) if X0 is None else self._reset_energy(np.asarray(X0), P)
        ideal = self.robot.sensors.ideal if options.ideal is None else options.ideal
        fs = 1.0 / self.dt
        sig = np.array([self.robot.sensors.accel_noise_density * options.accel_noise] * 2
                       + [self.robot.sensors.gyro_noise_density * options.gyro_noise])
        sig = sig * math.sqrt(fs / 2) * options.noise * (0.0 if ideal else 1.0)
        noise = rng.standard_normal((3, N)) * sig[:, None] if (self.sampled and sig.any()) else np.zeros((3, N))
        F = np.zeros((3, N))
        if tip_force is not None:
            f = tip_force(t) if callable(tip_force) else np.asarray(tip_force, dtype=float)
            f = np.atleast_2d(f)
            if f.shape[0] == 1:
                f = np.repeat(f, N, axis=0)
            if f.shape[0] != N or f.shape[1] not in (2, 3):
                raise ValueError(f"tip_force must be [F_x, F_y(, M_z)] or one row per step ({N}) (got {f.shape})")
            F[:f.shape[1]] = f.T
        Ys = []
        C = self.chunk
        fmap = self._map(C)
        for k0 in range(0, N, C):
            k1 = min(k0 + C, N)
            m = k1 - k0
            fn = fmap if m == C else self._map(m)
            Xall, Y = fn(X, t[k0:k1][None, :], noise[:, k0:k1], F[:, k0:k1], P)
            X = Xall[:, -1].full().ravel()
            Ys.append(Y.full())
        Y = np.hstack(Ys) if Ys else np.zeros((self.nY, 0))
        return self._result(Y, X, options, motion)

    def _result(self, Y: np.ndarray, X: np.ndarray, options, motion) -> SimulationResult:
        n, nq = self.n, self.nq
        i = 0

        def take(k):
            nonlocal i
            out = Y[i:i + k].T
            i += k
            return out

        t = take(1)[:, 0]
        q, qd, tau, tip, rel = take(nq), take(nq), take(n), take(2), take(2)
        tipw, sat, dE, W = take(2), take(1)[:, 0], take(1)[:, 0], take(1)[:, 0]
        res = dE - W
        q_nom = self.dyn.rest_state(self._setpoint(options))
        tip_nom = self.dyn.tip(q_nom)
        error = rel - tip_nom  # vehicle at rest: relative position = tip - CG, frame = world
        error_world = tipw - tip_nom
        scale = X[-2] + (float(np.max(np.abs(dE))) if dE.size else 0.0)
        return SimulationResult(t=t, q=q, qd=qd, tau=tau, tip=tip, error=error, error_world=error_world,
                                saturated=sat > 0.5, energy_residual=res, energy_scale=max(scale, 1e-300),
                                final_state=X, dt=self.dt, options=options, motion=motion)

    def _setpoint(self, options: SimulationOptions) -> np.ndarray:
        return self.robot.nominal_joints if options.setpoint is None else np.asarray(options.setpoint)


_CACHE: dict[tuple, Simulator] = {}
_LOCK = threading.Lock()
_CLEANUP: list[bool] = []


def simulator(robot: linmodel.Robot, vehicle: str = "prescribed", sampled: bool = True, substeps: int = 2,
              chunk: int = 2000, jit: bool | None = None) -> Simulator:
    """The compiled :class:`Simulator` for this robot and structure (built once per process)."""
    key = (robot, vehicle, sampled, substeps, chunk, jit)
    with _LOCK:
        if key not in _CACHE:
            _CACHE[key] = Simulator(robot, vehicle, sampled, substeps, chunk, jit)
            if not _CLEANUP:
                # registered after linmodel.jit's temp-dir removal, so it runs first: the compiled
                # functions release their files before the directory goes
                atexit.register(_CACHE.clear)
                _CLEANUP.append(True)
        return _CACHE[key]


def simulate(robot: linmodel.Robot, duration_s: float, motion: BaseMotion | None = None,
             options: SimulationOptions | None = None, *, vehicle: str = "prescribed", sampled: bool = True,
             substeps: int = 2, rng: np.random.Generator | None = None, periodic_start: bool = False,
             tip_force=None, jit: bool | None = None) -> SimulationResult:
    """One closed-loop run (Eqs. 2, 16): a convenience over :func:`simulator` and :meth:`Simulator.run`.

    ``jit``: None compiles where a compiler works; False uses the SX virtual machine (no compile
    time, slower steps: the better choice for short runs).
    """
    sim = simulator(robot, vehicle, sampled, substeps, jit=jit)
    motion = motion or BaseMotion()
    options = options or SimulationOptions()
    X0 = sim.periodic_start(motion, options) if periodic_start else None
    return sim.run(duration_s, motion, options, rng=rng, X0=X0, tip_force=tip_force)


def steady_amplitude(t: np.ndarray, y: np.ndarray, period_s: float, start_s: float,
                     periods: int) -> tuple[float, float]:
    """Amplitude of ``y`` over ``periods`` whole periods from ``start_s``.

    Returns (half peak-to-peak after removing a linear trend, amplitude of the fundamental by a
    Fourier projection). The trend removal keeps a slowly decaying integral mode from inflating
    the peak-to-peak value.
    """
    dt = t[1] - t[0]
    k0 = int(round(start_s / dt))
    m = int(round(periods * period_s / dt))
    tt, yy = t[k0:k0 + m], y[k0:k0 + m]
    if yy.size < 2:
        raise ValueError(f"window of {periods} periods from {start_s} s is outside the run")
    A = np.vstack([np.ones_like(tt), tt - tt[0]]).T
    coef, *_ = np.linalg.lstsq(A, yy, rcond=None)
    r = yy - A @ coef
    w = 2 * np.pi / period_s
    c = 2 * np.mean(yy * np.exp(-1j * w * tt))
    return 0.5 * float(r.max() - r.min()), float(abs(c))


def step_halving_error(robot: linmodel.Robot, duration_s: float, motion: BaseMotion,
                       options: SimulationOptions, substeps: int = 2, vehicle: str = "prescribed",
                       sampled: bool = True, jit: bool | None = None) -> dict[str, float]:
    """Integrator accuracy: the run with ``substeps`` against ``2 substeps`` (same noise).

    Returns the max tip-error difference [m], the largest tip error [m], and the RK4 estimate of
    the coarse run's error, ``diff * 16/15``.
    """
    a = simulate(robot, duration_s, motion, options, vehicle=vehicle, sampled=sampled, substeps=substeps,
                 rng=np.random.default_rng(1), jit=jit)
    b = simulate(robot, duration_s, motion, options, vehicle=vehicle, sampled=sampled, substeps=2 * substeps,
                 rng=np.random.default_rng(1), jit=jit)
    diff = float(np.max(np.abs(a.error - b.error)))
    return {"max_difference_m": diff, "estimated_error_m": diff * 16 / 15,
            "max_error_m": float(np.max(np.abs(b.error))), "substeps": substeps,
            "relative_energy_residual": a.relative_energy_residual}
