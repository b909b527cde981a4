"""DDC on a free compliant vehicle (issues 4, 5, 8): the reaction-aware law certified and simulated, the
naive law's divergence shown twice (linear coupled loop and nonlinear simulation), and the linear coupled
loop checked against the nonlinear sampled simulation (its finite-difference period map and the growth and
decay rates of small perturbations)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import linmodel
from design.blocks.ddc import reaction_aware_gains, reaction_matrix
from design.simulation import BaseMotion, SimulationOptions, simulator
from design.stability.certificate import certify
from design.stability.checks import REQUIRED_CHECKS
from design.stability.grid import certification_grid, evaluate_grid
from design.stability.period_loop import LoopOptions, ddc_loop_gain, period_loop


# The naive law's divergence is shown with the raw differenced gyro (thv_ddot_estimator =
# "difference"): the tracking filter (the package default) damps it at most grid points, which
# the certificate test below covers with both estimators.
DEFAULT_ROBOT = linmodel.paper_robot()
ROBOT = replace(DEFAULT_ROBOT, sensors=replace(DEFAULT_ROBOT.sensors, thv_ddot_estimator="difference"))
QUIET = dict(noise=0.0, bias=False, quantise=False)


@pytest.fixture(scope="module")
def nominal():
    """Grid data at the nominal pose with the robot's payload, and the free vehicle's equilibrium."""
    return evaluate_grid(ROBOT, certification_grid(ROBOT, 1))


@pytest.fixture(scope="module")
def sim():
    return simulator(ROBOT, "free", jit=False)


def _equilibrium_state(sim, data, options, dq=None):
    q0 = data.q_eq[0].copy()
    if dq is not None:
        q0 = q0 + dq
    return sim.initial_state(BaseMotion(), options, q0=q0)


def _fd_period_map(sim, X, options, eps=1e-7):
    """Central finite differences of the nonlinear sampled step (no AD), at X."""
    P = sim.params(BaseMotion(), options)
    z3 = np.zeros(3)

    def f(x):
        return sim.step_fn(x, 0.0, z3, z3, P)[0].full().ravel()

    n = X.size
    J = np.zeros((n, n))
    for i in range(n):
        h = eps * max(1.0, abs(X[i]))
        e = np.zeros(n)
        e[i] = h
        J[:, i] = (f(X + e) - f(X - e)) / (2 * h)
    return J, f


def test_reaction_matrix_hand_identity(nominal):
    """(I - F_v B)^-1 = S H_M^-1 with S the Schur complement; F_v B's eigenvalues are -lambda/(1-lambda)."""
    H = nominal.H_eq[0]
    Fv, B, W = reaction_aware_gains(H)
    HM, Hvv = H[3:, 3:], H[:3, :3]
    S = HM - Fv @ np.linalg.solve(Hvv, Fv.T)
    assert np.allclose(W, S @ np.linalg.inv(HM), atol=1e-12)
    assert np.allclose(B, np.linalg.inv(H)[:3, 3:], atol=1e-12) and np.allclose(reaction_matrix(H), B)
    lam = np.linalg.eigvals(np.linalg.solve(HM, Fv @ np.linalg.solve(Hvv, Fv.T))).real
    assert np.allclose(np.sort(np.linalg.eigvals(Fv @ B).real), np.sort(-lam / (1 - lam)), atol=1e-9)
    assert ddc_loop_gain(nominal)[0] == pytest.approx(max(lam / (1 - lam)), rel=1e-9)


def _with_estimator(robot, estimator: str):
    return replace(robot, sensors=replace(robot.sensors, thv_ddot_estimator=estimator))


@pytest.mark.parametrize("estimator", ["tracking", "difference"])
def test_reaction_aware_coupled_loop_certified_naive_not(estimator):
    """The default grid (1,296 points): the package's DDC certified with either angular-acceleration
    estimate; the naive one unstable (informational, not counted) -- everywhere with the raw
    differenced gyro, where also the reaction-aware law without its latency predictor fails
    somewhere; the tracking filter's own prediction removes that lag."""
    robot = _with_estimator(DEFAULT_ROBOT, estimator)
    cert = certify(robot, scope=("coupled",), ddc_torque=False)
    c = {x.name: x for x in cert.checks}
    assert cert.grid.size >= 1000
    assert not cert.failed(), [x.name for x in cert.failed()]   # every required check that ran passed
    assert all(REQUIRED_CHECKS[name] == "sampled" for name in cert.not_run())   # the scope left those out
    assert c["coupled_eigenvalues"].numbers["max_abs_z"] < 1 and c["coupled_eigenvalues"].numbers["ddc"] == "reaction"
    assert c["coupled_lyapunov_matrix"].passed
    naive = c["coupled_eigenvalues_naive_ddc"]
    assert not naive.required and not naive.passed and naive.numbers["unstable_points"] > 0
    assert c["naive_ddc_self_loop_gain"].numbers["min_gain"] > 1 and not c["naive_ddc_self_loop_gain"].required
    lag = c["coupled_eigenvalues_reaction_lagged_ddc"]
    assert not lag.required
    if estimator == "difference":
        assert naive.numbers["unstable_points"] == cert.grid.size and not lag.passed
    # the exit status stays truthful: asking for the naive DDC as *the* law fails the certificate
    bad = certify(robot, 2, scope=("coupled",), options=LoopOptions(ddc="naive"))
    assert not bad.passed and "coupled_eigenvalues" in [x.name for x in bad.failed()]


@pytest.mark.parametrize("ddc,ideal", [("reaction", False), ("reaction", True), ("naive", False),
                                       ("reaction_lagged", False), ("off", False)])
def test_linear_coupled_loop_matches_simulation_period_map(sim, nominal, ddc, ideal):
    """Eigenvalues of the certified loop (the period map's exact Jacobian, payload as a parameter) vs the
    finite-difference Jacobian of the nonlinear CasADi step of the robot's own simulator at the free
    equilibrium: the dominant modes agree."""
    o = SimulationOptions(ddc=ddc, ideal=ideal, **QUIET)
    X = _equilibrium_state(sim, nominal, o)
    J, f = _fd_period_map(sim, X, o)
    assert np.max(np.abs(f(X) - X)[:2 * sim.nq]) < 1e-9            # an equilibrium of the nonlinear step
    es = np.linalg.eigvals(J)
    el = np.linalg.eigvals(period_loop(ROBOT, nominal, "free", LoopOptions(ddc=ddc, ideal_sensors=ideal, bias=False)).A[0])
    # the simulator's bookkeeping states (work integrals, velocity-integrator leak) sit at 1 and 1 - 1e-5
    es = es[(np.abs(es - 1) > 1e-6) & (np.abs(es - np.exp(-1e-5)) > 1e-8)]
    top = el[np.argsort(-np.abs(el))][:10]
    for z in top:
        assert np.min(np.abs(es - z)) < 2e-4 * max(1.0, abs(z)), (ddc, z)
    assert np.abs(es).max() == pytest.approx(np.abs(el).max(), rel=2e-4)
    assert (np.abs(el).max() < 1) == (ddc in ("reaction", "off"))


def test_naive_ddc_diverges_in_nonlinear_simulation_at_the_linear_rate(sim, nominal):
    """A 1e-12 rad perturbation on the free vehicle with the naive DDC grows per sample by the linear
    loop's spectral radius (2.8 near 240 Hz); with the torque limits it ends in a saturated oscillation of
    the whole arm, while the reaction-aware DDC stays near the equilibrium."""
    rho = np.abs(np.linalg.eigvals(period_loop(ROBOT, nominal, "free", LoopOptions(ddc="naive", bias=False)).A[0])).max()
    o = SimulationOptions(ddc="naive", torque_limits=False, **QUIET)
    dq = np.r_[0, 0, 0, 1e-12, 0, 0]
    X0 = _equilibrium_state(sim, nominal, o)
    X1 = _equilibrium_state(sim, nominal, o, dq)
    r0 = sim.run(0.03, options=o, X0=X0)
    r1 = sim.run(0.03, options=o, X0=X1)
    dev = np.linalg.norm(np.hstack([r1.q - r0.q, r1.qd - r0.qd]), axis=1)
    rate = (np.log(dev[22]) - np.log(dev[7])) / 15
    assert dev[22] < 1e-3                                   # still small: the linear regime
    assert np.exp(rate) == pytest.approx(rho, rel=0.05)
    assert rho > 2
    # the full run (default sensors with noise, torque limits): it diverges to the limits
    run = sim.run(1.0, options=SimulationOptions(ddc="naive"), X0=X0)
    assert run.saturated[200:].mean() > 0.5 and np.abs(run.q[:, 3:] - ROBOT.nominal_joints).max() > 0.1
    ok = sim.run(1.0, options=SimulationOptions(ddc="reaction"), X0=_equilibrium_state(sim, nominal, SimulationOptions()))
    assert not ok.saturated.any() and np.abs(ok.q[:, 3:] - ROBOT.nominal_joints).max() < 1e-3


def test_reaction_aware_free_vehicle_settles_at_the_linear_decay_rate(sim, nominal):
    """Reaction-aware DDC on the free vehicle, default sensors (noise, bias, encoders): a 0.02 rad error
    on joint 1 settles without saturating. Noise-free, the lightly damped 0.25 Hz arm mode decays at
    the linear loop's rate."""
    dq = np.r_[0, 0, 0, 0.02, 0, 0]
    o = SimulationOptions(ddc="reaction")
    run = sim.run(30.0, options=o, X0=_equilibrium_state(sim, nominal, o, dq))
    err = np.abs(run.q[:, 3:] - ROBOT.nominal_joints).max(axis=1)
    assert not run.saturated.any() and np.all(np.isfinite(run.q))
    assert err.max() < 0.03 and err[-5000:].max() < 0.25 * 0.02
    # decay of the slow arm mode: envelope of theta_1 against the linear eigenvalue
    el = np.linalg.eigvals(period_loop(ROBOT, nominal, "free", LoopOptions(ddc="reaction", bias=False)).A[0])
    osc = el[(np.abs(np.angle(el)) > 2 * np.pi * 0.1e-3) & (np.abs(np.angle(el)) < 2 * np.pi * 0.5e-3)]
    sigma_lin = np.log(np.abs(osc).max()) / sim.dt
    qo = SimulationOptions(ddc="reaction", **QUIET)
    quiet = sim.run(40.0, options=qo, X0=_equilibrium_state(sim, nominal, qo, 1e-3 * dq / 0.02))
    th = quiet.q[:, 3] - nominal.q_eq[0, 3]
    t = quiet.t
    win = [(a, a + 8.0) for a in (8.0, 16.0, 24.0, 32.0)]
    amp = []
    for a, b in win:
        m = (t >= a) & (t < b)
        y = th[m] - np.polyval(np.polyfit(t[m], th[m], 2), t[m])     # remove the slow integral drift
        amp.append(0.5 * np.ptp(y))
    sigma_sim = np.polyfit([0.5 * (a + b) for a, b in win], np.log(amp), 1)[0]
    assert sigma_lin < 0 and sigma_sim == pytest.approx(sigma_lin, rel=0.15)
