"""Values that would hang, exhaust memory or divide by zero are refused up front: one line, exit 2."""

from __future__ import annotations

import json

import numpy as np
import pytest

import linmodel
from design.stability.grid import DEFAULT_MAX_POINTS, MAX_GRID_POINTS, default_points_per_axis, grid_points
from reports.cli import main
from strategies import example_arm

EXAMPLE = linmodel.example_toml()


def _file(tmp_path, text, name="f.toml"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize("argv, message", [
    (["table2", "--scenario", "{s}"], "table2.substeps must be in [1, 64]"),
    (["insert", "--scenario", "{s}"], "run.substeps must be in [1, 64]"),
])
def test_substeps_are_bounded(argv, message, tmp_path, capsys):
    section = "table2" if argv[0] == "table2" else "run"
    s = _file(tmp_path, f"[{section}]\nsubsteps = 100000\n")
    assert main([a.replace("{s}", s) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err


@pytest.mark.parametrize("old, new, message", [
    ("delay_s = 1.0e-3", "delay_s = 1.0e3", "sensors.delay_s must be at most 1000 control periods"),
    ("gravity = 9.81", "gravity = 0.0", "world.gravity must be > 0 (got 0.0)"),
])
def test_robot_values_that_would_hang_or_divide_by_zero(old, new, message, tmp_path, capsys):
    assert old in EXAMPLE
    r = _file(tmp_path, EXAMPLE.replace(old, new))
    assert main(["zmp", "--robot", r]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and "Traceback" not in err


@pytest.mark.parametrize("argv", [["certify", "--seed", "-1"], ["contact", "--seed", "-1"], ["contact", "--seed", "x"]])
def test_seed_must_be_a_nonnegative_whole_number(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--seed" in err


def _largest_named(err: str) -> int:
    import re
    return int(re.search(r"use --grid (\d+) or less", err).group(1))


def _fits(robot, g: int, max_s: float, max_b: float) -> bool:
    from design.stability.cost import certify_cost
    c = certify_cost(robot, g)
    return grid_points(robot.n, g) <= MAX_GRID_POINTS and c.seconds <= max_s and c.bytes <= max_b


def test_certify_grid_is_bounded_and_coarser_for_many_links(capsys):
    from design.stability.cost import DEFAULT_GRID_SECONDS, DEFAULT_MAX_SECONDS, default_grid, memory_limit_bytes
    assert main(["certify", "--grid", "100", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "100,000,000 grid points" in err and err.count("\n") == 1
    g = _largest_named(err)                 # the grid named fits, the next one does not
    robot = linmodel.paper_robot()
    assert _fits(robot, g, DEFAULT_MAX_SECONDS, memory_limit_bytes())
    assert not _fits(robot, g + 1, DEFAULT_MAX_SECONDS, memory_limit_bytes())
    assert default_points_per_axis(3) == 6 and default_grid(robot) == 6
    for n in (1, 5, 8):
        g = default_points_per_axis(n)
        assert grid_points(n, g) <= max(DEFAULT_MAX_POINTS, grid_points(n, 2)) and g >= 2
    from design.stability.cost import certify_cost
    arm = linmodel.robot_from_dict(example_arm(5))
    g = default_grid(arm)                   # the finest within the default grid's time estimate
    assert 2 <= g < default_points_per_axis(5) and certify_cost(arm, g).seconds <= DEFAULT_GRID_SECONDS
    assert certify_cost(arm, g + 1).seconds > DEFAULT_GRID_SECONDS


def test_certify_refuses_a_grid_estimated_over_the_memory_or_the_time_limit(tmp_path, capsys):
    from design.stability.cost import certify_cost
    arm = linmodel.robot_from_dict(example_arm(5))
    r = _file(tmp_path, linmodel.robot_to_toml(arm))
    assert main(["certify", "--robot", r, "--grid", "4", "--max-memory-gb", "1", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "GB" in err and "--max-memory-gb" in err and "4,096 grid points" in err
    g = _largest_named(err)
    assert certify_cost(arm, g).bytes <= 2 ** 30 < certify_cost(arm, g + 1).bytes
    assert main(["certify", "--max-seconds", "5", "--quiet"]) == 2       # the paper's robot: about 10 s
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--max-seconds" in err and "estimated" in err
    assert main(["certify", "--max-seconds", "-1", "--quiet"]) == 2
    assert "--max-seconds must be a positive number" in capsys.readouterr().err


@pytest.mark.parametrize("stage", ["target_height = 5.0", "mouth_x = 8.0"])
def test_a_scenario_stage_out_of_reach_is_the_analysis_answer(stage, tmp_path, capsys):
    s = _file(tmp_path, f"[stage]\n{stage}\n")
    assert main(["insert", "--scenario", s, "--json", "--quiet"]) == 1
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert out["applicable"] is False and "out of this arm's reach" in out["reason"]
    assert "Traceback" not in captured.err and "internal error" not in captured.err


def test_certify_grid_far_beyond_the_bound_is_refused_at_once(capsys):
    import time
    t0 = time.perf_counter()
    assert main(["certify", "--grid", "99999999999999999999", "--quiet"]) == 2
    assert time.perf_counter() - t0 < 5.0
    robot = linmodel.paper_robot()
    from design.stability.cost import DEFAULT_MAX_SECONDS, memory_limit_bytes
    g = _largest_named(capsys.readouterr().err)
    assert _fits(robot, g, DEFAULT_MAX_SECONDS, memory_limit_bytes())


@pytest.mark.parametrize("xs", [(0.0,), (0.3,), (0.0, 0.0)])
def test_wheels_without_rotational_stiffness_are_refused(xs, tmp_path, capsys):
    """One wheel (or wheels on one vertical line through the CG) leaves theta without stiffness:
    no static equilibrium (np.linalg.solve of a singular K in ddc zmp before the rule)."""
    wheels = "".join(f"[[vehicle.wheels]]\nposition = [{x}, {-0.2 if x else 0.0}, 0.0]\n"
                     "tyre_stiffness = [2e5, 2e5, 2e5]\nsuspension_stiffness = [2e5, 2e5, 2e5]\n\n" for x in xs)
    text = EXAMPLE.replace("stiffness = [2.0e5, 2.0e5, 2.0e5]", "").replace("damping = [1.0e3, 1.0e3, 1.0e3]", "")
    text = text.replace("[[links]]", wheels + "[[links]]", 1)
    r = _file(tmp_path, text)
    assert main(["zmp", "--robot", r]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "vehicle.wheels must give a positive definite planar stiffness" in err


def test_wheels_apart_along_x_are_accepted(tmp_path):
    wheels = "".join(f"[[vehicle.wheels]]\nposition = [{x}, -0.2, 0.0]\n"
                     "tyre_stiffness = [2e5, 2e5, 2e5]\nsuspension_stiffness = [2e5, 2e5, 2e5]\n\n" for x in (-0.4, 0.4))
    text = EXAMPLE.replace("stiffness = [2.0e5, 2.0e5, 2.0e5]", "").replace("damping = [1.0e3, 1.0e3, 1.0e3]", "")
    robot = linmodel.load_robot(_file(tmp_path, text.replace("[[links]]", wheels + "[[links]]", 1)))
    assert np.linalg.eigvalsh(robot.vehicle.planar_matrices()[0])[0] > 0


@pytest.mark.parametrize("old, new, message", [
    ("sample_rate_hz = 1000.0", "sample_rate_hz = 1.0e5", "at most 16,667 Hz"),
    ("footprint = [-0.85, 0.85]", "footprint = [-1.0e-3, 1.0e-3]", "longer than twice the ZMP filter's margin"),
])
def test_zmp_refuses_robots_it_cannot_run_in_bounded_time(old, new, message, tmp_path, capsys):
    assert old in EXAMPLE
    r = _file(tmp_path, EXAMPLE.replace(old, new))
    assert main(["zmp", "--robot", r, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err
