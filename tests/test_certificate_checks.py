"""The certificate's checks that a design can stand, and its verdict when a scope leaves checks out.

Each refusal is checked against an independent computation: the equilibrium by the forward
dynamics (zero acceleration under the holding torque), the tip-over by the static moment
balance about the ground, the holding torque by G of Eq. 5.
"""

from __future__ import annotations

import dataclasses
import json

import casadi as ca
import numpy as np
import pytest

import linmodel
from design.stability.certificate import certify
from design.stability.checks import REQUIRED_CHECKS
from design.stability.grid import EQUILIBRIUM_TOL, certification_grid, evaluate_grid
from design.stability.statics import static_zmp, tip_over_bounds
from reports.cli import main

PAPER = linmodel.paper_robot()


def _robot(payload=None, stiffness=None, **sections):
    r = PAPER if payload is None else PAPER.with_payload(payload)
    if stiffness is not None:
        r = dataclasses.replace(r, vehicle=dataclasses.replace(r.vehicle, stiffness=(stiffness,) * 3))
    for name, fields in sections.items():
        r = dataclasses.replace(r, **{name: dataclasses.replace(getattr(r, name), **fields)})
    return r


def _evaluate(expr, dyn, q):
    """A CasADi expression of ``dyn.q`` at ``q``."""
    return ca.Function("f", [dyn.q], [expr])(q).full().ravel()


def test_equilibrium_is_one_of_the_forward_dynamics():
    robot = _robot(stiffness=2e4)
    data = evaluate_grid(robot, certification_grid(robot, 2))
    assert data.eq_converged.all() and data.eq_residuals.max() <= EQUILIBRIUM_TOL
    P = data.grid.poses.shape[0]
    for k in (0, P - 1, P, data.grid.size - 1):
        dyn = linmodel.derive(robot.with_payload(float(data.grid.masses[k])))
        q = data.q_eq[k]
        qdd = dyn.forward_dynamics(q, np.zeros(dyn.nq), dyn.G(q)[3:])
        assert np.abs(qdd).max() < 1e-8, qdd
        assert abs(q[2]) > 1e-4   # the arm's weight really tilts the vehicle


def test_soft_suspension_has_no_equilibrium_to_stand_on():
    cert = certify(_robot(stiffness=100.0), 2, scope=("sampled",), ddc_torque=False)
    eq = next(c for c in cert.checks if c.name == "equilibrium")
    assert not eq.passed and eq.numbers["not_found_points"] > 0
    assert not cert.passed and cert.verdict.startswith("not certified: equilibrium")


def test_payload_that_tips_the_vehicle_at_rest_is_refused():
    robot = _robot(payload=20.0)
    cert = certify(robot, 2, pose_halfwidth=np.deg2rad(2.0), scope=("sampled",), ddc_torque=False)
    tip = next(c for c in cert.checks if c.name == "static_tip_over")
    assert not tip.passed and "static_tip_over" in cert.verdict
    # independent: the static moment balance about the ground line puts the ZMP at the system's CG x
    data = cert.extras["grid_data"]
    dyn = linmodel.derive(robot)
    k = data.grid.size - 1
    z = static_zmp(robot, data)[k]
    com_x = sum(b.mass * float(_evaluate(b.com, dyn, data.q_eq[k])[0]) for b in dyn.bodies) / robot.total_mass
    assert z == pytest.approx(com_x, abs=1e-6)
    assert z > tip_over_bounds(robot)[1]



def test_payload_the_actuators_cannot_hold_is_refused():
    robot = _robot(payload=40.0)
    cert = certify(robot, 2, scope=("paper", "sampled"), ddc_torque=False, simulations=1)
    hold = next(c for c in cert.checks if c.name == "holding_torque")
    assert not hold.passed and hold.numbers["over_limit_points"] > 0
    dyn = linmodel.derive(robot)
    q = cert.extras["grid_data"].q_eq
    assert np.abs(np.array([dyn.G(qk)[3] for qk in q])).max() > robot.actuators.torque_limit[0]
    assert "holding_torque" in cert.verdict and "coupled_eigenvalues not run" in cert.verdict


def test_a_scope_that_leaves_a_required_check_out_never_certifies(capsys):
    cert = certify(PAPER, 1, scope=("sampled",), ddc_torque=False)
    assert all(c.passed for c in cert.checks if c.required)      # what ran passed ...
    assert not cert.passed                                       # ... but not everything ran
    assert cert.not_run() == ["coupled_equilibrium", "coupled_eigenvalues", "coupled_lyapunov_matrix"]
    assert cert.verdict == "not certified: coupled_equilibrium not run, coupled_eigenvalues not run, coupled_lyapunov_matrix not run"
    full = certify(PAPER, 1, ddc_torque=False, simulations=1)
    assert full.passed and full.verdict == "certified"
    assert set(REQUIRED_CHECKS) <= {c.name for c in full.checks}


@pytest.mark.parametrize("controller, sensors, scope", [({"sample_rate_hz": 20.0}, {}, "sampled"),
                                                        ({"sample_rate_hz": 100.0}, {}, "sampled"),
                                                        ({}, {"delay_s": 0.0}, "sampled,coupled"),
                                                        ({"sample_rate_hz": 640.5}, {}, "sampled,coupled")])
def test_degenerate_sampling_gives_a_verdict_and_strict_json(controller, sensors, scope, tmp_path, capsys):
    robot = _robot(controller=controller, sensors=sensors)
    path = tmp_path / "r.toml"
    path.write_text(linmodel.robot_to_toml(robot))
    rc = main(["certify", "--robot", str(path), "--grid", "1", "--scope", scope, "--json"])
    out = capsys.readouterr().out
    doc = json.loads(out, parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))
    assert rc in (0, 1) and doc["passed"] == (rc == 0) and doc["verdict"].startswith(("certified", "not certified"))


@pytest.mark.parametrize("rate", [20.0, 100.0])
def test_a_rate_too_slow_for_the_coupled_loops_rk4_is_refused(rate, tmp_path, capsys):
    """At 20 and 100 Hz the certificate's 2 RK4 sub-steps (25 and 5 ms) step past the stability
    limit of the paper's fastest suspension mode (-723.6 1/s: 3.85 ms): the coupled loop's
    eigenvalues came out 1.4e7 and 10.8 (1.0013 at 100 Hz with 8 sub-steps). Refused in one line."""
    path = tmp_path / "r.toml"
    path.write_text(linmodel.robot_to_toml(_robot(controller={"sample_rate_hz": rate})))
    rc = main(["certify", "--robot", str(path), "--grid", "1", "--scope", "sampled,coupled", "--json", "--quiet"])
    cap = capsys.readouterr()
    assert rc == 2 and cap.out == "" and cap.err.count("\n") == 1
    assert cap.err.startswith("ddc: error: vehicle.stiffness / vehicle.damping: the suspension's fastest mode, -723.6")
    assert f"controller.sample_rate_hz = {rate:g} x the certificate's RK4 substeps = 2, fixed" in cap.err


def test_no_simulations_means_the_paper_checks_are_not_run_never_passed():
    cert = certify(linmodel.paper_robot(), 2, simulations=0, ddc_torque=False)
    assert not cert.passed
    for name in ("lyapunov_nonincreasing", "energy_balance", "lasalle_convergence"):
        assert name in cert.not_run() and f"{name} not run" in cert.verdict
