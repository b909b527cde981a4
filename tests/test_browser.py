"""The report page checked in a real browser: headless Chromium loads ``index.html`` and reports
what it sees (every image decoded, no console message or error, every in-page link landing on an
element), then prints the page to PDF.

Chromium is driven from its command line: a copy of the page gets a small script first in its
``<head>`` that records errors and console calls from the start and, on ``load``, writes its
findings as JSON into the DOM, which ``--dump-dom`` returns. Console messages are also read from
Chromium's own log (``--enable-logging=stderr``): the page has no script of its own, so any is a
fault. Skipped only when Chromium is missing outside CI; in CI (``CI`` set) a missing Chromium fails.
"""

from __future__ import annotations

import html as html_lib
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from reports import report

_FINDINGS_ID = "ddc-browser-findings"

#: Recorded from the first byte of the page: errors (script and resource loads), console calls.
_PROBE = """<script>
(function () {
  var errors = [];
  window.addEventListener("error", function (e) {
    var t = e.target;
    errors.push(t && t !== window && t.tagName ? "failed to load " + t.tagName + " " + String(t.src || t.href).slice(0, 80)
                                               : "error: " + e.message);
  }, true);
  ["error", "warn", "log", "info", "debug"].forEach(function (level) {
    console[level] = function () { errors.push("console." + level + ": " + Array.prototype.join.call(arguments, " ")); };
  });
  window.addEventListener("load", function () {
    var imgs = Array.prototype.map.call(document.images, function (i) {
      return {alt: i.alt, complete: i.complete, width: i.naturalWidth, height: i.naturalHeight};
    });
    var links = Array.prototype.map.call(document.querySelectorAll("a[href^='#']"), function (a) {
      var id = decodeURIComponent(a.getAttribute("href").slice(1));
      return {href: a.getAttribute("href"), nav: !!a.closest("nav"), resolves: !!document.getElementById(id)};
    });
    // a table whose body rows do not have its header's number of cells is malformed
    var tables = Array.prototype.map.call(document.querySelectorAll("table"), function (t) {
      var head = t.tHead ? t.tHead.rows[0].cells.length : null;
      var rows = t.tBodies.length ? Array.prototype.map.call(t.tBodies[0].rows, function (r) { return r.cells.length; }) : [];
      return {caption: t.caption ? t.caption.textContent.slice(0, 60) : "", head: head, rows: rows};
    });
    var pre = document.createElement("pre");
    pre.id = "%s";
    pre.textContent = JSON.stringify({images: imgs, links: links, tables: tables, errors: errors});
    document.body.appendChild(pre);
  });
})();
</script>""" % _FINDINGS_ID

_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-extensions")


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def chromium() -> str:
    exe = _chromium()
    if exe is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is not installed: CI must check the report in a browser (.ci/run installs it)")
        pytest.skip("chromium is not installed (apt-get install chromium); CI installs it and runs this test")
    return exe


def _run(exe: str, tmp: Path, *args: str) -> subprocess.CompletedProcess:
    profile = tmp / "profile"
    profile.mkdir(exist_ok=True)
    return subprocess.run([exe, *_FLAGS, f"--user-data-dir={profile}", *args], capture_output=True, text=True,
                          timeout=180, check=False)


def _probe(exe: str, page: Path, tmp: Path) -> tuple[dict, str]:
    """The probe's findings on ``page`` (loaded from a copy with the probe first in its head) and
    the page's console lines in Chromium's log."""
    text = page.read_text(encoding="utf-8")
    assert "<head>" in text
    probed = tmp / ("probed-" + page.name)
    probed.write_text(text.replace("<head>", "<head>" + _PROBE, 1), encoding="utf-8")
    done = _run(exe, tmp, "--enable-logging=stderr", "--v=0", "--virtual-time-budget=10000", "--dump-dom",
                probed.as_uri())
    assert done.returncode == 0, done.stderr[-2000:]
    m = re.search(r'<pre id="%s">(.*?)</pre>' % _FINDINGS_ID, done.stdout, re.S)
    assert m, "the probe wrote no findings: the page did not load\n" + done.stderr[-2000:]
    console = [line for line in done.stderr.splitlines() if ":CONSOLE" in line]
    return json.loads(html_lib.unescape(m.group(1))), "\n".join(console)


@pytest.fixture(scope="module")
def report_page(paper_report) -> Path:
    rc, out = paper_report
    assert rc == 0
    return out / "index.html"


@pytest.fixture(scope="module")
def findings(chromium, report_page, tmp_path_factory) -> tuple[dict, str]:
    return _probe(chromium, report_page, tmp_path_factory.mktemp("chromium"))


def test_every_image_decodes(findings, report_page):
    found, _ = findings
    n_img = report_page.read_text(encoding="utf-8").count("<img ")
    assert n_img >= 10 and len(found["images"]) == n_img
    bad = [i["alt"] for i in found["images"] if not (i["complete"] and i["width"] > 0 and i["height"] > 0)]
    assert bad == []


def test_no_console_messages_or_errors(findings):
    found, console = findings
    assert found["errors"] == []
    assert console == ""


def test_contents_and_summary_links_land_on_the_page(findings):
    found, _ = findings
    links = found["links"]
    nav = [a for a in links if a["nav"]]
    assert len(nav) == len(report.section_modules())           # one contents entry per section
    # the summary links its rows and the required checks to their sections
    assert len(links) - len(nav) >= len(report.section_modules())
    assert [a["href"] for a in links if not a["resolves"]] == []


def test_every_table_row_has_its_header_s_cells(findings):
    found, _ = findings
    assert len(found["tables"]) >= 20
    bad = [t["caption"] for t in found["tables"] if t["head"] is None or not t["rows"]
           or any(n != t["head"] for n in t["rows"])]
    assert bad == []


def test_page_prints_to_pdf(chromium, report_page, tmp_path):
    pdf = tmp_path / "report.pdf"
    done = _run(chromium, tmp_path, "--no-pdf-header-footer", f"--print-to-pdf={pdf}", report_page.as_uri())
    assert done.returncode == 0, done.stderr[-2000:]
    data = pdf.read_bytes()
    assert data.startswith(b"%PDF") and len(data) > 100_000            # the figures are in it
    assert data.count(b"/Type /Page") - data.count(b"/Type /Pages") >= 5


def test_the_probe_sees_broken_images_links_and_console_errors(chromium, tmp_path):
    """The checks above can fail: a page with each fault is reported with each."""
    broken = tmp_path / "broken.html"
    broken.write_text("<!DOCTYPE html><html><head><meta charset='utf-8'></head><body>"
                      "<nav><a href='#here'>ok</a><a href='#nowhere'>dangling</a></nav><h2 id='here'>x</h2>"
                      "<img alt='undecodable' src='data:image/png;base64,AAAA'>"
                      "<table><thead><tr><th>a</th><th>b</th></tr></thead><tbody><tr><td>1</td></tr></tbody></table>"
                      "<script>console.error('boom')</script></body></html>", encoding="utf-8")
    found, console = _probe(chromium, broken, tmp_path)
    assert [i["alt"] for i in found["images"] if i["width"] == 0] == ["undecodable"]
    assert [a["href"] for a in found["links"] if not a["resolves"]] == ["#nowhere"]
    assert "console.error: boom" in found["errors"]
    assert any("failed to load IMG" in e for e in found["errors"])
    assert found["tables"] == [{"caption": "", "head": 2, "rows": [1]}]
