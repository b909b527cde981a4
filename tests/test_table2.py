"""Table 2 (design.table2, ddc table2): DDC's reduction, steady-state windows, the scenario file."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import linmodel
from design.simulation import SimulationOptions
from design.simulation.table2 import Table2Scenario, run_case, table2_scenario_from_dict, scenario_robot
from reports.cli import main

ROBOT = linmodel.paper_robot()


@pytest.fixture(scope="module")
def table2_json():
    from conftest import cli_output
    rc, out = cli_output(["table2", "--json"])   # the golden test reads the same run
    assert rc == 0
    return json.loads(out)


def test_json_structure_is_the_issues(table2_json):
    assert set(table2_json) == {"rows", "scenario", "forced_response"}
    assert table2_json["forced_response"]["seeds"] >= 5
    assert [r["frequency_hz"] for r in table2_json["rows"]] == [0.06, 0.1, 0.5, 1.0, 100.0]
    for row in table2_json["rows"]:
        assert set(row) == {"frequency_hz", "without_ddc", "with_ddc", "paper", "forced"}
        for k in ("without_ddc", "with_ddc"):
            f = row["forced"][k]
            for ax in "xy":
                for q in ("forced", "periodic", "single_run", "residual_rms"):
                    assert len(f[f"{q}_{ax}_mm_seeds"]) == table2_json["forced_response"]["seeds"]
                    assert f[f"{q}_{ax}_mm"] == pytest.approx(np.mean(f[f"{q}_{ax}_mm_seeds"]), rel=1e-12)
            assert f["window_s"] >= table2_json["scenario"]["fit_window_s"] - 1e-9
        for k in ("without_ddc", "with_ddc"):
            assert set(row[k]) == {"x_mm", "y_mm"}
            assert set(row["paper"][k]) == {"x_mm", "y_mm"}
    assert table2_json["scenario"]["roll_deg"] == 11.0 and table2_json["scenario"]["pitch_deg"] == 2.0
    assert table2_json["rows"][2]["paper"]["without_ddc"] == {"x_mm": 15.0, "y_mm": 13.0}


@pytest.mark.parametrize("f", [0.5, 1.0])
def test_ddc_reduces_amplitude_tenfold_with_default_sensors(table2_json, f):
    row = next(r for r in table2_json["rows"] if r["frequency_hz"] == f)
    without = max(row["without_ddc"].values())
    with_ddc = max(row["with_ddc"].values())
    assert without >= 10 * with_ddc, row


def test_successive_windows_agree_without_ddc():
    """The periodic start leaves no first-order transient: the two measuring windows agree to 2%."""
    sc = Table2Scenario()
    r = scenario_robot(ROBOT, sc)
    for f in (0.5, 1.0):
        a = run_case(r, sc, f, ddc=False)
        assert a.window_agreement < 0.02, (f, a)


def test_started_at_rest_the_slow_modes_show_and_the_periodic_start_removes_them():
    """Started at rest, the lightly damped ~10 s mode is still visible in the windows after 2 s."""
    sc = Table2Scenario(periodic_start=False)
    r = scenario_robot(ROBOT, sc)
    rest = run_case(r, sc, 0.5, ddc=False, options=SimulationOptions(noise=0.0))
    pss = run_case(r, Table2Scenario(), 0.5, ddc=False, options=SimulationOptions(noise=0.0))
    assert rest.window_agreement > 0.1 and pss.window_agreement < 0.02
    assert abs(rest.y - pss.y) > 0.2 * pss.y      # a run started at rest is far from steady after 6 s


def test_roll_reading_scales_gravity():
    """Roll alone with gravity compensation at the nominal attitude: a quasi-static error at twice
    the frequency, as from a gravity change of g (1 - cos(roll)); measured attitude removes it."""
    sc = Table2Scenario(pitch_deg=0.0, roll_deg=11.0, gravity_attitude="nominal", frequencies_hz=(0.06,))
    r = scenario_robot(ROBOT, sc)
    nominal = run_case(r, sc, 0.06, ddc=False, options=SimulationOptions(noise=0.0))
    sc_m = Table2Scenario(pitch_deg=0.0, roll_deg=11.0, gravity_attitude="measured", frequencies_hz=(0.06,))
    measured = run_case(r, sc_m, 0.06, ddc=False, options=SimulationOptions(noise=0.0))
    assert max(nominal.x, nominal.y) > 20 * max(measured.x, measured.y)


def test_scenario_file_validation():
    with pytest.raises(linmodel.RobotConfigError, match=r"table2.roll_dge is not a known key; did you mean 'table2.roll_deg'"):
        table2_scenario_from_dict({"table2": {"roll_dge": 1.0}}, ROBOT)
    with pytest.raises(linmodel.RobotConfigError, match=r"table2.frequencies_hz\[1\] must be > 0 \(got -1.0\)"):
        table2_scenario_from_dict({"table2": {"frequencies_hz": [1.0, -1.0]}}, ROBOT)
    with pytest.raises(linmodel.RobotConfigError, match=r"table2.error_frame must be 'vehicle' or 'world'"):
        table2_scenario_from_dict({"table2": {"error_frame": "tool"}}, ROBOT)
    with pytest.raises(linmodel.RobotConfigError, match="nominal_deg must have one entry per link"):
        table2_scenario_from_dict({"table2": {"nominal_deg": [10.0]}}, ROBOT)
    with pytest.raises(linmodel.RobotConfigError, match="scenario is not a known section"):
        table2_scenario_from_dict({"scenario": {}}, ROBOT)
    sc = table2_scenario_from_dict({"table2": {"pitch_deg": 1.0, "centre_m": [0.0, -0.3], "nominal_deg": [30, -30, -30]}}, ROBOT)
    r = scenario_robot(ROBOT, sc)
    assert np.allclose(r.nominal_joints, np.radians([30, -30, -30])) and r.payload.mass == 8.0
    assert ROBOT.nominal_joints[0] == pytest.approx(math.pi / 4)       # the description is unchanged


def test_cli_bad_scenario_exits_2_with_one_line(tmp_path, capsys):
    bad = tmp_path / "s.toml"
    bad.write_text("[table2]\npitch_deg = -2\n")
    assert main(["table2", "--scenario", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "table2.pitch_deg must be >= 0 (got -2.0)" in err[0]


def test_report_section_builds():
    """The report section renders (reduced frequencies; its own sensitivity runs) and states its verdict."""
    import matplotlib
    matplotlib.use("Agg")
    from design.simulation.table2 import run_table2
    from reports.sections import table2 as section
    table2 = run_table2(ROBOT, Table2Scenario(frequencies_hz=(0.06, 0.5, 1.0)), keep=True)
    html = section.render(section.compute(ROBOT, table2=table2))
    assert "Table 2" in html and html.count("<img") == 2 and "Honest limits at 100 Hz" in html
    assert "class='pass'" in html
