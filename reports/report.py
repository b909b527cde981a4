"""The HTML design report: one self-contained page built from ``reports.sections``.

Each section module computes what it shows in this run, from the robot it is
given; figures are embedded as PNG data URIs so the page stands alone.
"""

from __future__ import annotations

import base64
import datetime as _dt
import functools
import html
import importlib
import io
import pkgutil
import time
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

import linmodel

from . import sections
from .output import atomic_dir

__all__ = ["ReportContext", "write_report", "render_report", "section_modules"]


class ReportContext:
    """What a section gets: the robot, its derived dynamics (built once), and HTML helpers."""

    def __init__(self, robot: linmodel.Robot, robot_source: str = ""):
        self.robot = robot
        self.robot_source = robot_source
        self.cache: dict[str, Any] = {}   # results shared between sections of one run

    @functools.cached_property
    def dynamics(self) -> linmodel.Dynamics:
        return linmodel.derive(self.robot)

    # -- HTML helpers --------------------------------------------------------
    @staticmethod
    def esc(text: Any) -> str:
        return html.escape(str(text))

    @staticmethod
    def figure(fig: Any, alt: str = "") -> str:
        """Embed a matplotlib figure as a PNG data URI (and close it)."""
        import matplotlib.pyplot as plt
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
        plt.close(fig)
        data = base64.b64encode(buf.getvalue()).decode("ascii")
        return f'<figure><img alt="{html.escape(alt)}" src="data:image/png;base64,{data}"></figure>'

    @staticmethod
    def table(header: Sequence[str], rows: Iterable[Sequence[Any]], caption: str = "") -> str:
        head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
        body = "".join("<tr>" + "".join(f"<td>{html.escape(_cell(c))}</td>" for c in r) + "</tr>" for r in rows)
        cap = f"<caption>{html.escape(caption)}</caption>" if caption else ""
        return f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"

    @staticmethod
    def matrix(M: np.ndarray, labels: Sequence[str] | None = None, fmt: str = "{:.4g}",
               col_labels: Sequence[str] | None = None) -> str:
        M = np.atleast_2d(np.asarray(M, dtype=float))
        cols = col_labels or labels or [str(j) for j in range(M.shape[1])]
        head = "<th></th>" + "".join(f"<th>{html.escape(c)}</th>" for c in cols)
        rows = []
        for i, row in enumerate(M):
            name = labels[i] if labels else str(i)
            rows.append(f"<tr><th>{html.escape(name)}</th>" + "".join(
                f"<td>{fmt.format(v)}</td>" for v in row) + "</tr>")
        return f'<table class="matrix"><thead><tr>{head}</tr></thead><tbody>{"".join(rows)}</tbody></table>'


def _cell(c: Any) -> str:
    if isinstance(c, float):
        return f"{c:.4g}"
    return "" if c is None else str(c)


def section_modules() -> list[Any]:
    mods = [importlib.import_module(f"{sections.__name__}.{m.name}")
            for m in pkgutil.iter_modules(sections.__path__)]
    return sorted(mods, key=lambda m: m.ORDER)


_CSS = """
body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222;line-height:1.45}
h1{border-bottom:2px solid #345}h2{border-bottom:1px solid #ccc;margin-top:2em}
table{border-collapse:collapse;margin:1em 0;font-size:0.92em}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}
th{background:#f2f4f7}caption{caption-side:top;text-align:left;font-weight:600;padding-bottom:4px}
table.matrix td{font-family:monospace}figure{margin:1em 0}img{max-width:100%}
.how{color:#555;font-size:0.92em;border-left:3px solid #9ab;padding-left:0.8em}
.pass{color:#176317;font-weight:600}.fail{color:#a11;font-weight:600}nav li{margin:2px 0}
"""


def render_report(robot: linmodel.Robot, robot_source: str = "") -> str:
    """The report's HTML (every section computed now, from ``robot``)."""
    ctx = ReportContext(robot, robot_source)
    mods = section_modules()
    bodies: dict[str, tuple[str, float]] = {}
    # A section with BUILD_LAST (the summary) is built after the others, from their results.
    for mod in sorted(mods, key=lambda m: (getattr(m, "BUILD_LAST", False), m.ORDER)):
        t0 = time.perf_counter()
        body = mod.build(ctx)
        bodies[mod.__name__] = (body, time.perf_counter() - t0)
    parts, toc = [], []
    for i, mod in enumerate(mods, start=1):
        body, dt = bodies[mod.__name__]
        anchor = f"s{i}"
        toc.append(f'<li><a href="#{anchor}">{html.escape(mod.TITLE)}</a></li>')
        parts.append(f'<section id="{anchor}"><h2>{i}. {html.escape(mod.TITLE)}</h2>{body}'
                     f'<p class="how">Section computed in {dt:.2f} s by this run.</p></section>')
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>ddc report: {html.escape(robot.name)}</title>"
            f"<style>{_CSS}</style></head><body><h1>Design report: {html.escape(robot.name)}</h1>"
            f"<p>mobile-ddc {linmodel.__version__}; robot: {html.escape(robot_source or robot.name)}; "
            f"generated {stamp}. Every number and figure below was computed by this run.</p>"
            f"<nav><ol>{''.join(toc)}</ol></nav>{''.join(parts)}</body></html>")


def write_report(robot: linmodel.Robot, out_dir: str | Path, robot_source: str = "") -> Path:
    """Write ``out_dir/index.html`` atomically; returns its path."""
    import matplotlib
    matplotlib.use("Agg")
    page = render_report(robot, robot_source)
    out_dir = Path(out_dir)
    with atomic_dir(out_dir) as tmp:
        (tmp / "index.html").write_text(page, encoding="utf-8")
    return out_dir / "index.html"
