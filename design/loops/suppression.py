"""How much DDC suppresses in the linear model, and why it falls off: ideal sensors, the attitude
predictor, and the sensors' lag (Eq. 16 with the sensor chain of ``design.blocks.sensors``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

import linmodel
from linmodel.latency import lowpass_lag_s

from ..blocks.sensors import sensor_block
from .closed_loop import closed_loop
from .frequency import BodeData, bode_data

__all__ = ["SuppressionStudy", "suppression_study"]


@dataclass(frozen=True)
class SuppressionStudy:
    """DDC's suppression of the end-effector error from ``theta_v`` beside what limits it.

    ``ideal``: Bode data at ``frequencies_hz`` with ideal sensors and the exact model.
    ``without_predictor``: suppression (without / with DDC), shape (2, len(frequencies_hz)), rows
    x and y error (vehicle frame), with ``sensors.attitude_prediction = false`` (inf where the
    error with DDC is zero).
    ``chain_latency_s``: ``tau_LP + T``, the gyro low-pass's lag plus the delay (0 if ideal) [s];
    ``lag_estimate``: the low-frequency estimate ``1 / (w (tau_LP + T))`` at ``frequencies_hz``.
    ``high_hz``: the highest frequency of the Bode data, where ``lowpass_phase_deg`` (``atan(f /
    f_gyro)``) and ``delay_phase_deg`` (``360 f T``) are the sensor chain's phase lags [deg].
    """

    frequencies_hz: tuple[float, ...]
    ideal: BodeData
    without_predictor: np.ndarray
    chain_latency_s: float
    lag_estimate: tuple[float, ...]
    attitude_latency_s: float
    high_hz: float
    lowpass_phase_deg: float
    delay_phase_deg: float


def _without_predictor(data: BodeData, frequencies_hz: Sequence[float]) -> np.ndarray:
    """Suppression on x, y from theta_v with the attitude only low-passed and delayed."""
    raw = replace(data.blocks.sensor_model, attitude_prediction=False)
    swapped = data.blocks.replace(sensors=sensor_block(raw))
    g0, g1 = (np.abs(closed_loop(swapped, w).response(list(frequencies_hz))[:2, 2]) for w in (False, True))
    with np.errstate(divide="ignore"):       # inf where DDC cancels exactly (one link: it can)
        return g0 / g1


def suppression_study(robot: linmodel.Robot, data: BodeData,
                      frequencies_hz: Sequence[float] = (0.5, 1.0)) -> SuppressionStudy:
    """The study around ``data`` (:func:`design.loops.bode_data` of ``robot``, default sensors)."""
    sm = data.blocks.sensor_model
    ideal = bode_data(robot, list(frequencies_hz), dense=0, linearisation=data.blocks.linearisation,
                      ideal_sensors=True)
    tot = (lowpass_lag_s(sm.gyro_bandwidth_hz) + sm.delay_s) if not sm.ideal else 0.0
    est = tuple(1 / (2 * np.pi * f * tot) if tot else float("inf") for f in frequencies_hz)
    high = float(data.requested_hz[-1])
    lp = 0.0 if sm.ideal else math.degrees(math.atan(high / sm.gyro_bandwidth_hz))
    dl = 0.0 if sm.ideal else 360.0 * high * sm.delay_s
    return SuppressionStudy(frequencies_hz=tuple(float(f) for f in frequencies_hz), ideal=ideal,
                            without_predictor=_without_predictor(data, frequencies_hz), chain_latency_s=tot,
                            lag_estimate=est, attitude_latency_s=sm.attitude_latency_s, high_hz=high,
                            lowpass_phase_deg=lp, delay_phase_deg=dl)
