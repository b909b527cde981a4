"""ddc tune: the specification file, a tune run meeting its spec (checked independently), exit 1
naming the binding constraint."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

import linmodel
from design.blocks.sensors import SENSOR_INPUTS
from design.loops import closed_loop, default_blocks
from design.loops.closed_loop import _torque_sum
from design.loops.disk_margins import joint_loops_broken, multiloop_disk_margin
from design.tuning import TuningSpec, load_tuning_spec, required_disk_margin, tuning_spec_from_dict
from linmodel.linearise import torque_names
from reports.cli import main


def _two_link() -> linmodel.Robot:
    """A light two-link arm with modest gains (fast to linearise and tune)."""
    return linmodel.robot_from_dict({
        "vehicle": {"mass": 12.0, "inertia": 1.3, "stiffness": [2e5, 2e5, 2e5], "damping": [1e3, 1e3, 1e3]},
        "links": [{"length": 0.5, "mass": 2.0, "inertia": 0.05}, {"length": 0.4, "mass": 1.5, "inertia": 0.03}],
        "payload": {"mass": 1.0}, "actuators": {"torque_limit": [80.0, 40.0]},
        "nominal": {"joints": [0.6, -0.6]},
        "controller": {"kp": [60.0, 30.0], "kd": [1.0, 0.5], "ki": [1.0, 1.0], "kfp": [1.0, 1.0], "kfi": [1.0, 1.0]}})


def _write_robot(tmp_path, robot) -> str:
    path = tmp_path / "robot.toml"
    path.write_text(linmodel.config.to_toml(robot))
    return str(path)


def test_required_disk_margin_is_the_stricter_of_gain_and_phase():
    g = 10 ** (6 / 20)
    assert required_disk_margin(6, 30) == pytest.approx(2 * (g - 1) / (g + 1))     # the gain binds
    assert required_disk_margin(1, 60) == pytest.approx(2 * math.tan(math.radians(30)))   # the phase binds
    assert TuningSpec().min_disk_margin == pytest.approx(0.66456, abs=1e-5)


@pytest.mark.parametrize("table, message", [
    ({"tune": {"band_hz": [1.0, 0.1]}}, "tune.band_hz must be [low, high] with low < high (got (1.0, 0.1))"),
    ({"tune": {"min_dampin": 0.3}}, "tune.min_dampin is not a known key; did you mean 'tune.min_damping'?"),
    ({"tune": {"min_damping": 1.5}}, "tune.min_damping must be in [0, 1] (got 1.5)"),
    ({"tune": {"gain_range": [2.0, 3.0]}}, "tune.gain_range must be [down, up] with 0 < down <= 1 <= up"),
    ({"tuning": {}}, "tuning is not a known section; did you mean 'tune'?"),
])
def test_spec_errors_name_key_value_and_rule(table, message):
    with pytest.raises(linmodel.RobotConfigError) as e:
        tuning_spec_from_dict(table, "s.toml")
    assert str(e.value).startswith("s.toml: ") and message in str(e.value)


def test_bad_spec_file_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys):
    spec = tmp_path / "spec.toml"
    spec.write_text("[tune]\nphase_margin_deg = 120.0\n")
    out = tmp_path / "tuned.toml"
    assert main(["tune", "--spec", str(spec), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "tune.phase_margin_deg must be in [0, 89] (got 120.0)" in err
    assert not out.exists()


def test_tune_never_replaces_a_file_it_did_not_write(tmp_path, capsys):
    out = tmp_path / "mine.toml"
    out.write_text("# my notes\n")
    assert main(["tune", "--out", str(out), "--quiet"]) == 2
    assert "exists and was not written by mobile-ddc" in capsys.readouterr().err
    assert out.read_text() == "# my notes\n"


def _noise_torque_rms(robot: linmodel.Robot) -> np.ndarray:
    """RMS joint torque from the sensors' white noise with DDC, by python-control's frequency
    response of an interconnection with the sensors' inputs apart (not the tuner's path)."""
    blocks = default_blocks(robot)
    sens = blocks.sensors.copy()
    sens.update_names(inputs=[f"n_{u}" for u in SENSOR_INPUTS])
    n = robot.n
    ins = ["n_xv_ddot", "n_yv_ddot", "n_thv_dot", "n_thv_ddot"]
    sys = ct.interconnect([blocks.plant, sens, blocks.controller, _torque_sum(n, True), blocks.ddc],
                          inplist=ins, outlist=torque_names(n), check_unused=False)
    f = np.logspace(-3, math.log10(robot.controller.sample_rate_hz / 2), 4000)
    G = np.asarray(sys.frequency_response(2 * np.pi * f).complex).reshape(n, 4, f.size)
    s = robot.sensors
    psd = (np.abs(G[:, 0]) ** 2 + np.abs(G[:, 1]) ** 2) * s.accel_noise_density ** 2 \
        + np.abs(G[:, 2] + 2j * np.pi * f * G[:, 3]) ** 2 * s.gyro_noise_density ** 2
    return np.sqrt(np.trapezoid(psd, f, axis=1))


@pytest.mark.slow
def test_tune_meets_its_spec_on_a_small_arm(tmp_path, capsys):
    spec = tmp_path / "spec.toml"
    spec.write_text("[tune]\ngain_margin_db = 4.0\nphase_margin_deg = 30.0\nmin_damping = 0.3\n"
                    "torque_noise_fraction = 0.2\nmax_evaluations = 400\ncertify = false\n")
    out = tmp_path / "tuned.toml"
    robot = _two_link()
    assert main(["tune", "--robot", _write_robot(tmp_path, robot), "--spec", str(spec), "--out", str(out),
                 "--quiet"]) == 0
    tuned = linmodel.load_robot(out)
    s = load_tuning_spec(spec)
    # independently of the tuner: the disk margin, the damping, the torque noise of the written file
    blocks = default_blocks(tuned)
    assert multiloop_disk_margin(joint_loops_broken(blocks)).alpha >= s.min_disk_margin
    before = multiloop_disk_margin(joint_loops_broken(default_blocks(robot))).alpha
    assert before < s.min_disk_margin           # the start does not meet the spec: the tuner did it
    ev = np.linalg.eigvals(closed_loop(blocks, True).motion.A)
    assert ev.real.max() < 0 and (-ev.real / np.abs(ev)).min() >= s.min_damping - 1e-9
    limit = np.asarray(tuned.actuators.torque_limit)
    assert np.all(3 * _noise_torque_rms(tuned) <= s.torque_noise_fraction * limit * (1 + 1e-3))
    assert tuned.controller.kfp == robot.controller.kfp and tuned.links == robot.links   # only the gains change
    assert "worst-case tip error" in capsys.readouterr().out


@pytest.mark.slow
def test_infeasible_spec_exits_1_naming_the_binding_constraint(tmp_path, capsys):
    spec = tmp_path / "spec.toml"
    spec.write_text("[tune]\ngain_margin_db = 30.0\nmax_evaluations = 60\ncertify = false\n")
    out = tmp_path / "tuned.toml"
    assert main(["tune", "--robot", _write_robot(tmp_path, _two_link()), "--spec", str(spec), "--out", str(out),
                 "--quiet"]) == 1
    text = capsys.readouterr().out
    assert "specification not met: disk_margin binds" in text
    assert out.exists()                          # the best gains found are still written


def test_shipped_tuned_robot_meets_the_default_spec_on_the_linear_model():
    from reports.sections import tuning as section

    tuned = section.tuned_paper_robot()
    paper = linmodel.paper_robot()
    assert tuned.links == paper.links and tuned.vehicle == paper.vehicle and tuned.payload == paper.payload
    assert tuned.controller.kp != paper.controller.kp
    spec = TuningSpec()
    blocks = default_blocks(tuned)
    assert multiloop_disk_margin(joint_loops_broken(blocks)).alpha >= spec.min_disk_margin
    ev = np.linalg.eigvals(closed_loop(blocks, True).motion.A)
    assert (-ev.real / np.abs(ev)).min() >= spec.min_damping
    # the report section: both gain sets, the tuned one better on the linear objective
    r = section.compute(paper, table2=False)
    assert [s.label for s in r.sets] == ["Table 1's gains", "tuned (ddc tune)"]
    assert r.sets[1].evaluation.objective < r.sets[0].evaluation.objective
    assert r.sets[1].disk_margin >= spec.min_disk_margin > r.sets[0].disk_margin
    html = section.render(r)
    assert "multi-loop disk margin alpha" in html and "Table 2 by nonlinear simulation" not in html


def _paper_design():
    from design.simulation.table2 import Table2Scenario, scenario_robot
    from design.tuning import linear_design
    sc = Table2Scenario()
    r = scenario_robot(linmodel.paper_robot(), sc)
    freqs = np.array([0.06, 0.1, 1.0])
    return sc, r, freqs, linear_design(r, freqs, np.array([sc.x_m, sc.y_m, math.radians(sc.pitch_deg)]))


def test_linear_model_reads_the_sampled_loops_feed_forward_residual():
    """With DDC at 0.06-1 Hz the feed-forward nearly cancels the base motion and what is left is
    the sampled hold's delay: the tuner's linear model with the half-period delay agrees with the
    nonlinear sampled simulation (noise and quantiser off) to 6 % (measured: 1.5-4.6 %); without the delay it reads
    x at 0.06 Hz hundreds of times too small (the continuous loop's near-perfect cancellation)."""
    import dataclasses

    from design.tuning import evaluate_gains, gains_of
    from design.tuning.verify import deterministic_forced
    sc, r, freqs, d = _paper_design()
    assert d.hold_s == pytest.approx(0.5 / r.controller.sample_rate_hz)
    simulated = deterministic_forced(r, sc, freqs)[:, 0, :]          # with DDC, x and y
    linear = evaluate_gains(d, gains_of(r)).forced_with
    np.testing.assert_allclose(linear, simulated, rtol=0.06)
    continuous = evaluate_gains(dataclasses.replace(d, hold_s=0.0, sensor_cache={}), gains_of(r)).forced_with
    assert continuous[0, 0] < 0.05 * simulated[0, 0]


def test_nonlinear_check_names_the_worst_entry():
    from design.tuning.verify import NonlinearCheck
    before = np.full((2, 2, 2), 1e-3)
    after = before.copy()
    after[1, 0, 1] = 1.2e-3                       # 0.1 Hz, with DDC, y: 20 % worse
    after[0, 1, 0] = 0.5e-3
    c = NonlinearCheck((0.06, 0.1), before, after)
    assert c.worst == (pytest.approx(1.2), 0.1, True, 1)
    assert c.violation == pytest.approx(0.2)
    assert NonlinearCheck((0.06, 0.1), before, before * 0.9).violation == pytest.approx(-0.1)
    after[0, 0, 0] = np.nan                       # a run that diverged: worse than anything, null in JSON
    c = NonlinearCheck((0.06, 0.1), before, after)
    assert c.violation == np.inf and c.worst[1:] == (0.06, True, 0)
    assert c.to_dict()["after_with_ddc_mm"][0][0] is None and c.to_dict()["worst_ratio"] is None


def test_shipped_tuned_robot_is_no_worse_on_the_nonlinear_sampled_loop():
    """The shipped tuned gains against Table 1's on the nonlinear sampled loop (noise and quantiser
    off, Table 2's motion): no forced-response entry at Table 2's frequencies from 0.06 to 1 Hz,
    with or without DDC, x or y, is worse; with DDC at 0.06 and 0.1 Hz both are at most 0.5 mm."""
    from design.simulation.table2 import Table2Scenario, scenario_robot
    from design.tuning.verify import nonlinear_check
    from reports.sections import tuning as section
    sc = Table2Scenario()
    check = nonlinear_check(scenario_robot(linmodel.paper_robot(), sc),
                            scenario_robot(section.tuned_paper_robot(), sc), sc, (0.06, 0.1, 0.5, 1.0))
    assert check.violation <= 0.0, check.worst
    assert check.after[:2, 0].max() <= 0.5e-3


def test_evaluation_is_the_same_with_the_sensor_block_kept_or_built_anew():
    """The sensor block kept per estimator bandwidth (a finite-difference step in another gain
    reuses it) gives the evaluation of a design that builds it afresh, bit for bit."""
    import dataclasses

    from design.tuning import evaluate_gains, gains_of
    _, r, _, d = _paper_design()
    g1 = gains_of(r)
    g2 = dataclasses.replace(g1, estimator_bandwidth_hz=35.0, kp=tuple(1.1 * k for k in g1.kp))
    first = [evaluate_gains(d, g) for g in (g1, g2, g1, g2)]
    for g, e in zip((g1, g2, g1, g2), first):
        fresh = evaluate_gains(dataclasses.replace(d, sensor_cache={}), g)
        np.testing.assert_array_equal(e.forced_with, fresh.forced_with)
        np.testing.assert_array_equal(e.noise_rms, fresh.noise_rms)
        assert e.damping == fresh.damping
    assert not np.array_equal(first[0].forced_with, first[1].forced_with)


def test_search_runs_on_one_blas_thread(monkeypatch):
    """The search's path follows the last bits of the linear model: ``tune`` runs BLAS on one
    thread whatever the caller's setting (the same gains on any machine), and restores it."""
    from threadpoolctl import threadpool_info

    from design.tuning import search

    def blas_threads():
        return [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]

    seen = []
    monkeypatch.setattr(search, "_tune", lambda *args: seen.extend(blas_threads()) or "result")
    before = blas_threads()
    assert search.tune(linmodel.paper_robot()) == "result"
    assert seen and set(seen) == {1}
    assert blas_threads() == before
