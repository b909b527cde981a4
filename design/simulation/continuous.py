"""The controller of :mod:`design.simulation.controller` in continuous time (``sampled=False``).

The controller acts at every integrator stage; the integral, the derivative filter ``xi``
(``w = (theta - xi) / tau_f``) and the sensor low-passes are ODE states; the sensor delay is a
first-order Pade approximation (as in the linear model); no noise and no encoder quantisation. On a
free vehicle the accelerometer reads the acceleration under zero joint torque (the algebraic loop
``tau -> vehicle acceleration -> DDC -> tau`` is broken there), so only the reaction-aware law's
algebraic term applies; the naive law has no causal form here.
"""

from __future__ import annotations

import casadi as ca

from linmodel import Layout

from .controller import (CHANNELS, VEL_LEAK_S, ControllerModel, Measurements, channel_time_constants,
                         control_torque, raw_samples, select)
from .plant import VehicleSignals


def continuous_layout(cm: ControllerModel, delay_s: float) -> Layout:
    """The continuous controller's state: integral ``z``, derivative filter ``xi``, sensor
    low-passes ``lpy``, Pade delay states ``pade`` (none for ``delay_s = 0``), integrated
    accelerometer ``vel``, tracking filter ``est``."""
    n, nch = cm.n, CHANNELS.size
    return Layout([("z", n), ("xi", n), ("lpy", nch), ("pade", nch if delay_s > 0 else 0), ("vel", 2),
                   ("est", cm.estimator_size)])


def continuous_controller(cm: ControllerModel, p: dict, c: dict, sig: VehicleSignals, theta,
                          delay_s: float) -> tuple:
    """``(tau, sat, cdot)``: the torque [N m] at one instant and the controller's state derivative
    by name, from the true vehicle motion ``sig`` (free vehicle: under zero torque) and joint angles."""
    u = raw_samples(sig, p)
    if delay_s > 0:
        pade_dot = (u - c["pade"]) / (delay_s / 2)
        ud = 2 * c["pade"] - u
    else:
        pade_dot, ud = ca.SX(0, 1), u
    lp_dot = (ud - c["lpy"]) / channel_time_constants(p)
    ch, ch_dot = CHANNELS.split(c["lpy"]), CHANNELS.split(lp_dot)
    e = p["thd"] - theta
    w = (theta - c["xi"]) / p["tauf"]
    meas = Measurements(theta=theta, accel=select(p, sig.accel, ch["accel"]),
                        ang_accel=select(p, sig.ang_accel, ch_dot["rate"]),
                        velocity=select(p, sig.velocity, c["vel"]), rate=select(p, sig.rate, ch["rate"]),
                        pitch=select(p, sig.pitch, ch["pitch"] + p["tlat"] * ch["rate"]),
                        roll=select(p, sig.roll, ch["roll"] + p["tlat"] * ch_dot["roll"]))
    tau, sat, _, est_dot = control_torque(cm, p, meas, e, c["z"], w, "measured" if cm.free else None, c["est"])
    vel_dot = ch["accel"] - c["vel"] / VEL_LEAK_S
    return tau, sat, dict(z=e, xi=w, lpy=lp_dot, pade=pade_dot, vel=vel_dot, est=est_dot)


def continuous_rest_state(p: dict, c: dict, sig: VehicleSignals, theta, delay_s: float) -> dict:
    """The continuous controller's state at rest where ``sig`` (under zero torque) and ``theta``
    were taken: the filters at their steady state, the integral ``c["z"]`` kept."""
    u0 = raw_samples(sig, p)
    return dict(z=c["z"], xi=theta, lpy=u0, pade=u0 if delay_s > 0 else ca.SX(0, 1), vel=sig.velocity)
