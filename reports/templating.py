"""The report's Jinja2 environment: templates in ``reports/templates``, number filters registered once.

Templates hold the prose; every number in them is a field of a section's result, formatted by
one of the filters below (SI values in, the unit of the report's text out).
"""

from __future__ import annotations

import math
from typing import Any

import jinja2

from linmodel.compile import cache_dir

__all__ = ["environment", "render"]


def _num(x: Any, spec: str = ".4g") -> str:
    """``format(x, spec)``; ``None`` -> ``""`` (a table cell left empty), NaN -> ``"n/a"``."""
    if x is None:
        return ""
    return "n/a" if isinstance(x, float) and math.isnan(x) else format(x, spec)


def _mm(x_m: float | None, spec: str = ".3g") -> str:
    """Metres shown in millimetres: a simulated length, so a value that is not finite is a run
    that diverged (``"diverged"``)."""
    if x_m is None:
        return ""
    return format(1e3 * x_m, spec) if math.isfinite(x_m) else "diverged"


def _deg(x_rad: float | None, spec: str = ".1f") -> str:
    """Radians shown in degrees."""
    return "" if x_rad is None else format(math.degrees(x_rad), spec)


def _cell(c: Any) -> str:
    """A table cell as the old report wrote it: floats to 4 significant digits, None empty, NaN
    ``"n/a"`` (a table that knows why says so itself: "diverged", "undefined")."""
    if isinstance(c, float):
        return "n/a" if math.isnan(c) else f"{c:.4g}"
    return "" if c is None else str(c)


def _join(values, spec: str = ".4g", sep: str = ", ") -> str:
    """Numbers formatted one by one and joined."""
    return sep.join(format(v, spec) for v in values)


def _pct(x: float, spec: str = ".0f", sign: str = "") -> str:
    """A fraction shown in percent, followed by ``sign`` (``"%"`` where the text wants it); NaN ->
    ``"n/a"`` (without the sign)."""
    return "n/a" if math.isnan(x) else format(100 * x, spec) + sign


_FILTERS = {"num": _num, "mm": _mm, "deg": _deg, "cell": _cell, "nums": _join, "pct": _pct,
            "sig3": lambda x: _num(x, ".3g")}

_ENV: jinja2.Environment | None = None


class _TemplateCache(jinja2.FileSystemBytecodeCache):
    """Jinja2's compiled templates kept in the package's cache folder (``templates/`` there), keyed
    by each template's source and the Python version: loading one takes a millisecond, compiling
    the report's 13 about 0.45 s. A cache that cannot be written only costs the saving."""

    def dump_bytecode(self, bucket: jinja2.bccache.Bucket) -> None:
        try:
            super().dump_bytecode(bucket)
        except OSError:
            pass


def _bytecode_cache() -> jinja2.BytecodeCache | None:
    folder = cache_dir() / "templates"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    return _TemplateCache(str(folder))


def environment() -> jinja2.Environment:
    """The one environment (package templates, autoescaped HTML, undefined names are errors)."""
    global _ENV
    if _ENV is None:
        # ``*.html.j2`` named: select_autoescape's default ("html", ...) would not match the ".j2".
        env = jinja2.Environment(loader=jinja2.PackageLoader("reports", "templates"),
                                 autoescape=jinja2.select_autoescape(("html", "htm", "xml", "html.j2")),
                                 undefined=jinja2.StrictUndefined, keep_trailing_newline=True,
                                 bytecode_cache=_bytecode_cache())
        env.filters.update(_FILTERS)
        # ``x is nan``: a value that a run could not give (diverged, undefined, not run)
        env.tests["nan"] = lambda x: isinstance(x, float) and math.isnan(x)
        env.globals["nan"] = float("nan")
        _ENV = env
    return _ENV


def render(template: str, **context: Any) -> str:
    """Render ``reports/templates/<template>`` with ``context``."""
    return environment().get_template(template).render(**context)
