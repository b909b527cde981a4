"""Linear sensor blocks for the vehicle-motion measurements that feed DDC and gravity compensation.

One channel per measured signal: a first-order low-pass at the sensor bandwidth, then
a pure delay as a Pade approximation (the sampled simulation, :mod:`design.simulation`,
uses an exact whole-sample delay instead). ``robot.sensors.ideal`` (or
``ideal=True``) makes the block a static identity.

Channels (input -> output, ``_meas`` suffix):

- ``xv_ddot, yv_ddot``: accelerometers (``accel_bandwidth_hz``).
- ``xv_dot, yv_dot``: the accelerometers integrated. In the linear model integrating the
  low-passed acceleration equals low-passing the velocity, so the channel is the
  accelerometer's low-pass on the velocity; integrator drift and bias (and the
  high-pass that would bound them) are time-domain effects, not modelled here.
- ``thv_dot``: gyro (``gyro_bandwidth_hz``).
- ``thv_ddot``: the gyro rate differentiated; ``s LP(s) thv_dot = LP(s) thv_ddot``, so the
  channel is the gyro's low-pass on the angular acceleration (exact, and proper).
- ``thv_ddot`` with ``thv_ddot_estimator = "tracking"`` (an option; default ``"difference"``): that channel followed by
  the tracking filter :func:`tracking_filter`, ``E(s) = (1 + a s) / (1 + s / w_e)^3`` with
  ``w_e = 2 pi estimator_bandwidth_hz`` and ``a = 3 / w_e + L``, ``L`` the chain's latency
  (:func:`estimator_latency_s`). Reason: the differenced gyro carries the gyro's white noise
  times ``w`` up to the sensor bandwidth (a few rad/s^2 RMS at 1 kHz, tens of N m through
  ``F_v``, to the torque limits); ``E`` rolls that off as ``1 / w^2`` above ``w_e``, and its
  numerator predicts over the filter's own lag *and* the sensor latency, so that
  ``E(s) LP(s) exp(-s L) = 1 + O(s^2)``: no first-order phase lag, a gain error of about
  ``-3 (f / f_e)^2`` (0.75 % at 1 Hz for 20 Hz). The same ``E`` (Tustin at the sample rate) is
  applied in the sampled simulation, the cooperative chain and the coupled certificate's
  linearisation (:func:`tracking_filter_discrete`). ``"difference"`` is the raw path.
- ``theta_v``: attitude, the true ``theta_v`` through the gyro's low-pass and delay
  (an idealised inclinometer/gyro fusion). With ``attitude_prediction`` (the default) the
  controller advances it by the chain's known latency with the measured rate,
  ``thv_hat = thv_meas + T_lat thv_dot_meas``, ``T_lat = delay + 1 / (2 pi f_gyro)``
  (:func:`attitude_latency_s`): a first-order predictor, the "model predictive" part of
  the compensation applied to the attitude that gravity compensation uses. Without it
  the lagged attitude leaves a gravity residual of about ``2 pi f T_lat`` of the tilt
  torque, which dominates DDC's residual at low frequency.

Noise densities, biases and encoder quantisation are time-domain quantities
(:mod:`design.simulation` applies them); joint encoders are ideal in the linear model.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np
from scipy.linalg import block_diag

import linmodel
from linmodel.linearise import VEHICLE_DDOT, VEHICLE_DOT
from linmodel.latency import attitude_latency_s, estimator_latency_s

__all__ = ["SensorModel", "sensor_block", "SENSOR_INPUTS", "SENSOR_OUTPUTS", "measured",
           "attitude_latency_s", "estimator_latency_s", "tracking_filter", "tracking_filter_discrete",
           "thv_ddot_filter"]

#: Inputs of the sensor block (true vehicle motion), in this order.
SENSOR_INPUTS = ("theta_v",) + VEHICLE_DOT + VEHICLE_DDOT


def measured(name: str) -> str:
    """The measured signal's name: ``thv_ddot`` -> ``thv_ddot_meas``."""
    return f"{name}_meas"


#: Outputs of the sensor block.
SENSOR_OUTPUTS = tuple(measured(s) for s in SENSOR_INPUTS)


@dataclass(frozen=True)
class SensorModel:
    """The linear sensor assumptions: bandwidths [Hz], delay [s], Pade order, or ideal."""

    ideal: bool = False
    accel_bandwidth_hz: float = 200.0
    gyro_bandwidth_hz: float = 200.0
    delay_s: float = 1e-3
    pade_order: int = 3
    attitude_prediction: bool = True
    thv_ddot_estimator: str = "difference"
    estimator_bandwidth_hz: float = 20.0

    @classmethod
    def from_robot(cls, robot: linmodel.Robot, *, ideal: bool | None = None,
                   pade_order: int = 3) -> "SensorModel":
        """From ``robot.sensors`` (``ideal`` overrides the file's flag when given)."""
        s = robot.sensors
        return cls(ideal=s.ideal if ideal is None else bool(ideal),
                   accel_bandwidth_hz=s.accel_bandwidth_hz, gyro_bandwidth_hz=s.gyro_bandwidth_hz,
                   delay_s=s.delay_s, pade_order=int(pade_order),
                   attitude_prediction=s.attitude_prediction, thv_ddot_estimator=s.thv_ddot_estimator,
                   estimator_bandwidth_hz=s.estimator_bandwidth_hz)

    @property
    def attitude_latency_s(self) -> float:
        """The attitude predictor's horizon [s] (0 when ideal or prediction is off)."""
        if self.ideal or not self.attitude_prediction:
            return 0.0
        return attitude_latency_s(self)

    def bandwidth_hz(self, signal: str) -> float:
        """The low-pass corner of the channel measuring ``signal`` [Hz]."""
        return self.accel_bandwidth_hz if signal.startswith(("xv", "yv")) else self.gyro_bandwidth_hz

    def describe(self) -> str:
        if self.ideal:
            return "ideal sensors (perfect, instantaneous)"
        pred = (f"; attitude advanced by {self.attitude_latency_s * 1e3:.2f} ms with the gyro rate"
                if self.attitude_prediction else "; attitude not latency-compensated")
        est = (f"; angular acceleration through a {self.estimator_bandwidth_hz:g} Hz latency-compensated "
               "tracking filter" if self.thv_ddot_estimator == "tracking" else
               "; angular acceleration = the gyro rate differentiated")
        return (f"accelerometers {self.accel_bandwidth_hz:g} Hz and gyro {self.gyro_bandwidth_hz:g} Hz "
                f"first-order low-pass, delay {self.delay_s * 1e3:g} ms (Pade order {self.pade_order}){pred}{est}")


def tracking_filter(bandwidth_hz: float, latency_s: float) -> tuple[np.ndarray, ...]:
    """(A, B, C, D) of the angular-acceleration tracking filter ``E(s) = (1 + a s) / (1 + s / w)^3``.

    ``w = 2 pi bandwidth_hz``, ``a = 3 / w + latency_s``: unit DC gain, the numerator's lead
    cancels the triple pole's first-order lag ``3 / w`` and the measurement chain's latency, so
    ``E(s) exp(-s latency) = 1 - (3 / w^2 + ...) s^2 + O(s^3)`` (no first-order lag); above ``w``
    it falls as ``1 / s^2``, so the differenced gyro's noise (density ``~ w n_g``) falls as ``1 / w``.
    """
    w = 2 * np.pi * bandwidth_hz
    a = 3.0 / w + latency_s
    # controllable canonical form, states scaled by (w^3, w^2, w) so every entry is O(w) or O(1)
    # (the raw form's w^3 ~ 2e6 makes the closed loops' Lyapunov matrices needlessly ill-conditioned)
    A = w * np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, -3.0, -3.0]])
    B = np.array([[0.0], [0.0], [w]])
    C = np.array([[1.0, a * w, 0.0]])
    return A, B, C, np.zeros((1, 1))


def tracking_filter_discrete(bandwidth_hz: float, latency_s: float, T: float) -> tuple[np.ndarray, ...]:
    """:func:`tracking_filter` by Tustin at the sample period ``T`` (the sampled controllers' form):
    ``x_{k+1} = A x_k + B u_k``, ``y_k = C x_k + D u_k``."""
    from scipy.signal import cont2discrete
    Ad, Bd, Cd, Dd, _ = cont2discrete(tracking_filter(bandwidth_hz, latency_s), T, method="bilinear")
    return Ad, Bd, Cd, Dd


def thv_ddot_filter(sensors, T: float) -> tuple[np.ndarray, ...] | None:
    """The sampled angular-acceleration estimator of ``sensors`` (a ``linmodel.Sensors``) at period
    ``T``: :func:`tracking_filter_discrete` at ``estimator_bandwidth_hz`` over
    :func:`estimator_latency_s`, or None (the plain backward difference: ``"difference"``, or ideal
    sensors). The one definition the simulation, the cooperative chain and the certificate use."""
    if sensors.ideal or sensors.thv_ddot_estimator != "tracking":
        return None
    return tracking_filter_discrete(sensors.estimator_bandwidth_hz, estimator_latency_s(sensors, T), T)


def filter_steady_state(filt: tuple[np.ndarray, ...], u: float) -> np.ndarray:
    """The state of a discrete filter ``(A, B, C, D)`` held at a constant input ``u``:
    ``(I - A)^-1 B u`` (its output is then ``u``: unit DC gain)."""
    A, B = filt[0], filt[1]
    return np.linalg.solve(np.eye(A.shape[0]) - A, B[:, 0]) * u


def _series(first: tuple[np.ndarray, ...], second: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
    """(A, B, C, D) of ``second(first(u))`` (SISO)."""
    A1, B1, C1, D1 = first
    A2, B2, C2, D2 = second
    A = np.block([[A1, np.zeros((A1.shape[0], A2.shape[0]))], [B2 @ C1, A2]])
    return A, np.vstack([B1, B2 @ D1]), np.hstack([D2 @ C1, C2]), D2 @ D1


def _channel(bandwidth_hz: float, delay_s: float, order: int) -> tuple[np.ndarray, ...]:
    """(A, B, C, D) of LP(s) * Pade(delay): LP = 1 / (s / (2 pi f_c) + 1)."""
    wc = 2 * np.pi * bandwidth_hz
    A, B, C, D = np.array([[-wc]]), np.array([[wc]]), np.array([[1.0]]), np.array([[0.0]])
    if delay_s > 0 and order > 0:
        num, den = ct.pade(delay_s, order)
        P = ct.tf2ss(num, den)
        Ap, Bp, Cp, Dp = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (P.A, P.B, P.C, P.D))
        # series: LP then Pade
        A = np.block([[A, np.zeros((1, Ap.shape[0]))], [Bp @ C, Ap]])
        B = np.vstack([B, Bp @ D])
        C, D = np.hstack([Dp @ C, Cp]), Dp @ D
    return A, B, C, D


def sensor_block(model: SensorModel, name: str = "sensors",
                 ideal_channels: tuple[str, ...] = ()) -> ct.StateSpace:
    """The sensor block: inputs :data:`SENSOR_INPUTS`, outputs :data:`SENSOR_OUTPUTS`.

    Each channel is ``LP(s) exp(-s T)``, ``LP = 1 / (s / (2 pi f_c) + 1)``, the delay by
    a Pade approximant of ``model.pade_order``; a static identity when ``model.ideal``.
    ``ideal_channels``: inputs (e.g. ``("theta_v",)``) measured perfectly, the others not.
    """
    m = len(SENSOR_INPUTS)
    bad = set(ideal_channels) - set(SENSOR_INPUTS)
    if bad:
        raise ValueError(f"ideal_channels must be among {list(SENSOR_INPUTS)} (got {sorted(bad)})")
    if model.ideal or set(ideal_channels) == set(SENSOR_INPUTS):
        return ct.ss(np.zeros((0, 0)), np.zeros((0, m)), np.zeros((m, 0)), np.eye(m), name=name,
                     inputs=list(SENSOR_INPUTS), outputs=list(SENSOR_OUTPUTS))
    ident = (np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.eye(1))
    parts = [ident if s in ideal_channels else _channel(model.bandwidth_hz(s), model.delay_s, model.pade_order)
             for s in SENSOR_INPUTS]
    i_dd = SENSOR_INPUTS.index("thv_ddot")
    if model.thv_ddot_estimator == "tracking" and "thv_ddot" not in ideal_channels:
        parts[i_dd] = _series(parts[i_dd], tracking_filter(model.estimator_bandwidth_hz, estimator_latency_s(model)))
    A = block_diag(*[p[0] for p in parts])
    B = block_diag(*[p[1] for p in parts])
    C = block_diag(*[p[2] for p in parts])
    D = block_diag(*[p[3] for p in parts])
    if model.attitude_prediction and "theta_v" not in ideal_channels and "thv_dot" not in ideal_channels:
        # thv_hat = thv_meas + T_lat thv_dot_meas: a row operation on the outputs.
        M = np.eye(m)
        M[SENSOR_INPUTS.index("theta_v"), SENSOR_INPUTS.index("thv_dot")] = model.attitude_latency_s
        C, D = M @ C, M @ D
    npade = model.pade_order if (model.delay_s > 0 and model.pade_order > 0) else 0
    states = [f"{s}_{'lp' if k == 0 else (f'pade{k}' if k <= npade else f'est{k - npade}')}"
              for s, p in zip(SENSOR_INPUTS, parts) for k in range(p[0].shape[0])]
    return ct.ss(A, B, C, D, name=name, inputs=list(SENSOR_INPUTS), outputs=list(SENSOR_OUTPUTS),
                 states=states)
