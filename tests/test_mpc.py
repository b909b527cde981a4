"""The MPC (design.mpc): its QP against cvxpy, the dense solvers against OSQP, the harmonic preview on
a sinusoid, constraint satisfaction in a closed loop, and no exception on bad measurements."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import linmodel
from design.mpc.problem import PRODUCTS_AT
from design.mpc import (DaqpMpc, HarmonicPredictor, HoldPredictor, MpcController, MpcSettings, OsqpMpc,
                        ProxsuiteMpc, QpVectors, cvxpy_reference, simulate_mpc)
from design.simulation import SimulationOptions, simulator
from design.simulation.table2 import Table2Scenario, scenario_robot


@pytest.fixture(scope="module")
def paper_mpc():
    sc = Table2Scenario()
    robot = scenario_robot(linmodel.paper_robot(), sc)
    sim = simulator(robot, "prescribed", True, sc.substeps, jit=False)
    P = sim.params(sc.motion(1.0), SimulationOptions(ddc=False))
    settings = MpcSettings(torque_weight=0.1, increment_weight=1.0, preview="hold", rate_limit=3.0)
    return sim, P, settings, sc


def _random_vectors(rng, structure):
    N, (nx, n, nd, ns) = structure.N, structure.model.sizes
    x0 = np.concatenate([rng.normal(0, 0.5, n), rng.normal(0, 0.5, n), rng.normal(0, 0.05, n)])
    shift = rng.uniform(-0.5, 0.5, n)
    return QpVectors(x0=x0, d=np.tile(rng.normal(0, 3, nd), (N, 1)), r=np.zeros((N, nx)),
                     u_prev=rng.normal(0, 0.2, n), u_lo=-1 - shift, u_hi=1 - shift,
                     lo=-np.ones((N, ns)), hi=np.ones((N, ns)), u_ref=rng.normal(0, 0.3, (structure.nb, n)))


def test_osqp_matches_cvxpy_on_random_states(paper_mpc):
    sim, P, settings, _ = paper_mpc
    ctrl = MpcController(sim, P, settings)
    s = ctrl.structure
    solver = OsqpMpc(s, eps=1e-8, max_iter=100000, polish=True)
    rng = np.random.default_rng(3)
    for _ in range(4):
        v = _random_vectors(rng, s)
        U, status, _ = solver.solve(v)
        z_ref, prob = cvxpy_reference(s, v)
        assert status == 1
        f_osqp, f_ref = s.objective(solver.z, v), s.objective(z_ref, v)
        assert abs(f_osqp - f_ref) <= 1e-5 * max(1.0, abs(f_ref))
        assert np.max(np.abs(U.ravel() - z_ref[:U.size])) < 1e-3
        # the hard torque bounds hold
        assert np.all(U >= v.u_lo - 1e-6) and np.all(U <= v.u_hi + 1e-6)


@pytest.mark.parametrize("cls", [DaqpMpc, ProxsuiteMpc])
def test_dense_peers_solve_the_same_qp(paper_mpc, cls):
    sim, P, settings, _ = paper_mpc
    ctrl = MpcController(sim, P, settings)
    s = ctrl.structure
    rng = np.random.default_rng(5)
    v = _random_vectors(rng, s)
    z_ref, _ = cvxpy_reference(s, v)
    U, status, _ = cls(s).solve(v)
    assert status == 1
    assert np.max(np.abs(U.ravel() - z_ref[:U.size])) < 1e-3


@pytest.mark.parametrize("cls", [OsqpMpc, DaqpMpc, ProxsuiteMpc])
def test_iteration_counts_are_the_solvers_own_and_repeat(paper_mpc, cls):
    """The report's deterministic measure of effort: the same data give the same counts."""
    sim, P, settings, _ = paper_mpc
    s = MpcController(sim, P, settings).structure
    rng = np.random.default_rng(7)
    vs = [_random_vectors(rng, s) for _ in range(3)]
    runs = []
    for _ in range(2):
        solver = cls(s)
        runs.append([(solver.solve(v)[1], solver.iterations) for v in vs])
    assert runs[0] == runs[1]
    assert all(status == 1 and it >= 1 for status, it in runs[0])
    if cls is OsqpMpc:        # the count is the solver's: capped by its iteration limit
        capped = OsqpMpc(s, max_iter=3)
        capped.solve(vs[0])
        assert capped.iterations == 3
    if cls is DaqpMpc:        # DAQP's own cap, set on every workspace it sets up
        import design.mpc.solvers as solvers
        workspaces = [w._model for w in (solver._hard, solver._soft) if w._model is not None]
        assert workspaces and all(m.settings["iter_limit"] == solvers.DAQP_ITER_LIMIT for m in workspaces)
        assert solvers.DAQP_ITER_LIMIT > 5 * max(it for _, it in runs[0])


@pytest.mark.parametrize("rate_limit", [None, 3.0])
def test_daqp_refresh_answers_as_a_fresh_solver(paper_mpc, rate_limit):
    """New matrices of the same sizes, with and without soft rows (DAQP's update refused a
    matrix of no rows: every refresh of the cooperative master's MPC fell back for a sample)."""
    sim, P, settings, _ = paper_mpc
    s = dataclasses.replace(settings, rate_limit=rate_limit)
    ctrl = MpcController(sim, P, s)
    a = ctrl.structure
    b = MpcController(sim, P, s, theta_op=ctrl.theta_op + 0.3).structure
    rng = np.random.default_rng(11)
    v1, v2 = _random_vectors(rng, a), _random_vectors(rng, a)
    solver = DaqpMpc(a)
    assert solver.solve(v1)[1] == 1
    solver.refresh(b)
    U, status, _ = solver.solve(v2)
    U_ref, status_ref, _ = DaqpMpc(b).solve(v2)
    assert status == status_ref == 1
    np.testing.assert_allclose(U, U_ref, atol=1e-9)


@pytest.mark.parametrize("lead", [0, 2])
def test_preview_error_compares_every_prediction_with_its_sample(lead):
    """``relative_error`` by hand: each prediction ``pred_k[j]`` (made at sample k for sample
    ``k + lead + j``) against that sample, for the predictions up to ``N - 1`` samples old, rms over
    all of them relative to the rms of the samples they were compared with (a NaN reading skipped)."""
    N, rng = 7, np.random.default_rng(3)
    y = rng.standard_normal((40, 2))
    y[11, 1] = np.nan
    h = HoldPredictor(N, 2, lead=lead)
    preds = [h.update(yk) for yk in y]
    err = sig = 0.0
    for k in range(len(y)):
        for age in range(1, N):
            j = age - lead
            if k - age < 0 or not 0 <= j < N or not np.isfinite(y[k]).all():
                continue
            e = preds[k - age][j] - y[k]
            err, sig = err + float(np.sum(e ** 2)), sig + float(np.sum(y[k] ** 2))
    assert h.relative_error() == pytest.approx(np.sqrt(err / sig), rel=1e-12)


def test_harmonic_preview_on_a_sinusoid_is_below_one_percent():
    T, N, f = 1e-3, 20, 3.0
    p = HarmonicPredictor(N, 1, T)
    k = np.arange(int(6.0 / T))
    y = 0.2 + 1.3 * np.sin(2 * np.pi * f * k * T + 0.4)
    for i, yk in enumerate(y):
        p.update([yk])
        if i == int(3.0 / T):       # settled after 3 s: measure the error from here on
            p.reset_error()
    assert abs(p.frequency_hz[0] - f) < 1e-3 * f
    assert p.relative_error() < 0.01
    # the hold predictor on the same signal is far worse over 20 ms at 3 Hz
    h = HoldPredictor(N, 1)
    for yk in y:
        h.update([yk])
    assert h.relative_error() > 5 * p.relative_error()


def _short_run(sim, P, settings, sc, corrupt=None, duration=0.3):
    ctrl = MpcController(sim, P, settings)
    opts = SimulationOptions(ddc=False)
    res, stats = simulate_mpc(sim, ctrl, duration, sc.motion(1.0), opts, np.random.default_rng(0), corrupt)
    return ctrl, res, stats


def test_closed_loop_meets_the_constraints_every_step(paper_mpc):
    sim, P, settings, sc = paper_mpc
    ctrl, res, stats = _short_run(sim, P, settings, sc)
    assert stats.iterations.shape == stats.solve_s.shape and np.all(stats.iterations >= 1)
    lim = ctrl.tlim
    assert np.all(np.abs(res.tau) <= lim + 1e-9)
    # the soft joint-rate rows are met (no violation needed at 1 Hz)
    assert np.max(np.abs(res.qd[:, 3:])) <= settings.rate_limit
    assert np.all(np.isfinite(res.error)) and np.max(np.abs(res.error)) < 5e-3


def test_no_exception_on_nan_or_out_of_range_measurements(paper_mpc):
    sim, P, settings, sc = paper_mpc
    lay = sim.measurement

    def corrupt(k, m):
        m = m.copy()
        if k % 7 == 3:
            m[:] = np.nan
        elif k % 7 == 5:
            m[lay.slices["accel"]] = 1e12
        elif k % 7 == 6:
            m[lay.slices["theta"]] = np.inf
        return m

    ctrl, res, stats = _short_run(sim, P, settings, sc, corrupt, duration=0.1)
    assert stats.bad_measurements == sum(1 for k in range(100) if k % 7 in (3, 5, 6))
    assert np.all(np.isfinite(res.tau)) and np.all(np.abs(res.tau) <= ctrl.tlim + 1e-9)
    # a reading before any good one: the gravity compensation, clipped
    ctrl.reset(None)
    ctrl._last = None
    r = ctrl.step(np.full(lay.size, np.nan))
    assert r.bad_measurement and r.fallback and np.all(np.isfinite(r.tau))


def test_unconstrained_mpc_is_the_linear_law_with_margins(paper_mpc):
    from design.mpc import DaqpMpc, linear_mpc, mpc_margins
    sim, P, settings, _ = paper_mpc
    ctrl = MpcController(sim, P, MpcSettings(preview="hold"))
    s = ctrl.structure
    nx, nu, nd, ns = s.model.sizes
    lin = linear_mpc(s)
    rng = np.random.default_rng(2)
    x0, up = rng.normal(0, 0.1, nx), rng.normal(0, 0.1, nu)
    v = QpVectors(x0=x0, d=np.zeros((s.N, nd)), r=np.zeros((s.N, nx)), u_prev=up, u_lo=np.full(nu, -1e6),
                  u_hi=np.full(nu, 1e6), lo=np.zeros((s.N, ns)), hi=np.zeros((s.N, ns)))
    U, status, _ = DaqpMpc(s).solve(v)
    assert status == 1
    np.testing.assert_allclose(U[0], -lin.Kx @ x0 + lin.Ku @ up, rtol=1e-6, atol=1e-9)
    mm = mpc_margins(s, sim.dt)
    assert mm.stable
    assert all(0 < d < 2 for d in mm.disk_margin) and 0 < mm.disk_margin_all <= min(mm.disk_margin) + 1e-12
    assert all(0 < p < 180 for p in mm.phase_margin_deg)


@pytest.mark.slow
def test_zmp_swing_with_mpc_keeps_the_zmp_inside_with_the_margin():
    from design.mpc import simulate_zmp_mpc
    from design.zmp.point import footprint_world
    dyn = linmodel.derive(linmodel.paper_robot())
    m = simulate_zmp_mpc(dyn)
    rear, front = footprint_world(dyn.robot)
    margin, tol = 0.05, 1e-6          # the true ZMP (the plant's, every sample), no slack beyond float
    assert m.fallbacks == 0
    assert np.all(np.isfinite(m.run.zmp))
    assert m.run.zmp.min() >= rear + margin - tol and m.run.zmp.max() <= front - margin + tol
    # the margin is reached on both sides, and held there by the corrections of the linearised rows
    assert m.run.zmp.min() < rear + margin + 1e-3 and m.run.zmp.max() > front - margin - 1e-3
    assert m.resolves.sum() > 0
    assert np.all(np.abs(m.run.tau) <= np.asarray(dyn.robot.actuators.torque_limit) + 1e-9)
    # a lower joint tracking cost than the one-step filter's on the same swing
    from design.zmp.scenario import run_zmp_scenario
    wi = run_zmp_scenario(dyn).with_filter
    assert m.joint_cost < np.sum((wi.joints - wi.ref) ** 2) * (wi.t[1] - wi.t[0])


@pytest.mark.parametrize("blocks", [None, (2, 3, 5, 10)])
def test_condensed_qp_is_the_sparse_qp_with_the_states_eliminated(paper_mpc, blocks):
    """The dense form's cost and soft rows against the states stepped by hand, ``x_{k+1} = A x_k +
    B u_b(k) + E d_k + f``: the cost differs from the sparse one by a constant, and each soft row
    reads ``G_x x_k + G_u u_b(k)`` (``x_0`` at k = 0)."""
    sim, P, settings, _ = paper_mpc
    s = MpcController(sim, P, dataclasses.replace(settings, blocks=blocks)).structure
    m, (nx, nu, _, ns) = s.model, s.model.sizes
    rng = np.random.default_rng(11)
    nU, nS = s.nb * nu, s.N * ns
    assert s._condensed_matrices()["samples"] == 0
    for sample in range(PRODUCTS_AT + 1):   # by the recursion, then by the stored products
        v = dataclasses.replace(_random_vectors(rng, s), r=rng.normal(0, 0.1, (s.N, nx)))
        dq = s.condensed(v)
        U, S = rng.normal(0, 0.5, (s.nb, nu)), rng.uniform(0, 0.2, (s.N, ns))
        x, X, rows = v.x0, [], []
        for k in range(s.N):
            u = U[s.b_of_k[k]]
            rows.append(m.Gx @ x + m.Gu @ u)
            x = m.A @ x + m.B @ u + m.E @ v.d[k] + m.f
            X.append(x)
        z = np.concatenate([U.ravel(), np.ravel(X), S.ravel()])
        w = np.concatenate([U.ravel(), S.ravel()])
        gap = s.objective(z, v) - (0.5 * w @ dq.H @ w + dq.g @ w)
        # the constant dropped: the same for another input sequence of this sample
        U2 = rng.normal(0, 0.5, (s.nb, nu))
        x, X2 = v.x0, []
        for k in range(s.N):
            x = m.A @ x + m.B @ U2[s.b_of_k[k]] + m.E @ v.d[k] + m.f
            X2.append(x)
        w2 = np.concatenate([U2.ravel(), S.ravel()])
        gap2 = s.objective(np.concatenate([U2.ravel(), np.ravel(X2), S.ravel()]), v) - (0.5 * w2 @ dq.H @ w2 + dq.g @ w2)
        assert abs(gap - gap2) <= 1e-9 * max(1.0, abs(gap)), sample
        soft = dq.C[:nS] @ w - S.ravel()            # the lower rows: G w + S
        np.testing.assert_allclose(soft + (v.lo.ravel() - dq.lo[:nS]), np.ravel(rows), rtol=1e-10, atol=1e-10)


def _without_torque_limits(robot: linmodel.Robot) -> linmodel.Robot:
    import tomllib
    d = tomllib.loads(linmodel.robot_to_toml(robot))
    d.pop("actuators", None)
    return linmodel.robot_from_dict(d)


def test_torque_scale_is_the_limit_or_the_stretched_arms_gravity_torque():
    """By hand for two links: joint 1 carries both links and the payload at full reach, joint 2
    its own link and the payload; a joint with a limit keeps it."""
    from design.mpc.model import torque_scale
    from design.simulation.parameters import UNLIMITED_TORQUE
    from strategies import example_arm
    r = linmodel.robot_from_dict(example_arm(2, payload=4.0))
    (a, b), g, mp = r.links, r.world.gravity, 4.0
    want = g * np.array([a.mass * a.com * a.length + b.mass * (a.length + b.com * b.length) + mp * (a.length + b.length),
                         b.mass * b.com * b.length + mp * b.length])
    np.testing.assert_allclose(torque_scale(r, None), want, rtol=1e-12)
    np.testing.assert_allclose(torque_scale(r, [np.inf, UNLIMITED_TORQUE]), want, rtol=1e-12)
    np.testing.assert_allclose(torque_scale(r, [300.0, UNLIMITED_TORQUE]), [300.0, want[1]], rtol=1e-12)


def test_mpc_of_a_robot_without_torque_limits_holds_the_pose(paper_mpc):
    """No ``[actuators]`` table: the torques are scaled by the arm's gravity torques, not by the
    never-binding 10^12 N m limit (which made every torque weight vanish and the loop diverge)."""
    _, _, settings, sc = paper_mpc
    robot = scenario_robot(_without_torque_limits(linmodel.paper_robot()), sc)
    sim = simulator(robot, "prescribed", True, sc.substeps, jit=False)
    P = sim.params(sc.motion(1.0), SimulationOptions(ddc=False))
    ctrl, res, stats = _short_run(sim, P, settings, sc)
    assert stats.fallbacks == 0 and stats.bad_measurements == 0
    assert np.all(np.isfinite(res.error)) and np.max(np.abs(res.error)) < 5e-3
    assert np.max(np.abs(res.tau)) < 1e3


def test_zmp_swing_with_mpc_runs_without_torque_limits():
    from design.mpc import simulate_zmp_mpc
    from design.zmp.point import footprint_world
    from design.zmp.scenario import ZmpScenario
    dyn = linmodel.derive(_without_torque_limits(linmodel.paper_robot()))
    m = simulate_zmp_mpc(dyn, ZmpScenario(hold_s=0.05))        # the default swing, a shorter hold
    rear, front = footprint_world(dyn.robot)
    assert m.fallbacks == 0 and np.all(np.isfinite(m.run.tau)) and np.all(np.isfinite(m.run.zmp))
    assert m.run.zmp.min() >= rear + 0.05 - 1e-6 and m.run.zmp.max() <= front - 0.05 + 1e-6


def test_a_prediction_that_overflows_falls_back_without_a_warning(paper_mpc, monkeypatch):
    """A state far outside the model's range overflows the condensed prediction (a random 3-link
    arm's diverging swing did): the step falls back, and nothing is printed on stderr."""
    import warnings
    sim, P, settings, sc = paper_mpc
    ctrl = MpcController(sim, P, settings)
    real = ctrl.solver.solve

    def overflowing(v):
        U, status, dt = real(v)
        return U * (np.float64(1e308) * 10.0), status, dt        # inf * ..., as an overflowed horizon gives
    monkeypatch.setattr(ctrl.solver, "solve", overflowing)
    m = np.zeros(sim.measurement.size)
    m[sim.measurement.slices["theta"]] = ctrl.theta_op
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always", RuntimeWarning)
        step = ctrl.step(m)
    assert [str(w.message) for w in seen] == []
    assert step.fallback and np.all(np.isfinite(step.tau))
