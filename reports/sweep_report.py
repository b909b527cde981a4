"""The sweep report: one HTML page (the style of ``ddc report``) from a sweep's table.

A pass/fail map over two swept parameters (each cell: the share of its variants that pass,
over the other parameters), the distributions of the margins and of DDC's suppression
(histograms), the worst variants with the command that writes each one's robot file
(``ddc sweep SPEC --extract HASH``), and the error rows. Holds no physics: every number is a
column of the table.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .templating import render

__all__ = ["sweep_page", "DISTRIBUTIONS", "WORST_BY"]

#: Columns whose distributions are drawn, when the table has them (prefix match for the suppression).
DISTRIBUTIONS = ("min_stability_margin", "suppression_", "zmp_margin", "margin_static_tip_over",
                 "margin_joint_margins", "margin_coupled_eigenvalues")
#: The worst variants: the first of these columns the table has, smallest first.
WORST_BY = ("zmp_margin", "min_stability_margin", "margin_sampled_eigenvalues")
_MAP_BINS = 10
_WORST = 10
_PER_PREFIX = 5


def _columns(table) -> dict[str, list]:
    return {name: table.column(name).to_pylist() for name in table.column_names}


def _bins(values: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """Each value's cell on one axis: the distinct values of a grid, or 10 bins of samples."""
    uniq = np.unique(values)
    if uniq.size <= 2 * _MAP_BINS:
        return np.searchsorted(uniq, values), [f"{u:.3g}" for u in uniq]
    edges = np.linspace(values.min(), values.max(), _MAP_BINS + 1)
    idx = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, _MAP_BINS - 1)
    return idx, [f"{edges[k]:.3g}-{edges[k + 1]:.3g}" for k in range(_MAP_BINS)]


def pass_map(cols: dict[str, list], x: str, y: str) -> dict[str, Any]:
    """Rows (``y``) x columns (``x``) of ``{"share", "count", "errors"}`` cells."""
    xi, xl = _bins(np.asarray(cols[x], float))
    yi, yl = _bins(np.asarray(cols[y], float))
    cells = [[{"passed": 0, "count": 0, "errors": 0} for _ in xl] for _ in yl]
    for a, b, p, e in zip(xi, yi, cols["passed"] if "passed" in cols else [None] * len(xi), cols["error"]):
        c = cells[b][a]
        c["count"] += 1
        c["errors"] += e is not None
        c["passed"] += bool(p)
    for row in cells:
        for c in row:
            c["share"] = c["passed"] / c["count"] if c["count"] else None
            c["colour"] = _colour(c["share"])
    return {"x": x, "y": y, "x_labels": xl, "y_labels": yl, "rows": cells[::-1], "y_rows": yl[::-1]}


def _colour(share: float | None) -> str:
    if share is None:
        return "#eeeeee"
    r = int(round(225 - 110 * share)), int(round(120 + 110 * share)), 120
    return "#%02x%02x%02x" % r


def _histograms(cols: dict[str, list]) -> list[dict[str, Any]]:
    from .figures import png_data_uri
    from .figures.sweep import histogram_figure
    names = []
    for want in DISTRIBUTIONS:
        found = [c for c in cols if (c == want or (want.endswith("_") and c.startswith(want)))]
        names += found[:_PER_PREFIX]
    out = []
    for name in names[:12]:
        v = np.asarray([x for x in cols[name] if isinstance(x, (int, float)) and math.isfinite(x)], float)
        if v.size == 0:
            continue
        out.append({"name": name, "uri": png_data_uri(histogram_figure(v, name, log=name.startswith("suppression_"))),
                    "min": float(v.min()), "median": float(np.median(v)), "max": float(v.max())})
    return out


def _worst(cols: dict[str, list], keys: tuple[str, ...], spec_path: str) -> dict[str, Any]:
    by = next((c for c in WORST_BY if c in cols), None)
    if by is None:
        return {"by": None, "rows": []}
    order = sorted((v, i) for i, v in enumerate(cols[by]) if isinstance(v, (int, float)) and math.isfinite(v))
    rows = [{"variant": cols["variant"][i], "hash": cols["hash"][i], "value": v,
             "params": [cols[k][i] for k in keys], "passed": (cols.get("passed") or [None] * (i + 1))[i],
             "command": f"ddc sweep {spec_path} --extract {cols['hash'][i]} > robot_{cols['hash'][i][:8]}.toml"}
            for v, i in order[:_WORST]]
    return {"by": by, "rows": rows}


def sweep_page(spec, table, *, map_keys: tuple[str, str] | None = None, version: str = "",
               seconds: float | None = None) -> str:
    """The report's HTML for ``spec`` (a :class:`design.sweep.SweepSpec`) and its ``table``."""
    cols = _columns(table)
    keys = spec.keys
    map_keys = map_keys or ((keys[0], keys[1]) if len(keys) >= 2 else None)
    n = len(cols["variant"])
    passed = sum(1 for p in cols.get("passed", []) if p)
    errors = [(v, h, e) for v, h, e in zip(cols["variant"], cols["hash"], cols["error"]) if e is not None]
    return render("sweep.html.j2", name=spec.name, source=spec.source, base=spec.base_name, version=version,
                  keys=keys, count=n, passed=passed, error_count=len(errors), errors=errors[:20],
                  parameters=[{"key": p.key, "min": float(np.min(spec.points[:, k])),
                               "max": float(np.max(spec.points[:, k])), "distinct": int(np.unique(spec.points[:, k]).size)}
                              for k, p in enumerate(spec.parameters)],
                  analyses=[k for k, v in spec.analyses_json().items() if v is not None],
                  sampling=spec.sampling, pmap=pass_map(cols, *map_keys) if map_keys else None,
                  histograms=_histograms(cols), worst=_worst(cols, keys, spec.source), seconds=seconds)
