"""ddc bode: the JSON structure, the figure and the JSON from one BodeData, bad input."""

from __future__ import annotations

import json

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

import linmodel
from design.loops.frequency import TABLE2_HZ, bode_data, bode_json
from reports.cli import main
from reports.figures.bode import bode_figure


@pytest.fixture(scope="module")
def data():
    return bode_data(linmodel.paper_robot(), [0.5, 1.0, 100.0], dense=60)


def test_json_structure_and_values(capsys):
    assert main(["bode", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc) == {"rows", "margins", "disk_margins"}
    assert [(d["loop"], d["broken_at"].split(" (")[0]) for d in doc["disk_margins"]] == [
        ("continuous", "plant input"), ("continuous", "plant output")]
    rows = doc["rows"]
    assert len(rows) == len(TABLE2_HZ) * 3 * 4
    assert {r["frequency_hz"] for r in rows} == set(TABLE2_HZ)
    assert {r["input"] for r in rows} == {"x_v", "y_v", "theta_v"}
    assert {r["output"] for r in rows} == {"x_err_vehicle", "y_err_vehicle", "x_err_world", "y_err_world"}
    for r in rows:
        assert set(r) == {"frequency_hz", "input", "output", "gain_without_ddc", "gain_with_ddc"}
    assert [m["joint"] for m in doc["margins"]] == ["theta1", "theta2", "theta3"]
    for m in doc["margins"]:
        assert {"gain_margin", "gain_margin_db", "phase_margin_deg"} <= set(m)
    # The JSON is the design layer's rows, unchanged.
    ref = bode_json(bode_data(linmodel.paper_robot(), dense=0))
    assert doc["rows"] == ref["rows"]


def test_freq_flag(capsys):
    assert main(["bode", "--json", "--freq", "2", "0.3"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert [r["frequency_hz"] for r in rows[::12]] == [2.0, 0.3]


def test_figure_markers_are_the_json_gains(data):
    fig = bode_figure(data)
    marks = {}
    for ax in fig.axes:
        for line in ax.get_lines():
            gid = line.get_gid()
            if gid and gid.startswith("mark:"):
                marks[gid] = np.asarray(line.get_ydata(), float)
    rows = data.rows()
    assert marks
    for gid, y in marks.items():
        _, key, out, inp = gid.split(":")
        expect = [r[f"gain_{key}"] for r in rows if r["input"] == inp and r["output"] == out]
        assert np.array_equal(y, expect)
    import matplotlib.pyplot as plt
    plt.close(fig)


@pytest.mark.parametrize("suffix,magic", [(".png", b"\x89PNG"), (".svg", b"<?xml")])
def test_out_writes_png_or_svg(tmp_path, capsys, suffix, magic):
    out = tmp_path / f"bode{suffix}"
    assert main(["bode", "--out", str(out), "--freq", "1"]) == 0
    assert out.read_bytes().startswith(magic)
    assert "theta_v" in capsys.readouterr().out  # the table on stdout


@pytest.mark.parametrize("argv,msg", [(["--freq", "-1"], "--freq"), (["--freq", "nan"], "--freq"),
                                      (["--out", "x.pdf"], "--out")])
def test_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, argv, msg):
    argv = [a if a != "x.pdf" else str(tmp_path / "x.pdf") for a in argv]
    assert main(["bode", *argv]) == 2
    err = capsys.readouterr().err
    assert msg in err and len(err.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())


def test_report_section_builds_and_states_the_numbers():
    from reports.sections import linear

    result = linear.compute(linmodel.paper_robot())
    html = linear.render(result)
    assert "data:image/png;base64" in html and "45.0, -45.0, -45.0" in html
    data = result.bode
    k = data.marked[data.requested_hz.index(1.0)]
    assert f"{data.suppression('y_err_vehicle', 'theta_v')[k]:.4g}" in html


@pytest.mark.parametrize("which", ["8-link example", "extreme 1"])
def test_long_arm_margins_without_overflow_warnings(which):
    """An 8-link arm's joint loops overflow python-control's polynomial margins far above their
    crossovers, and a soft arm on a stiff suspension (``strategies.extreme_robot(1)``) makes them
    NaN: they are read on the frequency grid instead, with no warning, and agree with the
    polynomial method's numbers."""
    import warnings

    import control as ct

    from design.loops.closed_loop import default_blocks, joint_loop
    from design.loops.frequency import continuous_joint_margins, margin_summary
    from strategies import example_arm, extreme_robot

    blocks = default_blocks(linmodel.robot_from_dict(example_arm(8) if which.startswith("8") else extreme_robot(1)))
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        got = continuous_joint_margins(blocks)
    overflowed = 0
    for j, m in enumerate(got):
        L = joint_loop(blocks, j)
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always", RuntimeWarning)
            gm, pm, sm, wpc, wgc, _ = (np.atleast_1d(np.asarray(x, dtype=float))
                                       for x in ct.stability_margins(L, returnall=True))
        overflowed += bool(seen)
        want = margin_summary(m["joint"], gm, pm, sm, wpc, wgc, int(np.sum(L.poles().real > 1e-9)))
        for key in ("gain_margin_db", "phase_margin_deg"):
            assert (m[key] is None) == (want[key] is None)
            if m[key] is not None:
                assert abs(m[key] - want[key]) <= 1e-6 * max(1.0, abs(want[key]))
    assert overflowed >= 1                  # the case the grid is for did occur
