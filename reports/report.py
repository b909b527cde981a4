"""The HTML design report: one self-contained page built from ``reports.sections``.

Each section computes a typed result from the robot (``compute``) and renders it from its
template (``render``); the summary is computed last from the other sections' results and shown
first, with the report's required checks. Figures are embedded as PNG data URIs so the page
stands alone.

A section that raises does not stop the report: the page shows its error in its place, and the
summary lists it. The page holds no clock time unless asked (``stamp``, ``timings``): the same
robot gives the same bytes.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import time
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, Callable

from markupsafe import Markup

import linmodel

from . import background
from .output import check_report_dir, report_dir
from .progress import Progress
from .sections import certify as certify_section
from .sections import contact as contact_section
from .sections import cooperative as cooperative_section
from .sections import dynamics as dynamics_section
from .sections import linear as linear_section
from .sections import mpc as mpc_section
from .sections import robot as robot_section
from .sections import summary as summary_section
from .sections import table2 as table2_section
from .sections import tuning as tuning_section
from .sections import zmp as zmp_section
from .templating import render

__all__ = ["ReportResults", "RequiredCheck", "Page", "Drafts", "compute_report", "draw_sections", "build_page",
           "render_report", "write_report", "section_modules", "report_time", "report_progress"]

#: Seconds each section's computation takes on the paper's robot (two cores), for the time left;
#: the certificate's and the MPC's in one process (no background).
EXPECTED_S = {robot_section: 0.05, dynamics_section: 0.1, linear_section: 0.9, table2_section: 5.2,
              certify_section: 8.3, zmp_section: 0.3, contact_section: 1.8, cooperative_section: 1.8,
              summary_section: 0.01, tuning_section: 1.1, mpc_section: 7.0}
#: With the background: the MPC's stage runs twice here (its last Table 2 case, 2 s, then the
#: merge of its runs, at once): about a second each.
_MPC_HERE_S = 1.0
DRAW_STAGE, WRITE_STAGE = "drawing the figures", "writing"
EARLY_DRAW_STAGE = "drawing the figures of the sections above"
_DRAW_S, _WRITE_S = 4.0, 0.05
#: With the background: the report's own figures drawn while it computes, then the rest.
_EARLY_DRAW_S, _LATE_DRAW_S = 3.9, 0.9
#: Seconds the report waits for its background sections after its own (they take less).
_WAIT_S = 0.5

#: How long an error message may be on the page.
_ERROR_CHARS = 400


@dataclass(frozen=True)
class ReportResults:
    """Every section's result for one robot (None: it raised, see ``failures``), and the seconds
    each took to compute."""

    robot: linmodel.Robot
    source: str
    summary: summary_section.SummarySection | None
    parameters: robot_section.RobotSection | None
    dynamics: dynamics_section.DynamicsSection | None
    linear: linear_section.LinearSection | None
    table2: table2_section.Table2Section | None
    certify: certify_section.CertifySection | None
    zmp: zmp_section.ZmpSection | None
    contact: contact_section.ContactSection | None
    cooperative: cooperative_section.CooperativeSection | None
    seconds: dict[str, float]           # by section module name
    failures: dict[str, str]            # by section module name: "ErrorType: message"
    quick: bool = False                 # ``ddc report --quick``: coarser grids, fewer seeds and trials
    tuning: tuning_section.TuningSection | None = None   # Table 1's gains against the tuned ones
    mpc: mpc_section.MpcSection | None = None            # the MPC beside DDC

    def by_section(self) -> list[tuple[ModuleType, Any]]:
        """``(section module, its result)`` in the page's order."""
        pairs = [(summary_section, self.summary), (robot_section, self.parameters),
                 (dynamics_section, self.dynamics), (linear_section, self.linear), (table2_section, self.table2),
                 (certify_section, self.certify), (zmp_section, self.zmp), (contact_section, self.contact),
                 (cooperative_section, self.cooperative), (tuning_section, self.tuning), (mpc_section, self.mpc)]
        return sorted(pairs, key=lambda p: p[0].ORDER)


@dataclass(frozen=True)
class RequiredCheck:
    """A check the exit status of ``ddc report`` depends on: the verdict the matching command
    (``ddc certify``, ``ddc zmp``, ``ddc insert``) would give on the report's run."""

    name: str
    section: str                        # the title of the section that shows it
    passed: bool
    detail: str = ""


@dataclass(frozen=True)
class Page:
    """The report's HTML, its required checks, and the sections that could not be computed or
    drawn (``(title, error)``)."""

    html: str
    checks: tuple[RequiredCheck, ...]
    errors: tuple[tuple[str, str], ...]

    @property
    def passed(self) -> bool:
        """Every section computed and every required check passed."""
        return not self.errors and all(c.passed for c in self.checks)


def section_modules() -> list[ModuleType]:
    """The section modules in the page's order (``ORDER``)."""
    mods = [summary_section, robot_section, dynamics_section, linear_section, table2_section,
            certify_section, zmp_section, contact_section, cooperative_section, tuning_section, mpc_section]
    return sorted(mods, key=lambda m: m.ORDER)


def report_progress(enabled: bool = True) -> Progress:
    """The progress bar of a whole report: every section, the figures, the write (the sections
    computed in the background, :mod:`reports.background`, as the wait for them at the end)."""
    later = background.SECTIONS if background.available() else ()
    stages = [(m.TITLE, EXPECTED_S[m]) for m in section_modules() if m is not summary_section and m not in later]
    if later:
        stages += [(mpc_section.TITLE, _MPC_HERE_S), (EARLY_DRAW_STAGE, _EARLY_DRAW_S),
                   (background.waiting_stage(), _WAIT_S)]
    stages += [(summary_section.TITLE, EXPECTED_S[summary_section]), (DRAW_STAGE, _LATE_DRAW_S if later else _DRAW_S),
               (WRITE_STAGE, _WRITE_S)]
    return Progress("report", stages, enabled=enabled)


def _describe(e: BaseException) -> str:
    text = " ".join(str(e).split()) or "(no message)"
    text = text if len(text) <= _ERROR_CHARS else text[:_ERROR_CHARS - 3] + "..."
    return f"{type(e).__name__}: {text}"


class _Runner:
    """Runs the sections' computations: times each, keeps its failure instead of raising, shows progress."""

    def __init__(self, progress: Progress | None) -> None:
        self.seconds: dict[str, float] = {}
        self.failures: dict[str, str] = {}
        self.drawn: dict[str, tuple[dict, dict]] = {}     # entries drawn in the background, with their errors
        self.progress = progress or Progress("report", (), enabled=False)

    def run(self, module: ModuleType, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        name = module.__name__
        if name in self.failures:       # a section fails once (dynamics: the derivation, then the section)
            return None
        t0 = time.perf_counter()
        with self.progress.stage(module.TITLE):
            try:
                return fn(*args, **kwargs)
            except Exception as e:  # noqa: BLE001  a section must never stop the report
                self.failures[name] = _describe(e)
                return None
            finally:
                self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - t0


def compute_report(robot: linmodel.Robot, robot_source: str = "", progress: Progress | None = None,
                   quick: bool = False,
                   while_waiting: Callable[[list[tuple[ModuleType, Any]], dict, dict], None] | None = None,
                   drawer: Callable[[ModuleType, Any, dict], tuple[dict, dict]] | None = None,
                   drawn: dict | None = None) -> ReportResults:
    """Every section's result, computed now from ``robot`` (the dynamics derived once); a section
    that raises has result None and its error in ``failures``. ``quick``: the sections' coarser
    grids, fewer seeds and trials (each section's text quotes what it used). The sections that
    need only the robot run beside the others where two cores allow (:mod:`reports.background`);
    ``while_waiting(pairs, seconds, failures)`` is called with this process's sections (``(module,
    result)``, the seconds and failures so far) before the report waits for those; ``drawer``
    draws the background's :data:`reports.background.DRAWN_THERE` sections there, their ``(page
    entry, errors)`` put into ``drawn`` by module name."""
    tm = _Runner(progress)
    started = background.start(robot, quick, _Runner, drawer)
    params = tm.run(robot_section, robot_section.compute, robot, robot_source)
    dyn = tm.run(dynamics_section, linmodel.derive, robot)
    dynamics = tm.run(dynamics_section, dynamics_section.compute, robot, dyn)
    linear = tm.run(linear_section, linear_section.compute, robot, quick=quick)
    table2 = tm.run(table2_section, table2_section.compute, robot, quick=quick)
    zmp = tm.run(zmp_section, zmp_section.compute, robot, dyn)
    contact = tm.run(contact_section, contact_section.compute, robot, quick=quick)
    coop = tm.run(cooperative_section, cooperative_section.compute, robot)
    tuning = tm.run(tuning_section, tuning_section.compute, robot, table2=not quick,
                    own_table2=None if table2 is None else table2.table2)
    last_case = tm.run(mpc_section, background.mpc_last_case, robot, quick)
    if while_waiting is not None:
        while_waiting([(robot_section, params), (dynamics_section, dynamics), (linear_section, linear),
                       (table2_section, table2), (zmp_section, zmp), (contact_section, contact),
                       (cooperative_section, coop), (tuning_section, tuning)], tm.seconds, tm.failures)
    later = background.finish(started, robot, quick, tm)
    if drawn is not None:
        drawn.update(tm.drawn)
    certify = later[certify_section.__name__]
    rest = later[mpc_section.__name__]
    runs = rest.merged(last_case) if rest is not None and last_case is not None else None
    mpc = tm.run(mpc_section, mpc_section.compute, robot, table2=table2, zmp=zmp, dynamics=dyn, quick=quick,
                 runs=runs)     # None only where a share failed: the section then stays failed
    summary = tm.run(summary_section, summary_section.compute, linear=linear, table2=table2, certify=certify,
                     zmp=zmp, contact=contact, cooperative=coop)
    return ReportResults(robot, robot_source, summary, params, dynamics, linear, table2, certify, zmp, contact,
                         coop, tm.seconds, tm.failures, quick=quick, tuning=tuning, mpc=mpc)


def required_checks(results: ReportResults) -> tuple[RequiredCheck, ...]:
    """The verdicts of the report's runs that decide its exit status (sections that computed)."""
    checks = []
    if results.certify is not None:
        cert = results.certify.certificate
        checks.append(RequiredCheck("Stability certificate: every required check passes", certify_section.TITLE,
                                    cert.passed, ", ".join(c.name for c in cert.failed())))
    if results.zmp is not None:
        z = results.zmp
        checks.append(RequiredCheck("Static ZMP at the nominal pose inside the footprint (no tip-over at rest)",
                                    zmp_section.TITLE, z.static_inside,
                                    "" if z.static_inside else f"static ZMP {z.static_zmp_m:.3f} m, footprint "
                                    f"[{z.static_footprint[0]:g}, {z.static_footprint[1]:g}] m"))
        checks.append(RequiredCheck("ZMP inside the footprint with the tip-over filter", zmp_section.TITLE,
                                    bool(results.zmp.scenario.inside_with_filter)))
    coop = results.cooperative
    if coop is not None and coop.runs is not None:
        ok = bool(coop.runs.summary()["with_ddc"]["success"])
        checks.append(RequiredCheck("Cooperative insertion with DDC succeeds", cooperative_section.TITLE, ok))
    elif coop is not None and coop.out_of_reach:     # the arm is of the modelled kind but cannot reach the stage
        checks.append(RequiredCheck("Cooperative insertion with DDC succeeds", cooperative_section.TITLE, False,
                                    "out of reach"))
    return tuple(checks)


def _section_errors(failures: dict[str, str], cooperative: Any) -> dict[str, str]:
    """Errors by section module name: those raised, and the cooperative run's own (it keeps it)."""
    errors = dict(failures)
    if cooperative is not None and cooperative.runs is None and not cooperative.not_applicable:
        errors.setdefault(cooperative_section.__name__, cooperative.error or "the simulation failed")
    return errors


def _without_clock(result: Any) -> Any:
    """The result less its clock times (the Table 2 sweep's seconds, the insertion runs' wall
    time; a NaN time is not shown), so that a page depends on its robot alone."""
    nan = float("nan")
    if isinstance(result, table2_section.Table2Section):
        return dataclasses.replace(result, seconds=nan)
    if isinstance(result, mpc_section.MpcSection):
        return mpc_section.without_clock(result)
    if isinstance(result, cooperative_section.CooperativeSection) and result.runs is not None:
        runs = result.runs
        return dataclasses.replace(result, runs=dataclasses.replace(
            runs, with_ddc=dataclasses.replace(runs.with_ddc, wall_s=nan),
            without_ddc=dataclasses.replace(runs.without_ddc, wall_s=nan)))
    return result


def _draw(mod: ModuleType, result: Any, seconds_by_section: dict[str, float], timings: bool,
          errors: dict[str, str]) -> dict:
    """One section's entry of the page: its HTML, or the error that stopped it; with ``timings``
    the seconds it took (computed and drawn)."""
    body, t0 = None, time.perf_counter()
    if result is not None:
        try:
            # rendered (escaped) by the section's own template
            body = Markup(mod.render(result if timings else _without_clock(result)))
        except Exception as e:  # noqa: BLE001  a section must never stop the report
            errors[mod.__name__] = _describe(e)
    seconds = seconds_by_section.get(mod.__name__, 0.0) + time.perf_counter() - t0
    return {"title": mod.TITLE, "body": body, "error": errors.get(mod.__name__) if body is None else None,
            "seconds": seconds if timings else None}


@dataclass
class Drafts:
    """Sections drawn before the page is built (:func:`draw_sections`): their entries and errors
    by module name, part of them still being drawn in a forked process."""

    drawn: dict[str, dict]
    errors: dict[str, str]
    far: background.Beside | None = None

    def collect(self) -> "Drafts":
        """Every entry, the forked process's included."""
        if self.far is not None:
            drawn, errors = self.far.result()
            self.drawn.update(drawn)
            self.errors.update(errors)
            self.far = None
        return self


def draw_sections(pairs: list[tuple[ModuleType, Any]], seconds: dict[str, float], errors: dict[str, str],
                  timings: bool) -> Drafts:
    """The page entries of ``pairs`` (``(section module, result)``): those of
    :data:`reports.background.DRAWN_BESIDE` in a forked process (:class:`reports.background.Beside`,
    collected by :meth:`Drafts.collect`), the others here now. ``errors``: the sections' failures
    (an entry shows its section's); a section that fails to draw adds its own."""
    def draw(which: list) -> tuple[dict, dict]:
        errs = dict(errors)
        return {mod.__name__: _draw(mod, result, seconds, timings, errs) for mod, result in which}, errs

    far_pairs = [p for p in pairs if p[0] in background.DRAWN_BESIDE]
    far = background.Beside(lambda: draw(far_pairs)) if far_pairs else None
    drawn, errs = draw([p for p in pairs if p[0] not in background.DRAWN_BESIDE])
    return Drafts(drawn, errs, far)


def build_page(results: ReportResults, stamp: _dt.datetime | None = None, timings: bool = False,
               drafts: Drafts | None = None) -> Page:
    """The page of ``results``: the summary, with the required checks and every section that could
    not be computed or drawn, first. ``stamp``: the time it names (None: none); ``timings``: each
    section's seconds (clock time: two pages of one robot then differ); ``drafts``: sections
    already drawn (:func:`draw_sections`, with the same ``timings``)."""
    errors = _section_errors(results.failures, results.cooperative)
    pairs = [(mod, result) for mod, result in results.by_section() if mod is not summary_section]
    drafts = drafts.collect() if drafts is not None else Drafts({}, {})
    rest = draw_sections([p for p in pairs if p[0].__name__ not in drafts.drawn], results.seconds, errors,
                         timings).collect()
    errors.update(drafts.errors)
    errors.update(rest.errors)
    by_name = {**drafts.drawn, **rest.drawn}
    drawn = {mod: by_name[mod.__name__] for mod, _ in pairs}
    checks = required_checks(results)
    failed = tuple((m.TITLE, errors[m.__name__]) for m in section_modules() if m.__name__ in errors
                   and m is not summary_section)
    summary = _draw(summary_section, results.summary, results.seconds, timings, errors)
    checks_html = Markup(render("checks.html.j2", checks=checks, failed=failed))
    summary["body"] = checks_html + (summary["body"] or "")
    drawn[summary_section] = summary
    errors_shown = tuple((m.TITLE, errors[m.__name__]) for m in section_modules() if m.__name__ in errors)
    html = render("base.html.j2", robot_name=results.robot.name, version=linmodel.__version__,
                  source=results.source or results.robot.name,
                  stamp=stamp.strftime("%Y-%m-%d %H:%M UTC") if stamp is not None else None,
                  sections=[drawn[m] for m in section_modules()], quick=results.quick)
    return Page(html, checks, errors_shown)


def render_report(robot: linmodel.Robot, robot_source: str = "", results: ReportResults | None = None,
                  stamp: _dt.datetime | None = None, timings: bool = False) -> str:
    """The report's HTML (every section computed now from ``robot``, unless ``results`` are given)."""
    return build_page(results or compute_report(robot, robot_source), stamp, timings).html


def report_time(stamp: bool, source_date_epoch: str | None = None) -> _dt.datetime | None:
    """The time the page names: ``SOURCE_DATE_EPOCH``'s (integer seconds since 1970-01-01 UTC, the
    reproducible-builds convention) when set, else now if ``stamp``, else None (no time)."""
    if source_date_epoch is not None and source_date_epoch.strip() != "":
        try:
            return _dt.datetime.fromtimestamp(int(source_date_epoch), _dt.timezone.utc)
        except (ValueError, OverflowError, OSError):
            raise ValueError("SOURCE_DATE_EPOCH must be a whole number of seconds since 1970-01-01 UTC "
                             f"(got {source_date_epoch!r})") from None
    return _dt.datetime.now(_dt.timezone.utc) if stamp else None


def write_report(robot: linmodel.Robot, out_dir: str | Path, robot_source: str = "", *, force: bool = False,
                 stamp: _dt.datetime | None = None, timings: bool = False,
                 progress: Progress | None = None, quick: bool = False) -> tuple[Path, Page]:
    """Write ``out_dir/index.html`` atomically (``reports.output.report_dir``: a new or empty
    folder, or an earlier report with ``force``; checked before anything is computed); ``quick``: see
    :func:`compute_report`.
    Returns the page's path and the page."""
    out_dir = Path(out_dir)
    check_report_dir(out_dir, force)
    progress = progress or Progress("report", (), enabled=False)
    early: list[Drafts] = []

    def draw_early(pairs: list, seconds: dict, failures: dict) -> None:
        # this process's sections drawn while the background ones are computed (two cores kept busy)
        if background.available():
            coop = next((r for m, r in pairs if m is cooperative_section), None)
            with progress.stage(EARLY_DRAW_STAGE):
                early.append(draw_sections(pairs, seconds, _section_errors(failures, coop), timings))

    def draw_there(mod: ModuleType, result: Any, seconds: dict) -> tuple[dict, dict]:
        errors: dict[str, str] = {}
        return _draw(mod, result, seconds, timings, errors), errors

    there: dict[str, tuple[dict, dict]] = {}
    results = compute_report(robot, robot_source, progress, quick, while_waiting=draw_early, drawer=draw_there,
                             drawn=there)
    drafts = early[0] if early else Drafts({}, {})
    for name, (entry, errors) in there.items():
        drafts.drawn[name] = entry
        drafts.errors.update(errors)
    with progress.stage(DRAW_STAGE):
        page = build_page(results, stamp, timings, drafts)
    with progress.stage(WRITE_STAGE), report_dir(out_dir, force) as tmp:
        (tmp / "index.html").write_text(page.html, encoding="utf-8")
    return out_dir / "index.html", page
