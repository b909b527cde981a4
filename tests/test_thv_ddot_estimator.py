"""The angular-acceleration tracking filter (sensors.thv_ddot_estimator = "tracking") against the
differenced gyro: torque noise at rest against the analytic variance of each path, and the linear
DDC suppression it keeps."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import signal

import linmodel
from design.loops.closed_loop import closed_loop, default_blocks
from design.simulation import BaseMotion, SimulationOptions, simulate

BASE = linmodel.paper_robot()


def _robot(est: str, bw: float = 20.0) -> linmodel.Robot:
    return dataclasses.replace(BASE, sensors=dataclasses.replace(BASE.sensors, thv_ddot_estimator=est,
                                                                 estimator_bandwidth_hz=bw))


def _analytic_thv_ddot_std(robot: linmodel.Robot) -> float:
    """Std of the estimated angular acceleration for white gyro noise, from the transfer functions
    written out here: Tustin low-pass, backward difference / T, and (tracking) the Tustin form of
    (1 + a s) / (1 + s / w)^3 with a = 3 / w + delay + 1 / (2 pi f_g) + T / 2."""
    s = robot.sensors
    T = 1.0 / robot.controller.sample_rate_hz
    sigma = s.gyro_noise_density * np.sqrt(0.5 / T)
    tau = 1 / (2 * np.pi * s.gyro_bandwidth_hz)
    a_lp, b_lp = (2 * tau - T) / (2 * tau + T), T / (2 * tau + T)
    u = np.zeros(20000)
    u[0] = 1.0
    h = signal.lfilter([b_lp, b_lp], [1, -a_lp], u)
    h = signal.lfilter([1 / T, -1 / T], [1.0], h)
    if s.thv_ddot_estimator == "tracking":
        w = 2 * np.pi * s.estimator_bandwidth_hz
        a = 3 / w + s.delay_s + tau + T / 2
        num, den, _ = signal.cont2discrete(([a, 1.0], np.poly([-w, -w, -w]) / w ** 3), T, method="bilinear")
        h = signal.lfilter(np.ravel(num), den, h)
    return float(sigma * np.sqrt(np.sum(h ** 2)))


@pytest.fixture(scope="module")
def torque_noise():
    """Per joint: measured DDC torque std at rest (gyro noise only) and its analytic value |F_v[:, 2]| std."""
    dyn = linmodel.derive(BASE)
    lin = linmodel.linearise(dyn, dyn.rest_state())
    out = {}
    for est in ("difference", "tracking"):
        r = _robot(est)
        o = SimulationOptions(ddc=True, accel_noise=0.0, torque_limits=False, quantise=False)
        res = simulate(r, 3.0, BaseMotion(), o, jit=False, rng=np.random.default_rng(3))
        out[est] = (res.tau[500:].std(axis=0), np.abs(lin.F_v[:, 2]) * _analytic_thv_ddot_std(r))
    return out


def test_torque_noise_matches_the_analytic_variance(torque_noise):
    for est, (meas, ref) in torque_noise.items():
        assert np.allclose(meas, ref, rtol=0.1), (est, meas, ref)


def test_tracking_filter_cuts_torque_noise_tenfold(torque_noise):
    d, t = torque_noise["difference"][0], torque_noise["tracking"][0]
    assert np.all(t < d / 8), (d, t)      # 57/27/9 N m -> 5.4/2.6/0.9 N m (20 Hz)


@pytest.mark.parametrize("f_hz", [0.5, 1.0])
def test_tracking_filter_keeps_linear_suppression(f_hz):
    """Its numerator predicts over the chain's latency: suppression is no worse than the difference's."""
    dyn = linmodel.derive(BASE)
    lin = linmodel.linearise(dyn, dyn.rest_state())
    ratio = {}
    for est in ("difference", "tracking"):
        b = default_blocks(_robot(est), linearisation=lin)
        g = [np.abs(closed_loop(b, w).response([f_hz])[:2, 2, 0]) for w in (False, True)]
        ratio[est] = g[0] / g[1]
    assert np.all(ratio["tracking"] >= 25) and np.all(ratio["tracking"] >= ratio["difference"]), ratio
