"""linmodel.linearise against independent paths: Pinocchio, CasADi built here, nonlinear ODEs."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.optimize import fsolve

import linmodel
import pinocchio_model
from strategies import robots


@pytest.fixture(scope="module")
def paper():
    robot = linmodel.paper_robot()
    dyn = linmodel.derive(robot)
    return robot, dyn, linmodel.linearise(dyn, dyn.rest_state())


def _pin_arm_accel(model, data, n, theta, theta_dot, u, dd):
    """Arm accelerations under the computed-torque law of Eq. 9 with the vehicle prescribed.

    Pinocchio only: tau = u + (velocity + gravity terms of the arm at zero vehicle velocity);
    H_M thdd = tau - F_v dd - nle_arm.
    """
    q = np.concatenate([np.zeros(3), theta])
    qd = np.concatenate([np.zeros(3), theta_dot])
    H = pin.crba(model, data, q).copy()
    H = np.triu(H) + np.triu(H, 1).T
    nle = pin.nonLinearEffects(model, data, q, qd)[3:].copy()
    tau = u + nle
    return np.linalg.solve(H[3:, 3:], tau - H[3:, :3] @ dd - nle)


def test_eq14_matrices_are_the_computed_torque_linearisation(paper):
    robot, dyn, lin = paper
    n = dyn.n
    model, data = pinocchio_model.build(robot)
    th0 = robot.nominal_joints

    def f(x, u, dd):
        return np.concatenate([x[n:], _pin_arm_accel(model, data, n, x[:n], x[n:], u, dd)])

    x0, u0, dd0 = np.concatenate([th0, np.zeros(n)]), np.zeros(n), np.zeros(3)
    eps = 1e-6
    A_fd = np.column_stack([(f(x0 + eps * e, u0, dd0) - f(x0 - eps * e, u0, dd0)) / (2 * eps)
                            for e in np.eye(2 * n)])
    h = 1e-2  # f is affine in u and dd: a large step has no truncation error, less rounding
    B_fd = np.column_stack([(f(x0, u0 + h * e, dd0) - f(x0, u0 - h * e, dd0)) / (2 * h)
                            for e in np.eye(n)])
    Bd_fd = np.column_stack([(f(x0, u0, dd0 + h * e) - f(x0, u0, dd0 - h * e)) / (2 * h)
                             for e in np.eye(3)])
    assert np.allclose(lin.A, A_fd, atol=1e-7)
    assert np.allclose(lin.B, B_fd, rtol=1e-7, atol=1e-9)
    assert np.array_equal(lin.C, np.hstack([np.eye(n), np.zeros((n, n))]))
    assert np.array_equal(lin.D, np.zeros((n, n)))
    # The Eq. 11 model's disturbance columns: -B F_v on the accelerations, zero velocity coupling at rest.
    ss = lin.ss
    acc = [ss.input_labels.index(s) for s in ("xv_ddot", "yv_ddot", "thv_ddot")]
    vel = [ss.input_labels.index(s) for s in ("xv_dot", "yv_dot", "thv_dot")]
    assert np.allclose(ss.B[:, acc], Bd_fd, rtol=1e-7, atol=1e-9)
    assert np.allclose(ss.B[:, vel], 0.0, atol=1e-12)
    assert np.allclose(lin.f_v, 0) and np.allclose(lin.h_M, 0)


@settings(max_examples=15, deadline=None)
@given(robot=robots(max_links=4), seed=st.integers(0, 2**31))
def test_partitions_equal_pinocchio(robot, seed):
    dyn = linmodel.derive(robot)
    model, data = pinocchio_model.build(robot)
    rng = np.random.default_rng(seed)
    q = np.concatenate([rng.uniform(-0.2, 0.2, 3), rng.uniform(-np.pi, np.pi, dyn.n)])
    qd = rng.uniform(-1.0, 1.0, dyn.nq)
    lin = linmodel.linearise(dyn, q, qd)
    H = pin.crba(model, data, q).copy()
    H = np.triu(H) + np.triu(H, 1).T
    Cp = pin.computeCoriolisMatrix(model, data, q, qd).copy()
    scale = max(np.abs(H).max(), 1.0)
    assert np.abs(lin.F_v - H[3:, :3]).max() < 1e-9 * scale
    assert np.abs(lin.H_M - H[3:, 3:]).max() < 1e-9 * scale
    assert np.abs(lin.f_v - Cp[3:, :3]).max() < 1e-9 * scale
    assert np.abs(lin.h_M - Cp[3:, 3:]).max() < 1e-9 * scale
    # Eq. 8's factor 2: d(C qd)/d qd_vehicle = 2 f_v for the Christoffel form.
    assert np.abs(lin.velocity_coupling - 2 * lin.f_v).max() < 1e-8 * scale
    # Gravity stiffness against Pinocchio's generalised gravity by central differences.
    eps = 1e-6
    dG = np.column_stack([(pin.computeGeneralizedGravity(model, data, q + eps * e)
                           - pin.computeGeneralizedGravity(model, data, q - eps * e)) / (2 * eps)
                          for e in np.eye(dyn.nq)])
    assert np.allclose(lin.gravity_joints, dG[3:, 3:], atol=1e-5 * scale)
    assert np.allclose(lin.gravity_vehicle, dG[3:, :3], atol=1e-5 * scale)


def test_signal_names(paper):
    _, dyn, lin = paper
    assert list(lin.ss.state_labels) == ["theta1", "theta2", "theta3", "theta1_dot", "theta2_dot", "theta3_dot"]
    assert list(lin.ss.input_labels) == ["tau1", "tau2", "tau3", "xv_ddot", "yv_ddot", "thv_ddot",
                                         "xv_dot", "yv_dot", "thv_dot"]
    assert list(lin.ss.output_labels) == ["theta1", "theta2", "theta3"]
    assert list(lin.arm.output_labels)[-4:] == ["x_err_vehicle", "y_err_vehicle", "x_err_world", "y_err_world"]
    assert "theta_v" in lin.arm.input_labels and "F_x" in lin.full.input_labels


def _arm_nonlinear(dyn, lin, d_fun, dtau, T):
    """The arm rows of Eq. 2 with the vehicle prescribed, integrated with SciPy."""
    n = dyn.n

    def rhs(t, x):
        d, dd, ddd = d_fun(t)
        q = np.concatenate([d, x[:n]])
        qd = np.concatenate([dd, x[n:]])
        H, Cqd, G = (np.asarray(m.full()) for m in dyn.HCG_fn(q, qd))
        Cqd, G = Cqd.ravel(), G.ravel()
        tau = lin.tau_e + dtau(t)
        thdd = np.linalg.solve(H[3:, 3:], tau - H[3:, :3] @ ddd - Cqd[3:] - G[3:])
        return np.concatenate([x[n:], thdd])

    x0 = np.concatenate([lin.q_e[3:], np.zeros(n)])
    ts = np.linspace(0, T, 41)
    sol = solve_ivp(rhs, (0, T), x0, t_eval=ts, rtol=1e-10, atol=1e-12)
    return ts, sol.y - x0[:, None]


def _arm_linear(lin, d_fun, dtau, T):
    arm = lin.arm
    n = lin.n

    def rhs(t, x):
        d, dd, ddd = d_fun(t)
        return arm.A @ x + arm.B @ np.concatenate([dtau(t), d, dd, ddd])

    ts = np.linspace(0, T, 41)
    return solve_ivp(rhs, (0, T), np.zeros(2 * n), t_eval=ts, rtol=1e-10, atol=1e-13).y


def test_small_input_linear_equals_nonlinear_to_first_order(paper):
    _, dyn, lin = paper
    T, w = 0.6, 2 * np.pi * 1.0
    errs = []
    for eps in (2e-3, 1e-3):
        def d_fun(t, eps=eps):
            a = np.array([0.3, -0.2, 1.0]) * eps
            return a * np.sin(w * t), a * w * np.cos(w * t), -a * w**2 * np.sin(w * t)

        def dtau(t, eps=eps):
            return eps * np.array([20.0, -10.0, 5.0]) * np.cos(3 * t)

        _, x_nl = _arm_nonlinear(dyn, lin, d_fun, dtau, T)
        x_l = _arm_linear(lin, d_fun, dtau, T)
        scale = np.abs(x_l).max()
        assert scale > 1e-2 * eps  # the input really moves the arm
        errs.append(np.abs(x_nl - x_l).max() / scale)
    # Relative error O(eps): first-order agreement, and it halves when eps halves.
    assert errs[0] < 0.05
    assert 1.6 < errs[0] / errs[1] < 2.5


def test_free_vehicle_linearisation_at_the_static_equilibrium(paper):
    robot, dyn, _ = paper
    q0 = dyn.rest_state()
    tau_g = lambda q: dyn.G(q)[3:]

    def vehicle_residual(v):
        q = np.concatenate([v, q0[3:]])
        return dyn.forward_dynamics(q, np.zeros(dyn.nq), tau_g(q))[:3]

    v = fsolve(vehicle_residual, np.zeros(3), xtol=1e-14)
    q_s = np.concatenate([v, q0[3:]])
    lin = linmodel.linearise(dyn, q_s)
    assert np.abs(lin.full_residual).max() < 1e-8
    full = lin.full
    nq = dyn.nq
    du = np.array([2.0, -1.0, 0.5, 0.0, 0.0, 0.0])  # small torque step (N m)
    T = 0.05

    def nl(t, x):
        return np.concatenate([x[nq:], dyn.forward_dynamics(x[:nq], x[nq:], lin.tau_e + du[:3])])

    x0 = np.concatenate([q_s, np.zeros(nq)])
    ts = np.linspace(0, T, 26)
    y_nl = solve_ivp(nl, (0, T), x0, t_eval=ts, rtol=1e-10, atol=1e-13).y - x0[:, None]
    y_l = solve_ivp(lambda t, x: full.A @ x + full.B @ du, (0, T), np.zeros(2 * nq), t_eval=ts,
                    rtol=1e-10, atol=1e-14).y
    assert np.abs(y_nl - y_l).max() < 0.02 * np.abs(y_l).max()


def test_bad_operating_point_is_rejected(paper):
    _, dyn, _ = paper
    with pytest.raises(ValueError, match="q_e must have 6 entries"):
        linmodel.linearise(dyn, [0.0, 0.0])
