"""ddc export (design.export): the C99 of the controller step compiles strictly, runs the same
torques as the CasADi controller step by step, and reproduces Table 2 in the loop."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import shutil
import subprocess

import numpy as np
import pytest

import linmodel
from design.export import (STRICT_FLAGS, CompiledController, controller_export, export_sources, run_in_loop)
from design.simulation import SimulationOptions, simulator
from design.simulation.table2 import Table2Scenario, scenario_robot
from reports.cli import main
from reports.output import MARKER

CC = linmodel.compile.find_compiler(None)
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler on this machine (gcc, cc or $CC)")

SCENARIO = Table2Scenario()
TABLE2_ROBOT = scenario_robot(linmodel.paper_robot(), SCENARIO)


def _robot(n: int) -> linmodel.Robot:
    """An n-link arm (tests/test_compiled.py's fixture) with the paper's sensors and limits."""
    links = [{"length": 0.4 + 0.1 * i, "mass": 1.0 + 0.5 * i, "inertia": 0.02 + 0.01 * i,
              "com": 0.3 + 0.1 * (i % 4)} for i in range(n)]
    gains = {"kp": [400.0] * n, "kd": [40.0] * n, "ki": [100.0] * n, "kfp": [1.0] * n, "kfi": [1.0] * n}
    return linmodel.robot_from_dict({
        "vehicle": {"mass": 12.0, "inertia": 1.3, "stiffness": [2e5, 2e5, 2e5],
                    "damping": [1e3, 1e3, 1e3], "mount": [0.1, -0.05]},
        "links": links, "payload": {"mass": 2.0}, "controller": gains})


def _write(tmp_path, robot, vehicle, name="ctrl", jit=None):
    out = tmp_path / name
    out.mkdir()
    for k, v in export_sources(controller_export(robot, vehicle, simulator(robot, vehicle, True, 2, jit=jit))).items():
        (out / k).write_text(v)
    return out


def _strict_build(folder, tmp_path) -> str:
    exe = tmp_path / "example"
    run = subprocess.run([CC, *STRICT_FLAGS, "-o", str(exe), *(str(folder / f) for f in ("ddc.c", "ddc_casadi.c",
                          "main.c")), "-lm"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    ex = subprocess.run([str(exe)], capture_output=True, text=True)
    assert ex.returncode == 0, ex.stdout + ex.stderr
    return ex.stdout


def _lockstep(sim, ctl, duration_s, motion, options, X0=None, rng_seed=1):
    """The C controller in the loop and, beside it on the same state and readings, the CasADi
    controller_step: (C torques, CasADi torques, C states, CasADi next states), one row per step."""
    taup = sim.controller_state.slices["taup"]
    seen, want = [], []

    def observe(k, c, m, ref, P):
        seen.append(c)
        c_next = sim.controller_step(c, m, ref, P)[0].full().ravel()
        want.append(c_next)
    run_in_loop(sim, ctl, duration_s, motion, options, rng=np.random.default_rng(rng_seed), X0=X0, observe=observe)
    c_c, c_ca = np.array(seen[1:]), np.array(want[:-1])     # C's state after step k, CasADi's next state of step k
    return c_c[:, taup], c_ca[:, taup], c_c, c_ca


def test_export_compiles_strictly_and_its_example_runs(tmp_path):
    out = _write(tmp_path, linmodel.paper_robot(), "free")
    text = _strict_build(out, tmp_path)
    assert text.count("tau =") == 10
    meta = json.loads((out / "export.json").read_text())
    assert meta["vehicle"] == "free" and meta["n"] == 3
    assert [f["name"] for f in meta["measurement"]] == ["theta", "accel", "gyro", "pitch", "roll"]
    header = (out / "ddc.h").read_text()
    for decl in ("void ddc_init(ddc_state* state);", "int ddc_step(ddc_state* state, const ddc_measurement* m, "
                 "const ddc_reference* ref, ddc_output* out);"):
        assert decl in header
    source = (out / "ddc_casadi.c").read_text() + (out / "ddc.c").read_text()
    assert "malloc" not in source and "static double" not in source and "static casadi_real" not in source


def test_a_one_link_export_compiles_strictly_with_arrays_per_joint(tmp_path):
    out = _write(tmp_path, _robot(1), "prescribed", jit=False)
    assert _strict_build(out, tmp_path).count("tau =") == 10
    header = (out / "ddc.h").read_text()
    assert "double theta[1];" in header and "double kp[1];" in header and "double tauf;" in header


def test_table2_half_hertz_with_noise_c_equals_casadi_step_by_step(tmp_path):
    """10 s of Table 2's 0.5 Hz case, sensor noise drawn in Python: torques equal to 1e-12 relative."""
    sim = simulator(TABLE2_ROBOT, "prescribed", True, SCENARIO.substeps)
    ctl = CompiledController(_write(tmp_path, TABLE2_ROBOT, "prescribed"))
    motion = SCENARIO.motion(0.5)
    opts = dataclasses.replace(SimulationOptions(), ddc=True, gravity_attitude=SCENARIO.gravity_attitude)
    assert sim.draw_noise(opts, np.random.default_rng(1), 10).std() > 0        # the noise is on
    X0 = sim.periodic_start(motion, opts)
    tau_c, tau_ca, c_c, c_ca = _lockstep(sim, ctl, 10.0, motion, opts, X0)
    assert tau_c.shape == (9999, 3)
    assert np.max(np.abs(tau_c - tau_ca) / np.maximum(np.abs(tau_ca), 1e-300)) <= 1e-12
    scale = np.maximum(np.abs(c_ca), 1e-300)
    assert np.max(np.abs(c_c - c_ca) / np.maximum(scale, np.max(np.abs(c_ca), axis=0))) <= 1e-12


def test_five_link_robot_exports_compiles_and_matches(tmp_path):
    robot = _robot(5)
    out = _write(tmp_path, robot, "free", jit=False)      # the loop compiles what it runs itself
    _strict_build(out, tmp_path)
    sim = simulator(robot, "free", True, 2, jit=False)
    ctl = CompiledController(out)
    motion = dataclasses.replace(SCENARIO.motion(1.0))
    tau_c, tau_ca, _, _ = _lockstep(sim, ctl, 1.0, motion, SimulationOptions())
    assert tau_c.shape == (999, 5) and np.ptp(tau_ca, axis=0).min() > 0
    assert np.max(np.abs(tau_c - tau_ca) / np.maximum(np.abs(tau_ca), 1e-300)) <= 1e-12


def test_c_in_the_loop_equals_the_simulator_run(tmp_path):
    """run_in_loop with the C step gives the simulator's own run (mapaccum of the fused period)."""
    sim = simulator(TABLE2_ROBOT, "prescribed", True, SCENARIO.substeps)
    ctl = CompiledController(_write(tmp_path, TABLE2_ROBOT, "prescribed"))
    opts = SimulationOptions(ddc=False)
    a = sim.run(2.0, SCENARIO.motion(1.0), opts, rng=np.random.default_rng(3))
    b = run_in_loop(sim, ctl, 2.0, SCENARIO.motion(1.0), opts, rng=np.random.default_rng(3))
    assert np.max(np.abs(a.error - b.error)) <= 1e-12
    assert np.max(np.abs(a.tau - b.tau)) <= 1e-9 * np.max(np.abs(a.tau))
    assert np.allclose(a.final_state, b.final_state, rtol=1e-12, atol=1e-12)


def test_c_api_is_reentrant_and_keeps_its_state_on_non_finite_input(tmp_path):
    out = _write(tmp_path, linmodel.paper_robot(), "free")
    a, b = CompiledController(out), CompiledController(out)
    rng = np.random.default_rng(0)
    nominal = linmodel.paper_robot().nominal_joints
    a.ref[:] = b.ref[:] = nominal
    for k in range(20):                          # a and b interleaved; b also sees a's readings
        a.m[:] = rng.normal(0, 0.01, a.m.size)
        a.m[:3] += nominal
        b.m[:] = a.m
        assert a.step() == 0 and b.step() == 0
    assert np.array_equal(a.x, b.x) and np.array_equal(a.tau, b.tau)
    before, held = a.x.copy(), a.tau.copy()
    a.m[3] = np.nan
    assert a.step() == 1
    assert np.array_equal(a.x, before) and np.array_equal(a.tau, held)


def test_reset_settles_the_state_on_the_readings(tmp_path):
    """ddc_reset is the generated rest state (CasADi's, exactly); at the nominal pose it is
    ddc_init's; elsewhere the next steps on the same readings hold the same torque."""
    robot = linmodel.paper_robot()
    export = controller_export(robot, "free", simulator(robot, "free", True, 2))
    ctl = CompiledController(_write(tmp_path, robot, "free"))
    ctl.m[:] = 0.0
    ctl.m[:3] = robot.nominal_joints
    assert ctl.reset() == 0
    assert np.allclose(ctl.x, export.rest_state, rtol=0, atol=1e-9)
    enc = 2 * np.pi / 2 ** robot.sensors.encoder_bits
    pose = enc * np.round((robot.nominal_joints + np.array([0.2, -0.3, 0.1])) / enc)   # on the encoder's grid
    ctl.m[:3], ctl.m[export.measurement.slices["pitch"]] = pose, 0.01     # and a pitch of 0.01 rad
    ctl.ref[:] = pose
    assert ctl.reset() == 0
    want = export.rest(ctl.m.copy(), ctl.p.copy()).full().ravel()
    assert np.array_equal(ctl.x, want)
    held = ctl.x[export.state.slices["taup"]].copy()
    assert np.min(np.abs(held)) > 1.0                                    # the gravity torque, not zeros
    for _ in range(50):
        assert ctl.step() == 0
        assert np.allclose(ctl.tau, held, rtol=1e-9, atol=1e-9)


def _cli(argv, capsys):
    rc = main(argv)
    return rc, capsys.readouterr()


def test_export_refuses_other_folders_and_replaces_its_own_with_force(tmp_path, capsys):
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    rc, cap = _cli(["export", "--out", str(other)], capsys)
    assert rc == 2 and len(cap.err.strip().splitlines()) == 1 and sorted(p.name for p in other.iterdir()) == ["notes.txt"]
    out = tmp_path / "ctrl"
    assert _cli(["export", "--out", str(out)], capsys)[0] == 0
    assert (out / MARKER).exists() and (out / "ddc.h").exists()
    assert _cli(["export", "--out", str(out)], capsys)[0] == 2
    assert _cli(["export", "--out", str(out), "--force", "--vehicle", "prescribed"], capsys)[0] == 0
    assert json.loads((out / "export.json").read_text())["vehicle"] == "prescribed"


def test_table2_refuses_a_free_vehicle_export_in_one_line(tmp_path, capsys):
    out = tmp_path / "ctrl"
    assert _cli(["export", "--out", str(out)], capsys)[0] == 0
    rc, cap = _cli(["table2", "--controller", "c", str(out), "--quiet"], capsys)
    assert rc == 2 and "--vehicle prescribed" in cap.err and len(cap.err.strip().splitlines()) == 1
    assert cap.out == ""


def _table2(capsys, tmp_path, frequencies, controller):
    argv = ["table2", "--json", "--quiet"]
    if frequencies is not None:
        scen = tmp_path / "scenario.toml"
        scen.write_text(f"[table2]\nfrequencies_hz = {list(frequencies)}\n")
        argv += ["--scenario", str(scen)]
    rc, cap = _cli(argv + (["--controller", "c", str(controller)] if controller else []), capsys)
    assert rc == 0, cap.err
    return json.loads(cap.out)


def _assert_same_table(a, b):
    assert a["scenario"] == b["scenario"]
    for ra, rb in zip(a["rows"], b["rows"], strict=True):
        for case in ("without_ddc", "with_ddc"):
            for axis in ("x_mm", "y_mm"):
                assert abs(ra[case][axis] - rb[case][axis]) * 1e-3 <= 1e-9, (ra, rb)


def test_table2_with_the_c_controller_equals_casadi_on_two_frequencies(tmp_path, capsys):
    out = tmp_path / "ctrl"
    assert _cli(["export", "--out", str(out), "--vehicle", "prescribed"], capsys)[0] == 0
    _assert_same_table(_table2(capsys, tmp_path, (0.5, 100.0), None), _table2(capsys, tmp_path, (0.5, 100.0), out))


@pytest.mark.slow
def test_table2_with_the_c_controller_equals_casadi(tmp_path, capsys):
    out = tmp_path / "ctrl"
    assert _cli(["export", "--out", str(out), "--vehicle", "prescribed"], capsys)[0] == 0
    _assert_same_table(_table2(capsys, tmp_path, None, None), _table2(capsys, tmp_path, None, out))


@pytest.mark.skipif(shutil.which("cmake") is None, reason="no cmake on this machine")
def test_the_readme_commands_build_and_run_the_example(tmp_path, capsys):
    out = tmp_path / "ctrl"
    assert _cli(["export", "--out", str(out)], capsys)[0] == 0
    for cmd in (["cmake", "-S", str(out), "-B", str(out / "build")], ["cmake", "--build", str(out / "build")],
                [str(out / "build" / "example")]):
        run = subprocess.run(cmd, capture_output=True, text=True)
        assert run.returncode == 0, run.stdout + run.stderr
    assert run.stdout.count("tau =") == 10
