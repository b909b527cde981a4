"""The tuning's linear model: one gain set's tip error, margins, damping and torque noise.

The continuous loop of :mod:`design.loops.closed_loop` (Eqs. 15-16 on the arm linearised at the
nominal pose with the robot's payload, Eqs. 8-14): the plant, the DDC block and the vehicle
motion are built once (:func:`linear_design`); a gain set (``kp, kd, ki`` per joint, the
derivative filter ``tau_f`` [s], the angular-acceleration estimator's bandwidth [Hz]) changes
only the PID block and the sensor block, so one evaluation is two ``control.interconnect`` calls
and some frequency responses (tens of milliseconds).

What :func:`evaluate_gains` measures:

- ``forced``: the tip error amplitude [m] (vehicle frame, x and y) under Table 2's base
  oscillation (pitch ``theta_v`` and the vehicle translation, in phase) at each frequency of the
  band, with and without DDC. The roll of Table 2 scales the in-plane gravity by ``cos(roll)``, a
  second-order effect at twice the frequency, absent from the linear model.
- ``noise_rms``: the tip error's RMS [m] (x, y) from the sensors' white noise with DDC on:
  ``sigma^2 = int_0^{f_s/2} |T(j 2 pi f)|^2 d^2 df`` with ``d`` the noise densities (accelerometer
  [m/s^2/sqrt(Hz)] on ``xv_ddot, yv_ddot``; gyro [rad/s/sqrt(Hz)] on ``thv_dot`` and, differenced,
  ``j w`` times it on ``thv_ddot``), the simulator's per-sample noise ``d sqrt(f_s / 2)`` being
  white up to Nyquist. The integrated accelerometer channels' drift is not modelled (as in
  :mod:`design.blocks.sensors`). The same integral on the joint torques gives ``torque_rms``.
- ``objective`` = ``max over the band and over x, y of (forced + noise_sigmas * noise_rms)`` [m].
- ``disk_margin``: the multi-loop disk margin of the loop broken at the plant input (every joint
  at once, :func:`design.loops.disk_margins.joint_loops_broken`): during the search the estimate
  ``1 / max_w sigma_max(S - I/2)`` on a fixed grid (``mu <= sigma_max``: conservative at each frequency, cheap; a peak between grid points can be missed);
  :func:`final_margin` computes the exact one (``mu`` bounds, refined peak).
- ``gravity_response``: the tip error amplitude [m] per unit relative change of gravity, the
  joint torque disturbance ``G_arm(q_e)`` (without DDC): Table 2's roll scales the in-plane
  gravity by ``cos(roll)``, and its product with the pitch reaches the tip at the excitation
  frequency, a second-order term the loop's stiffness against gravity torques sets.
- the sampled controller's hold: the torque a sample computes is held for the period ``T``, a
  mean delay of ``T / 2`` that the continuous loop lacks. It is applied, exactly
  (``exp(-j w T / 2)``), to the feed-forward torques (the gravity compensation at the measured
  attitude and the DDC), which the responses compose by frequency response. It matters where the
  feed-forward nearly cancels the disturbance: on the paper's robot with DDC at 0.06 Hz the
  continuous loop reads 0.006 um in x, the sampled simulation 2.3 um (it halves at 2 kHz), this
  model 2.3 um. The PID's own feedback path keeps no delay (the margins and damping are those of
  the continuous loop; the certificate checks the sampled one).
- ``damping``: the smallest damping ratio of the closed loop's modes (with DDC; every state:
  the arm, the PID, the sensors' low-passes, Pade delays and estimator).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import control as ct
import numpy as np

import linmodel
from linmodel.linearise import VEHICLE, VEHICLE_DDOT, VEHICLE_DOT, Linearisation, linearise, torque_names

from ..blocks.ddc import ddc_block
from ..blocks.pid import PIDGains, pid_block
from ..blocks.sensors import SENSOR_INPUTS, SENSOR_OUTPUTS, SensorModel, sensor_block
from ..loops.closed_loop import Blocks, _torque_sum
from ..loops.disk_margins import DiskMargin, joint_loops_broken, multiloop_disk_margin, sensitivity_response

__all__ = ["Gains", "LinearDesign", "Evaluation", "linear_design", "evaluate_gains", "final_margin",
           "gains_of", "robot_with_gains"]

#: Frequencies of the margin's grid [rad/s] (log-spaced; the certified margin refines its peak).
_MARGIN_W = np.logspace(-2, 3.5, 160)
#: Frequencies of the noise integral, from this fraction of Hz to Nyquist.
_NOISE_F0_HZ = 1e-3
_NOISE_POINTS = 300
#: Eigenvector condition number up to which responses go through the eigendecomposition.
_EIG_COND = 1e8
#: A stand-in sensor block where the loop broken at the plant input does not use one.
_IDEAL_SENSORS = sensor_block(SensorModel(ideal=True))


@dataclass(frozen=True)
class Gains:
    """A gain set: per-joint ``kp`` [N m/rad], ``kd`` [N m s/rad], ``ki`` [N m/(rad s)], the
    derivative filter ``tau_f`` [s] and the angular-acceleration estimator's bandwidth [Hz]."""

    kp: tuple[float, ...]
    kd: tuple[float, ...]
    ki: tuple[float, ...]
    derivative_filter_s: float
    estimator_bandwidth_hz: float

    def vector(self) -> np.ndarray:
        """``log`` of every gain (the search's coordinates)."""
        return np.log(np.r_[self.kp, self.kd, self.ki, self.derivative_filter_s, self.estimator_bandwidth_hz])

    @classmethod
    def from_vector(cls, x: np.ndarray, n: int) -> "Gains":
        v = np.exp(np.asarray(x, float))
        return cls(tuple(v[:n]), tuple(v[n:2 * n]), tuple(v[2 * n:3 * n]), float(v[3 * n]), float(v[3 * n + 1]))

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()}


def gains_of(robot: linmodel.Robot) -> Gains:
    """The robot file's gain set."""
    c = robot.controller
    return Gains(tuple(c.kp), tuple(c.kd), tuple(c.ki), float(c.derivative_filter_s),
                 float(robot.sensors.estimator_bandwidth_hz))


def robot_with_gains(robot: linmodel.Robot, g: Gains) -> linmodel.Robot:
    """``robot`` with the gain set (the description itself is unchanged)."""
    c = dataclasses.replace(robot.controller, kp=tuple(map(float, g.kp)), kd=tuple(map(float, g.kd)),
                            ki=tuple(map(float, g.ki)), derivative_filter_s=float(g.derivative_filter_s))
    s = dataclasses.replace(robot.sensors, estimator_bandwidth_hz=float(g.estimator_bandwidth_hz))
    return dataclasses.replace(robot, controller=c, sensors=s)


@dataclass(frozen=True, eq=False)
class LinearDesign:
    """What every evaluation shares: the robot, its linearisation, the DDC block, the band [Hz],
    Table 2's motion amplitudes on ``x_v, y_v, theta_v`` [m, m, rad], the noise densities."""

    robot: linmodel.Robot
    lin: Linearisation
    ddc: ct.StateSpace
    band_hz: np.ndarray
    motion: np.ndarray
    noise_density: dict[str, float]
    torque_limit: np.ndarray | None
    noise_sigmas: float
    gravity_torque: np.ndarray
    noise_hz: np.ndarray
    ddc_band: np.ndarray          # (freqs, n, 7): the DDC's response over the sensors' outputs
    ddc_noise: np.ndarray
    ddc_damping: float
    hold_s: float = 0.0           # the feed-forward torques' delay [s]: half a sample period
    sensor_cache: dict = dataclasses.field(default_factory=dict, repr=False)   # see _sensors


def linear_design(robot: linmodel.Robot, band_hz: np.ndarray, motion: np.ndarray,
                  noise_sigmas: float = 1.0) -> LinearDesign:
    """Linearise ``robot`` at its nominal pose once (vehicle at rest, the robot's payload)."""
    dyn = linmodel.derive(robot)
    lin = linearise(dyn, dyn.rest_state())
    s = robot.sensors
    nd = {"xv_ddot": s.accel_noise_density, "yv_ddot": s.accel_noise_density, "thv_dot": s.gyro_noise_density}
    lim = None if robot.actuators.torque_limit is None else np.asarray(robot.actuators.torque_limit, float)
    tau_g = np.asarray(dyn.G(dyn.rest_state()), float).ravel()[3:]
    f_noise = np.logspace(np.log10(_NOISE_F0_HZ), np.log10(robot.controller.sample_rate_hz / 2), _NOISE_POINTS)
    ddc = ddc_block(lin)
    cols = [SENSOR_OUTPUTS.index(u) for u in ddc.input_labels]

    def over_sensors(f: np.ndarray) -> np.ndarray:
        R = np.zeros((f.size, robot.n, len(SENSOR_OUTPUTS)), complex)
        R[:, :, cols] = _response(ddc, f)
        return R

    band = np.asarray(band_hz, float)
    return LinearDesign(robot, lin, ddc, band, np.asarray(motion, float), nd, lim, float(noise_sigmas), tau_g,
                        f_noise, over_sensors(band), over_sensors(f_noise), _damping(np.asarray(ddc.A))[1],
                        0.5 / robot.controller.sample_rate_hz)


@dataclass(frozen=True)
class Evaluation:
    """One gain set's linear figures (module docstring); lengths in m, torques in N m."""

    stable: bool
    objective: float
    forced_with: np.ndarray       # (freqs, 2) x, y
    forced_without: np.ndarray    # (freqs, 2)
    noise_rms: np.ndarray         # (2,) x, y
    torque_rms: np.ndarray        # (n,)
    disk_margin_bound: float
    damping: float
    gravity_response: np.ndarray  # (freqs, 2) per unit relative change of gravity [m]

    def summary(self) -> dict:
        return {"stable": self.stable, "objective_mm": 1e3 * self.objective,
                "worst_forced_with_ddc_mm": 1e3 * float(self.forced_with.max()),
                "noise_rms_mm": (1e3 * self.noise_rms).tolist(), "torque_noise_rms_nm": self.torque_rms.tolist(),
                "disk_margin_estimate": self.disk_margin_bound, "min_damping": self.damping}


def _sensors(d: LinearDesign, g: Gains, f_hz: np.ndarray) -> tuple[float, np.ndarray]:
    """The sensor block's smallest damping ratio and its response (freqs, 7, 7) at ``f_hz``;
    they depend on the estimator's bandwidth alone, which a finite-difference step in any other
    gain leaves alone, so the last few are kept on ``d``."""
    key = (float(g.estimator_bandwidth_hz), np.asarray(f_hz, float).tobytes())
    if key not in d.sensor_cache:
        sens = sensor_block(SensorModel.from_robot(robot_with_gains(d.robot, g)))
        if len(d.sensor_cache) >= 8:
            d.sensor_cache.pop(next(iter(d.sensor_cache)))
        d.sensor_cache[key] = (_damping(np.asarray(sens.A))[1], _response(sens, f_hz))
    return d.sensor_cache[key]


def _closed(d: LinearDesign, g: Gains) -> ct.StateSpace:
    """The closed loop without DDC. The loop's inputs: the plant's vehicle
    motion (9), the measured attitude ``theta_v_meas`` of the gravity compensation (1), the
    feed-forward torques ``tau_ff*`` (n); outputs the tip errors (vehicle frame) and the joint
    torques. On a prescribed vehicle the sensors and the DDC are a feed-forward outside the
    loop, so they are composed with it by frequency response (:func:`_with_sensors`, the sensors'
    block: :func:`_sensors`)."""
    n = d.robot.n
    pid = pid_block(PIDGains(np.asarray(g.kp), np.asarray(g.ki), np.asarray(g.kd), g.derivative_filter_s), d.lin)
    ins = list(VEHICLE + VEHICLE_DOT + VEHICLE_DDOT) + ["theta_v_meas"] + torque_names(n, "tau_ff")
    outs = ["x_err_vehicle", "y_err_vehicle"] + torque_names(n)
    return ct.interconnect([d.lin.arm, pid, _torque_sum(n, True)], inplist=ins, outlist=outs, inputs=ins,
                           outputs=outs, check_unused=False)


def _with_sensors(G0: np.ndarray, ddc: np.ndarray | None, S: np.ndarray, f_hz: np.ndarray,
                  hold_s: float) -> np.ndarray:
    """The responses (freqs, outputs, 9 + 7) to the plant's motion inputs and the sensors'
    inputs (:data:`SENSOR_INPUTS`) from the loop's ``G0`` (:func:`_closed`), the sensors' ``S``
    (freqs, 7, 7) and the DDC's (freqs, n, 7 sensor outputs; None: without DDC) at ``f_hz``, the
    feed-forward torques delayed by ``hold_s`` (module text)."""
    att = SENSOR_OUTPUTS.index("theta_v_meas")
    ff = G0[:, :, 9:] * np.exp(-2j * np.pi * np.asarray(f_hz, float) * hold_s)[:, None, None]
    G = np.concatenate([G0[:, :, :9], ff[:, :, :1] @ S[:, att:att + 1, :]], axis=2)
    if ddc is not None:
        G[:, :, 9:] += ff[:, :, 1:] @ ddc @ S
    return G


def _response(sys: ct.StateSpace, f_hz: np.ndarray) -> np.ndarray:
    """Complex response (freqs, outputs, inputs) at ``f_hz``: through the eigendecomposition of
    ``A`` (one ``O(n^2)`` product per frequency) when its eigenvectors are well conditioned, else
    one solve per frequency."""
    A, B, C, D = (np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
    s = 2j * np.pi * np.asarray(f_hz, float)
    if A.shape[0] == 0:
        return np.broadcast_to(D, (s.size,) + D.shape).astype(complex)
    lam, V = np.linalg.eig(A)
    if np.linalg.cond(V) < _EIG_COND:
        Bt, Ct = np.linalg.solve(V, B), C @ V
        return (Ct[None, :, :] / (s[:, None, None] - lam[None, None, :])) @ Bt + D
    X = np.linalg.solve(s[:, None, None] * np.eye(A.shape[0]) - A, np.broadcast_to(B, (s.size,) + B.shape))
    return C @ X + D


def _motion_columns(d: LinearDesign, G: np.ndarray, f_hz: np.ndarray) -> np.ndarray:
    """Response (freqs, outputs) to the base oscillation ``d.motion`` on ``x_v, y_v, theta_v``:
    the plant's position, rate and acceleration channels and the sensors' (``G_p + s G_v + s^2 G_a``)."""
    s = 2j * np.pi * f_hz
    out = np.zeros(G.shape[:2], complex)
    for k in range(3):
        m = d.motion[k]
        out += m * (G[:, :, k] + s[:, None] * G[:, :, 3 + k] + s[:, None] ** 2 * G[:, :, 6 + k])
        sk = 9 + SENSOR_INPUTS.index(VEHICLE_DOT[k])
        out += m * (s[:, None] * G[:, :, sk] + s[:, None] ** 2 * G[:, :, 9 + SENSOR_INPUTS.index(VEHICLE_DDOT[k])])
    out += d.motion[2] * G[:, :, 9 + SENSOR_INPUTS.index("theta_v")]
    return out


def _noise_rms(d: LinearDesign, G: np.ndarray) -> np.ndarray:
    """RMS of every output from the sensors' white noise, up to Nyquist (module docstring), from
    the responses ``G`` (freqs, outputs, 16) with DDC at :attr:`LinearDesign.noise_hz`."""
    f = d.noise_hz
    col = {u: 9 + SENSOR_INPUTS.index(u) for u in SENSOR_INPUTS}
    s = 2j * np.pi * f
    psd = (np.abs(G[:, :, col["xv_ddot"]]) ** 2 * d.noise_density["xv_ddot"] ** 2
           + np.abs(G[:, :, col["yv_ddot"]]) ** 2 * d.noise_density["yv_ddot"] ** 2
           + np.abs(G[:, :, col["thv_dot"]] + s[:, None] * G[:, :, col["thv_ddot"]]) ** 2 * d.noise_density["thv_dot"] ** 2)
    return np.sqrt(np.trapezoid(psd, f, axis=0) + psd[0] * f[0])


def _damping(A: np.ndarray) -> tuple[bool, float]:
    ev = np.linalg.eigvals(A)
    if ev.size == 0:
        return True, 1.0
    mag = np.abs(ev)
    z = np.where(mag > 0, -ev.real / np.where(mag > 0, mag, 1.0), 1.0)
    return bool(ev.real.max() < 0), float(z.min())


def _blocks(d: LinearDesign, g: Gains) -> Blocks:
    pid = pid_block(PIDGains(np.asarray(g.kp), np.asarray(g.ki), np.asarray(g.kd), g.derivative_filter_s), d.lin)
    return Blocks(plant=d.lin.arm, controller=pid, ddc=d.ddc, sensors=_IDEAL_SENSORS, n=d.robot.n,
                  linearisation=d.lin)


def _margin_bound(d: LinearDesign, g: Gains) -> float:
    loop = joint_loops_broken(_blocks(d, g))
    M = sensitivity_response(loop, _MARGIN_W) - 0.5 * np.eye(loop.n)
    return float(1.0 / np.linalg.svd(M, compute_uv=False)[:, 0].max())


def final_margin(d: LinearDesign, g: Gains) -> DiskMargin:
    """The multi-loop disk margin (balanced) of the loop broken at the plant input, exact for up
    to three joints (:func:`design.loops.disk_margins.multiloop_disk_margin`)."""
    return multiloop_disk_margin(joint_loops_broken(_blocks(d, g)))


def evaluate_gains(d: LinearDesign, g: Gains) -> Evaluation:
    """The linear figures of one gain set (module docstring)."""
    n = d.robot.n
    sys0 = _closed(d, g)
    f_all = np.r_[d.band_hz, d.noise_hz]
    zeta_sensors, S = _sensors(d, g, f_all)
    # block-triangular (prescribed vehicle): the loop's modes, the sensors' and the DDC block's
    stable, zeta = _damping(np.asarray(sys0.A))
    zeta = min(zeta, d.ddc_damping, zeta_sensors)
    inf2 = np.full((d.band_hz.size, 2), np.inf)
    if not stable:
        return Evaluation(False, np.inf, inf2, inf2, np.full(2, np.inf), np.full(n, np.inf), -1.0, zeta, inf2)
    G0 = _response(sys0, f_all)
    nb = d.band_hz.size
    G = _with_sensors(G0, np.r_[d.ddc_band, d.ddc_noise], S, f_all, d.hold_s)
    fw = np.abs(_motion_columns(d, G[:nb], d.band_hz))[:, :2]
    fo = np.abs(_motion_columns(d, _with_sensors(G0[:nb], None, S[:nb], d.band_hz, d.hold_s), d.band_hz))[:, :2]
    gravity = np.abs(G0[:nb, :2, 10:10 + n] @ d.gravity_torque)
    rms = _noise_rms(d, G[nb:])
    objective = float((fw + d.noise_sigmas * rms[None, :2]).max())
    return Evaluation(True, objective, fw, fo, rms[:2], rms[2:2 + n], _margin_bound(d, g), zeta, gravity)
