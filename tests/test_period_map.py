"""The sampled period as three Functions (measure, controller_step, plant_step), the period map's
exact Jacobian by the chain rule through them, and the closed loop's equilibrium by Newton."""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

import linmodel
from design.simulation import BaseMotion, SimulationOptions, simulator

ROBOT = linmodel.paper_robot()
QUIET = dict(noise=0.0, quantise=False)
MOTION = BaseMotion(frequency_hz=1.3, pitch_rad=0.03, roll_rad=0.1, x_m=0.01, y_m=0.02)


def _robot(delay_s: float, estimator: str, **sensors) -> linmodel.Robot:
    return replace(ROBOT, sensors=replace(ROBOT.sensors, delay_s=delay_s, thv_ddot_estimator=estimator, **sensors))


def _states(sim, options, K: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``K`` random states about the state at rest under MOTION, and the parameters."""
    P = sim.params(MOTION, options)
    X0 = sim.initial_state(MOTION, options)
    rng = np.random.default_rng(seed)
    return X0[:, None] + 1e-2 * rng.standard_normal((sim.nX, K)), P


def _full_jacobian(sim) -> ca.Function:
    """The independent path: CasADi's Jacobian of the fused period function at t = 0."""
    Xs, Ps = ca.SX.sym("X", sim.nX), ca.SX.sym("P", sim.parameters.size)
    Xn, _ = sim.step_fn(Xs, 0.0, ca.DM.zeros(3), ca.DM.zeros(3), Ps)
    return ca.Function("full_jacobian", [Xs, Ps], [ca.jacobian(Xn, Xs)])


@pytest.mark.parametrize("vehicle", ["prescribed", "free"])
def test_the_period_function_is_the_three_functions_composed(vehicle):
    sim = simulator(_robot(1e-3, "tracking"), vehicle, jit=False)
    X, P = _states(sim, SimulationOptions(model_payload_kg=3.0), 1, 0)
    X = X[:, 0]
    rng = np.random.default_rng(1)
    t, noise, F = 0.37, rng.standard_normal(3), rng.standard_normal(3)
    s, c = sim.state.split(X), sim.controller_state.split(sim.state.split(X)["c"])
    m = sim.measure(s["x"], c["taup"], t, noise, F, P)
    c_next, tau, _ = sim.controller_step(s["c"], m, sim.parameters.split(P)["thd"], P)
    x_next, power = sim.plant_step(s["x"], tau, t, F, P)
    assert sim.measurement.size == m.numel() and power.numel() == 4 * sim.substeps
    got = np.concatenate([x_next.full().ravel(), c_next.full().ravel()])
    want = sim.step_fn(X, t, noise, F, P)[0].full().ravel()[:sim.period.dynamic.size]
    np.testing.assert_allclose(got, want, rtol=1e-14, atol=1e-14)
    # the set-point is controller_step's input, not read from P
    c_ref = sim.controller_step(s["c"], m, sim.parameters.split(P)["thd"] + 0.1, P)[0]
    assert not np.allclose(c_ref.full(), c_next.full())


@pytest.mark.parametrize("vehicle", ["prescribed", "free"])
@pytest.mark.parametrize("delay_s, estimator", [(1e-3, "tracking"), (0.0, "difference")])
def test_period_jacobian_is_the_jacobian_of_the_period_function(vehicle, delay_s, estimator):
    sim = simulator(_robot(delay_s, estimator), vehicle, jit=False)
    full = _full_jacobian(sim)
    nd = sim.period.dynamic.size
    for ideal in (False, True):
        options = SimulationOptions(ideal=ideal, model_payload_kg=5.0, **QUIET)
        X, P = _states(sim, options, 3, int(ideal))
        A, layout = sim.period_jacobian(X, P)
        assert A.shape == (3, nd, nd) and layout.size == nd and "taup" in layout
        for k in range(3):
            J = full(X[:, k], P).full()
            np.testing.assert_allclose(A[k], J[:nd, :nd], rtol=1e-10, atol=1e-10 * np.max(np.abs(J)))

            assert not np.any(J[:nd, nd:])                                       # W, absP, E0 act on no state


@pytest.mark.parametrize("vehicle", ["prescribed", "free"])
def test_period_jacobian_matches_finite_differences(vehicle):
    sim = simulator(_robot(1e-3, "tracking"), vehicle, jit=False)
    options = SimulationOptions(**QUIET)
    X, P = _states(sim, options, 1, 3)
    X = X[:, 0]
    A = sim.period_jacobian(X, P)[0][0]
    nd = A.shape[0]
    z3 = np.zeros(3)
    J = np.zeros((nd, nd))
    for i in range(nd):
        h = 1e-6 * max(1.0, abs(X[i]))
        e = np.zeros(sim.nX)
        e[i] = h
        J[:, i] = (sim.step_fn(X + e, 0.0, z3, z3, P)[0].full().ravel()[:nd]
                   - sim.step_fn(X - e, 0.0, z3, z3, P)[0].full().ravel()[:nd]) / (2 * h)
    np.testing.assert_allclose(A, J, rtol=1e-5, atol=1e-6 * np.max(np.abs(A)))


def test_period_jacobian_refuses_the_quantiser_and_the_continuous_mode():
    sim = simulator(ROBOT, "prescribed", jit=False)
    X, P = _states(sim, SimulationOptions(), 1, 0)
    with pytest.raises(ValueError, match="quantis"):
        sim.period_jacobian(X, P)
    cont = simulator(ROBOT, "prescribed", sampled=False, jit=False)
    with pytest.raises(ValueError, match="sampled"):
        cont.period_jacobian(np.zeros(cont.nX), cont.params(BaseMotion(), SimulationOptions()))


def test_equilibrium_of_the_free_vehicle_settles_under_its_weight():
    sim = simulator(ROBOT, "free", jit=False)
    P = sim.params(BaseMotion(), SimulationOptions(**QUIET))
    q = sim.dyn.rest_state()
    q1 = q.copy()
    q1[3:] += 0.02
    eq = sim.equilibrium(np.stack([q, q1], axis=1), P, tol=1e-10)
    assert eq.converged.all() and np.all(eq.residual <= 1e-10)
    x = sim.plant.state.split(sim.state.split(eq.X)["x"])
    taup = sim.controller_state.split(sim.state.split(eq.X)["c"])["taup"]
    K, _ = (np.asarray(m) for m in ROBOT.vehicle.planar_matrices())
    Mg = ROBOT.total_mass * ROBOT.world.gravity
    for k in range(2):
        qk = x["q"][:, k]
        G = sim.dyn.G_fn(qk).full().ravel()
        # Eq. 2 at rest: the arm's torque holds its weight, the suspension the whole robot's
        np.testing.assert_allclose(taup[:, k], G[3:], atol=1e-8)
        np.testing.assert_allclose(-K @ qk[:3] + [0.0, Mg, 0.0], G[:3], atol=1e-6)
        np.testing.assert_allclose(qk[3:], ROBOT.nominal_joints, atol=1e-9)   # the integrals remove the error
        assert abs(qk[2]) > 1e-5 and np.max(np.abs(x["qd"][:, k])) < 1e-10
    run = sim.run(0.5, BaseMotion(), SimulationOptions(**QUIET), X0=eq.X[:, 0])
    nd = sim.period.dynamic.size
    assert np.max(np.abs(run.final_state[:nd] - eq.X[:nd, 0])) < 1e-9


def test_equilibrium_on_a_prescribed_base_the_integral_takes_up_a_mismatched_ddc_model():
    # an accelerometer bias makes the DDC (its model's F_v) push at rest: the integral cancels it
    robot = _robot(1e-3, "tracking", accel_bias=0.05)
    sim = simulator(robot, "prescribed", jit=False)
    q = sim.dyn.rest_state()
    z = {}
    for m_model in (robot.payload.mass, robot.payload.mass + 2.0):
        P = sim.params(BaseMotion(), SimulationOptions(model_payload_kg=m_model, **QUIET))
        eq = sim.equilibrium(q, P, tol=1e-10)
        assert eq.converged.all()
        x = sim.plant.state.split(sim.state.split(eq.X)["x"])
        c = sim.controller_state.split(sim.state.split(eq.X)["c"])
        np.testing.assert_allclose(x["q"][3:, 0], robot.nominal_joints, atol=1e-10)
        np.testing.assert_allclose(c["taup"][:, 0], sim.dyn.G_fn(x["q"][:, 0]).full().ravel()[3:], atol=1e-8)
        z[m_model] = c["z"][:, 0]
    assert np.max(np.abs(z[robot.payload.mass + 2.0] - z[robot.payload.mass])) > 1e-2


def test_equilibrium_batches_over_parameters():
    sim = simulator(ROBOT, "prescribed", jit=False)
    Ps = np.stack([sim.params(BaseMotion(), SimulationOptions(setpoint=tuple(ROBOT.nominal_joints + d), **QUIET))
                   for d in (0.0, 0.05)], axis=1)
    eq = sim.equilibrium(sim.dyn.rest_state(), Ps)
    assert eq.X.shape == (sim.nX, 2) and eq.converged.all()
    q = sim.plant.state.split(sim.state.split(eq.X)["x"])["q"]
    np.testing.assert_allclose(q[3:, 1] - q[3:, 0], 0.05, atol=1e-9)


@pytest.mark.parametrize("vehicle", ["prescribed", "free"])
def test_the_feed_forward_torque_enters_before_the_ddc_and_the_limits(vehicle):
    """controller_step_ff with tau_ff = 0 is controller_step bit for bit; without DDC and limits a
    feed-forward torque adds to the torque as it is; on a free vehicle with the reaction-aware DDC
    it goes through the DDC's solve (I - F_v B)^-1, so it is not just added."""
    sim = simulator(_robot(1e-3, "tracking"), vehicle, jit=False)
    rng = np.random.default_rng(2)
    X, P = _states(sim, SimulationOptions(), 1, 0)
    s = sim.state.split(X[:, 0])
    m = sim.measure(s["x"], sim.controller_state.split(s["c"])["taup"], 0.1, rng.standard_normal(3),
                    np.zeros(3), P)
    ref, ff = sim.parameters.split(P)["thd"], rng.standard_normal(sim.n)
    zero = [o.full() for o in sim.period.controller_step_ff(s["c"], m, ref, P, np.zeros(sim.n))]
    assert all(np.array_equal(a, b.full()) for a, b in zip(zero, sim.controller_step(s["c"], m, ref, P)))
    P_off = sim.params(BaseMotion(), SimulationOptions(ddc=False, torque_limits=False))
    base = sim.controller_step(s["c"], m, ref, P_off)[1].full().ravel()
    with_ff = sim.period.controller_step_ff(s["c"], m, ref, P_off, ff)[1].full().ravel()
    np.testing.assert_allclose(with_ff - base, ff, rtol=1e-12, atol=1e-12)
    if vehicle == "free":
        on = sim.controller_step(s["c"], m, ref, P)[1].full().ravel()
        on_ff = sim.period.controller_step_ff(s["c"], m, ref, P, ff)[1].full().ravel()
        assert np.max(np.abs((on_ff - on) - ff)) > 1e-6 * np.max(np.abs(ff))


def test_newton_solves_regular_and_singular_points_and_gives_up_where_none_exists():
    """Three points at once: a regular fixed point (LU), one with a free direction (I - A
    singular: least squares, minimum-norm), and a map with no fixed point (F(d) = d + 1 in one
    entry): found, found, and given up after a few stalled steps rather than max_iter."""
    from design.simulation.equilibrium import STALL_STEPS, newton_fixed_point
    a = np.array([[0.5, 0.1], [0.0, 0.3]])
    target = np.array([1.0, -2.0])

    def step(X, k):
        out = X.copy()
        for j, col in zip(k, range(X.shape[1])):
            d = X[:, col]
            if j == 0:
                out[:, col] = target + a @ (d - target)
            elif j == 1:
                out[:, col] = np.array([d[0], 0.5 * d[1] + 1.0])      # d0 free, d1 -> 2
            else:
                out[:, col] = np.array([d[0] + 1.0, 0.5 * d[1]])      # no fixed point
        return out

    def jac(X, k):
        J = {0: a, 1: np.diag([1.0, 0.5]), 2: np.diag([1.0, 0.5])}
        return np.stack([J[int(j)] for j in k])

    X, res, ok, it = newton_fixed_point(step, jac, np.zeros((2, 3)), 2, 1e-12, 30)
    assert ok.tolist() == [True, True, False]
    np.testing.assert_allclose(X[:, 0], target, atol=1e-12)
    assert X[1, 1] == pytest.approx(2.0, abs=1e-12) and X[0, 1] == 0.0          # minimum-norm: d0 kept
    assert res[2] == pytest.approx(1.0) and it <= STALL_STEPS + 3


def test_newton_does_not_iterate_points_known_to_have_no_fixed_point():
    """``no_fixed_point`` points get one Jacobian evaluation (at the start: the caller's
    linearisation there), are not moved and come back unconverged; the others converge as
    without the mask."""
    from design.simulation.equilibrium import newton_fixed_point
    a = np.array([[0.5, 0.1], [0.0, 0.3]])
    target = np.array([1.0, -2.0])
    seen = []

    def step(X, k):
        return target[:, None] + a @ (X - target[:, None])

    def jac(X, k):
        seen.append(list(map(int, k)))
        return np.repeat(a[None], len(k), axis=0)

    X0 = np.zeros((2, 3))
    X, res, ok, it = newton_fixed_point(step, jac, X0, 2, 1e-12, 30, no_fixed_point=np.array([False, True, False]))
    assert ok.tolist() == [True, False, True]
    np.testing.assert_allclose(X[:, [0, 2]], np.repeat(target[:, None], 2, axis=1), atol=1e-12)
    assert np.array_equal(X[:, 1], X0[:, 1]) and res[1] > 0.5
    assert seen[0] == [0, 1, 2] and all(1 not in k for k in seen[1:])


def test_a_pose_gravity_holds_beyond_the_torque_limits_has_no_equilibrium_and_the_certificate_says_so():
    """A 1-link arm whose torque limit is below its holding torque on part of the grid: those
    points are marked, Newton leaves them (no fixed point: the saturated arm sags), the equilibrium
    check fails and says why; the other points converge."""
    from strategies import example_arm

    from design.stability import certification_grid, evaluate_grid, holding_beyond_limits, period_loop
    from design.stability.certificate import _equilibrium_check
    d = example_arm(1)
    robot = linmodel.robot_from_dict(d)
    grid = certification_grid(robot, 3)
    data = evaluate_grid(robot, grid)
    hold = np.abs(data.G_rest[:, 3])
    d["actuators"]["torque_limit"] = [float(np.median(hold))]
    limited = linmodel.robot_from_dict(d)
    beyond = holding_beyond_limits(limited, data, "prescribed")
    assert np.array_equal(beyond, hold > np.median(hold)) and 0 < beyond.sum() < grid.size
    loop = period_loop(limited, data, "prescribed")
    assert np.array_equal(loop.beyond_limits, beyond)
    assert not loop.converged[beyond].any() and loop.converged[~beyond].all()
    check = _equilibrium_check("sampled_equilibrium", "sampled", loop, grid)
    assert not check.passed and check.numbers["points_beyond_torque_limits"] == int(beyond.sum())
    assert "torque limit" in check.note


def test_a_small_grid_derives_its_jacobian_without_storing_it_and_as_the_stored_form_does(tmp_path, monkeypatch):
    """On a small grid (CasADi's virtual machine) the loop's Jacobian is derived without common
    subexpression elimination and never written to the cache; the eliminated form that a compiled
    grid stores gives the same Jacobian parts. A 1-link structure not built before."""
    from strategies import example_arm

    from design.stability import certification_grid, evaluate_grid, period_loop
    from design.stability.period_loop import loop_simulator
    monkeypatch.setenv("MOBILE_DDC_CACHE", str(tmp_path))
    robot = linmodel.robot_from_dict(example_arm(1, lengths=[0.613]))
    loop = period_loop(robot, evaluate_grid(robot, certification_grid(robot, 2)))
    assert list(tmp_path.glob("*.casadi")) == []
    period = loop_simulator(robot, "prescribed")._period_map()
    plain, cse = period._derive_jacobian_parts(cse=False), period._derive_jacobian_parts(cse=True)
    assert cse.n_instructions() < plain.n_instructions()
    x, c = loop.X[:period.plant.state.size, :1], loop.X[period.plant.state.size:period.dynamic.size, :1]
    P = period.parameters.size
    rng = np.random.default_rng(3)
    args = [x, c, 0.0, rng.uniform(0.5, 1.5, (P, 1))]
    for a, b in zip(plain(*args), cse(*args)):
        np.testing.assert_allclose(a.full(), b.full(), rtol=1e-10, atol=1e-10)

