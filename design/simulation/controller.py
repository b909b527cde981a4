"""The sampled joint controller of the simulation as CasADi expressions (Eq. 16, Table 1).

Per joint, at ``robot.controller.sample_rate_hz`` with the torque held over the period::

    tau = Kp e + Ki int(e) - Kd w + s_hat G_arm(qhat)
          + [DDC] F_v^model(qhat) dd_meas + f_v^model(qhat, qdhat) d_meas,
    e = theta_d - theta_meas,   w = s/(tau_f s + 1) theta_meas,
    qhat = [0, 0, thv_hat, theta_meas],   s_hat = cos(roll_hat),

clipped to ``robot.actuators.torque_limit``. ``f_v d`` is the vehicle-velocity columns of the arm
rows of ``C(qhat, qdhat)`` times the measured vehicle velocity. The DDC's model may carry another
payload mass (``model_payload_kg``): ``H`` and ``C`` are affine in the payload mass, so its ``F_v``
and ``f_v`` are exactly ``X(0) + m (X(1) - X(0))`` of ``linmodel.derive`` of the robot with a 0 kg
and a 1 kg payload. Gravity compensation uses the robot's own (exact) model.

Sensor chain, per sample:

- joint encoders quantised to ``2 pi / 2**encoder_bits`` (round to nearest);
- accelerometer (vehicle x, y acceleration, world axes, gravity removed: idealised) and gyro
  (``thv_dot``) with white noise and bias, a first-order Tustin low-pass at
  ``accel_bandwidth_hz`` / ``gyro_bandwidth_hz`` (:func:`linmodel.discrete.tustin_lowpass`), then an
  exact whole-sample delay ``round(delay_s * fs)``;
- ``thv_ddot``: backward difference of the delayed, filtered gyro rate, then (``sensors.
  thv_ddot_estimator = "tracking"``) the latency-compensated tracking filter
  :func:`design.blocks.thv_ddot_filter`; vehicle linear velocity: the delayed accelerometer
  integrated with a 100 s leak (so a bias does not grow without bound);
- attitude ``thv_hat`` and ``roll_hat``: the true angles through the gyro's low-pass and delay (an
  idealised inclinometer/gyro fusion), no noise; with ``sensors.attitude_prediction`` advanced by
  the chain's latency ``T_lat = delay + 1/(2 pi f_gyro)`` (:func:`linmodel.latency.attitude_latency_s`):
  ``thv_hat = thv_meas + T_lat thv_dot_meas``, and likewise ``roll_hat`` with the roll rate taken as
  the difference of the roll channel (a roll gyro idealised);
- PID: backward-Euler integral, Tustin derivative filter.

``ideal`` sensors (a run-time switch) bypass all of it: true, instantaneous signals.

On a free vehicle the measured acceleration contains the vehicle's reaction to the arm's own
torques, and the reaction-aware DDC (:mod:`design.blocks.ddc`) solves for it:
``tau = (I - F_v B)^-1 (tau_rest + F_v (dd_meas - filtered(B tau_prev)) + f_v d_meas)`` with
``B = (H^-1)[vehicle, arm]`` (:func:`linmodel.reaction_matrix`) of the DDC's model at the measured
pose, the prediction ``B tau_prev`` through the same low-passes and delay as the sensors
(:func:`design.blocks.predicted_reaction`; unfiltered with ideal sensors); stable on the paper's
robot. ``"naive"`` is Eq. 16 as printed, ``tau_rest + F_v dd_meas + f_v d_meas``: on the paper's
robot this sampled loop diverges (period-map eigenvalue about 2.8 near 240 Hz with the default
sensors), kept to show it. Without DDC the free-vehicle loop is stable. With a prescribed vehicle
``B = 0`` and both laws are Eq. 16's.

The controller's state is laid out by name (:func:`sampled_layout`), what the sensors read by
:func:`measurement_layout` (:func:`sensor_readings`: the joint angles before the encoder's
quantiser, the vehicle-motion channels with noise and bias, and the true signals that ideal
sensors pass on); :func:`sampled_step` maps ``(state, readings, set-point, parameters)`` to
``(torque, next state)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca

import linmodel
from linmodel import N_VEHICLE, Layout
from linmodel.discrete import backward_euler_integral, tustin_derivative, tustin_lowpass
from linmodel.latency import lowpass_lag_s
from linmodel.reaction import reaction_matrix

from ..blocks import ddc_torque, external_acceleration, predicted_reaction
from .plant import VEHICLE, VehicleSignals

#: Channels of the vehicle-motion sensors: accelerometer x, y; gyro rate; pitch (theta_v); roll.
CHANNELS = Layout([("accel", 2), ("rate", 1), ("pitch", 1), ("roll", 1)])
#: Time constant of the leak on the integrated accelerometer [s].
VEL_LEAK_S = 100.0


@dataclass(frozen=True)
class ControllerModel:
    """What the controller's expressions are built from, fixed per compiled simulator.

    ``dyn`` the robot's dynamics (gravity compensation), ``dyn0``/``dyn1`` with a 0 kg and 1 kg
    payload (the DDC's model, affine in the payload mass); ``free`` vehicle; ``estimator`` the
    angular-acceleration tracking filter ``(A, B, C, D)`` (CasADi DM; discrete in the sampled mode,
    continuous otherwise) or None; ``T`` the sample period [s]; ``delay`` in whole samples.
    """

    dyn: linmodel.Dynamics
    dyn0: linmodel.Dynamics
    dyn1: linmodel.Dynamics
    free: bool
    estimator: tuple | None
    T: float
    delay: int
    payload_parameter: bool = False

    def gravity(self, p: dict, q) -> ca.SX:
        """``G(q)`` (Eq. 5) of the robot's own model: its payload, or the run-time ``p["payload"]``
        where the plant takes the payload as a parameter (``G`` is affine in the point mass)."""
        if not self.payload_parameter:
            return self.dyn.G_fn(q)
        G0 = self.bound(self.dyn0, p).G_fn(q)
        return G0 + p["payload"] * (self.bound(self.dyn1, p).G_fn(q) - G0)

    @staticmethod
    def bound(d, p: dict):
        """``d`` at the run-time geometry ``p["geometry"]`` where the robot's numbers are
        parameters (:class:`linmodel.parametric_dynamics.ParametricDynamics`), else ``d``."""
        return d.bind(p.get("geometry"))

    @property
    def n(self) -> int:
        return self.dyn.n

    @property
    def coords(self) -> Layout:
        """The generalised coordinates ``q`` (and forces): ``vehicle`` (3), ``arm`` (n)."""
        return Layout([("vehicle", N_VEHICLE), ("arm", self.n)])

    @property
    def estimator_size(self) -> int:
        return 0 if self.estimator is None else self.estimator[0].shape[0]


@dataclass
class Measurements:
    """What the control law sees at one instant (SX): joint angles ``theta`` [rad], vehicle
    acceleration ``accel`` (2,) [m/s^2] and ``ang_accel`` [rad/s^2], ``velocity`` (2,) [m/s],
    ``rate`` [rad/s], the attitude ``pitch`` and ``roll`` [rad] (predicted where enabled)."""

    theta: ca.SX
    accel: ca.SX
    ang_accel: ca.SX
    velocity: ca.SX
    rate: ca.SX
    pitch: ca.SX
    roll: ca.SX

    @property
    def dd(self) -> ca.SX:
        """The vehicle acceleration ``[x, y, theta]``."""
        return ca.vertcat(self.accel, self.ang_accel)

    @property
    def d(self) -> ca.SX:
        """The vehicle velocity ``[x, y, theta]``."""
        return ca.vertcat(self.velocity, self.rate)


def sampled_layout(cm: ControllerModel) -> Layout:
    """The sampled controller's state: PID (``z`` integral, ``w`` filtered rate, ``thp`` last
    angles), sensor low-passes (``lpy``, ``lpu``) and delay line (``buf``), last gyro and roll
    samples (``gyp``, ``rlp``), integrated accelerometer ``vel``, held torque ``taup``; the
    reaction-aware DDC's prediction ``B tau_prev`` through the sensor chain (``tly``, ``tlu``,
    ``tbuf``) and its last external acceleration ``aep``; the tracking filter ``est``."""
    n, D, nch = cm.n, cm.delay, CHANNELS.size
    return Layout([("z", n), ("w", n), ("thp", n), ("lpy", nch), ("lpu", nch), ("buf", nch * D),
                   ("gyp", 1), ("rlp", 1), ("vel", 2), ("taup", n),
                   ("tly", N_VEHICLE), ("tlu", N_VEHICLE), ("tbuf", N_VEHICLE * D), ("aep", N_VEHICLE),
                   ("est", cm.estimator_size)])


#: The sensors' white noise per sample: accelerometer x, y [m/s^2], gyro [rad/s].
NOISE = Layout([("accel", 2), ("rate", 1)])


def measurement_layout(n: int) -> Layout:
    """What the sensors read at one sample (:func:`sensor_readings`), ``n`` joints: ``theta`` the
    joint angles [rad] before the encoder's quantiser; ``accel`` [m/s^2] and ``gyro`` [rad/s] with
    white noise and bias, ``pitch`` and ``roll`` [rad]; the true ``accel_true``, ``rate_true``,
    ``ang_accel`` [rad/s^2] and ``velocity`` [m/s] (2,) that ideal sensors pass on instead."""
    return Layout([("theta", n), ("accel", 2), ("gyro", 1), ("pitch", 1), ("roll", 1),
                   ("accel_true", 2), ("rate_true", 1), ("ang_accel", 1), ("velocity", 2)])


def sensor_readings(sig: VehicleSignals, theta, p: dict, noise) -> ca.SX:
    """The readings (:func:`measurement_layout`) of the true vehicle motion ``sig`` and joint
    angles ``theta`` [rad], with the white ``noise`` (:data:`NOISE`) and the biases of ``p``."""
    u = CHANNELS.split(raw_samples(sig, p, noise))
    return measurement_layout(theta.numel()).join(
        theta=theta, accel=u["accel"], gyro=u["rate"], pitch=u["pitch"], roll=u["roll"],
        accel_true=sig.accel, rate_true=sig.rate, ang_accel=sig.ang_accel, velocity=sig.velocity)


def select(p: dict, true, meas):
    """``true`` with ideal sensors, ``meas`` otherwise (the run-time switch ``p["ideal"]``)."""
    return p["ideal"] * true + (1 - p["ideal"]) * meas


def channel_time_constants(p: dict) -> ca.SX:
    """Low-pass time constants of :data:`CHANNELS` [s]: the accelerometer's, then the gyro's."""
    ta, tg = lowpass_lag_s(p["abw"]), lowpass_lag_s(p["gbw"])
    return CHANNELS.join(accel=ca.vertcat(ta, ta), rate=tg, pitch=tg, roll=tg)


def raw_samples(sig: VehicleSignals, p: dict, noise=None) -> ca.SX:
    """The sensors' raw samples (:data:`CHANNELS`): the true signals, plus the white ``noise``
    [accel x, accel y, rate] where given, plus the biases."""
    accel, rate = sig.accel, sig.rate
    if noise is not None:
        nz = VEHICLE.split(noise)
        accel, rate = accel + nz["xy"], rate + nz["theta"]
    return CHANNELS.join(accel=accel + p["abias"], rate=rate + p["gbias"], pitch=sig.pitch, roll=sig.roll)


def vehicle_channels(v) -> ca.SX:
    """The entries of a :data:`CHANNELS` vector that measure the vehicle's ``[x, y, theta]`` motion."""
    ch = CHANNELS.split(v)
    return ca.vertcat(ch["accel"], ch["rate"])


def delay_line(buffer, value) -> tuple:
    """A whole-sample delay: ``(oldest entry, buffer shifted with value appended)``; an empty
    buffer is no delay."""
    width = value.numel()
    if buffer.numel() == 0:
        return value, ca.SX(0, 1)
    return buffer[:width], ca.vertcat(buffer[width:], value)


def encoder(p: dict, theta) -> ca.SX:
    """Joint angles quantised to the encoder step ``p["enc"]`` [rad] (round to nearest; 0: exact)."""
    enc = p["enc"]
    return ca.if_else(enc > 0, enc * ca.floor(theta / ca.fmax(enc, 1e-300) + 0.5), theta)


def measured_pose(p: dict, theta_m, pitch_m) -> ca.SX:
    """``qhat = [0, 0, thv_hat, theta_meas]`` (``thv_hat = 0`` for ``gravity_attitude = "nominal"``)."""
    return ca.vertcat(0.0, 0.0, p["gatt"] * pitch_m, theta_m)


def model_terms(cm: ControllerModel, p: dict, qhat, qdhat) -> tuple:
    """``F_v``, ``f_v`` and (free vehicle) the reaction matrix ``B`` of the DDC's model with
    payload ``p["m_model"]`` [kg] at ``qhat``, ``qdhat`` (``B`` None on a prescribed vehicle)."""
    n0, arm, m = N_VEHICLE, cm.coords.slices["arm"], p["m_model"]
    d0, d1 = cm.bound(cm.dyn0, p), cm.bound(cm.dyn1, p)
    H0, H1 = d0.H_fn(qhat), d1.H_fn(qhat)
    C0, C1 = d0.C_fn(qhat, qdhat), d1.C_fn(qhat, qdhat)
    Hm, Cm = H0 + m * (H1 - H0), C0 + m * (C1 - C0)
    B = reaction_matrix(Hm) if cm.free else None
    return Hm[arm, :n0], Cm[arm, :n0], B


def gravity_torque(cm: ControllerModel, p: dict, theta_m, pitch, roll) -> ca.SX:
    """``cos(roll) G_arm([0, 0, pitch, theta_m])`` [N m]: gravity compensation at a measured pose
    (the torque held before the first sample)."""
    G = cm.gravity(p, ca.vertcat(0.0, 0.0, pitch, theta_m))
    return ca.cos(roll) * cm.coords.split(G)["arm"]


def estimate(cm: ControllerModel, p: dict, accel, est) -> tuple:
    """The angular acceleration through the tracking filter (ideal sensors: bypassed).

    Returns ``(accel, est_next)``: the next filter state (sampled) or its derivative (continuous).
    """
    if est is None or cm.estimator is None:
        return accel, ca.SX(0, 1)
    Ae, Be, Ce, De = cm.estimator
    a = VEHICLE.split(accel)
    u = a["theta"]
    y = Ce @ est + De * u
    return ca.vertcat(a["xy"], p["ideal"] * u + (1 - p["ideal"]) * y), Ae @ est + Be * u


def control_torque(cm: ControllerModel, p: dict, meas: Measurements, e, z, w, pred=None, est=None,
                   tau_ff=None) -> tuple:
    """Eq. 16 with integral action, gravity compensation and DDC; then the torque limits.

    ``e`` the joint error, ``z`` its integral, ``w`` the filtered joint rate; ``tau_ff`` [N m] a
    feed-forward torque added to the PID's (None: none), so that it passes through the DDC's
    reaction-aware solve and the limits like the PID's torque. ``pred``: None
    (prescribed vehicle: ``B = 0``, naive = reaction-aware), ``"measured"`` (continuous free
    vehicle: the measurement already excludes the reaction, only the algebraic term), or
    ``(c, a_lp, b_lp)`` (sampled free vehicle: the controller state and the vehicle channels'
    Tustin coefficients for the prediction ``B tau_prev`` through the sensor chain). ``est``: the
    tracking filter's state (None: no filter).
    Returns ``(tau, sat, (u, y, buffer_next, a_m), est_next)``, the middle of the prediction chain.
    """
    gatt = p["gatt"]
    qhat = measured_pose(p, meas.theta, meas.pitch)
    s_hat = gatt * ca.cos(meas.roll) + (1 - gatt)
    Gc = s_hat * cm.coords.split(cm.gravity(p, qhat))["arm"]
    qdhat = ca.vertcat(meas.velocity, meas.rate, w)
    Fv, fv, B = model_terms(cm, p, qhat, qdhat)
    tau_rest = p["kp"] * e + p["ki"] * z - p["kd"] * w + Gc
    if tau_ff is not None:
        tau_rest = tau_rest + tau_ff
    chain = (ca.SX.zeros(N_VEHICLE), ca.SX.zeros(N_VEHICLE), ca.SX.zeros(N_VEHICLE * cm.delay),
             ca.SX.zeros(N_VEHICLE))
    dd_m = meas.dd
    accel = dd_m
    if pred is None:
        B = None
    elif not isinstance(pred, str):
        c, a_lp, b_lp = pred
        ut, yt, tout, tbuf_next = predicted_reaction(B, c["taup"], c["tly"], c["tlu"], c["tbuf"], a_lp, b_lp)
        a_m, a_hat = external_acceleration(dd_m, select(p, ut, tout), c["aep"], p["lead"])
        accel = p["aware"] * a_hat + (1 - p["aware"]) * dd_m
        chain = (ut, yt, tbuf_next, a_m)
    accel, est_next = estimate(cm, p, accel, est)
    tau = ddc_torque(tau_rest, Fv, accel, fv @ meas.d, B=B, on=p["ddc"], aware=p["aware"])
    lim = p["tlim"]
    tau_c = ca.fmin(ca.fmax(tau, -lim), lim)
    sat = ca.mmax(ca.fabs(tau) >= lim)
    return tau_c, sat, chain, est_next


def sampled_sensors(cm: ControllerModel, p: dict, c: dict, m: dict, u, lowpass: tuple) -> tuple:
    """One sample of the vehicle-motion sensor chain from the raw samples ``u`` (:data:`CHANNELS`)
    through the channels' Tustin low-passes ``lowpass = (a, b)``; ``m`` the readings by name
    (:func:`measurement_layout`), whose true signals ideal sensors pass on.

    Returns ``(meas, next)``: the :class:`Measurements` without ``theta`` (None), and the chain's
    next state (``lpy``, ``lpu``, ``buf``, ``gyp``, ``rlp``, ``vel``) by name.
    """
    T = cm.T
    a_lp, b_lp = lowpass
    y = a_lp * c["lpy"] + b_lp * (u + c["lpu"])
    out, buf_next = delay_line(c["buf"], y)
    ch = CHANNELS.split(out)
    thdd_m = (ch["rate"] - c["gyp"]) / T
    leak = math.exp(-T / VEL_LEAK_S)
    vel_m = leak * c["vel"] + T * ch["accel"]
    roll_rate_m = (ch["roll"] - c["rlp"]) / T
    meas = Measurements(theta=None, accel=select(p, m["accel_true"], ch["accel"]),
                        ang_accel=select(p, m["ang_accel"], thdd_m), velocity=select(p, m["velocity"], vel_m),
                        rate=select(p, m["rate_true"], ch["rate"]),
                        pitch=select(p, m["pitch"], ch["pitch"] + p["tlat"] * ch["rate"]),
                        roll=select(p, m["roll"], ch["roll"] + p["tlat"] * roll_rate_m))
    return meas, dict(lpy=y, lpu=u, buf=buf_next, gyp=ch["rate"], rlp=ch["roll"], vel=vel_m)


def sampled_measurements(cm: ControllerModel, p: dict, c: dict, m: dict) -> tuple:
    """What the controller measures at one sample: ``(meas, sensors_next, lowpass)``, the
    :class:`Measurements` (encoder angles included), the sensor chain's next state by name
    (:func:`sampled_sensors`) and the channels' Tustin coefficients ``(a, b)``. The pose the
    controller sees is ``measured_pose(p, meas.theta, meas.pitch)``."""
    u = CHANNELS.join(accel=m["accel"], rate=m["gyro"], pitch=m["pitch"], roll=m["roll"])
    lowpass = tustin_lowpass(channel_time_constants(p), cm.T)
    meas, sensors_next = sampled_sensors(cm, p, c, m, u, lowpass)
    theta = m["theta"]
    meas.theta = select(p, theta, encoder(p, theta))
    return meas, sensors_next, lowpass


def sampled_step(cm: ControllerModel, p: dict, c: dict, m: dict, ref, tau_ff=None) -> tuple:
    """The controller's update at one sample: ``(tau, sat, c_next)``.

    ``c`` the state by name (:func:`sampled_layout`), ``m`` what the sensors read by name
    (:func:`measurement_layout`; the true signals pass through with ideal sensors), ``ref`` the
    joint set-point [rad], ``tau_ff`` a feed-forward torque [N m] added before the DDC and the
    limits (None: none; :func:`control_torque`); ``tau`` [N m] after the limits, ``sat`` 1 where a
    joint is at its limit.
    """
    T = cm.T
    meas, sensors_next, (a_lp, b_lp) = sampled_measurements(cm, p, c, m)
    e = ref - meas.theta
    z = backward_euler_integral(c["z"], e, T)
    a_f, b_f = tustin_derivative(p["tauf"], T)
    w = a_f * c["w"] + b_f * (meas.theta - c["thp"])
    pred = None
    if cm.free:
        pred = (c, vehicle_channels(a_lp), vehicle_channels(b_lp))
    tau, sat, (ut, yt, tbuf_next, a_m), est_next = control_torque(cm, p, meas, e, z, w, pred, c["est"], tau_ff)
    c_next = dict(z=z, w=w, thp=meas.theta, taup=tau, tly=yt, tlu=ut, tbuf=tbuf_next, aep=a_m, est=est_next,
                  **sensors_next)
    return tau, sat, c_next


def sampled_rest_state(cm: ControllerModel, p: dict, c: dict, sig: VehicleSignals, theta) -> dict:
    """The controller state consistent with a plant at rest where ``sig`` and ``theta`` were
    taken: every filter at its steady state, the integral ``c["z"]`` kept. The torque held before
    the first sample is the gravity compensation, and the accelerometer and the reaction
    prediction start consistent with it (``sig`` depends on ``c["taup"]`` on a free vehicle)."""
    quant = encoder(p, theta)
    tau0 = gravity_torque(cm, p, quant, sig.pitch, sig.roll)
    sig0 = VehicleSignals(accel=ca.substitute(sig.accel, c["taup"], tau0), rate=sig.rate, pitch=sig.pitch,
                          roll=sig.roll, ang_accel=sig.ang_accel, velocity=sig.velocity)
    u0 = raw_samples(sig0, p)
    ch = CHANNELS.split(u0)
    nq, ne, D = cm.n + N_VEHICLE, cm.estimator_size, cm.delay
    est0 = ca.SX.zeros(ne)
    if cm.free:
        ut0 = model_terms(cm, p, measured_pose(p, quant, sig.pitch), ca.SX.zeros(nq))[2] @ tau0
    else:
        ut0 = ca.SX.zeros(N_VEHICLE)
    if cm.free and ne:
        # the tracking filter at rest on its input: the reaction-aware law's external acceleration,
        # whose angular part is -(B tau)[theta]; the measured one (zero at rest) otherwise
        Ae, Be = cm.estimator[0], cm.estimator[1]
        est0 = ca.solve(ca.DM.eye(ne) - Ae, Be) * (-p["aware"] * VEHICLE.split(ut0)["theta"])
    return dict(z=c["z"], thp=quant, lpy=u0, lpu=u0, buf=ca.repmat(u0, D, 1), gyp=ch["rate"], rlp=ch["roll"],
                vel=sig.velocity, taup=tau0, tly=ut0, tlu=ut0, tbuf=ca.repmat(ut0, D, 1),
                aep=ca.vertcat(ch["accel"], 0.0) - ut0, est=est0)
