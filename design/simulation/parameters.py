"""The run-time parameter vector of the compiled closed loop: motion, controller gains, sensor
settings and option switches, so that changing any of them never recompiles the period function."""

from __future__ import annotations

import dataclasses

import numpy as np

import linmodel
from linmodel import N_VEHICLE, Layout
from linmodel.latency import attitude_latency_s, reaction_latency_s
from linmodel.parametric_dynamics import geometry_names, geometry_vector

from ..blocks import ddc_mode
from .motion import MOTION, BaseMotion
from .options import SimulationOptions

#: A torque limit that never binds [N m] (the limits are parameters, always applied).
UNLIMITED_TORQUE = 1e12


def parameter_layout(n: int, geometric: bool = False) -> Layout:
    """The parameter vector of a robot with ``n`` joints.

    ``motion`` (:data:`design.simulation.motion.MOTION`); ``payload`` the plant's payload mass [kg]
    (read only by a plant built with the payload as a parameter, :class:`design.simulation.plant.
    Plant`); switches ``ddc``, ``aware`` (reaction-aware
    DDC), ``ideal`` (sensors), ``gatt`` (gravity compensation at the measured attitude); ``lead``
    the external-acceleration predictor's latency per vehicle channel in samples; ``m_model`` the
    DDC model's payload [kg]; ``enc`` the encoder step [rad] (0: not quantised); ``abias``,
    ``gbias`` the sensor biases [m/s^2, rad/s]; ``tlim`` [N m]; ``thd`` the set-point [rad];
    ``kp``, ``kd``, ``ki`` the PID gains; ``tauf`` the derivative filter [s]; ``abw``, ``gbw`` the
    accelerometer's and gyro's bandwidths [Hz]; ``tlat`` the attitude predictor's horizon [s].
    ``geometric``: then ``geometry``, the robot's physical numbers
    (:func:`linmodel.parametric_dynamics.geometry_names`), for a loop built once for every robot
    with ``n`` links.
    """
    geometry = [("geometry", len(geometry_names(n)))] if geometric else []
    return Layout([("motion", MOTION.size), ("payload", 1), ("ddc", 1), ("aware", 1), ("lead", N_VEHICLE), ("ideal", 1),
                   ("gatt", 1), ("m_model", 1), ("enc", 1), ("abias", 1), ("gbias", 1), ("tlim", n),
                   ("thd", n), ("kp", n), ("kd", n), ("ki", n), ("tauf", 1), ("abw", 1), ("gbw", 1),
                   ("tlat", 1), *geometry])


def parameter_vector(robot: linmodel.Robot, vehicle: str, sampled: bool, dt: float, motion: BaseMotion,
                     options: SimulationOptions, geometric: bool = False) -> np.ndarray:
    """The parameters (:func:`parameter_layout`) of one run of ``robot`` on a ``vehicle``
    ("prescribed" or "free") under ``motion`` and ``options``, sampled at ``dt`` [s] or not
    (``geometric``: with ``robot``'s physical numbers as ``geometry``)."""
    r = robot
    ideal = r.sensors.ideal if options.ideal is None else options.ideal
    m_model = r.payload.mass if options.model_payload_kg is None else options.model_payload_kg
    lim = r.actuators.torque_limit
    tlim = np.full(r.n, UNLIMITED_TORQUE) if (lim is None or not options.torque_limits) else np.array(lim)
    thd = r.nominal_joints if options.setpoint is None else np.asarray(options.setpoint, dtype=float)
    enc = 2 * np.pi / 2 ** r.sensors.encoder_bits if (options.quantise and sampled) else 0.0
    bias = 1.0 if options.bias else 0.0
    predict = r.sensors.attitude_prediction if options.attitude_prediction is None else options.attitude_prediction
    tlat = attitude_latency_s(dataclasses.replace(r.sensors, ideal=bool(ideal), attitude_prediction=predict))
    mode = ddc_mode(options.ddc)
    if mode == "naive" and vehicle == "free" and not sampled:
        raise ValueError("ddc='naive' needs the sampled mode on a free vehicle (the continuous mode has no "
                         "causal measurement of the torque's own reaction)")
    aware = mode in ("reaction", "reaction_lagged")
    lead = (reaction_latency_s(dataclasses.replace(r.sensors, ideal=bool(ideal)), dt) / dt
            if (mode == "reaction" and sampled) else np.zeros(N_VEHICLE))
    geometry = {"geometry": geometry_vector(r)} if geometric else {}
    return parameter_layout(r.n, geometric).join(
        motion=motion.vector(), payload=r.payload.mass, ddc=float(mode != "off"), aware=float(aware), lead=lead, ideal=float(ideal),
        gatt=1.0 if options.gravity_attitude == "measured" else 0.0, m_model=m_model, enc=enc,
        abias=bias * r.sensors.accel_bias, gbias=bias * r.sensors.gyro_bias, tlim=tlim, thd=thd,
        kp=r.controller.kp, kd=r.controller.kd, ki=r.controller.ki, tauf=r.controller.derivative_filter_s,
        abw=r.sensors.accel_bandwidth_hz, gbw=r.sensors.gyro_bandwidth_hz, tlat=tlat, **geometry)
