"""Report section: the zero-moment point (Eq. 20) of a fast swing, without and with the QP filter."""

from __future__ import annotations

from dataclasses import dataclass

import linmodel
from design.zmp.scenario import ZmpScenarioResult, run_zmp_scenario

from ..figures import png_data_uri
from ..figures.zmp import zmp_figure
from ..templating import render as _render

ORDER = 60
TITLE = "Tip-over: the zero-moment point and the QP filter (Eq. 20)"


@dataclass(frozen=True)
class ZmpSection:
    """The swing without and with the filter; ``summary`` is ``ddc zmp --json``'s structure."""

    scenario: ZmpScenarioResult
    summary: dict
    start_rad: tuple[float, ...]        # the swing's reference at its start and end
    goal_rad: tuple[float, ...]
    payload_kg: float
    sample_rate_hz: float
    is_paper_robot: bool


def compute(robot: linmodel.Robot, dynamics: linmodel.Dynamics | None = None) -> ZmpSection:
    res = run_zmp_scenario(dynamics or linmodel.derive(robot))
    ref = res.without_filter.ref
    return ZmpSection(scenario=res, summary=res.summary(), start_rad=tuple(float(x) for x in ref[0]),
                      goal_rad=tuple(float(x) for x in ref[-1]), payload_kg=robot.payload.mass,
                      sample_rate_hz=robot.controller.sample_rate_hz, is_paper_robot=robot == linmodel.paper_robot())


def render(result: ZmpSection) -> str:
    return _render("zmp.html.j2", r=result, res=result.scenario, s=result.summary,
                   zmp_png=png_data_uri(zmp_figure(result.scenario)))
