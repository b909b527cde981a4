"""The CasADi dynamics against Pinocchio, energy conservation and hand-derivable structure."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import linmodel
import pinocchio_model
from strategies import robots, states


def rel_err(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return np.abs(a - b).max() / max(np.abs(b).max(), 1.0)


@settings(max_examples=40, deadline=None)
@given(robot=robots(), seed=st.integers(0, 2**31))
def test_h_cqd_g_equal_pinocchio(robot, seed):
    dyn = linmodel.derive(robot)
    model, data = pinocchio_model.build(robot)
    q, qd = states(dyn.nq, seed)
    H_ref, Cqd_ref, G_ref = pinocchio_model.hcg(model, data, q, qd)
    H, Cqd, G = (np.asarray(x.full()).squeeze() for x in dyn.HCG_fn(q, qd))
    assert rel_err(dyn.H(q), H_ref) < 1e-9
    assert rel_err(H, H_ref) < 1e-9
    assert rel_err(dyn.C(q, qd) @ qd, Cqd_ref) < 1e-9
    assert rel_err(Cqd, Cqd_ref) < 1e-9
    assert rel_err(dyn.G(q), G_ref) < 1e-9
    assert rel_err(G, G_ref) < 1e-9


@settings(max_examples=15, deadline=None)
@given(robot=robots(max_links=4), seed=st.integers(0, 2**31))
def test_coriolis_matrix_is_pinocchio_christoffel(robot, seed):
    dyn = linmodel.derive(robot)
    model, data = pinocchio_model.build(robot)
    q, qd = states(dyn.nq, seed)
    C_ref = pin.computeCoriolisMatrix(model, data, q, qd)
    assert rel_err(dyn.C(q, qd), C_ref) < 1e-9


@settings(max_examples=20, deadline=None)
@given(robot=robots(), seed=st.integers(0, 2**31))
def test_hdot_minus_2c_is_skew_symmetric(robot, seed):
    dyn = linmodel.derive(robot)
    q, qd = states(dyn.nq, seed)
    h = 1e-6
    Hdot = (dyn.H(q + h * qd) - dyn.H(q - h * qd)) / (2 * h)   # independent of C's construction
    N = Hdot - 2 * dyn.C(q, qd)
    assert np.abs(N + N.T).max() < 1e-6 * max(np.abs(N).max(), 1.0)


@settings(max_examples=15, deadline=None)
@given(robot=robots(), seed=st.integers(0, 2**31))
def test_forward_dynamics_equals_pinocchio_aba_with_tip_force(robot, seed):
    dyn = linmodel.derive(robot)
    model, data = pinocchio_model.build(robot)
    q, qd = states(dyn.nq, seed)
    rng = np.random.default_rng(seed)
    tau = rng.normal(0, 5, dyn.n)
    F = rng.normal(0, 10, 3)
    # Pinocchio with our generalised forces: joint torques + suspension + J^T F.
    J = dyn.J_fn(q).full()
    Q = np.concatenate([np.zeros(3), tau]) + dyn.suspension(q, qd) + J.T @ F
    ref = pin.aba(model, data, q, qd, Q)
    assert rel_err(dyn.forward_dynamics(q, qd, tau, tip_force=F), ref) < 1e-8
    # [Fx, Fy] is the same as [Fx, Fy, 0].
    F2 = np.array([F[0], F[1], 0.0])
    assert np.allclose(dyn.forward_dynamics(q, qd, tau, F[:2]), dyn.forward_dynamics(q, qd, tau, F2))


def test_tip_and_jacobian_by_hand_single_link():
    robot = linmodel.robot_from_dict({
        "vehicle": {"mass": 10.0, "inertia": 1.0, "stiffness": [1e5] * 3, "damping": [0.0] * 3,
                    "mount": [0.2, 0.1]},
        "links": [{"length": 0.8, "mass": 2.0, "inertia": 0.1, "com": 0.5}],
        "payload": {"mass": 1.0},
        "controller": {k: [1.0] for k in ("kp", "kd", "ki", "kfp", "kfi")},
    })
    dyn = linmodel.derive(robot)
    xv, yv, tv, t1 = 0.1, -0.05, 0.3, 0.7
    q = np.array([xv, yv, tv, t1])
    mount = np.array([0.2 * np.cos(tv) - 0.1 * np.sin(tv), 0.2 * np.sin(tv) + 0.1 * np.cos(tv)])
    tip = np.array([xv, yv]) + mount + 0.8 * np.array([np.cos(tv + t1), np.sin(tv + t1)])
    assert np.allclose(dyn.tip(q), tip, atol=1e-14)
    # Gravity on theta_1: (m_link * l/2 + m_payload * l) g cos(tv + t1); on y_v: total weight.
    G = dyn.G(q)
    assert np.isclose(G[3], (2.0 * 0.4 + 1.0 * 0.8) * 9.81 * np.cos(tv + t1), rtol=1e-12)
    assert np.isclose(G[1], 13.0 * 9.81, rtol=1e-12)
    # H_11 of the joint: I + m (l/2)^2 + m_p l^2.
    assert np.isclose(dyn.H(q)[3, 3], 0.1 + 2.0 * 0.16 + 1.0 * 0.64, rtol=1e-12)
    # The Jacobian by finite differences of the tip.
    h = 1e-7
    Jfd = np.column_stack([(dyn.tip(q + h * e) - dyn.tip(q - h * e)) / (2 * h) for e in np.eye(4)])
    assert np.allclose(dyn.tip_jacobian(q), Jfd, atol=1e-8)


def test_suspension_preload_holds_the_weight_and_springs_act_on_the_vehicle_only():
    robot = linmodel.paper_robot()
    dyn = linmodel.derive(robot)
    q = dyn.rest_state()
    S = dyn.suspension(q, np.zeros(dyn.nq))
    assert np.isclose(S[1], robot.total_mass * robot.world.gravity)
    assert np.allclose(S[[0, 2]], 0) and np.allclose(S[3:], 0)
    dq = np.array([1e-3, -2e-3, 3e-3, 0.4, 0.1, -0.2])
    dqd = np.array([0.1, 0.2, -0.3, 1.0, 1.0, 1.0])
    S2 = dyn.suspension(q + dq, dqd) - S
    assert np.allclose(S2[:3], -2e5 * dq[:3] - 1e3 * dqd[:3])
    assert np.allclose(S2[3:], 0)


def _undamped(robot: linmodel.Robot) -> linmodel.Robot:
    from dataclasses import replace
    return replace(robot, vehicle=replace(robot.vehicle, damping=(0.0, 0.0, 0.0)))


@pytest.mark.parametrize("make", [linmodel.paper_robot,
                                  lambda: linmodel.paper_robot().with_payload(0.0)])
def test_undamped_unforced_system_conserves_energy_over_10_s(make):
    robot = _undamped(make())
    dyn = linmodel.derive(robot)
    x = ca.SX.sym("x", 2 * dyn.nq)
    q, qd = x[: dyn.nq], x[dyn.nq:]
    rhs = ca.vertcat(qd, dyn.fd_fn(q, qd, ca.DM.zeros(dyn.nq), ca.DM.zeros(3)))
    times = np.linspace(0.0, 10.0, 401)
    integ = ca.integrator("sim", "cvodes", {"x": x, "ode": rhs}, 0.0, times[1:],
                          {"abstol": 1e-12, "reltol": 1e-12, "max_num_steps": 200000})
    q0 = dyn.rest_state() + np.array([2e-3, -1e-3, 5e-3, 0.3, -0.2, 0.4])
    qd0 = np.array([0.05, -0.02, 0.1, 1.5, -1.0, 2.0])
    traj = integ(x0=np.concatenate([q0, qd0]))["xf"].full()
    E = []
    T_max = 0.0
    for k in range(traj.shape[1]):
        T, V = dyn.energy(traj[: dyn.nq, k], traj[dyn.nq:, k])
        E.append(T + V)
        T_max = max(T_max, T)
    T0, V0 = dyn.energy(q0, qd0)
    drift = np.abs(np.array(E) - (T0 + V0)).max()
    assert T_max > 1.0  # the motion is not trivial: the arm swings
    assert drift / T_max < 1e-6


def test_energy_rate_equals_power_of_damping_and_inputs():
    """dE/dt = qd^T (Q + J^T F - D qd_v): the energy function and the dynamics agree."""
    robot = linmodel.paper_robot()
    dyn = linmodel.derive(robot)
    rng = np.random.default_rng(3)
    q, qd = states(dyn.nq, 7)
    tau, F = rng.normal(0, 5, dyn.n), rng.normal(0, 5, 3)
    qdd = dyn.forward_dynamics(q, qd, tau, F)
    E = lambda s: sum(dyn.energy(q + s * qd + 0.5 * s * s * qdd, qd + s * qdd))
    D = lambda h: (E(h) - E(-h)) / (2 * h)
    dE = (4 * D(5e-6) - D(1e-5)) / 3   # Richardson: the motion is stiff, plain differences are O(h^2)
    Q = np.concatenate([np.zeros(3), tau])
    power = qd @ (Q + dyn.J_fn(q).full().T @ F) - qd[:3] @ (np.diag(robot.vehicle.damping) @ qd[:3])
    assert np.isclose(dE, power, rtol=1e-6, atol=1e-6)


def test_forward_dynamics_rejects_wrong_sizes():
    dyn = linmodel.derive(linmodel.paper_robot())
    q = dyn.rest_state()
    with pytest.raises(ValueError, match="Q must have 3"):
        dyn.forward_dynamics(q, np.zeros(6), np.zeros(4))
    with pytest.raises(ValueError, match="tip_force"):
        dyn.forward_dynamics(q, np.zeros(6), np.zeros(3), tip_force=[1.0])


def test_eight_link_arm_derives():
    data = {"vehicle": {"mass": 10.0, "inertia": 1.0, "stiffness": [2e5] * 3, "damping": [1e3] * 3},
            "links": [{"length": 0.3, "mass": 1.0, "inertia": 0.01}] * 8,
            "controller": {k: [1.0] * 8 for k in ("kp", "kd", "ki", "kfp", "kfi")}}
    dyn = linmodel.derive(linmodel.robot_from_dict(data))
    assert dyn.nq == 11 and dyn.H(np.zeros(11)).shape == (11, 11)
    assert np.all(np.linalg.eigvalsh(dyn.H(np.full(11, 0.3))) > 0)
