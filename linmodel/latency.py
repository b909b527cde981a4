"""Latencies of the sensor chains [s]: the one definition that predictors and reports use.

A first-order low-pass ``1 / (s / (2 pi f) + 1)`` lags a slow signal by ``1 / (2 pi f)``; the
sensor delay adds ``delay_s``; a backward difference at period ``T`` adds ``T / 2``. ``sensors``
is a :class:`linmodel.Sensors` (or any object with its fields). Ideal sensors have no latency.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["lowpass_lag_s", "attitude_latency_s", "estimator_latency_s", "reaction_latency_s"]


def lowpass_lag_s(bandwidth_hz: float) -> float:
    """Low-frequency lag ``1 / (2 pi f)`` [s] (the time constant) of a first-order low-pass at ``f`` [Hz]."""
    return 1.0 / (2 * math.pi * bandwidth_hz)


def attitude_latency_s(sensors) -> float:
    """Latency of the attitude chain [s], ``delay + 1 / (2 pi f_gyro)``, that the predictor removes.

    0 for ideal sensors or with ``attitude_prediction = false``. The sampled simulation uses the
    same horizon: ``thv_hat = thv_meas + attitude_latency_s * thv_dot_meas``.
    """
    if sensors.ideal or not sensors.attitude_prediction:
        return 0.0
    return sensors.delay_s + lowpass_lag_s(sensors.gyro_bandwidth_hz)


def estimator_latency_s(sensors, sample_period_s: float = 0.0) -> float:
    """Latency of the measured angular acceleration that the tracking filter predicts over [s].

    ``delay + 1 / (2 pi f_gyro) + T / 2``: the whole-sample delay, the gyro low-pass's
    low-frequency lag and (sampled, ``sample_period_s = T``) the backward difference's half
    sample; ``T = 0`` for the continuous linear model. 0 for ideal sensors.
    """
    if sensors.ideal:
        return 0.0
    return sensors.delay_s + lowpass_lag_s(sensors.gyro_bandwidth_hz) + 0.5 * sample_period_s


def reaction_latency_s(sensors, sample_period_s: float) -> np.ndarray:
    """Latency of the measured external acceleration per channel ``[x, y, theta]`` [s], which the
    reaction-aware DDC's predictor removes: ``delay + 1 / (2 pi f)`` (``f`` the accelerometer's or
    the gyro's bandwidth), plus ``T / 2`` on theta (the angular acceleration is the backward
    difference of the rate). Zeros for ideal sensors. With ``thv_ddot_estimator = "tracking"``
    theta's entry is 0: the tracking filter predicts over that latency itself."""
    if sensors.ideal:
        return np.zeros(3)
    d = sensors.delay_s
    la = d + lowpass_lag_s(sensors.accel_bandwidth_hz)
    lg = d + lowpass_lag_s(sensors.gyro_bandwidth_hz) + 0.5 * sample_period_s
    if getattr(sensors, "thv_ddot_estimator", "difference") == "tracking":
        lg = 0.0
    return np.array([la, la, lg])
