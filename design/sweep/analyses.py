"""The sweep's per-variant analyses: ``certify``, ``table2`` and ``zmp`` rows of one robot.

Each function runs the package's own analysis on one robot and flattens what a sweep table
needs into a row of plain numbers (SI units): the certificate's verdict, first failing check and
the margins of its required checks (:func:`design.stability.certify` on an ``n_per_axis`` grid),
Table 2's amplitudes with and without DDC at the chosen frequencies
(:func:`design.simulation.run_table2`, the variant's own payload), the zero-moment point's
extremes in the fast swing (:func:`design.zmp.run_zmp_scenario`). A simulation that diverges
gives non-finite numbers, which the sweep records as an error row.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

import linmodel

__all__ = ["certify_row", "table2_row", "zmp_row"]


def certify_row(robot: linmodel.Robot, cfg) -> dict[str, Any]:
    """``certified``, ``certify_verdict``, ``certify_failed`` and ``margin_<check>`` per required check."""
    from ..stability.certificate import certify
    cert = certify(robot, cfg.n_per_axis, simulations=cfg.simulations, ddc_torque=False,
                   robust=cfg.robust, information=False, seed=0, compiled=cfg.compiled, shared=True)
    row: dict[str, Any] = {"certified": bool(cert.passed), "certify_verdict": cert.verdict,
                           "certify_failed": cert.failed()[0].name if cert.failed() else None}
    for c in cert.checks:
        if c.required:
            row[f"margin_{c.name}"] = float(c.margin)
    return row


def table2_row(robot: linmodel.Robot, cfg) -> dict[str, Any]:
    """``table2_<f>hz_x_mm`` / ``_y_mm`` without and with DDC (``_ddc_``), their reductions."""
    from ..simulation.table2 import Table2Scenario, run_table2
    scenario = Table2Scenario(frequencies_hz=tuple(cfg.frequencies_hz), payload_kg=robot.payload.mass,
                              settle_s=cfg.settle_s, window_s=cfg.window_s)
    result = run_table2(robot, scenario, shared=True)     # one build for every variant of the structure
    row: dict[str, Any] = {}
    worst = 0.0
    for r in result.rows:
        tag = f"table2_{r.frequency_hz:g}hz"
        for key, amp in (("", r.without_ddc), ("_ddc", r.with_ddc)):
            row[f"{tag}{key}_x_mm"] = 1e3 * float(amp.x)
            row[f"{tag}{key}_y_mm"] = 1e3 * float(amp.y)
            worst = max(worst, abs(amp.x), abs(amp.y))
        row[f"{tag}_reduction"] = float(r.reduction)
    row["table2_stable"] = bool(math.isfinite(worst))
    return row


def _zmp_scenario(cfg):
    from ..zmp.filter import ZmpFilterSettings
    from ..zmp.scenario import ZmpScenario
    return ZmpScenario(move_s=cfg.move_s, hold_s=cfg.hold_s, filter=ZmpFilterSettings(backend="auto"))


def prepare_zmp(robot: linmodel.Robot, cfg) -> None:
    """Build (and compile) the ZMP plant and filters that :func:`zmp_row` shares among the variants
    of ``robot``'s structure, so that workers forked afterwards inherit them."""
    from ..zmp import shared_zmp_dynamics, zmp_filter
    from ..zmp.filter import ZmpFilterSettings
    from ..zmp.scenario import _plant_of
    dyn, scenario = shared_zmp_dynamics(robot), _zmp_scenario(cfg)
    _plant_of(dyn, 1.0 / robot.controller.sample_rate_hz, scenario.substeps)
    zmp_filter(dyn, ZmpFilterSettings(margin=0.0, backend=scenario.filter.backend))
    if cfg.filter:
        zmp_filter(dyn, scenario.filter)


def zmp_row(robot: linmodel.Robot, cfg) -> dict[str, Any]:
    """``zmp_min``, ``zmp_max`` [m, world x] without the filter, ``zmp_margin`` to the footprint
    (negative: the robot tips), ``zmp_inside``; with ``filter``: the filtered run's extremes too.
    The plant and the filter are the structure's (:func:`design.zmp.shared_zmp_dynamics`: built and
    compiled once per process), run with the variant's numbers."""
    from ..zmp import shared_zmp_dynamics, zmp_filter
    from ..zmp.point import footprint_world
    from ..zmp.scenario import simulate_zmp
    dyn, scenario = shared_zmp_dynamics(robot), _zmp_scenario(cfg)
    lo, hi = footprint_world(robot)
    run = simulate_zmp(dyn, scenario, None)
    z = np.asarray(run.zmp, float)
    row: dict[str, Any] = {"zmp_min": float(np.min(z)), "zmp_max": float(np.max(z))}
    row["zmp_margin"] = float(min(row["zmp_min"] - lo, hi - row["zmp_max"]))
    row["zmp_inside"] = bool(row["zmp_margin"] >= 0)
    if cfg.filter:
        filtered = simulate_zmp(dyn, scenario, zmp_filter(dyn, scenario.filter))
        zf = np.asarray(filtered.zmp, float)
        row.update({"zmp_filtered_min": float(np.min(zf)), "zmp_filtered_max": float(np.max(zf)),
                    "zmp_infeasible_steps": int(np.sum(filtered.infeasible))})
    return row
