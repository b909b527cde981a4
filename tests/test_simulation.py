"""Nonlinear sampled simulation (design.simulation): against the linear model's Bode gains, an exact
DDC, the energy balance, step halving, torque limits, seeded noise, the free vehicle's equilibrium."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import linmodel
from design.simulation import (BaseMotion, SimulationOptions, simulate, simulator, steady_amplitude,
                               step_halving_error)

ROBOT = linmodel.paper_robot()
SMALL = math.radians(0.01)   # small amplitude: the nonlinear loop behaves linearly


def _amp(res, period, start, periods=2, which="fund"):
    k = 1 if which == "fund" else 0
    return np.array([steady_amplitude(res.t, res.error[:, i], period, start, periods)[k] for i in (0, 1)])


def _linear_gain(ideal: bool, ddc: bool, f: float) -> np.ndarray:
    """|x_err_vehicle|, |y_err_vehicle| per rad of theta_v from the continuous linear closed loop (design.loops)."""
    from design.loops.closed_loop import closed_loops
    from design.loops.frequency import frequency_gain
    cl = closed_loops(ROBOT, ideal_sensors=ideal)["with_ddc" if ddc else "without_ddc"]
    G = frequency_gain(cl.ss, [f])
    j = list(cl.ss.input_labels).index("theta_v")
    outs = list(cl.ss.output_labels)
    return np.abs([G[outs.index("x_err_vehicle"), j, 0], G[outs.index("y_err_vehicle"), j, 0]])


@pytest.mark.parametrize("f", [0.5, 1.0])
@pytest.mark.parametrize("ideal", [True, False])
def test_small_amplitude_matches_linear_bode_without_ddc(f, ideal):
    """Sampled nonlinear simulation vs the analytic Bode gain of the linear model: within 5%."""
    lin = _linear_gain(ideal, False, f)
    m = BaseMotion(f, SMALL, 0.0)
    o = SimulationOptions(ddc=False, ideal=ideal, noise=0.0, quantise=False)
    res = simulate(ROBOT, 2.0 + 2.0 / f, m, o, periodic_start=True)
    sim = _amp(res, 1.0 / f, 2.0) / SMALL
    assert np.all(np.abs(sim - lin) <= 0.05 * lin), (sim, lin)


@pytest.mark.parametrize("f", [0.5, 1.0])
def test_continuous_mode_with_ddc_and_sensor_lag_matches_linear_bode(f):
    """Continuous mode (Pade delay, continuous filters) with DDC: the residual is the sensor lag's,
    and matches the linear model's DDC residual within 5%."""
    lin = _linear_gain(False, True, f)
    m = BaseMotion(f, SMALL, 0.0)
    o = SimulationOptions(ddc=True, ideal=False, noise=0.0, quantise=False)
    res = simulate(ROBOT, 2.0 + 2.0 / f, m, o, sampled=False, periodic_start=True)
    sim = _amp(res, 1.0 / f, 2.0) / SMALL
    assert np.all(np.abs(sim - lin) <= 0.05 * lin), (sim, lin)


def test_exact_model_ideal_sensors_leaves_numerical_error_only():
    """Continuous control, exact model, ideal sensors: DDC cancels the disturbance to rounding.
    Sampled: what is left is the zero-order hold's half-sample lag, which halves with the period."""
    m = BaseMotion(0.5, math.radians(2.0), 0.0)
    o = SimulationOptions(ddc=True, ideal=True)
    cont = simulate(ROBOT, 4.0, m, o, sampled=False, periodic_start=True)
    assert np.max(np.abs(cont.error)) < 1e-9
    without = simulate(ROBOT, 4.0, m, dataclasses.replace(o, ddc=False), periodic_start=True)
    amp_without = _amp(without, 2.0, 0.0, 2, "p2p").max()
    sampled = simulate(ROBOT, 4.0, m, o, periodic_start=True)
    amp_1k = _amp(sampled, 2.0, 0.0, 2, "p2p").max()
    w, T = 2 * np.pi * 0.5, 1e-3
    assert amp_1k < 2 * (w * T / 2) * amp_without       # a half-sample lag of the cancellation
    fast = dataclasses.replace(ROBOT, controller=dataclasses.replace(ROBOT.controller, sample_rate_hz=2000.0))
    sampled2 = simulate(fast, 4.0, m, o, periodic_start=True, jit=False)
    amp_2k = _amp(sampled2, 2.0, 0.0, 2, "p2p").max()
    assert 0.4 < amp_2k / amp_1k < 0.6                  # first order in the sample period


def test_energy_residual_small_and_catches_integrator_error():
    """E - E0 - W stays at rounding level with the default step and grows like h^4 with coarse steps."""
    m = BaseMotion(100.0, math.radians(2.0), math.radians(11.0))
    o = SimulationOptions(ddc=False, noise=0.0)
    fine = simulator(ROBOT, substeps=4, jit=False).run(0.5, m, o)     # also the SX-VM fallback
    coarse = simulator(ROBOT, substeps=1, jit=False).run(0.5, m, o)
    assert fine.relative_energy_residual < 1e-6
    ratio = coarse.relative_energy_residual / fine.relative_energy_residual
    assert 100 < ratio < 600        # RK4: a quarter of the step, 4**4 = 256 times less
    slow = simulate(ROBOT, 4.0, BaseMotion(0.5, math.radians(2.0), math.radians(11.0)), o)
    assert slow.relative_energy_residual < 1e-10


def test_step_halving_accuracy_stated():
    est = step_halving_error(ROBOT, 2.0, BaseMotion(1.0, math.radians(2.0), math.radians(11.0)),
                             SimulationOptions(ddc=True), jit=False)
    assert est["estimated_error_m"] < 1e-9 and est["max_error_m"] > 1e-5


def test_torque_limits_hold_and_saturation_reported():
    m = BaseMotion(100.0, math.radians(2.0), 0.0)
    res = simulate(ROBOT, 0.2, m, SimulationOptions(ddc=True))
    lim = np.array(ROBOT.actuators.torque_limit)
    assert np.all(np.abs(res.tau) <= lim + 1e-9)
    assert res.saturated.mean() > 0.5
    free = simulate(ROBOT, 0.2, m, SimulationOptions(ddc=True, torque_limits=False))
    assert np.abs(free.tau[:, 0]).max() > 10 * lim[0]   # what DDC asks for at 100 Hz


def test_noise_is_seeded():
    m = BaseMotion(1.0, math.radians(2.0), 0.0)
    sim = simulator(ROBOT)
    a = sim.run(0.5, m, SimulationOptions(), rng=np.random.default_rng(7))
    b = sim.run(0.5, m, SimulationOptions(), rng=np.random.default_rng(7))
    c = sim.run(0.5, m, SimulationOptions(), rng=np.random.default_rng(8))
    assert np.array_equal(a.tau, b.tau) and not np.array_equal(a.tau, c.tau)
    quiet = sim.run(0.5, m, SimulationOptions(noise=0.0), rng=np.random.default_rng(7))
    assert not np.array_equal(a.tau, quiet.tau)


def test_encoder_resolution_bounds_static_error():
    """At rest with only encoder quantisation, the tip error stays within the resolution's lever arm."""
    res = simulate(ROBOT, 1.0, BaseMotion(), SimulationOptions(noise=0.0, bias=False))
    step = 2 * np.pi / 2 ** ROBOT.sensors.encoder_bits
    reach = sum(link.length for link in ROBOT.links)
    assert np.max(np.abs(res.error)) < ROBOT.n * step * reach


def test_free_vehicle_settles_to_static_tilt_and_keeps_energy_balance():
    """Free vehicle on its suspension (no DDC): the arm's moment tilts the vehicle to the static
    balance of Eq. 2's vehicle rows (S - G = 0 at rest); the energy balance, with the suspension
    damping's and a tip force's work, converges like h^4."""
    dyn = linmodel.derive(ROBOT)
    res = simulate(ROBOT, 2.0, BaseMotion(), SimulationOptions(ddc=False), vehicle="free", substeps=4, jit=False)
    q, qd = res.q[-1], res.qd[-1]
    bal = dyn.suspension(q, qd) - dyn.G(q)
    Mg = ROBOT.total_mass * ROBOT.world.gravity
    assert np.max(np.abs(bal[:3])) < 1e-3 * Mg
    assert abs(q[2]) > 1e-4                      # the suspension did deflect
    F = np.array([2.0, -5.0, 0.0])
    a = simulate(ROBOT, 1.0, BaseMotion(), SimulationOptions(ddc=False), vehicle="free", substeps=2, tip_force=F, jit=False)
    b = simulate(ROBOT, 1.0, BaseMotion(), SimulationOptions(ddc=False), vehicle="free", substeps=4, tip_force=F, jit=False)
    assert b.relative_energy_residual < 1e-5
    assert 8 < a.relative_energy_residual / b.relative_energy_residual < 32


def test_free_vehicle_with_ddc_stays_bounded_and_keeps_energy_balance():
    """Free vehicle from rest with the package's (reaction-aware) DDC and default sensors: bounded, no
    saturation, the energy balance holds (tests/test_coupled_ddc.py: stability, naive divergence)."""
    res = simulate(ROBOT, 2.0, BaseMotion(), SimulationOptions(), vehicle="free", substeps=4, jit=False)
    assert np.all(np.isfinite(res.q)) and not res.saturated.any()
    assert np.abs(res.q[-500:, 3:] - ROBOT.nominal_joints).max() < 2e-3
    coarse = simulate(ROBOT, 2.0, BaseMotion(), SimulationOptions(), vehicle="free", substeps=2, jit=False)
    assert res.relative_energy_residual < 2e-5          # the start from rest tips the vehicle: a stiff transient
    assert 8 < coarse.relative_energy_residual / res.relative_energy_residual < 32      # RK4: h^4
    with pytest.raises(ValueError, match="ddc must be"):
        SimulationOptions(ddc="reactive")
    with pytest.raises(ValueError, match="sampled mode"):
        simulate(ROBOT, 0.01, BaseMotion(), SimulationOptions(ddc="naive"), vehicle="free", sampled=False, jit=False)


def test_prescribed_vehicle_naive_and_reaction_aware_ddc_coincide():
    """A prescribed base does not respond to the arm (B = 0): both DDC laws are Eq. 16's, bit for bit."""
    m = BaseMotion(0.5, math.radians(2.0), math.radians(11.0))
    sim = simulator(ROBOT, jit=False)
    a = sim.run(0.5, m, SimulationOptions(ddc="reaction"), rng=np.random.default_rng(3))
    b = sim.run(0.5, m, SimulationOptions(ddc="naive"), rng=np.random.default_rng(3))
    assert np.array_equal(a.tau, b.tau) and np.array_equal(a.q, b.q)
