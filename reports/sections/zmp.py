"""Report section: the zero-moment point (Eq. 20) of a fast swing, without and with the QP filter."""

from __future__ import annotations

from dataclasses import dataclass

import linmodel
from design.zmp.point import footprint_world, zero_moment_point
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
    cg_height_m: float = float("nan")
    static_zmp_m: float = float("nan")  # at rest at the nominal pose, suspension undeflected (world x)
    static_footprint: tuple[float, float] = (float("nan"), float("nan"))

    @property
    def static_inside(self) -> bool:
        """The static ZMP at the nominal pose lies inside the footprint (False: the vehicle tips over at rest)."""
        z, (lo, hi) = self.static_zmp_m, self.static_footprint
        return bool(z == z and lo <= z <= hi)


def static_zmp(robot: linmodel.Robot, dyn: linmodel.Dynamics) -> float:
    """The ZMP [m, world x] at rest at the nominal pose, suspension undeflected."""
    q0 = [0.0, 0.0, 0.0, *robot.nominal_joints]
    return zero_moment_point(dyn, q0, [0.0] * dyn.nq, [0.0] * dyn.nq)


def static_inside(robot: linmodel.Robot, dyn: linmodel.Dynamics) -> bool:
    """:meth:`ZmpSection.static_inside` computed alone: the static ZMP inside the footprint."""
    z, (lo, hi) = static_zmp(robot, dyn), footprint_world(robot)
    return bool(z == z and lo <= z <= hi)


def compute(robot: linmodel.Robot, dynamics: linmodel.Dynamics | None = None) -> ZmpSection:
    dyn = dynamics or linmodel.derive(robot)
    res = run_zmp_scenario(dyn)
    static = static_zmp(robot, dyn)
    ref = res.without_filter.ref
    return ZmpSection(scenario=res, summary=res.summary(), start_rad=tuple(float(x) for x in ref[0]),
                      goal_rad=tuple(float(x) for x in ref[-1]), payload_kg=robot.payload.mass,
                      sample_rate_hz=robot.controller.sample_rate_hz, is_paper_robot=robot == linmodel.paper_robot(),
                      cg_height_m=robot.vehicle.cg_height, static_zmp_m=static,
                      static_footprint=footprint_world(robot))


def render(result: ZmpSection) -> str:
    return _render("zmp.html.j2", r=result, res=result.scenario, s=result.summary,
                   zmp_png=png_data_uri(zmp_figure(result.scenario)))
