"""Stability certification: must pass for the paper's robot (prescribed-motion loops and the
coupled loop with the package's reaction-aware DDC), must fail for destabilising gains, payloads
outside the certified range, and the coupled loop with the naive (delayed) DDC; each failing case
confirmed on an independently built system (more on the coupled loop: tests/test_coupled_ddc.py)."""

from __future__ import annotations

import json
from dataclasses import replace

import control as ct
import numpy as np
import pytest

import linmodel
from design.loops.closed_loop import default_blocks, closed_loop
from design.blocks.ddc import ddc_block
from design.blocks.pid import PIDGains, pid_block
from design.blocks.sensors import SensorModel, sensor_block
from design.stability.certificate import certify
from design.stability.grid import certification_grid, evaluate_grid
from design.stability.period_loop import LoopOptions
from design.stability.lyapunov import lyapunov_simulation
from linmodel.linearise import VEHICLE, VEHICLE_DDOT, VEHICLE_DOT, linearise
from reports.cli import main



@pytest.fixture(scope="module")
def robot():
    return linmodel.paper_robot()


def _with_gains(robot, **gains):
    return replace(robot, controller=replace(robot.controller, **gains))


def _by_name(cert):
    return {c.name: c for c in cert.checks}


def _continuous_eigs(robot, **kw):
    """Independent: the continuous closed loop (control.interconnect of named blocks)."""
    cl = closed_loop(default_blocks(robot, **kw), with_ddc=True)
    return np.linalg.eigvals(cl.motion.A)


def test_paper_robot_prescribed_loops_certified(robot):
    cert = certify(robot, 3, scope=("paper", "sampled"), simulations=2, ddc_torque=False)
    failed = [c.name for c in cert.failed()]
    assert not failed, failed
    assert cert.not_run() == ["coupled_equilibrium", "coupled_eigenvalues", "coupled_lyapunov_matrix"] and not cert.passed
    c = _by_name(cert)
    assert c["sampled_eigenvalues"].numbers["max_abs_z"] < 1
    assert c["joint_margins"].numbers["min_phase_margin_deg"] > 0
    # the frozen-parameter certificate agrees with the continuous loop of design.loops at the nominal pose
    assert _continuous_eigs(robot).real.max() < 0


def test_negative_derivative_gain_fails(robot):
    bad = _with_gains(robot, kd=(-7.0, 6.0, 9.0))
    cert = certify(bad, 2, scope=("paper", "sampled"), simulations=2)
    c = _by_name(cert)
    assert not cert.passed
    assert not c["kd_positive_definite"].passed
    assert not c["sampled_eigenvalues"].passed
    assert _continuous_eigs(bad).real.max() > 0                       # independent
    run = lyapunov_simulation(bad, 8.0, bad.nominal_joints, [0.05, 0.0, 0.0], [0.0, 0.0, 0.0],
                              duration=40.0, samples=801)
    assert run.diverged or run.final_ratio > 10                       # the nonlinear loop diverges


def test_large_integral_gain_fails(robot):
    # Routh, per joint: H s^3 + Kd s^2 + Kp s + Ki is unstable when Ki > Kd Kp / H.
    bad = _with_gains(robot, ki=(2000.0, 1.0, 1.0))
    cert = certify(bad, 2, scope=("sampled",))
    assert not cert.passed and not _by_name(cert)["sampled_eigenvalues"].passed
    assert _continuous_eigs(bad).real.max() > 0                       # independent


def test_payload_outside_certified_range_fails(robot):
    cert = certify(robot, 2, payload_range=(0.0, 4.0), scope=("sampled",))
    c = _by_name(cert)
    assert not c["operating_point_covered"].passed
    assert c["operating_point_covered"].margin == pytest.approx(-4.0)
    assert not cert.passed


def test_naive_ddc_destabilises_coupled_loop_reaction_aware_does_not(robot):
    """The paper's robot on its free vehicle: the naive DDC's reaction loop (gain 9-35 per sample)
    diverges with the 200 Hz / 1 ms sensors and the raw differenced gyro; the package's reaction-aware
    DDC and no DDC are stable."""
    from dataclasses import replace
    robot = replace(robot, sensors=replace(robot.sensors, thv_ddot_estimator="difference"))
    cert = certify(robot, 2, scope=("coupled",), options=LoopOptions(ddc="naive"))
    c = _by_name(cert)
    assert not cert.passed
    assert not c["coupled_eigenvalues"].passed and c["naive_ddc_self_loop_gain"].numbers["min_gain"] > 1
    default = certify(robot, 2, scope=("coupled",), ddc_torque=False)
    assert not default.failed() and _by_name(default)["coupled_eigenvalues"].numbers["max_abs_z"] < 1
    assert not _by_name(default)["coupled_eigenvalues_naive_ddc"].required
    off = certify(robot, 2, scope=("coupled",), options=LoopOptions(ddc=False))
    assert _by_name(off)["coupled_eigenvalues"].passed
    # independent (naive DDC): continuous interconnect of design.loops' blocks on linmodel's free-vehicle model
    dyn = linmodel.derive(robot)
    lin = linearise(dyn, dyn.rest_state())
    A, B, nq = lin.full.A, lin.full.B, dyn.nq
    C = np.vstack([lin.full.C[:nq], A[nq:][:3], np.eye(2 * nq)[nq:nq + 3]])
    D = np.vstack([lin.full.D[:nq], B[nq:][:3], np.zeros((3, B.shape[1]))])
    plant = ct.ss(A, B, C, D, inputs=["tau1", "tau2", "tau3", "F_x", "F_y", "M_z"],
                  outputs=list(VEHICLE) + ["theta1", "theta2", "theta3"] + list(VEHICLE_DDOT)
                  + list(VEHICLE_DOT), name="plant")
    summ = ct.ss(np.zeros((0, 0)), np.zeros((0, 6)), np.zeros((3, 0)), np.hstack([np.eye(3)] * 2),
                 inputs=[f"tau_fb{i}" for i in (1, 2, 3)] + [f"tau_ff{i}" for i in (1, 2, 3)],
                 outputs=["tau1", "tau2", "tau3"], name="sum")
    cl = ct.interconnect([plant, sensor_block(SensorModel.from_robot(robot)),
                          pid_block(PIDGains.from_robot(robot), lin), ddc_block(lin), summ],
                         inplist=["F_x"], outlist=["theta1"], check_unused=False)
    assert np.linalg.eigvals(cl.A).real.max() > 0


def test_lyapunov_function_nonincreasing_with_ddc(robot):
    run = lyapunov_simulation(robot, 8.0, robot.nominal_joints, [0.2, -0.1, 0.1], [0.3, 0.0, -0.2],
                              duration=20.0, samples=801)
    assert not run.diverged
    assert run.max_increase <= 1e-8
    assert run.balance_error < 1e-6
    assert run.final_ratio < 0.5


def test_cli_bad_input_exit_2(tmp_path, capsys):
    out = tmp_path / "c.json"
    for argv in (["--payload-range", "-1", "4"], ["--payload-range", "5", "4"], ["--grid", "0"],
                 ["--scope", "nope"]):
        assert main(["certify", *argv, "--out", str(out)]) == 2
        assert "ddc: error:" in capsys.readouterr().err
    assert not out.exists()


def test_cli_json_certificate(tmp_path):
    out = tmp_path / "c.json"
    rc = main(["certify", "--grid", "2", "--scope", "sampled", "--out", str(out)])
    doc = json.loads(out.read_text())
    assert rc == (0 if doc["passed"] else 1)
    assert doc["version"] == linmodel.__version__ and "toml" in doc["robot"]
    assert linmodel.robot_from_dict(__import__("tomllib").loads(doc["robot"]["toml"])).n == 3
    for c in doc["checks"]:
        assert {"name", "where", "verdict", "margin", "numbers"} <= set(c)
    rc = main(["certify", "--grid", "2", "--scope", "coupled", "--out", str(out)])
    doc = json.loads(out.read_text())
    assert rc == 1 and doc["failed_checks"] == []                  # the reaction-aware DDC passes ...
    assert doc["not_run_checks"] == ["sampled_equilibrium", "sampled_eigenvalues", "sampled_lyapunov_matrix", "joint_margins"]
    assert doc["verdict"].startswith("not certified: sampled_equilibrium not run")   # ... but it is not all
    info = {c["name"]: c for c in doc["checks"]}["coupled_eigenvalues_naive_ddc"]
    assert info["verdict"] == "fail" and info["required"] is False  # the naive one: information
    rc = main(["certify", "--grid", "2", "--scope", "coupled", "--payload-range", "0", "4", "--out", str(out)])
    assert rc == 1 and json.loads(out.read_text())["failed_checks"] == ["operating_point_covered"]


def test_report_section_builds(robot):
    import matplotlib
    matplotlib.use("Agg")
    from reports.sections import certify as section
    html = section.render(section.compute(robot))
    assert "Verdict" in html and "<img" in html and "coupled_eigenvalues" in html
