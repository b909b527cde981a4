"""A suspension the fixed-step RK4 cannot resolve is refused, not simulated to nonsense.

The rule (linmodel.step_limit): the suspension's modes with the arm free under the held torque,
``lambda``, must satisfy ``|R(lambda t)| <= 1`` for every ``t`` up to ``RK4_SAFETY`` times the step
``1 / (controller.sample_rate_hz * substeps)``. Checked here against independent paths: RK4's
stability limits on the axes by hand, the modes against the eigenvalues of the plant's exact
Jacobian (CasADi), the limit against the plant's own RK4 steps (divergence past it, none inside),
and the commands' exit status and one-line error through ``reports.cli.main``.
"""

from __future__ import annotations

import dataclasses
import json
import math

import casadi as ca
import numpy as np
import pytest

import linmodel
from linmodel.discrete import rk4_step
from linmodel.step_limit import RK4_SAFETY, rk4_amplification, rk4_stable_step, rk4_step_limit, suspension_modes
from design.simulation import Simulator
from design.zmp.scenario import ZmpScenario, run_zmp_scenario, static_equilibrium
from reports.cli import main

PAPER = linmodel.paper_robot()
#: RK4 on the negative real axis: R(x) = 1 at the real root of x^3 + 4 x^2 + 12 x + 24 = 0.
REAL_LIMIT = float(min(r.real for r in np.roots([1, 4, 12, 24]) if abs(r.imag) < 1e-12))


def _vehicle(**fields) -> linmodel.Robot:
    return dataclasses.replace(PAPER, vehicle=dataclasses.replace(PAPER.vehicle, **fields))


def _damping_for(ratio: float, step_s: float) -> float:
    """The paper's robot with a uniform damping D whose fastest mode is stable up to ``step_s /
    ratio``. Joint 1 at the CG: with the arm free its rotation adds nothing to the vehicle's
    (I = 1 kg m^2), so the fastest mode is the real root of I s^2 + D s + K = 0 (K = 2e5 N m/rad),
    stable for ``|lambda| h <= REAL_LIMIT``: ``D = (I lambda^2 + K) / lambda``."""
    lam = -REAL_LIMIT * ratio / step_s
    return (PAPER.vehicle.inertia * lam ** 2 + PAPER.vehicle.stiffness[2]) / lam


def _write(tmp_path, robot: linmodel.Robot, name: str = "r.toml") -> str:
    path = tmp_path / name
    path.write_text(linmodel.robot_to_toml(robot))
    return str(path)


def test_rk4_limits_on_the_axes_are_the_textbook_ones():
    assert REAL_LIMIT == pytest.approx(-2.785293563, abs=1e-9)
    assert rk4_stable_step(-1.0) == pytest.approx(-REAL_LIMIT, rel=1e-9)   # |R| <= 1 + 1e-9
    # |R(iy)|^2 = 1 - y^6/72 + y^8/576: stable up to y = sqrt(8)
    assert rk4_stable_step(1j) == pytest.approx(math.sqrt(8.0), rel=1e-9)
    assert rk4_stable_step(complex(1e-13, 1.0)) == pytest.approx(math.sqrt(8.0), rel=1e-9)  # rounding: undamped
    assert rk4_stable_step(0j) == math.inf
    lam = complex(-3.0, 40.0)
    h = rk4_stable_step(lam)
    t = np.linspace(0, h, 2001)[1:]
    assert np.all(np.abs(rk4_amplification(lam * t)) <= 1 + 1e-9)
    assert abs(rk4_amplification(lam * h * 1.001)) > 1


def test_the_paper_robots_fastest_mode_is_the_vehicles_rotation_by_hand():
    # I s^2 + D s + K = 0 with I = 1 kg m^2, D = 1e3 N m s/rad, K = 2e5 N m/rad
    lam = -500.0 - math.sqrt(500.0 ** 2 - 2e5)
    lim = rk4_step_limit(linmodel.derive(PAPER), 5e-4)
    assert lim.mode == pytest.approx(lam, rel=1e-12)
    assert lim.stable_step_s == pytest.approx(-REAL_LIMIT / -lam, rel=1e-9)
    assert lim.needed_step_s == pytest.approx(lim.stable_step_s / RK4_SAFETY)
    assert lim.ok and lim.step_s / lim.stable_step_s < 0.14         # 0.5 ms against 3.85 ms


@pytest.mark.parametrize("mount", [(0.0, 0.0), (0.3, 0.2), (-0.4, 0.5)])
def test_the_modes_are_the_fast_eigenvalues_of_the_plants_exact_jacobian(mount):
    """With the torque held the joints are free: the block model's modes are the six fastest
    eigenvalues of d(xdot)/dx of Eq. 2 at the static equilibrium (the rest are the arm's, |lambda|
    about 5 1/s); the joints held rigid would give modes five times slower on the paper's robot."""
    robot = _vehicle(mount=mount)
    dyn = linmodel.derive(robot)
    nq = dyn.nq
    qe = static_equilibrium(dyn, robot.nominal_joints)
    tau = np.asarray(dyn.G_fn(qe)).ravel()[3:]
    x = ca.SX.sym("x", 2 * nq)
    f = ca.vertcat(x[nq:], dyn.fd_fn(x[:nq], x[nq:], ca.vertcat(ca.DM.zeros(3), ca.DM(tau)), ca.DM.zeros(3)))
    A = ca.Function("J", [x], [ca.jacobian(f, x)])(np.r_[qe, np.zeros(nq)]).full()
    exact = np.linalg.eigvals(A)
    exact = exact[np.argsort(-np.abs(exact))]
    K, D = robot.vehicle.planar_matrices()
    modes = suspension_modes(dyn.H_fn(dyn.rest_state(robot.nominal_joints)).full(), K, D)
    for lam in exact[:6]:
        assert np.min(np.abs(modes - lam)) <= 2e-3 * abs(lam)
    assert np.abs(exact[6]) < 0.05 * np.abs(exact[5])
    held = suspension_modes(dyn.H_fn(dyn.rest_state(robot.nominal_joints)).full()[:3, :3], K, D)
    if mount == (0.0, 0.0):
        assert np.max(np.abs(held)) < 0.25 * np.max(np.abs(modes))


@pytest.mark.parametrize("ratio, diverges", [(0.97, False), (1.03, True)])
def test_the_limit_is_where_the_plants_own_rk4_diverges(ratio, diverges):
    """The plant under the held torque, integrated by the package's RK4 step (no check on this
    path): 3 % inside the stable step a perturbation decays, 3 % past it it grows without bound."""
    h = 5e-4
    robot = _vehicle(damping=(_damping_for(ratio, h),) * 3)
    dyn = linmodel.derive(robot)
    nq = dyn.nq
    qe = static_equilibrium(dyn, robot.nominal_joints)
    Q = ca.vertcat(ca.DM.zeros(3), ca.DM(np.asarray(dyn.G_fn(qe)).ravel()[3:]))
    xs = ca.SX.sym("x", 2 * nq)
    xn, _ = rk4_step(lambda _t, x: ca.vertcat(x[nq:], dyn.fd_fn(x[:nq], x[nq:], Q, ca.DM.zeros(3))), 0.0, xs, h)
    step = ca.Function("step", [xs], [xn]).mapaccum(400)
    x0 = np.r_[qe, np.zeros(nq)]
    x0[nq + 2] = 1e-6                                   # theta_v rate [rad/s]
    dev = np.abs(step(x0).full() - x0[:, None])
    growth = np.nanmax(np.where(np.isfinite(dev), dev, np.inf))
    assert rk4_step_limit(dyn, h).step_s / rk4_step_limit(dyn, h).stable_step_s == pytest.approx(ratio, rel=1e-6)
    assert (growth > 1.0) if diverges else (growth < 1e-5)


STIFF = _vehicle(stiffness=(1e9, 1e9, 1e9))


@pytest.mark.parametrize("argv, key", [(["zmp", "--json"], "ddc zmp's RK4 substeps = 4, fixed"),
                                       (["certify", "--grid", "2", "--json"], "the certificate's RK4 substeps = 2, fixed"),
                                       (["insert", "--json"], "[run] substeps = 2"),
                                       (["report", "--out", "{tmp}/rep"], "the report's RK4 substeps = 2, fixed")])
def test_a_stiff_suspension_is_refused_in_one_line(argv, key, tmp_path, capsys):
    """1e9 N/m at 1 kHz: the zmp swing printed ZMPs of -1.8e18 m, the certificate coupled eigenvalues
    of 6.5e6, the insertion an internal error (a pose of NaN). Now: exit 2, one line, nothing out."""
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv] + ["--robot", _write(tmp_path, STIFF), "--quiet"]
    rc = main(argv)
    cap = capsys.readouterr()
    assert rc == 2 and cap.out == "" and cap.err.count("\n") == 1
    err = cap.err
    assert err.startswith("ddc: error: vehicle.stiffness / vehicle.damping: the suspension's fastest mode, "
                          "-500 +- 3.162e+04j 1/s (5033 Hz")
    assert f"controller.sample_rate_hz = 1000 x {key}" in err and "needs an RK4 step of at most 0.0723 ms" in err
    assert "it would diverge" in err and "raise controller.sample_rate_hz to" in err
    assert ("raise [run] substeps to 14" in err) == (argv[0] == "insert")
    assert not (tmp_path / "rep").exists()


def test_a_heavily_damped_suspension_names_the_wheels_and_the_bound_on_substeps(tmp_path):
    wheel = {"position": [0.3, -0.2, 0.25], "tyre_stiffness": [4e5] * 3, "suspension_stiffness": [1e5] * 3,
             "tyre_damping": [1e7] * 3, "suspension_damping": [1e7] * 3}
    data = {"vehicle": {"mass": 10.0, "inertia": 1.0, "wheels": [wheel, dict(wheel, position=[-0.3, -0.2, 0.25])]},
            "links": [{"length": 0.5, "mass": 2.0, "inertia": 0.05}],
            "controller": {k: [1.0] for k in ("kp", "kd", "ki", "kfp", "kfi")}, "payload": {"mass": 1.0}}
    dyn = linmodel.derive(linmodel.robot_from_dict(data))
    with pytest.raises(linmodel.RobotConfigError) as e:
        linmodel.check_rk4_step(dyn, 2, "[run] substeps")
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("vehicle.wheels: the suspension's fastest mode")
    assert "(real: damping)" in msg and "more than 64)" in msg and "raise [run] substeps" not in msg


def test_the_free_simulator_refuses_the_prescribed_one_and_the_export_do_not():
    """A prescribed vehicle does not integrate the suspension (Table 2 is the same as the paper
    robot's); the export takes the controller step only."""
    with pytest.raises(linmodel.RobotConfigError, match=r"x substeps = 2\)\): it would diverge"):
        Simulator(STIFF, "free", jit=False)
    assert Simulator(STIFF, "prescribed", jit=False).vehicle == "prescribed"
    assert Simulator(STIFF, "free", jit=False, substeps_key=None).vehicle == "free"


def test_just_inside_the_limit_runs_and_matches_finer_steps_just_outside_is_refused(tmp_path, capsys):
    """``ddc zmp`` steps 0.25 ms: a damping whose fastest mode needs 0.263 ms (0.95 of the step the
    rule allows) runs, and its swing without the filter is the swing at 16 sub-steps to 1 % in the
    ZMP's extremes; one that needs 0.238 ms (1.05) is refused."""
    h = 1e-3 / ZmpScenario().substeps
    inside = _vehicle(damping=(_damping_for(0.95 / RK4_SAFETY, h),) * 3)
    outside = _vehicle(damping=(_damping_for(1.05 / RK4_SAFETY, h),) * 3)
    assert rk4_step_limit(linmodel.derive(inside), h).step_s / rk4_step_limit(linmodel.derive(inside), h).needed_step_s \
        == pytest.approx(0.95, rel=1e-6)
    rc = main(["zmp", "--json", "--quiet", "--robot", _write(tmp_path, inside)])
    cap = capsys.readouterr()
    assert rc in (0, 1) and cap.err == ""
    doc = json.loads(cap.out, parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))
    ref = run_zmp_scenario(linmodel.derive(inside), ZmpScenario(substeps=16)).without_filter.zmp
    wo = doc["without_filter"]
    assert wo["zmp_min"] == pytest.approx(float(ref.min()), rel=0.01)
    assert wo["zmp_max"] == pytest.approx(float(ref.max()), rel=0.01)
    rc = main(["zmp", "--json", "--quiet", "--robot", _write(tmp_path, outside, "out.toml")])
    cap = capsys.readouterr()
    assert rc == 2 and cap.out == "" and cap.err.count("\n") == 1
    assert "too close to the limit" in cap.err
