"""How the Table 2 residual with DDC depends on the sensors and the model, and where DDC runs out.

Runs of :func:`design.simulation.table2.run_case` (the nonlinear sampled simulation of the
Table 2 experiment, Eq. 16's controller with DDC) with one setting changed at a time: the
accelerometer's noise density, the payload mass the DDC's model assumes, and at a high
frequency the torque limits and the sensors' lag.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import linmodel

from .simulator import SimulationOptions
from .table2 import Amplitude, Table2Scenario, run_case

__all__ = ["DdcSensitivity", "ddc_sensitivity", "HighFrequencyLimits", "high_frequency_limits",
           "sensor_phase_lag_deg"]


@dataclass(frozen=True)
class DdcSensitivity:
    """Residual amplitudes with DDC at ``frequency_hz`` [Hz].

    ``noise``: ``(scale, amplitude)``, the accelerometer noise density times ``scale`` (gyro as in
    the robot file); ``mass``: ``(error, amplitude)``, the DDC model's payload ``m (1 + error)``
    while the plant keeps ``m``.
    """

    frequency_hz: float
    noise: tuple[tuple[float, Amplitude], ...]
    mass: tuple[tuple[float, Amplitude], ...]


def ddc_sensitivity(robot: linmodel.Robot, scenario: Table2Scenario, frequency_hz: float,
                    noise_scales: Sequence[float], mass_errors: Sequence[float]) -> DdcSensitivity:
    """The residual with DDC against accelerometer noise and payload-mass error in the DDC model.

    ``robot``: already carrying the scenario's payload and pose (``scenario_robot``).
    """
    noise = tuple((float(s), run_case(robot, scenario, frequency_hz, True, SimulationOptions(accel_noise=s)))
                  for s in noise_scales)
    mass = tuple((float(e), run_case(robot, scenario, frequency_hz, True,
                                     SimulationOptions(model_payload_kg=robot.payload.mass * (1 + e))))
                 for e in mass_errors)
    return DdcSensitivity(float(frequency_hz), noise, mass)


def sensor_phase_lag_deg(sensors: linmodel.Sensors, sample_rate_hz: float, frequency_hz: float) -> float:
    """Phase lag [deg] of the measured attitude at ``frequency_hz``: delay, gyro low-pass, one sample.

    ``w T_delay + atan(f / f_gyro) + w / f_s`` with ``w = 2 pi f``: the whole-sample delay, the
    first-order low-pass's exact phase and the sample-and-hold counted as one full sample.
    """
    w = 2 * math.pi * frequency_hz
    return math.degrees(w * sensors.delay_s + math.atan(frequency_hz / sensors.gyro_bandwidth_hz)
                        + w * sample_rate_hz ** -1)


@dataclass(frozen=True)
class HighFrequencyLimits:
    """DDC at a high base frequency without torque limits, with the robot file's and with ideal sensors.

    ``angular_acceleration``: the prescribed pitch's amplitude ``pitch w^2`` [rad/s^2];
    ``sensor_phase_deg``: :func:`sensor_phase_lag_deg` there.
    """

    frequency_hz: float
    angular_acceleration: float
    sensor_phase_deg: float
    unlimited: Amplitude
    unlimited_ideal: Amplitude


def high_frequency_limits(robot: linmodel.Robot, scenario: Table2Scenario,
                          frequency_hz: float = 100.0) -> HighFrequencyLimits:
    """DDC at ``frequency_hz`` [Hz] without torque limits (robot file's sensors, then ideal ones)."""
    w = 2 * math.pi * frequency_hz
    return HighFrequencyLimits(
        frequency_hz=float(frequency_hz),
        angular_acceleration=math.radians(scenario.pitch_deg) * w ** 2,
        sensor_phase_deg=sensor_phase_lag_deg(robot.sensors, robot.controller.sample_rate_hz, frequency_hz),
        unlimited=run_case(robot, scenario, frequency_hz, True, SimulationOptions(torque_limits=False)),
        unlimited_ideal=run_case(robot, scenario, frequency_hz, True,
                                 SimulationOptions(torque_limits=False, ideal=True)))
