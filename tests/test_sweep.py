"""Design sweeps: the parametric derivation against the per-robot one, the batched loops against
python-control, identical tables whatever runs them, resume, error rows, bad sweep files."""

from __future__ import annotations

import dataclasses
import textwrap

import numpy as np
import pytest

import linmodel
from design.loops.closed_loop import closed_loop, default_blocks, joint_loop
from design.loops.frequency import continuous_joint_margins
from design.sweep import (batch_loops, batch_margins, load_sweep, motion_response, result_table, run_sweep,
                          SweepStore, sweep_from_dict)
from design.sweep import run as sweep_run
from linmodel.parametric import ARM_TERMS, parametric_model
from reports.cli import main


def _random_robot(rng: np.random.Generator, n: int) -> linmodel.Robot:
    base = linmodel.paper_robot()
    links = tuple(linmodel.Link(length=rng.uniform(0.3, 1.0), mass=rng.uniform(1, 6), inertia=rng.uniform(0.05, 0.6),
                                com=rng.uniform(0.1, 0.9)) for _ in range(n))
    c = base.controller
    controller = dataclasses.replace(c, kp=tuple(rng.uniform(40, 200, n)), kd=tuple(rng.uniform(3, 15, n)),
                                     ki=tuple(rng.uniform(0, 20, n)), kfp=(0.0,) * n, kfi=(0.0,) * n)
    vehicle = dataclasses.replace(base.vehicle, mass=rng.uniform(5, 30), inertia=rng.uniform(0.5, 3),
                                  mount=(rng.uniform(-0.2, 0.2), rng.uniform(0, 0.3)))
    return dataclasses.replace(base, links=links, controller=controller, vehicle=vehicle,
                               payload=linmodel.Payload(rng.uniform(0, 12)),
                               world=linmodel.World(rng.uniform(9.0, 10.0)),
                               nominal=linmodel.Nominal(tuple(rng.uniform(-1.2, 1.2, n))),
                               actuators=linmodel.Actuators())


@pytest.mark.parametrize("n", [2, 3])
def test_parametric_arm_linearisation_equals_the_per_robot_one(n):
    rng = np.random.default_rng(10 + n)
    robots = [_random_robot(rng, n) for _ in range(6)]
    model = parametric_model(n)
    out = model.arm_batch(np.stack([model.parameters(r) for r in robots]))
    for k, robot in enumerate(robots):
        dyn = linmodel.derive(robot)
        lin = linmodel.linearise(dyn, dyn.rest_state())
        ref = dict(zip(ARM_TERMS, (lin.arm.A, lin.arm.B, lin.arm.C, lin.arm.D, lin.gravity_joints,
                                   lin.gravity_vehicle, lin.velocity_coupling, lin.F_v, lin.tau_e[:, None])))
        for name, value in ref.items():
            np.testing.assert_allclose(out[name][k], value, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(value).max()),
                                       err_msg=name)


def test_batched_loops_and_margins_equal_python_control():
    rng = np.random.default_rng(3)
    robots = [linmodel.paper_robot()] + [_random_robot(rng, 3) for _ in range(5)]
    model = parametric_model(3)
    loops = batch_loops(robots, model.arm_batch(np.stack([model.parameters(r) for r in robots])))
    freqs = [0.1, 0.5, 1.0, 5.0]
    resp = {key: motion_response(m, freqs) for key, m in loops.motion.items()}
    margins = batch_margins(loops.joint, ["theta1", "theta2", "theta3"])
    for k, robot in enumerate(robots):
        blocks = default_blocks(robot)
        for key, with_ddc in (("without_ddc", False), ("with_ddc", True)):
            ref = closed_loop(blocks, with_ddc).response(freqs)[:4]
            np.testing.assert_allclose(resp[key][k], ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())
        for j in range(3):
            L = joint_loop(blocks, j)
            np.testing.assert_allclose(loops.joint[j][0][k], L.A, atol=1e-9 * np.abs(L.A).max())
        for got, want in zip(margins[k], continuous_joint_margins(blocks)):
            assert got.keys() == want.keys()
            for name in want:
                if isinstance(want[name], float):
                    assert got[name] == pytest.approx(want[name], rel=1e-6), (k, want["joint"], name)
                else:
                    assert got[name] == want[name], (k, want["joint"], name)


SMALL = """
name = "small"
batch = 4
[[parameters]]
key = "payload.mass"
min = 0.0
max = 12.0
count = 3
[[parameters]]
key = "vehicle.mount[1]"
values = [0.0, 0.15, 0.3]
[[parameters]]
key = "links[0].length"
values = [0.7, 0.9]
[analyses.linear]
frequencies_hz = [0.1, 0.5, 1.0, 2.0, 5.0]
"""


def _spec(tmp_path, text=SMALL, name="s.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return load_sweep(path)


def _table(spec, out, **kw):
    store = SweepStore(out)
    run = run_sweep(spec, store, progress=False, **kw)
    table = result_table(spec, store.records(spec, run.records))
    assert table.equals(result_table(spec, store.records(spec)))       # as computed = as stored
    return table, run


def test_jobs_and_dask_give_identical_tables(tmp_path):
    from dask.distributed import Client, LocalCluster
    spec = _spec(tmp_path)
    one, _ = _table(spec, tmp_path / "j1", jobs=1)
    two, _ = _table(spec, tmp_path / "j2", jobs=2)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, protocol="tcp", host="127.0.0.1",
                      dashboard_address=None) as cluster, Client(cluster) as client:
        dask, _ = _table(spec, tmp_path / "dask", scheduler=client)
    assert one.num_rows == 18 and one.column("error").null_count == 18
    assert one.equals(two) and one.equals(dask)


def test_killed_and_resumed_equals_uninterrupted(tmp_path, monkeypatch):
    spec = _spec(tmp_path)
    whole, _ = _table(spec, tmp_path / "whole")
    real, calls = sweep_run.run_batch, []

    def dies_on_the_third(*args):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt("killed")
        return real(*args)

    monkeypatch.setattr(sweep_run, "run_batch", dies_on_the_third)
    with pytest.raises(KeyboardInterrupt):
        _table(spec, tmp_path / "resumed")
    monkeypatch.setattr(sweep_run, "run_batch", real)
    resumed, run = _table(spec, tmp_path / "resumed")
    assert run.stored_before == 8 and run.computed == 10       # two batches of 4 survived the kill
    assert resumed.equals(whole)


def test_a_diverging_variant_is_an_error_row(tmp_path):
    # 10 Hz control with a 2e7 N/m suspension: RK4 at 25 ms steps on a 1,400 rad/s mode diverges.
    spec = _spec(tmp_path, """
        batch = 2
        [[parameters]]
        key = "controller.sample_rate_hz"
        values = [10.0]
        [[parameters]]
        key = "vehicle.stiffness[1]"
        values = [2.0e7]
        [analyses.zmp]
        move_s = 0.5
        hold_s = 0.0
        [analyses.linear]
        """)
    table, _ = _table(spec, tmp_path / "o")
    row = table.to_pylist()[0]
    assert row["error"] is not None and row["error"].startswith("zmp: ")
    assert row["passed"] is None
    assert row["closed_loop_stable"] is not None          # the other analysis still reported


def test_sampling_is_seeded_and_latin(tmp_path):
    text = """
        [sampling]
        method = "latin_hypercube"
        count = 20
        seed = 7
        [[parameters]]
        key = "payload.mass"
        min = 0.0
        max = 12.0
        [[parameters]]
        key = "vehicle.stiffness[1]"
        scale = "log"
        min = 2e4
        max = 2e6
        [analyses.linear]
        """
    a, b = _spec(tmp_path, text, "a.toml"), _spec(tmp_path, text, "b.toml")
    assert np.array_equal(a.points, b.points) and [v.hash for v in a.variants] == [v.hash for v in b.variants]
    # one point in each of the 20 strata of every axis
    assert sorted(np.floor(a.points[:, 0] / 12.0 * 20).astype(int)) == list(range(20))
    u = np.log(a.points[:, 1] / 2e4) / np.log(100.0)
    assert sorted(np.floor(u * 20).astype(int)) == list(range(20))
    c = _spec(tmp_path, text.replace("seed = 7", "seed = 8"), "c.toml")
    assert not np.array_equal(a.points, c.points)


BAD = {
    "unknown key": ("name = 'x'\nbatchs = 3\n" + SMALL.split("\n", 2)[2], "batchs is not a known key"),
    "bad index": (SMALL.replace('"links[0].length"', '"links[5].length"'), "links has 3 entries"),
    "invalid variant": (SMALL.replace("min = 0.0\nmax = 12.0", "min = -4.0\nmax = 12.0"),
                        "payload.mass must be >= 0 (got -4.0)"),
    "min above max": (SMALL.replace("min = 0.0\nmax = 12.0", "min = 5.0\nmax = 1.0"), "max must be >= min"),
    "no analyses": (SMALL.split("[analyses.linear]")[0] + "[analyses]\n", "analyses must name at least one"),
    "toml": ("[[parameters]\n", "TOML syntax error"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_sweep_files_are_one_line_exit_2(tmp_path, capsys, case):
    text, message = BAD[case]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main(["sweep", str(path), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ddc: error: ") and message in err[0], err
    assert "Traceback" not in err[0] and not (tmp_path / "o").exists()


def test_command_writes_table_report_and_extracts_a_robot(tmp_path, capsys):
    spec_path = tmp_path / "s.toml"
    spec_path.write_text(SMALL)
    out = tmp_path / "o"
    assert main(["sweep", str(spec_path), "--out", str(out), "--csv", "--quiet"]) == 0
    import pyarrow.parquet as pq
    table = pq.read_table(out / "table.parquet")
    assert table.num_rows == 18 and (out / "table.csv").read_text().count("\n") == 19
    html = (out / "report.html").read_text()
    assert "Pass/fail map" in html and "--extract" in html
    assert (out / "sweep.toml").read_text() == SMALL
    capsys.readouterr()
    assert main(["sweep", str(spec_path), "--out", str(out), "--quiet"]) == 0
    assert "(0 computed, 18 found stored" in capsys.readouterr().out
    assert main(["sweep", str(spec_path), "--out", str(out), "--force", "--quiet"]) == 0
    assert "(18 computed, 0 found stored" in capsys.readouterr().out
    assert pq.read_table(out / "table.parquet").equals(table)
    row = table.to_pylist()[7]
    assert main(["sweep", str(spec_path), "--extract", row["hash"][:10]]) == 0
    (tmp_path / "r.toml").write_text(capsys.readouterr().out)
    robot = linmodel.load_robot(tmp_path / "r.toml")
    assert robot.payload.mass == row["payload.mass"] and robot.vehicle.mount[1] == row["vehicle.mount[1]"]
    assert robot.links[0].length == row["links[0].length"]
    # a folder that ddc sweep did not make is refused
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep")
    assert main(["sweep", str(spec_path), "--out", str(tmp_path / "mine"), "--quiet"]) == 2


def test_example_sweep_file_is_valid():
    import tomllib
    from design.sweep import example_sweep_toml
    spec = sweep_from_dict(tomllib.loads(example_sweep_toml()))
    assert len(spec.variants) == 1000
    assert spec.keys == ("payload.mass", "vehicle.stiffness[1]", "vehicle.mount[1]")


def test_a_certify_analysis_over_the_limits_is_refused_before_any_work(tmp_path, capsys):
    """A 5-link base robot's certificate on 5 points per axis (15,625 grid points a variant) is
    estimated beyond one process's time limit: one line naming the key, the estimate and the
    largest grid that fits, exit 2, nothing written; that grid is accepted."""
    from strategies import example_arm

    from design.stability.cost import DEFAULT_MAX_SECONDS, certify_cost
    robot = linmodel.robot_from_dict(example_arm(5))
    (tmp_path / "arm5.toml").write_text(linmodel.robot_to_toml(robot))
    text = textwrap.dedent("""
        name = "certify5"
        robot = "arm5.toml"
        [[parameters]]
        key = "payload.mass"
        values = [1.0, 2.0]
        [analyses.certify]
        n_per_axis = {n}
        """)
    path = tmp_path / "c.toml"
    path.write_text(text.format(n=5))
    assert main(["sweep", str(path), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "analyses.certify.n_per_axis = 5" in err[0] and "15,625 grid points" in err[0]
    assert "use n_per_axis = 4 or less" in err[0] and not (tmp_path / "o").exists()
    assert certify_cost(robot, 4, information=False).seconds <= DEFAULT_MAX_SECONDS
    path.write_text(text.format(n=4))
    assert len(load_sweep(path).variants) == 2


CERTIFY = """
name = "certify-geometry"
batch = 2
[[parameters]]
key = "vehicle.mount[1]"
values = [0.05, 0.25]
[[parameters]]
key = "links[0].length"
values = [0.7, 0.9]
[[parameters]]
key = "vehicle.stiffness[1]"
values = [{k}]
[analyses.certify]
n_per_axis = 2
"""


def _certify_spec(tmp_path, k="2e5", extra=""):
    base = linmodel.paper_robot()
    v = base.vehicle
    vehicle = dataclasses.replace(v, wheels=(), stiffness=(3e5, 2e5, 4e4), damping=(3e3, 2.5e3, 400.0))
    (tmp_path / "base.toml").write_text(linmodel.robot_to_toml(dataclasses.replace(base, vehicle=vehicle)))
    return _spec(tmp_path, 'robot = "base.toml"\n' + CERTIFY.format(k=k) + extra, "c.toml")


def test_certify_variants_of_other_geometry_share_one_build_of_the_loops(tmp_path):
    """Mount, link length and suspension stiffness differ between the four variants: the
    certified loops are built once (one prescribed and one free simulator), and each variant's
    row is the certificate of its own robot file."""
    from design.stability import certify
    from design.stability.period_loop import _loop_simulator
    spec = _certify_spec(tmp_path)
    assert spec.analyses.certify.compiled is False          # 4 x 16 points: the virtual machine
    before = _loop_simulator.cache_info()
    table, _ = _table(spec, tmp_path / "out", jobs=1)
    after = _loop_simulator.cache_info()
    assert table.num_rows == 4 and table.column("error").null_count == 4
    assert after.currsize - before.currsize <= 2 and after.hits - before.hits >= 6
    rows = table.to_pylist()
    for v, row in zip(spec.variants, rows):
        cert = certify(spec.robot(v), 2, simulations=1, ddc_torque=False, robust=False, information=False,
                       shared=True)
        assert row["certified"] == cert.passed
        for c in cert.checks:
            if c.required and np.isfinite(c.margin):
                assert row[f"margin_{c.name}"] == pytest.approx(c.margin, rel=1e-9, abs=1e-12), c.name


#: The checks whose margin is the Lyapunov simulation's own integration error (CVODES at reltol
#: 1e-10), and the tolerance each is held to: any rounding of the right-hand side moves them.
_INTEGRATION_ERRORS = {"energy_balance": "BALANCE_TOL", "lyapunov_nonincreasing": "INCREASE_TOL",
                       "lasalle_convergence": "CONVERGENCE_RATIO"}


def test_a_certificate_through_the_shared_model_is_the_robots_own(tmp_path, monkeypatch):
    """``certify(shared=True)``, the sweep's path, derives nothing of its own and gives the robot's
    own certificate: the same verdict and checks, margins to 1e-9 (those that measure the
    Lyapunov simulation's integration error to 1 % of the tolerance they are held to)."""
    from design.stability import certificate, certify
    spec = _certify_spec(tmp_path)
    robot = spec.robot(spec.variants[1])
    kw = dict(simulations=2, ddc_torque=False, robust=False, information=False)
    own = certify(robot, 2, **kw)
    certify(spec.robot(spec.variants[0]), 2, shared=True, **kw)       # the structure built
    built, real_init = [], linmodel.Dynamics.__init__
    monkeypatch.setattr(linmodel.Dynamics, "__init__", lambda self, r: (built.append(r), real_init(self, r))[1])
    shared = certify(robot, 2, shared=True, **kw)
    assert built == []
    monkeypatch.setattr(linmodel.Dynamics, "__init__", real_init)
    assert shared.verdict == own.verdict and [c.name for c in shared.checks] == [c.name for c in own.checks]
    for a, b in zip(own.checks, shared.checks):
        assert a.verdict == b.verdict, a.name
        if not np.isfinite(a.margin):
            assert not np.isfinite(b.margin), a.name
        elif a.name in _INTEGRATION_ERRORS:
            tol = getattr(certificate, _INTEGRATION_ERRORS[a.name])
            assert abs(b.margin - a.margin) <= 0.01 * tol, a.name
        else:
            assert b.margin == pytest.approx(a.margin, rel=1e-9, abs=1e-12), a.name


def test_certify_sweep_goes_through_c_when_its_points_together_are_many(tmp_path):
    """``compiled`` is decided from the sweep file alone (so a resumed or a Dask run computes the
    same way): 4 x 16 points stay in the virtual machine, 64 variants x 16 points reach 1,000;
    a value in the file is kept."""
    many = ", ".join(f"{2e5 + 1e3 * i:g}" for i in range(16))
    for name in ("many", "kept"):
        (tmp_path / name).mkdir()
    assert _certify_spec(tmp_path / "many", many).analyses.certify.compiled is True
    assert _certify_spec(tmp_path / "kept", extra="compiled = true\n").analyses.certify.compiled is True
