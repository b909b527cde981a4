"""The report's MPC section (reports.sections.mpc): the MPC beside DDC, every number from the run."""

from __future__ import annotations

import html
import re
import types

import numpy as np
import pytest

import linmodel
from design.simulation.table2 import Table2Scenario, run_table2
from reports.sections import mpc as mpc_section
from reports.sections import zmp as zmp_section


def _text(page_html: str) -> str:
    body = re.sub(r'src="data:[^"]*"', "", page_html)
    return " ".join(html.unescape(re.sub(r"<[^>]+>", " ", body)).split())


@pytest.fixture(scope="module")
def paper_section():
    robot = linmodel.paper_robot()
    sc = Table2Scenario(frequencies_hz=mpc_section.QUICK_MPC_HZ, seeds=1)
    table2 = types.SimpleNamespace(table2=run_table2(robot, sc, forced=False))
    zmp = zmp_section.compute(robot)
    return robot, table2, zmp, mpc_section.compute(robot, table2=table2, zmp=zmp, quick=True)


@pytest.mark.slow
def test_section_puts_the_runs_numbers_beside_ddc(paper_section):
    robot, table2, zmp, sec = paper_section
    assert [r.frequency_hz for r in sec.rows] == list(mpc_section.QUICK_MPC_HZ)
    limit = np.asarray(robot.actuators.torque_limit)
    text = _text(mpc_section.render(sec))
    for row, ddc in zip(sec.rows, table2.table2.rows):
        assert row.ddc is ddc.with_ddc                       # DDC's numbers are the Table 2 run's
        assert np.all(np.asarray(row.mpc.max_torque) <= limit + 1e-9)
        assert f"{1e3 * row.mpc.x:.3g} / {1e3 * row.mpc.y:.3g}" in text
        assert f"{1e3 * ddc.with_ddc.x:.3g} / {1e3 * ddc.with_ddc.y:.3g}" in text
    # at 100 Hz the MPC keeps the arm controlled where DDC asks for far beyond the limits
    assert sec.rows[-1].mpc.y < 0.2 * sec.rows[-1].ddc.y
    # the swing: the filter's run is the ZMP section's, the MPC inside the shrunk footprint
    filt, mpc = sec.zmp_rows
    assert filt["measure"] == zmp.scenario.with_filter.tracking_cost
    tol = 1e-6                                           # the true ZMP, held to float tolerance
    assert sec.zmp_bounds[0] - tol <= mpc["zmp_min"] and mpc["zmp_max"] <= sec.zmp_bounds[1] + tol
    assert mpc["joint_cost"] < filt["joint_cost"]
    assert f"{mpc['zmp_min']:.5f}" in text and f"{mpc['zmp_max']:.5f}" in text
    # the margins are the unconstrained MPC's, computed here
    assert sec.margins.stable and f"{sec.margins.disk_margin_all:.3f}" in text
    # the QP's iterations per sample: the solver's counts of each run, in the table
    assert set(sec.iterations) == {f"Table 2, {f:g} Hz" for f in mpc_section.QUICK_MPC_HZ} | {"ZMP swing"}
    for row in sec.rows:
        it = sec.iterations[f"Table 2, {row.frequency_hz:g} Hz"]
        assert row.stats["iterations_max"] == it.max() >= 1
        assert f"{np.median(it):g} / {it.max()}" in text
    assert sec.iterations["ZMP swing"].sum() >= sec.zmp.run.t.size
    assert "histogram" not in text or "QP solve time" in text


@pytest.mark.slow
def test_page_without_timings_holds_no_solve_time(paper_section):
    *_, sec = paper_section
    with_clock = mpc_section.render(sec)
    plain = mpc_section.render(mpc_section.without_clock(sec))
    assert "QP solve times" in with_clock and "solve median / p99" in with_clock
    assert "QP solve times" not in plain and "solve median" not in plain
    # the solver's effort is on every page: its iteration counts, computed in the run
    assert plain.count("<img") == 1 and "iterations per sample" in plain
    assert with_clock.count("<img") == 2
    assert "ddc report --stamp" in _text(plain)
    # what is left is the same for the same robot: the MPC's decisions do not depend on the clock
    again = mpc_section.compute(linmodel.paper_robot(), table2=paper_section[1], zmp=paper_section[2], quick=True)
    assert mpc_section.render(mpc_section.without_clock(again)) == plain


@pytest.mark.slow
@pytest.mark.parametrize("n", [1, 2])
def test_section_runs_for_a_users_arm(n):
    from strategies import example_arm
    robot = linmodel.robot_from_dict(example_arm(n))
    zmp = zmp_section.compute(robot)
    sec = mpc_section.compute(robot, zmp=zmp, quick=True)
    assert all(len(r.mpc.max_torque) == n for r in sec.rows)
    assert len(sec.margins.disk_margin) == n
    assert bool(sec.zmp_rows) == zmp.static_inside and bool(sec.not_run) != zmp.static_inside
    text = _text(mpc_section.render(mpc_section.without_clock(sec)))
    assert "MPC" in text and "DDC" in text


def test_runs_in_two_shares_merge_into_the_whole(monkeypatch):
    """The report runs the MPC's last Table 2 case in its own process and the rest beside it: the
    two shares merged are the runs of one call, in its order."""
    from reports.sections import mpc

    def case(r, sc, f, settings):
        stats = type("S", (), {"summary": lambda self: {"f": f}, "solve_s": [f], "iterations": [int(f)]})()
        return type("C", (), {"amplitude": f"amp {f:g}", "stats": stats})()

    class Swing:
        solve_s, iterations = [0.5], [7]

    monkeypatch.setattr(mpc, "run_mpc_case", case)
    monkeypatch.setattr(mpc, "simulate_zmp_mpc", lambda dyn, settings: Swing())
    monkeypatch.setattr(mpc, "_margins", lambda robot, sc, settings, points: f"margins {points}")
    robot = linmodel.paper_robot()
    sc = mpc.Table2Scenario()
    whole = mpc.run_mpc(robot, sc, True, dynamics=object())
    rest = mpc.run_mpc(robot, sc, True, dynamics=object(), cases=slice(None, -1))
    last = mpc.run_mpc(robot, sc, True, dynamics=object(), cases=slice(-1, None), swing=False)
    assert len(rest.cases) == len(mpc.MPC_HZ) - 1 and len(last.cases) == 1
    assert last.zmp is None and last.margins is None and isinstance(rest.zmp, Swing)
    merged = rest.merged(last)
    for field in ("cases", "not_run", "margins", "settle_s", "window_s"):
        assert getattr(merged, field) == getattr(whole, field)
    assert isinstance(merged.zmp, Swing)
    assert list(merged.solve_s) == list(whole.solve_s) == [f"Table 2, {f:g} Hz" for f in mpc.MPC_HZ] + ["ZMP swing"]
    assert merged.iterations == whole.iterations
    outside = mpc.run_mpc(robot, sc, False, dynamics=object(), cases=slice(0))
    assert outside.zmp is None and "outside the footprint" in outside.not_run and outside.cases == ()
