"""Report section: Table 2 by nonlinear simulation, Fig. 13 time plots, DDC sensitivity, 100 Hz limits."""

from __future__ import annotations

import time
from dataclasses import dataclass

import linmodel
from design.simulation.sensitivity import (DdcSensitivity, HighFrequencyLimits, ddc_sensitivity,
                                           high_frequency_limits)
from design.simulation.table2 import Table2Result, Table2Row, Table2Scenario, run_table2

from .. import paper
from ..figures import png_data_uri
from ..figures.table2 import fig13_figure, sensitivity_figure
from ..templating import render as _render

ORDER = 40
TITLE = "Time-domain simulation: Table 2 and Fig. 13 with and without DDC"

#: Sensitivity grid (reduced for the report's time budget; the CLI runs the same functions).
NOISE_SCALES = (0.0, 1.0, 3.0, 10.0, 30.0)
MASS_ERRORS = (-0.2, -0.1, 0.0, 0.1, 0.2)
SENS_HZ = 0.5
#: Where DDC's limits are shown [Hz] (Table 2's last row).
LIMITS_HZ = 100.0
#: ``ddc report --quick``: a coarser sensitivity grid, fewer seeds and a shorter fit window for the forced
#: response (the page says so: its tables quote the seeds and the window).
QUICK_NOISE_SCALES = (0.0, 1.0, 10.0)
QUICK_MASS_ERRORS = (-0.2, 0.0, 0.2)
QUICK_SEEDS = 2
#: Table 2's frequencies less 0.1 Hz (Fig. 13 needs 0.06 and 0.5 Hz, the acceptance 0.5 and 1 Hz, the limits 100 Hz).
QUICK_FREQUENCIES_HZ = (0.06, 0.5, 1.0, 100.0)
QUICK_FIT_WINDOW_S = 8.0
#: Processes for the forced response (without and with DDC at once; the same numbers as one).
REPORT_JOBS = 2
#: Frequencies of the acceptance check [Hz] and the reduction it asks for there.
ACCEPT_HZ = (0.5, 1.0)
ACCEPT_REDUCTION = 10.0


@dataclass(frozen=True)
class Table2Section:
    """The Table 2 sweep, the residual's sensitivity and DDC's limits at 100 Hz."""

    table2: Table2Result
    seconds: float                      # the sweep's wall time incl. compilation (nan: given)
    sensitivity: DdcSensitivity
    limits: HighFrequencyLimits
    paper_rows: tuple[dict | None, ...]  # Table 2's row beside each of ours
    accepted: tuple[Table2Row, ...]     # the rows at ACCEPT_HZ
    passed: bool                        # every accepted row reduced >= ACCEPT_REDUCTION
    high_row: Table2Row | None          # the row at LIMITS_HZ
    energy_residual_max: float
    is_paper_robot: bool
    paper_range: tuple[float, float]
    accept_reduction: float = ACCEPT_REDUCTION


def scenario(quick: bool = False) -> Table2Scenario:
    """The section's Table 2 scenario (``quick``: ``QUICK_FREQUENCIES_HZ``, ``QUICK_SEEDS`` seeds,
    a ``QUICK_FIT_WINDOW_S`` fit window)."""
    if quick:
        return Table2Scenario(frequencies_hz=QUICK_FREQUENCIES_HZ, seeds=QUICK_SEEDS, fit_window_s=QUICK_FIT_WINDOW_S)
    return Table2Scenario()


def compute(robot: linmodel.Robot, table2: Table2Result | None = None, quick: bool = False) -> Table2Section:
    """``table2``: a sweep already run (its 0.5 and 0.06 Hz rows keeping their time series);
    ``quick``: ``QUICK_FREQUENCIES_HZ``, ``QUICK_SEEDS`` seeds, a ``QUICK_FIT_WINDOW_S`` fit window
    and the coarser sensitivity grid."""
    seconds = float("nan")
    if table2 is None:
        t0 = time.perf_counter()
        table2 = run_table2(robot, scenario(quick), keep={0.5, 0.06}, forced=True, n_jobs=REPORT_JOBS)
        seconds = time.perf_counter() - t0
    noise, mass = (QUICK_NOISE_SCALES, QUICK_MASS_ERRORS) if quick else (NOISE_SCALES, MASS_ERRORS)
    r, sc = table2.robot, table2.scenario
    accepted = tuple(row for row in table2.rows if row.frequency_hz in ACCEPT_HZ)
    return Table2Section(
        table2=table2, seconds=seconds,
        sensitivity=ddc_sensitivity(r, sc, SENS_HZ, noise, mass),
        limits=high_frequency_limits(r, sc, LIMITS_HZ),
        paper_rows=tuple(paper.table2_row(row.frequency_hz) for row in table2.rows),
        accepted=accepted, passed=all(row.reduction >= ACCEPT_REDUCTION for row in accepted),
        high_row=next((x for x in table2.rows if x.frequency_hz == LIMITS_HZ), None),
        energy_residual_max=max(max(x.without_ddc.energy_residual, x.with_ddc.energy_residual)
                                for x in table2.rows),
        is_paper_robot=robot == linmodel.paper_robot(), paper_range=paper.table2_reduction_range())


def _paper_without_mm(f: float, axis: str) -> float | None:
    return paper.table2_amplitude_mm(f, "without_ddc", axis)


def render(result: Table2Section) -> str:
    return _render("table2.html.j2", r=result, t2=result.table2, sc=result.table2.scenario,
                   robot=result.table2.robot, sens=result.sensitivity, lim=result.limits,
                   fig13_png=png_data_uri(fig13_figure(result.table2, _paper_without_mm if result.is_paper_robot
                                                       else lambda f, axis: None)),
                   sens_png=png_data_uri(sensitivity_figure(result.sensitivity)))
