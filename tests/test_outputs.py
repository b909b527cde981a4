"""What the commands write: nothing of the user's lost, atomic output, reproducible pages, exit
statuses of ``ddc report``, progress on stderr only."""

from __future__ import annotations

import io
import json
import os

import pytest

import linmodel
from reports import report
from reports.cli import build_parser, main
from reports.commands.certify import certificate_is_ours
from reports.output import MARKER, OutputError, check_report_dir, png_is_ours, svg_is_ours, write_bytes
from reports.progress import Progress


def _tree(path):
    """Every file under ``path`` with its bytes (to show a folder was left byte-identical)."""
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def _one_error_line(capsys, *words):
    captured = capsys.readouterr()
    err = captured.err
    assert err.count("\n") == 1 and err.startswith("ddc: error: "), err
    for w in words:
        assert w in err
    return captured


@pytest.fixture
def quick_report(monkeypatch):
    """``ddc report`` without its computations: every section empty (the output rules only)."""
    def quick(robot, robot_source="", progress=None, quick=False, **hooks):
        return report.ReportResults(robot, robot_source, *([None] * 9), seconds={}, failures={})
    monkeypatch.setattr(report, "compute_report", quick)


# -- ddc report --out: new, empty or an earlier report; nothing else --------------------------

def test_report_refuses_an_existing_file(tmp_path, capsys, quick_report):
    afile = tmp_path / "afile"
    afile.write_bytes(b"the user's file\n")
    for extra in ([], ["--force"]):
        assert main(["report", "--quiet", "--out", str(afile), *extra]) == 2
        _one_error_line(capsys, str(afile), "not a directory")
        assert afile.read_bytes() == b"the user's file\n" and sorted(tmp_path.iterdir()) == [afile]


def test_report_refuses_a_users_directory(tmp_path, capsys, quick_report):
    docs = tmp_path / "mydocs"
    (docs / "sub").mkdir(parents=True)
    (docs / "notes.txt").write_text("notes")
    (docs / "sub" / "index.html").write_text("mine")
    before = _tree(tmp_path)
    for extra in ([], ["--force"]):
        assert main(["report", "--quiet", "--out", str(docs), *extra]) == 2
        _one_error_line(capsys, "did not make", "notes.txt")
        assert _tree(tmp_path) == before


def test_report_into_a_new_or_empty_directory_marks_it(tmp_path, capsys, quick_report):
    for out in (tmp_path / "new" / "deeper", tmp_path / "empty"):
        if out.name == "empty":
            out.mkdir()
        assert main(["report", "--quiet", "--out", str(out)]) == 0
        assert sorted(p.name for p in out.iterdir()) == sorted([MARKER, "index.html"])
        assert json.loads((out / MARKER).read_text())["files"] == ["index.html"]
    assert capsys.readouterr().err == ""


def test_earlier_report_is_replaced_only_with_force(tmp_path, capsys, quick_report):
    out = tmp_path / "rep"
    assert main(["report", "--quiet", "--out", str(out)]) == 0
    (out / "index.html").write_text("earlier")
    before = _tree(tmp_path)
    assert main(["report", "--quiet", "--out", str(out)]) == 2
    _one_error_line(capsys, "earlier report", "--force")
    assert _tree(tmp_path) == before
    assert main(["report", "--quiet", "--out", str(out), "--force"]) == 0
    assert "Design report" in (out / "index.html").read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]          # no temporary left


def test_earlier_report_with_a_users_file_added_is_refused_even_with_force(tmp_path, capsys, quick_report):
    out = tmp_path / "rep"
    assert main(["report", "--quiet", "--out", str(out)]) == 0
    (out / "notes.txt").write_text("added later")
    before = _tree(tmp_path)
    assert main(["report", "--quiet", "--out", str(out), "--force"]) == 2
    _one_error_line(capsys, "notes.txt", "did not write")
    assert _tree(tmp_path) == before


def test_a_forged_or_broken_marker_is_not_an_earlier_report(tmp_path):
    out = tmp_path / "rep"
    out.mkdir()
    (out / "index.html").write_text("mine")
    for text in ("not json", json.dumps({"written_by": "someone", "files": ["index.html"]})):
        (out / MARKER).write_text(text)
        with pytest.raises(OutputError, match="did not make"):
            check_report_dir(out, force=True)


def test_failed_write_leaves_the_earlier_report_untouched(tmp_path, capsys, monkeypatch, quick_report):
    out = tmp_path / "rep"
    assert main(["report", "--quiet", "--out", str(out)]) == 0
    before = _tree(tmp_path)
    real_replace = os.replace

    def replace(src, dst):  # the new report's rename fails (disk full), after the old one was moved aside
        if os.path.basename(str(src)).startswith(".rep.") and ".old-" not in str(src):
            raise OSError(28, "No space left on device")
        return real_replace(src, dst)

    monkeypatch.setattr("reports.output.os.replace", replace)
    assert main(["report", "--quiet", "--force", "--out", str(out)]) == 3
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "No space left on device" in err and "Traceback" not in err
    assert _tree(tmp_path) == before and sorted(p.name for p in tmp_path.iterdir()) == ["rep"]


def test_failed_file_write_leaves_nothing_not_even_new_folders(tmp_path, monkeypatch):
    target = tmp_path / "a" / "b" / "fig.png"
    monkeypatch.setattr("reports.output.os.replace", lambda s, d: (_ for _ in ()).throw(OSError(5, "I/O error")))
    with pytest.raises(OSError):
        write_bytes(target, b"data")
    assert list(tmp_path.iterdir()) == []


# -- file outputs: bode --out, certify --out ----------------------------------------------------

def test_bode_out_refuses_a_users_file_and_a_directory(tmp_path, capsys):
    user = tmp_path / "bode.png"
    user.write_bytes(b"\x89PNG\r\n\x1a\n not from ddc")
    assert main(["bode", "--out", str(user), "--freq", "1"]) == 2
    captured = _one_error_line(capsys, "was not written by mobile-ddc", "--force")
    assert captured.out == "" and user.read_bytes() == b"\x89PNG\r\n\x1a\n not from ddc"
    folder = tmp_path / "x.svg"
    folder.mkdir()
    assert main(["bode", "--out", str(folder), "--force", "--freq", "1"]) == 2
    _one_error_line(capsys, "is a directory")
    assert list(folder.iterdir()) == []


@pytest.mark.parametrize("suffix,ours", [(".png", png_is_ours), (".svg", svg_is_ours)])
def test_bode_out_replaces_its_own_figure_and_a_users_with_force(tmp_path, capsys, suffix, ours):
    out = tmp_path / f"bode{suffix}"
    out.write_bytes(b"someone else's figure")
    assert main(["bode", "--out", str(out), "--force", "--freq", "1"]) == 0
    first = out.read_bytes()
    assert ours(first)
    assert main(["bode", "--out", str(out), "--freq", "1"]) == 0       # its own: no --force needed
    assert out.read_bytes() == first                                   # and the same bytes again
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]
    assert not ours(b"someone else's figure")


def test_certify_out_refuses_a_users_file_before_computing(tmp_path, capsys):
    user = tmp_path / "c.json"
    user.write_text('{"certificate": "mine"}')
    assert main(["certify", "--out", str(user)]) == 2                  # refused at once: no grid run
    captured = _one_error_line(capsys, "was not written by mobile-ddc")
    assert captured.out == "" and user.read_text() == '{"certificate": "mine"}'
    assert certificate_is_ours(b'{"certificate": "mobile-ddc stability", "passed": true}')
    assert not certificate_is_ours(b'{"certificate": "mine"}') and not certificate_is_ours(b"\x00")


def test_every_command_that_writes_states_the_rule_in_its_help():
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    writers = [name for name, p in sub.choices.items() if any("--out" in a.option_strings for a in p._actions)]
    assert sorted(writers) == ["bode", "certify", "export", "report", "sweep", "tune"]
    for name in writers:
        actions = {o: a for a in sub.choices[name]._actions for o in a.option_strings}
        assert "--force" in actions and "--force" in actions["--out"].help


# -- reproducible pages, exit statuses --------------------------------------------------------

@pytest.fixture(scope="module")
def failing_robot_reports(tmp_path_factory):
    """A robot that does not certify (kp = 1 N m/rad on every joint), its report written twice
    (``--quick`` and the certificate on the smallest grid: every section, in seconds): the
    second time with every section in this process (:mod:`reports.background` off). Each run's
    ``(exit status, page, the progress stages it opened, the stages its bar lists)``."""
    tmp = tmp_path_factory.mktemp("kp1")
    robot = tmp / "kp1.toml"
    text = linmodel.example_toml()
    assert "kp = [80.0, 110.0, 150.0]" in text
    robot.write_text(text.replace("kp = [80.0, 110.0, 150.0]", "kp = [1.0, 1.0, 1.0]"))
    runs = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(report.certify_section, "REPORT_GRID", 2)
        mp.setattr(report.certify_section, "QUICK_GRID", 2)
        mp.delenv("SOURCE_DATE_EPOCH", raising=False)
        opened: list[str] = []
        stage = Progress.stage

        def recording(self, label):
            opened.append(label)
            return stage(self, label)
        mp.setattr(Progress, "stage", recording)
        for k in range(2):
            if k == 1:
                mp.setattr(report.background, "available", lambda: False)
            out = tmp / f"rep{k}"
            opened.clear()
            rc = main(["report", "--quiet", "--quick", "--robot", str(robot), "--out", str(out)])
            runs.append((rc, (out / "index.html").read_bytes(), list(opened), dict(report.report_progress(False).expected)))
    return runs


def test_report_of_a_robot_that_does_not_certify_exits_1_with_a_complete_page(failing_robot_reports):
    rc, page, _, _ = failing_robot_reports[0]
    assert rc == 1
    html = page.decode()
    for mod in report.section_modules():
        assert mod.TITLE in html
    assert "could not be computed" not in html
    summary = html[html.index("Summary of results"):html.index('<section id="s2">')]
    assert "Required checks" in summary and "NOT certified" in summary
    assert 'class="fail">FAIL (' in summary                            # the certificate's failed checks named


def test_a_loop_called_stable_prints_a_pole_radius_below_one(monkeypatch):
    """The certificate's prose: every loop it calls stable prints its largest |z| below 1, every one
    it says diverges at or above 1 (enough digits: a 2-link arm's 0.99999, its PID integral's slow
    pole, is not "1")."""
    import re

    from strategies import example_arm
    monkeypatch.setattr(report.certify_section, "QUICK_GRID", 2)
    res = report.certify_section.compute(linmodel.robot_from_dict(example_arm(2)), quick=True)
    found = re.findall(r"(stays stable on this grid|diverges|grow): max \|z\| = ([0-9.]+)",
                       report.certify_section.render(res))
    assert len(found) == 2
    for verdict, radius in found:
        assert (float(radius) < 1) == (verdict == "stays stable on this grid"), (verdict, radius)


def test_same_robot_same_bytes(failing_robot_reports):
    (_, a, _, _), (_, b, _, _) = failing_robot_reports
    assert a == b
    assert b"generated" not in a and b"computed in" not in a          # no clock time unless asked


def test_the_progress_bar_lists_every_stage_the_report_opens(failing_robot_reports):
    """With and without the background process: each stage the report opens is one its bar
    counts (its expected seconds, so the time left adds up), and each listed stage is opened."""
    for _, _, opened, listed in failing_robot_reports:
        assert set(opened) == set(listed), (set(opened) ^ set(listed))
    (_, _, with_background, _), (_, _, alone, _) = failing_robot_reports
    assert report.EARLY_DRAW_STAGE in with_background and report.EARLY_DRAW_STAGE not in alone


def test_stamp_and_source_date_epoch(monkeypatch, tmp_path, capsys):
    results = report.ReportResults(linmodel.paper_robot(), "", *([None] * 9), seconds={}, failures={})
    fixed = report.report_time(False, "1000000000")
    assert report.report_time(False, None) is None and report.report_time(True, "1000000000") == fixed
    page = report.build_page(results, fixed).html
    assert "generated 2001-09-09 01:46 UTC" in page and "computed in" not in page
    assert page == report.build_page(results, report.report_time(False, "1000000000")).html
    assert "Section computed in" in report.build_page(results, report.report_time(True), timings=True).html
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "yesterday")
    assert main(["report", "--out", str(tmp_path / "rep")]) == 2
    _one_error_line(capsys, "SOURCE_DATE_EPOCH", "'yesterday'")
    assert list(tmp_path.iterdir()) == []


def test_a_section_that_raises_does_not_stop_the_report(tmp_path, capsys, monkeypatch):
    def boom(*args, **kwargs):
        raise RuntimeError("section failed\non two lines")

    failing = (report.robot_section, report.table2_section, report.certify_section, report.zmp_section,
               report.contact_section, report.cooperative_section, report.mpc_section,
               report.tuning_section)                  # the slow ones too: seconds, not minutes
    for mod in failing:
        monkeypatch.setattr(mod, "compute", boom)
    monkeypatch.setattr(report.mpc_section, "run_mpc", boom)   # the MPC's runs (computed in the background)
    out = tmp_path / "rep"
    assert main(["report", "--quiet", "--out", str(out)]) == 3
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err and captured.out.startswith(f"wrote {out / 'index.html'}")
    assert all(line.startswith("ddc: error: report section") for line in captured.err.splitlines())
    html = (out / "index.html").read_text()
    assert html.count("could not be computed or drawn: RuntimeError: section failed on two lines") == len(failing)
    assert "Augmented inertia H(q)" in html                            # the dynamics section, computed
    summary = html[html.index("Summary of results"):html.index('<section id="s2">')]
    assert summary.count("FAIL: RuntimeError") == len(failing)


def test_sections_drawn_early_keep_their_drawing_errors(monkeypatch):
    """The report's own sections drawn while the background computes (``draw_sections``: some in a
    forked process, some here): a section whose drawing raises is shown failed on the page, as one
    whose computation raised."""
    def boom(result):
        raise RuntimeError("drawing failed")

    monkeypatch.setattr(report.zmp_section, "render", boom)         # drawn in the forked process
    monkeypatch.setattr(report.linear_section, "render", boom)      # drawn here
    assert report.zmp_section in report.background.DRAWN_BESIDE
    assert report.linear_section not in report.background.DRAWN_BESIDE
    failures = {report.robot_section.__name__: "ValueError: no robot"}
    drafts = report.draw_sections([(report.zmp_section, object()), (report.linear_section, object()),
                                   (report.robot_section, None)], {}, failures, False)
    drafts.collect()
    for mod in (report.zmp_section, report.linear_section):
        entry = drafts.drawn[mod.__name__]
        assert entry["body"] is None and entry["error"] == "RuntimeError: drawing failed"
        assert drafts.errors[mod.__name__] == "RuntimeError: drawing failed"
    assert drafts.drawn[report.robot_section.__name__]["error"] == "ValueError: no robot"
    results = report.ReportResults(linmodel.paper_robot(), "", *([None] * 9), seconds={}, failures=failures)
    page = report.build_page(results, drafts=drafts)
    assert dict(page.errors) == {report.zmp_section.TITLE: "RuntimeError: drawing failed",
                                 report.linear_section.TITLE: "RuntimeError: drawing failed",
                                 report.robot_section.TITLE: "ValueError: no robot"}
    assert page.html.count("could not be computed or drawn: RuntimeError: drawing failed") == 2


# -- progress: on stderr, after validation, off with --quiet ----------------------------------

def test_progress_on_stderr_only_and_quiet(capsys):
    argv = ["contact", "--json", "--trials", "2", "--runs", "0", "--noise", "0", "0.1"]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["trials_per_level"] == 2           # stdout: the JSON alone
    assert "ddc contact: Fig. 11: 2 trials x 2 noise levels" in captured.err and "left" in captured.err
    assert main([*argv, "--quiet"]) == 0
    assert capsys.readouterr().err == ""


def test_progress_names_the_stage_and_the_time_left():
    buf = io.StringIO()
    with Progress("x", [("first", 1.0), ("second", 3.0)], file=buf) as bar:
        with bar.stage("first"):
            pass
        assert "ddc x: first" in buf.getvalue() and "25%" in buf.getvalue()
        with bar.stage("second"):
            pass
    assert "left" in buf.getvalue() and "100%" in buf.getvalue()
    quiet = io.StringIO()
    with Progress("x", [("first", 1.0)], enabled=False, file=quiet) as bar, bar.stage("first"):
        pass
    assert quiet.getvalue() == ""


@pytest.mark.parametrize("umask", [0o022, 0o027, 0o077])
def test_outputs_are_created_with_the_users_umask(umask, tmp_path):
    from reports.output import atomic_dir
    old = os.umask(umask)
    try:
        f = write_bytes(tmp_path / "new" / "f.bin", b"x")
        with atomic_dir(tmp_path / "d") as tmp:
            (tmp / "a").write_text("a")
    finally:
        os.umask(old)
    assert f.stat().st_mode & 0o777 == 0o666 & ~umask
    assert (tmp_path / "d").stat().st_mode & 0o777 == 0o777 & ~umask


def test_a_failed_secondary_output_still_prints_the_result(tmp_path, monkeypatch, capsys):
    """The figure cannot be written at the end (a full disk): the --json result is printed, then
    one line about the figure, exit 2, nothing left behind."""
    import errno
    import tempfile

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(tempfile, "mkstemp", full)
    out = tmp_path / "figs" / "b.png"
    assert main(["bode", "--json", "--freq", "0.5", "--out", str(out)]) == 2
    captured = capsys.readouterr()
    doc = json.loads(captured.out, parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))
    assert [r["frequency_hz"] for r in doc["rows"]][:1] == [0.5]
    assert captured.err.count("\n") == 1 and "cannot write" in captured.err and str(out) in captured.err
    assert not (tmp_path / "figs").exists()


@pytest.mark.skipif(not report.background.available(), reason="forks only on Linux with two or more cores")
def test_beside_runs_forked_and_here_where_the_fork_fails():
    """``background.Beside``: the function runs in a forked process (another pid); where it fails
    there, it is run here instead."""
    from reports import background

    parent = os.getpid()
    assert background.Beside(os.getpid).result() != parent

    def only_here():
        if os.getpid() != parent:
            raise RuntimeError("the forked process failed")
        return "computed here"

    assert background.Beside(only_here).result() == "computed here"


def test_background_seconds_add_to_the_shares_run_here():
    """A section run in two shares (the MPC's) is timed as both: the background's seconds are
    added to those of the share the report's process ran, not put in their place; the entries it
    drew come back with its results."""
    from reports import background
    from reports.report import _Runner

    entry = ({"title": "c", "body": "<p>drawn there</p>"}, {})
    done = background.Beside(lambda: ({"m": "result"}, {"m": 2.0, "c": 5.0}, {}, {"c": entry}))
    runner = _Runner(None)
    runner.seconds["m"] = 1.5
    assert background.finish(done, None, False, runner) == {"m": "result"}
    assert runner.seconds == {"m": 3.5, "c": 5.0} and runner.drawn == {"c": entry}



def _fresh_environment(monkeypatch, cache):
    from reports import templating
    monkeypatch.setenv("MOBILE_DDC_CACHE", str(cache))
    monkeypatch.setattr(templating, "_ENV", None)
    return templating.environment()


def _counting_compiles(monkeypatch, env) -> list:
    names, real = [], env.compile
    monkeypatch.setattr(env, "compile", lambda source, name=None, *a, **k: names.append(name) or real(source, name, *a, **k))
    return names


def test_templates_compiled_once_are_loaded_from_the_cache(tmp_path, monkeypatch):
    """A later process loads the compiled template instead of compiling its source again; an edited
    source is compiled anew."""
    _fresh_environment(monkeypatch, tmp_path).get_template("summary.html.j2")
    assert len(list((tmp_path / "templates").iterdir())) == 1
    env = _fresh_environment(monkeypatch, tmp_path)
    compiled = _counting_compiles(monkeypatch, env)
    env.get_template("summary.html.j2")
    assert compiled == []
    source, filename, uptodate = env.loader.get_source(env, "summary.html.j2")
    monkeypatch.setattr(env.loader, "get_source", lambda e, name: (source + "<!-- edited -->", filename, uptodate))
    env.cache.clear()
    env.get_template("summary.html.j2")
    assert compiled == ["summary.html.j2"]


def test_an_unwritable_template_cache_only_costs_the_saving(tmp_path, monkeypatch):
    import jinja2.bccache
    blocked = tmp_path / "file"
    blocked.write_text("not a folder")
    env = _fresh_environment(monkeypatch, blocked)        # the cache folder cannot be made
    assert env.bytecode_cache is None and env.get_template("summary.html.j2")
    env = _fresh_environment(monkeypatch, tmp_path / "cache")

    def full(*a, **k):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(jinja2.bccache.tempfile, "NamedTemporaryFile", full)
    assert env.get_template("summary.html.j2") is not None          # compiled, not saved
    assert list((tmp_path / "cache" / "templates").iterdir()) == []
