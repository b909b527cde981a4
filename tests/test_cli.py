"""The ddc command: exit statuses, one-line errors, atomic output, the report."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tomllib

import pytest

import linmodel
from reports import report
from reports.cli import main
from reports.output import MARKER

from conftest import cli_output


def test_robot_example_prints_a_loadable_file(capsys, tmp_path):
    assert main(["robot", "--example"]) == 0
    text = capsys.readouterr().out
    path = tmp_path / "r.toml"
    path.write_text(text)
    assert linmodel.load_robot(path) == linmodel.paper_robot()
    assert main(["robot", "--robot", str(path)]) == 0
    assert linmodel.robot_from_dict(tomllib.loads(capsys.readouterr().out)) == linmodel.paper_robot()


def test_bad_robot_file_is_one_line_exit_2_and_writes_nothing(capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(linmodel.example_toml().replace("mass = 3.0", "mass = -3.0", 1))
    out = tmp_path / "rep"
    assert main(["report", "--robot", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "links[1].mass must be > 0 (got -3.0)" in err
    assert not out.exists() and list(tmp_path.iterdir()) == [bad]


def test_bad_flag_is_one_line_exit_2(capsys):
    assert main(["report", "--no-such-flag"]) == 2
    err = capsys.readouterr().err
    assert err == "ddc: error: unrecognized arguments: --no-such-flag\n"
    assert main(["no-such-command"]) == 2


def _commands_with(flag: str) -> list[str]:
    from reports.cli import build_parser
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    return sorted(name for name, p in sub.choices.items()
                  if any(flag in a.option_strings for a in p._actions))


@pytest.mark.parametrize("command", _commands_with("--robot"))
def test_every_command_rejects_a_bad_robot_in_one_line(command, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    bad = tmp_path / "bad.toml"
    bad.write_text(linmodel.example_toml().replace("mass = 10.0 ", "mass = -1.0 ", 1))
    assert main([command, "--robot", str(bad)]) == 2
    captured = capsys.readouterr()
    assert captured.err == f"ddc: error: {bad}: vehicle.mass must be > 0 (got -1.0)\n"
    assert captured.out == "" and list(tmp_path.iterdir()) == [bad]


@pytest.mark.parametrize("command", _commands_with("--scenario"))
def test_every_command_rejects_an_unknown_scenario_key_in_one_line(command, capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[no_such_section]\nx = 1.0\n")
    assert main([command, "--scenario", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no_such_section" in err and "Traceback" not in err


def test_report_is_written_and_self_contained(paper_report):
    rc, out = paper_report
    assert rc == 0
    page = (out / "index.html").read_text()
    assert "Table 1" in page and "0.813" in page
    assert "http://" not in page and "https://" not in page  # nothing to fetch: it stands alone
    for mod in report.section_modules():
        assert mod.TITLE in page
    # The summary (built last, shown first) gathers every section's headline: a section that
    # failed quietly would be missing here.
    summary = page[page.index("Summary of results"):page.index('<section id="s2">')]
    for row in ("DDC suppression, linear model", "Table 2 at 0.5 Hz", "Stability certificate",
                "ZMP range", "Contact location RMS error", "Cooperative insertion, with DDC"):
        assert row in summary
    assert "failed" not in page.lower().replace("failed_checks", "")


def test_failed_report_leaves_the_previous_one_untouched(tmp_path, monkeypatch, capsys):
    """A run that fails after its sections (a section's own failure is shown on the page instead,
    see test_outputs.py) writes nothing: the earlier report stays as it was, no temporary left."""
    out = tmp_path / "rep"
    out.mkdir()
    (out / "index.html").write_text("previous")
    (out / MARKER).write_text(json.dumps({"written_by": "mobile-ddc report", "files": ["index.html"]}))

    def boom(*args, **kwargs):
        raise RuntimeError("page failed")

    monkeypatch.setattr(report, "compute_report", lambda robot, source="", progress=None, quick=False, **hooks: report.ReportResults(
        robot, source, *([None] * 9), seconds={}, failures={}))
    monkeypatch.setattr(report, "build_page", boom)
    assert main(["report", "--quiet", "--force", "--out", str(out)]) == 3
    assert capsys.readouterr().err == "ddc: internal error: RuntimeError: page failed (--debug shows the traceback)\n"
    assert (out / "index.html").read_text() == "previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]
    with pytest.raises(RuntimeError):
        main(["report", "--quiet", "--force", "--debug", "--out", str(out)])
    assert (out / "index.html").read_text() == "previous"


@pytest.mark.skipif(shutil.which("ddc") is None, reason="console script not installed")
def test_console_script_prints_no_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(linmodel.example_toml().replace("mass = 10.0 ", "mass = 'heavy' ", 1))
    r = subprocess.run(["ddc", "report", "--robot", str(bad), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr and r.stderr.count("\n") == 1
    assert "vehicle.mass must be a number (got 'heavy')" in r.stderr


def test_console_entry_ends_with_every_byte_written_and_the_exit_handlers_run(tmp_path):
    """``ddc`` (``reports.cli:console``) ends the process without the interpreter's teardown: what
    it printed arrives whole (a large stdout through a pipe, the same as ``main`` in this
    process), its status is main's, and the exit handlers ran (one registered by a command); a
    thread still working keeps the normal exit, which waits for it. (A bad input's exit 2 through
    the console script: the test above.)"""
    code = ("import atexit, gc, pathlib, sys; flag = pathlib.Path(sys.argv[1]); "
            "atexit.register(lambda: flag.write_text(f'ran {gc.get_threshold()} {gc.get_freeze_count() > 0}')); "
            "sys.argv[1:] = sys.argv[2:]; from reports.cli import console; console()")
    flag = tmp_path / "flag"
    r = subprocess.run([sys.executable, "-c", code, str(flag), "robot", "--example"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout == cli_output(["robot", "--example"])[1]
    # ... and the collector was set for one batch run (the modules imported before it frozen)
    from reports.cli import GC_THRESHOLDS
    assert flag.read_text() == f"ran {GC_THRESHOLDS} True"
    # a thread still working when the command returns: the normal exit waits for it
    late = ("import pathlib, sys, threading, time; from reports.cli import console; flag = pathlib.Path(sys.argv[1]); "
            "threading.Thread(target=lambda: (time.sleep(0.5), flag.write_text('done'))).start(); "
            "sys.argv[1:] = sys.argv[2:]; console()")
    r = subprocess.run([sys.executable, "-c", late, str(flag), "robot", "--example"], capture_output=True, text=True)
    assert r.returncode == 0 and flag.read_text() == "done"


def test_all_problems_of_a_robot_file_one_line_each_and_degree_warnings(capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    text = linmodel.example_toml().replace("mass = 3.0", "mass = -3.0", 1).replace("length = ", "lenght = ", 1)
    bad.write_text(text.replace("joints = [0.7853981633974483, -0.7853981633974483, -0.7853981633974483]",
                                "joints = [45.0, -45.0, -45.0]"))
    assert main(["robot", "--robot", str(bad)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert [s.split(":")[1].strip() for s in err].count("error") >= 2
    assert all(s.startswith(("ddc: error: ", "ddc: warning: ")) for s in err)
    assert any("nominal.joints[0] = 45.0 is in radians" in s and s.startswith("ddc: warning: ") for s in err)


def test_stdout_closed_by_its_reader_stops_quietly(monkeypatch, capsys):
    """``ddc robot --example | head -1``: the reader closes the pipe; the command stops with the
    shell's status for it (141), no 'internal error' line."""
    import io

    from reports.cli import BROKEN_PIPE, main

    class ClosedPipe(io.StringIO):
        def write(self, text):
            raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr("sys.stdout", ClosedPipe())
    assert main(["robot", "--example"]) == BROKEN_PIPE == 141
    assert capsys.readouterr().err == ""


def test_commands_run_with_one_blas_thread(monkeypatch):
    """The commands' small matrices run on one BLAS thread (no busy-waiting thread beside the
    report's two processes); the limit is lifted when ``main`` returns."""
    import argparse

    from threadpoolctl import threadpool_info

    def blas_threads():
        return [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]

    seen = []
    monkeypatch.setattr(argparse.ArgumentParser, "parse_args",
                        lambda self, argv=None: argparse.Namespace(_run=lambda a: seen.extend(blas_threads())))
    before = blas_threads()
    assert main(["robot"]) == 0
    assert seen and set(seen) == {1}
    assert blas_threads() == before
