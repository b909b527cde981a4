"""The zero-moment point (Eq. 20) and the tip-over QP filter.

References: Pinocchio's centroidal momentum rate on an equivalent model, hand-worked static
cases, the suspension's wrench (the only ground contact of the model), cvxpy (Clarabel) for
the QP, and the plant's own forward dynamics for the filter's torques.
"""

from __future__ import annotations

import io
import json
import contextlib

import numpy as np
import pinocchio as pin
import pytest
import scipy.linalg
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import linmodel
import pinocchio_model
from linmodel.discrete import rk4_step
from design.zmp.point import footprint_world, zero_moment_point, zmp_affine
from design.zmp.filter import ZmpFilter, ZmpFilterSettings, zmp_filter
from design.zmp.reference import ZmpFilterReference
from strategies import robots, states


def _cross(a, b) -> float:
    return a[0] * b[1] - a[1] * b[0]


def zmp_pinocchio(robot, q, qd, qdd, F=(0.0, 0.0, 0.0)) -> float:
    """ZMP from Pinocchio's total momentum rate: the ground reaction's moment about p vanishes."""
    model, data = pinocchio_model.build(robot)
    pin.computeCentroidalMomentumTimeVariation(model, data, q, qd, qdd)
    lin, ang = data.dhg.linear[:2], data.dhg.angular[2]
    c = data.com[0][:2]
    M = sum(i.mass for i in model.inertias)
    g = robot.world.gravity
    yg = -robot.vehicle.cg_height
    pin.framesForwardKinematics(model, data, q)
    # The tip: the last joint's placement times the last link's length along its x axis.
    Mlast = data.oMi[model.njoints - 1]
    tip = (Mlast.translation + Mlast.rotation @ np.array([robot.links[-1].length, 0, 0]))[:2]

    def moment_of_ground(xp):   # dL_p/dt minus the external moments (gravity, tip force), about p
        p = np.array([xp, yg])
        return (ang + _cross(c - p, lin) - _cross(c - p, [0.0, -M * g]) - _cross(tip - p, F[:2]) - F[2])

    m0, m1 = moment_of_ground(0.0), moment_of_ground(1.0)
    return -m0 / (m1 - m0)


@settings(max_examples=25, deadline=None)
@given(robot=robots(max_links=4), seed=st.integers(0, 2**31))
def test_zmp_equals_pinocchio_momentum_rate(robot, seed):
    dyn = linmodel.derive(robot)
    q, qd = states(dyn.nq, seed)
    rng = np.random.default_rng(seed + 1)
    qdd = rng.uniform(-3, 3, dyn.nq)
    F = rng.uniform(-20, 20, 3)
    ours = zero_moment_point(dyn, q, qd, qdd, F)
    ref = zmp_pinocchio(robot, q, qd, qdd, F)
    if np.isfinite(ours):
        assert abs(ours - ref) <= 1e-9 * max(1.0, abs(ref))
    else:   # no ZMP: the vertical ground reaction is not positive
        a, b, c, d = zmp_affine(dyn, q, qd, F)
        assert c + d @ qdd <= 0


def _one_link(payload=3.0, com=0.5, inertia=0.2):
    return linmodel.robot_from_dict({
        "vehicle": {"mass": 10.0, "inertia": 1.0, "stiffness": [2e5] * 3, "damping": [1e3] * 3,
                    "cg_height": 0.4},
        "links": [{"length": 1.0, "mass": 2.0, "inertia": inertia, "com": com}],
        "payload": {"mass": payload},
        "controller": {k: [1.0] for k in ("kp", "kd", "ki", "kfp", "kfi")},
    })


def test_static_hand_cases():
    robot = _one_link()
    dyn = linmodel.derive(robot)
    g = robot.world.gravity
    q = np.zeros(4)      # link along +x: vehicle at 0, link COM at 0.5, payload at 1.0
    z0 = np.zeros(4)
    W = 15.0 * g
    assert zero_moment_point(dyn, q, z0, z0) == pytest.approx((2.0 * 0.5 + 3.0 * 1.0) / 15.0, abs=1e-12)
    # Upward force Fy on the tip (x_S = 1): the ground carries W - Fy, its moment drops by Fy * 1.
    assert zero_moment_point(dyn, q, z0, z0, [0.0, 50.0]) == pytest.approx((4.0 * g - 50.0) / (W - 50.0), abs=1e-12)
    # Horizontal push Fx at the tip (height 0 + cg_height 0.4 above the ground line).
    assert zero_moment_point(dyn, q, z0, z0, [30.0, 0.0]) == pytest.approx((4.0 * g + 0.4 * 30.0) / W, abs=1e-12)
    # A counter-clockwise moment Mz on the robot moves the ZMP back by Mz / W.
    assert zero_moment_point(dyn, q, z0, z0, [0.0, 0.0, 20.0]) == pytest.approx((4.0 * g - 20.0) / W, abs=1e-12)
    # Arm straight up: everything over the CG.
    assert zero_moment_point(dyn, np.array([0, 0, 0, np.pi / 2]), z0, z0) == pytest.approx(0.0, abs=1e-12)


def test_rotational_inertia_term_by_hand():
    # Arm straight up (COM and payload at x = 0) spinning up at alpha: only tangential
    # accelerations (horizontal, -alpha r) and I alpha contribute: num = sum m r (r + h) alpha + I alpha.
    robot = _one_link(payload=3.0, inertia=0.2)
    dyn = linmodel.derive(robot)
    alpha, h = 2.0, 0.4
    q = np.array([0, 0, 0, np.pi / 2])
    qdd = np.array([0, 0, 0, alpha])
    num = 2.0 * 0.5 * (0.5 + h) * alpha + 3.0 * 1.0 * (1.0 + h) * alpha + 0.2 * alpha
    assert zero_moment_point(dyn, q, np.zeros(4), qdd) == pytest.approx(num / (15.0 * robot.world.gravity), abs=1e-12)


@settings(max_examples=15, deadline=None)
@given(robot=robots(max_links=4), seed=st.integers(0, 2**31))
def test_zmp_under_the_dynamics_is_the_suspension_wrench(robot, seed):
    # The suspension is the model's only ground contact: with qdd from Eq. 2 the ZMP of the
    # whole system is where the suspension's wrench S_v meets the ground line, whatever the torque.
    dyn = linmodel.derive(robot)
    q, qd = states(dyn.nq, seed)
    q[:3] *= 1e-3
    qd[:3] *= 1e-2
    rng = np.random.default_rng(seed)
    tau = rng.uniform(-5, 5, dyn.n)
    qdd = dyn.forward_dynamics(q, qd, tau)
    S = dyn.suspension(q, qd)[:3]
    yg = -robot.vehicle.cg_height
    assume(S[1] > 0)  # the ZMP exists only while the ground pushes up
    expected = q[0] + (S[2] - (q[1] - yg) * S[0]) / S[1]
    assert zero_moment_point(dyn, q, qd, qdd) == pytest.approx(expected, abs=1e-8 * max(1.0, abs(expected)))


def test_affine_form_matches():
    dyn = linmodel.derive(linmodel.paper_robot())
    rng = np.random.default_rng(3)
    q, qd, qdd = dyn.rest_state(), rng.uniform(-1, 1, dyn.nq), rng.uniform(-4, 4, dyn.nq)
    a, b, c, d = zmp_affine(dyn, q, qd, [5.0, -3.0, 1.0])
    assert (a + b @ qdd) / (c + d @ qdd) == pytest.approx(zero_moment_point(dyn, q, qd, qdd, [5.0, -3.0, 1.0]), abs=1e-12)


# -- the filter ----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def paper():
    dyn = linmodel.derive(linmodel.paper_robot())
    return dyn, zmp_filter(dyn), zmp_filter(dyn, ZmpFilterSettings(mode="demand"))


def _true_zmp(dyn, q, qd):
    return zero_moment_point(dyn, q, qd, dyn.forward_dynamics(q, qd, np.zeros(dyn.n)))


def _suspension_zmp(dyn, q, qd):
    """Where the suspension's wrench (the model's only ground contact) meets the ground line."""
    S = dyn.suspension(q, qd)[:3]
    return q[0] + (S[2] - (q[1] + dyn.robot.vehicle.cg_height) * S[0]) / S[1]


def _with_vehicle(q, qd, y):
    q, qd = np.array(q, float), np.array(qd, float)
    q[:3], qd[:3] = y[:3], y[3:]
    return q, qd


def frozen_prediction(dyn, q, qd, tau, h):
    """The suspension's ZMP h ahead under the held torque tau, H, C qd, G frozen at (q, qd): the
    vehicle's affine ODE solved by the matrix exponential (NumPy, SciPy), independent of the filter."""
    Minv = np.linalg.inv(dyn.H(q))[:3]
    _, Cqd, G = (x.full().ravel() for x in dyn.HCG_fn(q, qd))
    Q = np.concatenate([np.zeros(3), tau])

    def rate(y):
        return np.concatenate([y[3:], Minv @ (Q + dyn.suspension(*_with_vehicle(q, qd, y)) - Cqd - G)])

    y0 = np.concatenate([q[:3], qd[:3]])
    f0 = rate(y0)
    A = np.column_stack([rate(y0 + e) - f0 for e in np.eye(6)])     # the ODE is affine: exact
    M = np.zeros((7, 7))
    M[:6, :6], M[:6, 6] = A, f0 - A @ y0
    y = (scipy.linalg.expm(M * h) @ np.append(y0, 1.0))[:6]
    return _suspension_zmp(dyn, *_with_vehicle(q, qd, y))


def plant_zmp_after(dyn, q, qd, tau, h, substeps=20):
    """The true ZMP h ahead: the full nonlinear model under the held torque (RK4)."""
    nq = dyn.nq
    Q = np.concatenate([np.zeros(3), tau])
    x = np.concatenate([q, qd])
    f = lambda _t, x: np.concatenate([x[nq:], dyn.forward_dynamics(x[:nq], x[nq:], Q)])
    for _ in range(substeps):
        x, _ = rk4_step(f, 0.0, x, h / substeps)
    return _suspension_zmp(dyn, x[:nq], x[nq:])


def check_constraints(dyn, filt, q, qd, res, tol=1e-6):
    """The result against the plant's forward dynamics and an independent ZMP evaluation."""
    s = filt.settings
    qdd = dyn.forward_dynamics(q, qd, res.tau)
    assert np.abs(qdd[3:] - res.a).max() <= 1e-7 * max(1.0, np.abs(res.a).max())   # tau makes a
    if filt.torque_limit is not None:
        assert np.all(np.abs(res.tau) <= filt.torque_limit * (1 + tol))
    assert np.all(np.abs(res.a) <= filt.accel_limit * (1 + tol))
    lo, hi = filt.bounds
    if s.mode == "predicted":
        z = frozen_prediction(dyn, q, qd, res.tau, s.horizon_s)
        assert abs(z - res.zmp) <= 1e-8
        assert lo - tol <= z <= hi + tol
        # The frozen configuration against the nonlinear model over the period: under 1 mm.
        assert abs(plant_zmp_after(dyn, q, qd, res.tau, s.horizon_s) - z) <= 1e-3
    else:
        z = zero_moment_point(dyn, q, qd, np.concatenate([np.zeros(3), res.a]))
        assert lo - tol <= z <= hi + tol
    return z


states_st = st.tuples(st.lists(st.floats(-2.5, 2.5), min_size=3, max_size=3),
                      st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3),
                      st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6),
                      st.lists(st.floats(-300.0, 300.0), min_size=3, max_size=3))


def _state(dyn, joints, qdj, veh):
    from design.zmp.scenario import static_equilibrium
    q = static_equilibrium(dyn, joints)
    q[:3] += np.asarray(veh[:3]) * 2e-4
    qd = np.concatenate([np.asarray(veh[3:]) * 2e-2, qdj])
    return q, qd


@settings(max_examples=40, deadline=None)
@given(data=states_st, mode=st.sampled_from(["predicted", "demand"]))
def test_filter_meets_its_constraints(paper, data, mode):
    dyn, fp, fd = paper
    filt = fp if mode == "predicted" else fd
    joints, qdj, veh, a_cmd = data
    q, qd = _state(dyn, joints, qdj, veh)
    res = filt.step(q, qd, a_cmd)
    assert res.status in ("pass", "solved", "infeasible")
    assert np.all(np.isfinite(res.a)) and np.all(np.isfinite(res.tau))
    if res.feasible:
        check_constraints(dyn, filt, q, qd, res)
        if res.status == "pass":
            assert np.array_equal(res.a, np.asarray(a_cmd, dtype=float))
    else:
        assert res.violation > filt.settings.tol
        # the reference agrees that no admissible command exists
        a_ref, status = ZmpFilterReference(filt).solve(q, qd, a_cmd)
        assert a_ref is None and "infeasible" in status


@settings(max_examples=25, deadline=None)
@given(data=states_st)
def test_osqp_agrees_with_cvxpy(paper, data):
    dyn, filt, _ = paper
    joints, qdj, veh, a_cmd = data
    q, qd = _state(dyn, joints, qdj, veh)
    res = filt.step(q, qd, a_cmd)
    a_ref, status = ZmpFilterReference(filt).solve(q, qd, a_cmd)
    if res.feasible:
        assert a_ref is not None, status
        assert np.abs(res.a - a_ref).max() <= 1e-5 * max(1.0, np.abs(a_ref).max())
    else:
        assert a_ref is None


def test_scenario_commands_are_filtered_like_cvxpy(paper):
    # States along a fast swing, where the ZMP row is active; cvxpy through OSQP as well.
    dyn, filt, _ = paper
    ref = ZmpFilterReference(filt, solver="OSQP")
    rng = np.random.default_rng(0)
    active = 0
    for _ in range(30):
        q, qd = _state(dyn, rng.uniform(0.5, 2.5, 3), rng.uniform(-2, 2, 3), rng.uniform(-1, 1, 6))
        a_cmd = rng.uniform(-60, 60, 3)
        res = filt.step(q, qd, a_cmd)
        if res.status != "solved":
            continue
        active += 1
        a_ref, status = ref.solve(q, qd, a_cmd)
        assert np.abs(res.a - a_ref).max() <= 1e-3 * max(1.0, np.abs(a_ref).max())   # cvxpy's OSQP: eps 1e-5
    assert active >= 5


def test_infeasible_is_flagged_not_raised(paper):
    dyn, filt, _ = paper
    q = dyn.rest_state()
    q[2] = 0.01      # the vehicle pitched: its suspension moment puts the ZMP far beyond the footprint
    res = filt.step(q, np.zeros(dyn.nq), np.zeros(dyn.n))
    assert not res.feasible and res.status == "infeasible"
    assert np.all(np.isfinite(res.a)) and np.all(np.abs(res.tau) <= filt.torque_limit * (1 + 1e-6))
    assert abs(_true_zmp(dyn, q, np.zeros(dyn.nq))) > 1.0
    # garbage in the loop: flagged, never raised
    bad = filt.step(np.full(dyn.nq, np.nan), np.zeros(dyn.nq), np.zeros(dyn.n))
    assert not bad.feasible and bad.status.startswith("error")
    bad = filt.step(q, np.zeros(dyn.nq), np.zeros(dyn.n + 2))
    assert not bad.feasible and bad.status.startswith("error")


def test_torque_command_and_osqp_is_silent(paper, capfd):
    dyn, filt, _ = paper
    q, qd = _state(dyn, [1.2, -0.4, -0.4], [1.0, -1.0, 0.5], [0.0] * 6)
    a_cmd = np.array([40.0, -40.0, 30.0])
    tau_cmd = filt.evaluate(q, qd, a_cmd)["tau"]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        r1 = filt.step(q, qd, a_cmd)
        r2 = filt.step_torque(q, qd, tau_cmd)
    assert out.getvalue() == "" and capfd.readouterr().out == ""
    assert np.allclose(r1.a, r2.a, atol=1e-6)


def test_casadi_backend_matches_compiled(paper):
    dyn, filt, _ = paper
    vm = ZmpFilter(dyn, ZmpFilterSettings(backend="casadi"))
    q, qd = _state(dyn, [1.0, -0.5, 0.3], [0.5, 1.0, -1.0], [0.3] * 6)
    A1, l1, u1 = filt.qp_data(q, qd)
    A2, l2, u2 = vm.qp_data(q, qd)
    assert filt.backend in ("c", "casadi") and vm.backend == "casadi"
    assert np.allclose(A1, A2, rtol=1e-12, atol=1e-12) and np.allclose(l1, l2) and np.allclose(u1, u2)


def test_bad_settings_raise_at_build():
    dyn = linmodel.derive(linmodel.paper_robot())
    with pytest.raises(ValueError, match="margin"):
        ZmpFilter(dyn, ZmpFilterSettings(margin=0.9, backend="casadi"))
    with pytest.raises(ValueError, match="accel_limit"):
        ZmpFilter(dyn, ZmpFilterSettings(accel_limit=-1.0, backend="casadi"))
    with pytest.raises(ValueError, match="mode"):
        ZmpFilter(dyn, ZmpFilterSettings(mode="nope", backend="casadi"))


# -- the scenario and the command ----------------------------------------------------------

def test_scenario_and_cli_json(capsys):
    from reports.cli import main
    rc = main(["zmp", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert set(out) == {"footprint", "margin", "without_filter", "with_filter"}
    assert set(out["without_filter"]) == {"zmp_min", "zmp_max"}
    assert set(out["with_filter"]) == {"zmp_min", "zmp_max", "active_steps", "infeasible_steps"}
    fp = out["footprint"]
    assert fp == list(footprint_world(linmodel.paper_robot()))
    wo, wi = out["without_filter"], out["with_filter"]
    assert wo["zmp_min"] < fp[0] or wo["zmp_max"] > fp[1]          # tips without the filter
    assert fp[0] <= wi["zmp_min"] and wi["zmp_max"] <= fp[1]         # stays inside with it
    assert wi["active_steps"] > 0 and wi["infeasible_steps"] == 0


def test_cli_bad_robot_exits_2(tmp_path, capsys):
    from reports.cli import main
    bad = tmp_path / "r.toml"
    text = linmodel.example_toml()
    assert "footprint = [-0.85, 0.85]" in text
    bad.write_text(text.replace("footprint = [-0.85, 0.85]", "footprint = [0.85, -0.85]"))
    assert main(["zmp", "--robot", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "footprint" in err and "Traceback" not in err


def test_report_section_builds():
    import matplotlib
    matplotlib.use("Agg")
    from reports.sections import zmp as section
    robot = linmodel.paper_robot()
    result = section.compute(robot)
    html = section.render(result)
    assert "<img" in html and "with filter" in html and isinstance(result, section.ZmpSection)


# -- hostile input and faults -------------------------------------------------------------

@pytest.fixture(scope="module")
def pair():
    """A filter under test and a reference answered as new: ``fresh.reset()`` before each step
    (that this is a new filter's answer is itself tested below)."""
    dyn = linmodel.derive(linmodel.paper_robot())
    return dyn, ZmpFilter(dyn), ZmpFilter(dyn)


def _fresh(fresh, *step):
    fresh.reset()
    return fresh.step(*step)


def _same_answer(res, ref):
    assert res.status == ref.status, (res, ref)
    scale = max(1.0, np.abs(ref.tau).max())
    assert np.abs(res.tau - ref.tau).max() <= 1e-5 * scale, (res.tau, ref.tau)
    assert np.abs(res.a - ref.a).max() <= 1e-5 * max(1.0, np.abs(ref.a).max())


def _honest(res):
    """Never feasible with a number that is not finite; an error is the documented fallback."""
    finite = np.all(np.isfinite(res.a)) and np.all(np.isfinite(res.tau)) and np.isfinite(res.zmp)
    assert finite or not res.feasible, res
    if res.status.startswith("error"):
        assert not res.feasible and np.all(np.isfinite(res.a)) and np.all(np.isnan(res.tau))


def _sane_steps(dyn, filt):
    """Steps that need OSQP: three solved near the edge, one infeasible (the vehicle pitched)."""
    rng = np.random.default_rng(0)
    steps = []
    while len(steps) < 3:
        q, qd = _state(dyn, rng.uniform(0.5, 2.5, 3), rng.uniform(-2, 2, 3), rng.uniform(-1, 1, 6))
        a = rng.uniform(-60, 60, 3)
        if filt.step(q, qd, a).status == "solved":
            steps.append((q, qd, a))
    q = dyn.rest_state()
    q[2] = 0.01
    return steps + [(q, np.zeros(dyn.nq), np.zeros(dyn.n))]


def test_reset_answers_as_a_new_filter(pair):
    dyn, filt, _ = pair
    steps = _sane_steps(dyn, filt)
    for step in steps:
        filt.step(*step)
    filt.reset()
    new = ZmpFilter(dyn)
    for step in steps[::-1]:
        a, b = filt.step(*step), new.step(*step)
        assert a.status == b.status and np.array_equal(a.a, b.a) and np.array_equal(a.tau, b.tau)


def _poisoning_sequences(dyn, steps):
    (q1, qd1, a1), (q2, qd2, a2), (q3, qd3, a3), infeasible = steps
    huge_x = q1.copy()
    huge_x[0] = 1e200                       # the vehicle 1e200 m away: finite, absurd
    # Nine calls, every value below 1e100, the worst a vehicle rate of 4e91 m/s.
    qd_a, q_b, qd_c, q_d = qd2.copy(), q3.copy(), qd1.copy(), q2.copy()
    qd_a[1] = 4e91
    q_b[2] = 3e45
    qd_c[4] = 1e60
    q_d[0] = -7e99
    nine = [(q1, qd1, a1), (q2, qd_a, a2), (q2, qd2, a2), (q_b, qd3, a3), infeasible,
            (q1, qd_c, a1), (q3, qd3, a3), (q_d, qd2, a2), (q1, qd1, a1)]
    return [[(q1, qd1, a1), (huge_x, qd1, a1)] + steps, nine + steps]


def test_a_huge_state_does_not_poison_the_filter(pair, capfd):
    dyn, filt, fresh = pair
    steps = _sane_steps(dyn, filt)
    sane = {id(s) for s in steps}
    for sequence in _poisoning_sequences(dyn, steps):
        for step in sequence:
            res = filt.step(*step)
            _honest(res)
            if id(step) in sane or all(np.all(np.abs(x) < 1e3) for x in step):
                _same_answer(res, _fresh(fresh, *step))
            else:
                assert res.status.startswith("error: QP data"), res
    cached = zmp_filter(dyn)                 # the shared filter heals itself as well
    cached.step(*_poisoning_sequences(dyn, steps)[0][1])
    for step in steps:
        _same_answer(cached.step(*step), _fresh(fresh, *step))
    assert capfd.readouterr().out == ""      # OSQP's errors stay off stdout


def test_non_finite_data_is_never_a_pass(pair):
    dyn, filt, _ = pair
    q, qd = _state(dyn, [1.2, -0.4, -0.4], [1.0, -1.0, 0.5], [0.0] * 6)
    qd[3] = 1e300                            # finite input, NaN torques and ZMP
    res = filt.step(q, qd, np.array([1.0, 2.0, 3.0]))
    _honest(res)
    assert res.status == "error: QP data not finite at this state (the model overflows there)"
    assert np.array_equal(res.a, [1.0, 2.0, 3.0])
    res = filt.step(q, qd[:4], np.zeros(3))
    assert res.status == "error: qd must have 6 entries (got 4)" and not res.feasible
    res = filt.step(q, np.zeros(6), [np.inf, 0.0, 0.0], vehicle_accel=[np.nan, 0, 0])
    assert res.status == "error: vehicle_accel, a_cmd not finite" and np.array_equal(res.a, np.zeros(3))


def test_silenced_keeps_c_level_output_off_stdout(capfd):
    import ctypes
    from design.zmp.qp import silenced
    libc = ctypes.CDLL(None)
    print("before", flush=True)
    with silenced():
        libc.printf(b"from C\n")
        print("from Python")
    libc.printf(b"after\n")
    libc.fflush(None)
    assert capfd.readouterr().out == "before\nafter\n"


absurd = st.one_of(st.floats(1e3, 1e300), st.floats(-1e300, -1e3), st.sampled_from([np.nan, np.inf, -np.inf]))
hostile_steps = st.lists(st.one_of(states_st.map(lambda d: ("sane", d)),
                                   st.tuples(st.just("absurd"), st.sampled_from(["q", "qd", "a"]),
                                             st.integers(0, 5), absurd)),
                         min_size=2, max_size=8)


@settings(max_examples=40, deadline=None)
@given(sequence=hostile_steps)
def test_absurd_steps_leave_sane_steps_as_a_new_filter_answers_them(pair, sequence):
    dyn, filt, fresh = pair
    step = (*_state(dyn, [1.2, -0.4, -0.4], [1.0, -1.0, 0.5], [0.0] * 6), np.array([40.0, -40.0, 30.0]))
    for kind, *what in sequence:
        if kind == "sane":
            joints, qdj, veh, a_cmd = what[0]
            step = (*_state(dyn, joints, qdj, veh), np.asarray(a_cmd, float))
            res = filt.step(*step)
            _honest(res)
            _same_answer(res, _fresh(fresh, *step))
        else:
            name, i, value = what
            q, qd, a = (np.array(x, float) for x in step)
            x = {"q": q, "qd": qd, "a": a}[name]
            x[i % x.size] = value
            _honest(filt.step(q, qd, a))


def test_library_input_is_checked():
    dyn = linmodel.derive(linmodel.paper_robot())
    q0 = dyn.rest_state()
    with pytest.raises(ValueError, match=r"^q must have nq = 6 entries .*got 0"):
        zero_moment_point(dyn, [], q0, q0)
    with pytest.raises(ValueError, match=r"^qdd must have nq = 6"):
        zero_moment_point(dyn, q0, q0, q0[:5])
    with pytest.raises(ValueError, match=r"^qd must have nq = 6"):
        zmp_affine(dyn, q0, [0.0])
    with pytest.raises(ValueError, match=r"ZmpFilterSettings\.margin must be >= 0"):
        ZmpFilterSettings(margin=-0.01)
    with pytest.raises(ValueError, match=r"ZmpFilterSettings\.horizon_s"):
        ZmpFilterSettings(horizon_s=float("nan"))


def test_swing_holds_the_margin_on_the_true_zmp():
    from design.zmp.scenario import run_zmp_scenario
    dyn = linmodel.derive(linmodel.paper_robot())
    res = run_zmp_scenario(dyn)
    lo, hi = zmp_filter(dyn).bounds
    z = res.with_filter.zmp                  # the plant's own ZMP at every control instant
    assert np.all(np.isfinite(z)) and lo - 1e-3 <= z.min() and z.max() <= hi + 1e-3
    assert z.min() < lo + 0.01 and z.max() > hi - 0.01      # the margin is reached: the row was active
    assert not res.with_filter.infeasible.any()


def test_a_filter_whose_data_at_rest_are_out_of_range_is_built_and_never_raises():
    """A 1e7 N s/m suspension puts the QP data at rest near 1e31 (beyond OSQP's infinity, l > u):
    OSQP's setup refused it (ddc zmp: an internal error). The filter is set up on a neutral
    problem instead; its steps check their own data and answer with a status, never a "pass" of
    non-finite numbers."""
    import dataclasses
    robot = linmodel.paper_robot()
    robot = dataclasses.replace(robot, vehicle=dataclasses.replace(robot.vehicle, damping=(1e7, 1e7, 1e7)))
    dyn = linmodel.derive(robot)
    filt = ZmpFilter(dyn)
    q0 = dyn.rest_state()
    res = filt.step(q0, np.zeros(dyn.nq), np.zeros(robot.n))
    assert isinstance(res.status, str) and res.status
    if res.status in ("pass", "solved"):
        assert np.all(np.isfinite(res.a)) and res.feasible
