"""``ddc report`` on the user's robot: arms of 1, 2, 5 and 8 links made from ``ddc robot --example``,
a payload that tips the vehicle over at rest, a 3-link arm that cannot reach the insertion stage.

The page of a robot that is not the paper's must hold that robot's numbers and none of the paper's
(no Table 1 or Table 2 values, no claim that only holds for the paper's robot), be complete (every
section computed), and exit 0 or 1 by its required checks.
"""

from __future__ import annotations

import html
import re

import numpy as np
import pytest

import linmodel
from reports import report
from reports.cli import main
from reports.sections import cooperative as cooperative_section
from reports.sections import table2 as table2_section
from reports.sections import zmp as zmp_section
from strategies import example_arm, random_robot

#: Phrases that belong to the paper's robot or the paper's tables only.
PAPER_ONLY = ("paper w/o", "paper DDC", "robots of Table 1", "robot of Table 1", "Table 1's", "the Table 1 gains",
              "0.25 Hz", "anti-resonance", "45, -45, -45", "the paper reports", "the paper's Table 2 amplitude",
              "this package's defaults", "7-8 kg", "13-25 Hz", "Where we differ from the paper",
              "ours beside the paper's", "choices the paper leaves open")


def _write(tmp_path, data: dict, name: str = "robot.toml"):
    path = tmp_path / name
    path.write_text(linmodel.robot_to_toml(linmodel.robot_from_dict(data)), encoding="utf-8")
    return path


def _text(page_html: str) -> str:
    """The page as a reader sees it: tags and embedded images removed, whitespace collapsed."""
    body = re.sub(r'src="data:[^"]*"', "", page_html)
    return " ".join(html.unescape(re.sub(r"<[^>]+>", " ", body)).split())


def _table_headers(page_html: str) -> list[str]:
    return [html.unescape(h).strip() for h in re.findall(r"<th>([^<]*)</th>", page_html)]


def _deg(values) -> str:
    return ", ".join(f"{np.rad2deg(v):.1f}" for v in values)


def assert_page_is_this_robots(page: report.Page, robot: linmodel.Robot, results: report.ReportResults) -> None:
    """Every section computed; the robot's own numbers on the page; nothing of the paper's robot."""
    text = _text(page.html)
    assert page.errors == (), page.errors
    for phrase in PAPER_ONLY:
        assert phrase not in text, phrase
    assert not re.search(r"\(paper [-0-9.]", text)      # a Table 1 value in brackets
    assert "paper" not in _table_headers(page.html)
    # this robot's numbers, where the page states them
    assert f"{robot.n} link{'s' if robot.n != 1 else ''} on a {robot.vehicle.mass:g} kg vehicle" in text
    assert f"joints {_deg(robot.nominal_joints)} deg" in text
    assert f"static ZMP is at x = {results.zmp.static_zmp_m:.3f} m" in text
    assert f"footprint [{robot.vehicle.footprint[0]:g}, {robot.vehicle.footprint[1]:g}] m" in text
    # the Table 2 rows simulate this robot's arm: one torque per joint in the peak-torque column
    row = results.table2.table2.rows[0]
    assert len(row.with_ddc.max_torque) == robot.n
    if robot.n != 3:
        assert "Not applicable to this robot: the cooperative insertion's closed chain" in text
        assert f"this robot has {robot.n} link" in text


def _check_exit(rc: int, page: report.Page) -> None:
    assert rc == (0 if page.passed else 1)


# -- the fast case of the default run: a 2-link arm, quick, with a single noise seed ----------------

def test_two_link_quick_report_is_this_robots(tmp_path, monkeypatch):
    monkeypatch.setattr(table2_section, "QUICK_SEEDS", 1)
    robot = linmodel.robot_from_dict(example_arm(2))
    results = report.compute_report(robot, "robot.toml", quick=True)
    page = report.build_page(results)
    assert_page_is_this_robots(page, robot, results)
    assert "Quick report" in _text(page.html)
    # the cooperative insertion does not apply to 2 links: said, and not a required check
    assert results.cooperative.not_applicable and not results.cooperative.out_of_reach
    assert all(c.section != cooperative_section.TITLE for c in page.checks)
    assert "Cooperative insertion not applicable to this robot" in _text(page.html)


def test_the_paper_robot_page_keeps_its_comparisons():
    """The paper's own prose and columns stay for the paper's robot (sections computed cheaply here)."""
    robot = linmodel.paper_robot()
    params = report.robot_section.compute(robot)
    assert params.is_paper_robot
    body = report.robot_section.render(params)
    assert "Table 1 shows the paper's in brackets" in _text(body) and _has_paper_column(body)


# -- tip-over at rest and an insertion out of reach: the sections say so, the check fails -----------

def test_a_tip_over_payload_fails_the_static_zmp_check():
    robot = linmodel.robot_from_dict(example_arm(3, payload=20.0))
    res = zmp_section.compute(robot)
    assert not res.static_inside and res.static_zmp_m > robot.vehicle.footprint[1]
    body = zmp_section.render(res)
    assert "tips over at rest" in _text(body) and f"x = {res.static_zmp_m:.3f} m" in _text(body)
    results = report.ReportResults(robot, "", *([None] * 6), res, None, None, seconds={}, failures={})
    [check] = [c for c in report.required_checks(results) if c.name.startswith("Static ZMP")]
    assert not check.passed and check.section == zmp_section.TITLE and "static ZMP" in check.detail


def test_an_insertion_out_of_reach_is_a_failed_check_not_an_error():
    robot = linmodel.robot_from_dict(example_arm(3, lengths=[0.3, 0.2, 0.2]))
    res = cooperative_section.compute(robot)
    assert res.runs is None and res.out_of_reach and "out of this arm's reach" in res.not_applicable
    results = report.ReportResults(robot, "", *([None] * 8), res, seconds={}, failures={})
    [check] = report.required_checks(results)
    assert not check.passed and check.section == cooperative_section.TITLE and check.detail == "out of reach"
    assert report._section_errors(results.failures, results.cooperative) == {}
    body = _text(cooperative_section.render(res))
    assert "Not applicable to this robot: the insertion stage is out of this arm's reach" in body


@pytest.mark.slow
def test_two_copies_of_a_three_link_users_robot_do_the_insertion():
    """A 3-link arm that is not the paper's (heavier links) is the one simulated, twice."""
    data = example_arm(3)
    for link in data["links"]:
        link["mass"] *= 1.2
    robot = linmodel.robot_from_dict(data)
    res = cooperative_section.compute(robot)
    assert res.runs is not None and res.robot.links == robot.links and res.robot.payload.mass == 0.0
    assert res.scene.robot is res.robot
    paper = cooperative_section.compute(linmodel.paper_robot())
    # a different robot, a different run
    assert res.runs.with_ddc.load_n != paper.runs.with_ddc.load_n
    assert not _has_paper_column(cooperative_section.render(res))


def _has_paper_column(body: str) -> bool:
    return "paper" in _table_headers(body)


# -- the full reports, through the command ---------------------------------------------------------

def _run_report(tmp_path, data: dict, *extra: str) -> tuple[int, report.Page, linmodel.Robot, report.ReportResults]:
    """``ddc report`` on ``data``'s robot file; the page and results kept from the command's run."""
    path = _write(tmp_path, data)
    kept = {}
    build = report.build_page

    def keep(results, *args, **kwargs):
        kept["results"], kept["page"] = results, build(results, *args, **kwargs)
        return kept["page"]

    mp = pytest.MonkeyPatch()
    mp.setattr(report, "build_page", keep)
    try:
        rc = main(["report", "--quiet", "--robot", str(path), "--out", str(tmp_path / "out"), *extra])
    finally:
        mp.undo()
    html_on_disk = (tmp_path / "out" / "index.html").read_text(encoding="utf-8")
    assert html_on_disk == kept["page"].html
    return rc, kept["page"], linmodel.load_robot(path), kept["results"]


@pytest.mark.slow
@pytest.mark.parametrize("n", [1, 2, 5, 8])
def test_report_on_an_n_link_arm_is_complete_and_this_robots(tmp_path, n):
    rc, page, robot, results = _run_report(tmp_path, example_arm(n))
    assert rc in (0, 1)
    _check_exit(rc, page)
    assert_page_is_this_robots(page, robot, results)


@pytest.mark.slow
def test_report_on_a_tip_over_payload_exits_1_naming_the_zmp_section(tmp_path, capsys):
    rc, page, robot, results = _run_report(tmp_path, example_arm(3, payload=20.0), "--quick")
    out = capsys.readouterr()
    assert rc == 1 and "Traceback" not in out.err
    failed = [c for c in page.checks if not c.passed]
    assert zmp_section.TITLE in {c.section for c in failed}
    assert "required check failed: Static ZMP at the nominal pose inside the footprint" in out.out
    assert "tips over at rest" in _text(page.html)


@pytest.mark.slow
def test_report_on_an_arm_that_cannot_reach_the_stage_exits_1(tmp_path, capsys):
    rc, page, robot, results = _run_report(tmp_path, example_arm(3, lengths=[0.3, 0.2, 0.2]), "--quick")
    out = capsys.readouterr()
    assert rc == 1 and "Traceback" not in out.err and page.errors == ()
    assert cooperative_section.TITLE in {c.section for c in page.checks if not c.passed}
    assert "required check failed: Cooperative insertion with DDC succeeds (out of reach)" in out.out


@pytest.mark.slow
@pytest.mark.parametrize("seed, what", [(1, "2 links, no torque limits"), (2, "6 links: the robust LMI too large"),
                                        (5, "4 links: the loop with DDC diverges")])
def test_report_on_a_random_robot_is_complete(tmp_path, capsys, seed, what):
    """Robots of the kind a user writes, drawn at random: each of these broke the report once (an
    MPC without torque limits raised, Table 2 of a diverging loop raised, a 6-link LMI ran for
    minutes). The page is complete, says 'diverged' or 'n/a' where a number does not exist (never
    nan), and stderr holds no warning."""
    rc, page, robot, results = _run_report(tmp_path, random_robot(seed), "--quick")
    err = capsys.readouterr().err
    assert rc in (0, 1) and page.errors == (), page.errors
    _check_exit(rc, page)
    assert "Traceback" not in err and "Warning" not in err
    text = _text(page.html)
    assert not re.search(r"\bnan\b", text)
    assert_page_is_this_robots(page, robot, results)
    if seed == 2:
        assert "robust_common_lyapunov" in results.certify.checks
        assert results.certify.checks["robust_common_lyapunov"].verdict == "not run"


def test_forced_response_in_two_processes_gives_the_same_numbers():
    """The report runs Table 2's forced response without and with DDC in two processes: the same
    numbers as one process (each series keeps its seeds)."""
    from design.simulation.table2 import Table2Scenario, run_table2
    robot = linmodel.robot_from_dict(example_arm(2))
    sc = Table2Scenario(frequencies_hz=[1.0], seeds=1, fit_window_s=1.0, settle_s=0.5, window_s=0.5)
    one, two = (run_table2(robot, sc, forced=True, n_jobs=k).to_dict() for k in (1, 2))
    assert one["rows"][0]["forced"]["with_ddc"]["forced_x_mm"] > 0
    assert one == two


def test_ddc_insert_takes_the_users_robot(tmp_path, capsys):
    """``ddc insert --robot``: two copies of it; a 2-link arm is bad input for it (one line, exit 2),
    a 3-link arm out of reach is the analysis's no (exit 1, the reason)."""
    two = _write(tmp_path, example_arm(2), "two.toml")
    assert main(["insert", "--quiet", "--robot", str(two)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "this robot has 2 links" in err
    short = _write(tmp_path, example_arm(3, lengths=[0.3, 0.2, 0.2]), "short.toml")
    assert main(["insert", "--quiet", "--json", "--robot", str(short)]) == 1
    import json
    out = json.loads(capsys.readouterr().out)
    assert out["applicable"] is False and "out of this arm's reach" in out["reason"]
