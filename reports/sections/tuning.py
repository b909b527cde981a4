"""Report section: Table 1's gains against those ``ddc tune`` found (margins, damping, Bode, Table 2)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources

import numpy as np

import linmodel
from design.simulation.table2 import Table2Result, Table2Scenario, run_table2
from design.tuning import TuningSpec, band_frequencies, evaluate_gains, final_margin, gains_of, linear_design
from design.tuning.linear import Evaluation, Gains

from ..templating import render as _render

ORDER = 42
TITLE = "Gains against the tuning specification (ddc tune)"

#: The shipped result of ``ddc tune`` on the paper's robot (default specification).
TUNED_FILE = "data/tuned_paper_robot.toml"


@dataclass(frozen=True)
class GainSet:
    """One gain set's figures on the linear model, and its Table 2 sweep (None: not run)."""

    label: str
    gains: Gains
    evaluation: Evaluation
    disk_margin: float
    table2: Table2Result | None

    @property
    def torque_3sigma(self) -> tuple[float, ...]:
        """3 sigma of each joint's torque from the sensor noise [N m]."""
        return tuple(3 * float(v) for v in self.evaluation.torque_rms)


@dataclass(frozen=True)
class TuningSection:
    """The robot's gains and (paper's robot) the shipped tuned ones; the default specification."""

    sets: tuple[GainSet, ...]
    band_hz: tuple[float, ...]
    table2_hz: tuple[float, ...]
    spec: TuningSpec
    is_paper_robot: bool


def tuned_paper_robot() -> linmodel.Robot:
    """The shipped robot file ``ddc tune`` wrote for the paper's robot."""
    with resources.as_file(resources.files("linmodel").joinpath(TUNED_FILE)) as path:
        return linmodel.load_robot(path)


def compute(robot: linmodel.Robot, table2: bool = True, own_table2: Table2Result | None = None) -> TuningSection:
    """Both gain sets on the linear model and (``table2``) by Table 2's sweep; ``own_table2``: the
    robot's own sweep when the Table 2 section already ran it (the same scenario)."""
    spec = TuningSpec()
    scenario = Table2Scenario(payload_kg=robot.payload.mass)
    band = band_frequencies(spec, scenario)
    t2 = tuple(f for f in scenario.frequencies_hz if spec.band_hz[0] <= f <= spec.band_hz[1])
    d = linear_design(robot, band, np.array([scenario.x_m, scenario.y_m, math.radians(scenario.pitch_deg)]))
    paper = robot == linmodel.paper_robot()
    robots = [("Table 1's gains" if paper else "the robot file's gains", robot)]
    if paper:
        robots.append(("tuned (ddc tune)", tuned_paper_robot()))
    sets = []
    for label, r in robots:
        g = gains_of(r)
        sweep = None
        if table2:
            sweep = own_table2 if (r is robot and own_table2 is not None) else run_table2(r)
        e = evaluate_gains(d, g)
        # an unstable loop has no disk margin (shown as -1, as the certificate's check does)
        sets.append(GainSet(label, g, e, final_margin(d, g).alpha if e.stable else -1.0, sweep))
    return TuningSection(tuple(sets), tuple(float(f) for f in band), t2, spec, paper)


def render(result: TuningSection) -> str:
    k = [i for i, f in enumerate(result.band_hz) if f in result.table2_hz]
    return _render("tuning.html.j2", r=result, k=k)
