"""The HTML design report: one self-contained page built from ``reports.sections``.

Each section computes a typed result from the robot (``compute``) and renders it from its
template (``render``); the summary is computed last from the other sections' results and shown
first. Figures are embedded as PNG data URIs so the page stands alone.
"""

from __future__ import annotations

import datetime as _dt
import time
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, Callable

from markupsafe import Markup

import linmodel

from .output import atomic_dir
from .sections import certify as certify_section
from .sections import contact as contact_section
from .sections import cooperative as cooperative_section
from .sections import dynamics as dynamics_section
from .sections import linear as linear_section
from .sections import robot as robot_section
from .sections import summary as summary_section
from .sections import table2 as table2_section
from .sections import zmp as zmp_section
from .templating import render

__all__ = ["ReportResults", "compute_report", "render_report", "write_report", "section_modules"]


@dataclass(frozen=True)
class ReportResults:
    """Every section's result for one robot, and the seconds each took to compute."""

    robot: linmodel.Robot
    source: str
    summary: summary_section.SummarySection
    parameters: robot_section.RobotSection
    dynamics: dynamics_section.DynamicsSection
    linear: linear_section.LinearSection
    table2: table2_section.Table2Section
    certify: certify_section.CertifySection
    zmp: zmp_section.ZmpSection
    contact: contact_section.ContactSection
    cooperative: cooperative_section.CooperativeSection
    seconds: dict[str, float]           # by section module name

    def by_section(self) -> list[tuple[ModuleType, Any]]:
        """``(section module, its result)`` in the page's order."""
        pairs = [(summary_section, self.summary), (robot_section, self.parameters),
                 (dynamics_section, self.dynamics), (linear_section, self.linear), (table2_section, self.table2),
                 (certify_section, self.certify), (zmp_section, self.zmp), (contact_section, self.contact),
                 (cooperative_section, self.cooperative)]
        return sorted(pairs, key=lambda p: p[0].ORDER)


def section_modules() -> list[ModuleType]:
    """The section modules in the page's order (``ORDER``)."""
    mods = [summary_section, robot_section, dynamics_section, linear_section, table2_section,
            certify_section, zmp_section, contact_section, cooperative_section]
    return sorted(mods, key=lambda m: m.ORDER)


class _Timer:
    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    def run(self, module: ModuleType, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        out = fn(*args, **kwargs)
        self.seconds[module.__name__] = self.seconds.get(module.__name__, 0.0) + time.perf_counter() - t0
        return out


def compute_report(robot: linmodel.Robot, robot_source: str = "") -> ReportResults:
    """Every section's result, computed now from ``robot`` (the dynamics derived once)."""
    tm = _Timer()
    params = tm.run(robot_section, robot_section.compute, robot, robot_source)
    dyn = tm.run(dynamics_section, linmodel.derive, robot)
    dynamics = tm.run(dynamics_section, dynamics_section.compute, robot, dyn)
    linear = tm.run(linear_section, linear_section.compute, robot)
    table2 = tm.run(table2_section, table2_section.compute, robot)
    certify = tm.run(certify_section, certify_section.compute, robot)
    zmp = tm.run(zmp_section, zmp_section.compute, robot, dyn)
    contact = tm.run(contact_section, contact_section.compute, robot)
    coop = tm.run(cooperative_section, cooperative_section.compute, robot)
    summary = tm.run(summary_section, summary_section.compute, linear=linear, table2=table2, certify=certify,
                     zmp=zmp, contact=contact, cooperative=coop)
    return ReportResults(robot, robot_source, summary, params, dynamics, linear, table2, certify, zmp, contact,
                         coop, tm.seconds)


def render_report(robot: linmodel.Robot, robot_source: str = "", results: ReportResults | None = None) -> str:
    """The report's HTML (every section computed now from ``robot``, unless ``results`` are given)."""
    results = results or compute_report(robot, robot_source)
    sections = []
    for mod, result in results.by_section():
        t0 = time.perf_counter()
        body = Markup(mod.render(result))   # rendered (escaped) by the section's own template
        sections.append({"title": mod.TITLE, "body": body,
                         "seconds": results.seconds.get(mod.__name__, 0.0) + time.perf_counter() - t0})
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    return render("base.html.j2", robot_name=robot.name, version=linmodel.__version__,
                  source=robot_source or robot.name, stamp=stamp, sections=sections)


def write_report(robot: linmodel.Robot, out_dir: str | Path, robot_source: str = "") -> Path:
    """Write ``out_dir/index.html`` atomically; returns its path."""
    page = render_report(robot, robot_source)
    out_dir = Path(out_dir)
    with atomic_dir(out_dir) as tmp:
        (tmp / "index.html").write_text(page, encoding="utf-8")
    return out_dir / "index.html"
