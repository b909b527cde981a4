"""ddc export --zmp-filter (design.export.zmp_export): the tip-over QP filter as embedded C (CasADi's
QP data, OSQP's generated solvers) compiles, keeps the swing's ZMP inside the footprint and returns
the Python filter's torques; bad steps return a status and the fallback, never NaN commands."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

import linmodel
from design.export import (OSQP_FLAGS, STRICT_FLAGS, CompiledZmpFilter, ExportError, controller_export,
                           export_filter, export_sources)
from design.zmp import ZmpFilter, ZmpFilterSettings, ZmpScenario, footprint_world, simulate_zmp
from design.zmp.scenario import static_equilibrium
from reports.cli import main
from test_export import _robot

CC = linmodel.compile.find_compiler(None)
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler on this machine (gcc, cc or $CC)")

#: C against the Python filter (both polished: OSQP's own polish in Python, ddc_zmp.c's dense one in
#: C, the same active set): relative to max(1, |tau|). Measured on the swing: 6e-12.
TAU_RTOL = 1e-9


@pytest.fixture(scope="module")
def paper():
    return linmodel.derive(linmodel.paper_robot())


@pytest.fixture(scope="module")
def folder(tmp_path_factory, paper):
    out = tmp_path_factory.mktemp("zmpc") / "ctrl"
    files = export_sources(controller_export(paper.robot, "free"), export_filter(paper))
    for name, text in files.items():
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        (out / name).write_text(text)
    return out


@pytest.fixture()
def compiled(folder, paper):
    filt = CompiledZmpFilter(folder, paper)       # shared OSQP workspaces: set back to the rest state
    filt.reset()
    return filt


def _same_answer(c, p) -> None:
    """The C filter's step answers as the Python filter's: same status, torques to TAU_RTOL."""
    assert c.status == p.status
    assert np.max(np.abs(c.tau - p.tau) / np.maximum(1.0, np.abs(p.tau))) <= TAU_RTOL


def _python(dyn) -> ZmpFilter:
    """A new Python filter (its OSQP problems as set up, like the C's after reset)."""
    return ZmpFilter(dyn, ZmpFilterSettings())


def test_export_compiles_our_files_strictly_and_the_example_filters(folder, tmp_path):
    inc = [f"-I{folder}", f"-I{folder / 'osqp'}", f"-I{folder / 'osqp/inc/public'}", f"-I{folder / 'osqp/inc/private'}"]
    objs = []
    own = ["ddc.c", "ddc_casadi.c", "main.c", "ddc_zmp.c", "ddc_zmp_casadi.c"]
    osqp = sorted((folder / "osqp/src").glob("*.c")) + sorted((folder / "osqp").glob("*workspace.c"))
    assert len(osqp) > 10 and len(list((folder / "osqp").glob("*workspace.c"))) == 3
    for k, src in enumerate([folder / s for s in own] + osqp):
        obj = tmp_path / f"{k}.o"
        flags = STRICT_FLAGS if k < len(own) else OSQP_FLAGS
        run = subprocess.run([CC, *flags, *inc, "-c", str(src), "-o", str(obj)], capture_output=True, text=True)
        assert run.returncode == 0, (src, run.stderr)
        objs.append(str(obj))
    exe = tmp_path / "example"
    run = subprocess.run([CC, "-o", str(exe), *objs, "-lm"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    ex = subprocess.run([str(exe)], capture_output=True, text=True)
    assert ex.returncode == 0, ex.stdout + ex.stderr
    line = ex.stdout.strip().splitlines()[-1]
    assert line.startswith("zmp filter: status 0"), ex.stdout
    meta = json.loads((folder / "export.json").read_text())
    assert meta["zmp_filter"] is True and meta["zmp"]["settings"]["margin"] == ZmpFilterSettings().margin


def test_the_swing_with_the_c_filter_stays_inside_and_matches_the_python_filter(paper, compiled):
    scenario = ZmpScenario()
    c_run = simulate_zmp(paper, scenario, compiled)
    py_run = simulate_zmp(paper, scenario, _python(paper))
    rear, front = footprint_world(paper.robot)
    assert np.all(np.isfinite(c_run.zmp)) and rear <= c_run.zmp.min() and c_run.zmp.max() <= front
    unfiltered = simulate_zmp(paper, scenario, None)
    assert unfiltered.zmp.max() > front              # the swing needs the filter
    assert c_run.active.sum() > 100 and np.array_equal(c_run.active, py_run.active)
    assert np.array_equal(c_run.infeasible, py_run.infeasible)
    scale = np.maximum(1.0, np.abs(py_run.tau))
    assert np.max(np.abs(c_run.tau - py_run.tau) / scale) <= TAU_RTOL
    assert np.max(np.abs(c_run.zmp - py_run.zmp)) <= 1e-9


def test_torque_commands_match_the_python_filter(paper, compiled):
    rng = np.random.default_rng(3)
    py = _python(paper)
    statuses = set()
    for _ in range(40):
        q = static_equilibrium(paper, rng.uniform(0.5, 2.5, 3))
        qd = np.concatenate([rng.uniform(-1, 1, 3) * 2e-2, rng.uniform(-2, 2, 3)])
        tau_cmd = rng.uniform(-150, 150, 3)
        c, p = compiled.step_torque(q, qd, tau_cmd), py.step_torque(q, qd, tau_cmd)
        _same_answer(c, p)
        statuses.add(c.status)
        assert np.max(np.abs(c.a - p.a)) <= TAU_RTOL * max(1.0, np.abs(p.a).max())
    assert {"pass", "solved"} <= statuses


def _honest(res) -> None:
    """Never a NaN command; a feasible answer only with finite numbers."""
    assert np.all(np.isfinite(res.a))
    assert not res.feasible or (np.all(np.isfinite(res.tau)) and np.isfinite(res.zmp))


def test_bad_and_infeasible_steps_return_a_status_and_the_fallback(paper, compiled):
    py = _python(paper)
    q, z = paper.rest_state(), np.zeros(paper.nq)
    tilted = q.copy()
    tilted[2] = 0.01        # the vehicle pitched: the suspension's moment puts the ZMP far outside
    res, ref = compiled.step(tilted, z, np.zeros(paper.n)), py.step(tilted, z, np.zeros(3))
    _honest(res)
    assert res.status == ref.status == "infeasible" and not res.feasible
    assert np.all(np.abs(res.tau) <= py.torque_limit * (1 + 1e-6))
    assert np.max(np.abs(res.a - ref.a)) <= TAU_RTOL * np.abs(ref.a).max()     # the same least-violating command
    nan_q = np.full(paper.nq, np.nan)
    res = compiled.step(nan_q, z, [1.0, 500.0, -2.0])
    _honest(res)
    assert res.status == "error: input" and np.array_equal(res.a, [1.0, 200.0, -2.0])   # clipped to 200 rad/s^2
    assert np.all(np.isnan(res.tau)) and np.isnan(res.zmp) and res.violation == np.inf
    res = compiled.step(q, z, [np.inf, 0.0, 0.0])
    _honest(res)
    assert res.status == "error: input" and np.array_equal(res.a, np.zeros(3))
    huge = static_equilibrium(paper, [1.2, -0.4, -0.4])
    qd = np.zeros(paper.nq)
    qd[3] = 1e300           # finite input, QP data not finite
    res = compiled.step(huge, qd, [1.0, 2.0, 3.0])
    _honest(res)
    assert res.status == "error: data" and py.step(huge, qd, [1.0, 2.0, 3.0]).status.startswith("error: QP data")
    assert compiled.step_torque(huge, z, [np.nan, 0, 0]).status == "error: input"
    # after the errors the next steps are answered as by a new filter (the solvers set back)
    fresh = _python(paper)
    for k in range(5):
        qj = static_equilibrium(paper, [1.2, -0.4 + 0.1 * k, -0.4])
        vel = np.array([0.0, 0.0, 0.0, 2.0, -2.0, 1.0])
        a = np.array([150.0, -150.0, 80.0])
        _same_answer(compiled.step(qj, vel, a), fresh.step(qj, vel, a))


def _cli(argv, capsys):
    code = main(argv)
    return code, capsys.readouterr()


def test_ddc_zmp_with_the_compiled_filter(folder, tmp_path, capsys):
    code_c, c = _cli(["zmp", "--controller", "c", str(folder), "--json", "--quiet"], capsys)
    code_py, p = _cli(["zmp", "--json", "--quiet"], capsys)
    assert code_c == code_py == 0
    jc, jp = json.loads(c.out), json.loads(p.out)
    assert jc["without_filter"] == jp["without_filter"]
    for key in ("active_steps", "infeasible_steps"):
        assert jc["with_filter"][key] == jp["with_filter"][key]
    for key in ("zmp_min", "zmp_max"):
        assert abs(jc["with_filter"][key] - jp["with_filter"][key]) <= 1e-9
    plain = tmp_path / "plain"
    assert main(["export", "--out", str(plain)]) == 0
    capsys.readouterr()
    code, err = _cli(["zmp", "--controller", "c", str(plain), "--quiet"], capsys)
    assert code == 2 and "no ZMP filter" in err.err and len(err.err.strip().splitlines()) == 1
    with pytest.raises(ExportError):
        CompiledZmpFilter(plain)


def test_a_five_link_robot_exports_its_filter_and_matches(tmp_path):
    dyn = linmodel.derive(_robot(5))
    out = tmp_path / "ctrl5"
    for name, text in export_sources(controller_export(dyn.robot, "free"), export_filter(dyn)).items():
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        (out / name).write_text(text)
    compiled, py = CompiledZmpFilter(out, dyn), _python(dyn)
    compiled.reset()
    rng = np.random.default_rng(0)
    statuses = []
    for _ in range(60):
        q = static_equilibrium(dyn, rng.uniform(-1, 1, 5))
        qd = np.concatenate([rng.uniform(-1, 1, 3) * 2e-2, rng.uniform(-2, 2, 5)])
        a = rng.uniform(-200, 200, 5)
        c, p = compiled.step(q, qd, a), py.step(q, qd, a)
        _same_answer(c, p)
        statuses.append(c.status)
    assert statuses.count("solved") >= 20
