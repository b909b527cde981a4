"""Report section: the cooperative insertion (paper Figs. 14-16), with and without DDC."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import linmodel
from design.cooperative.kinematics import link_points
from design.cooperative import (PHASES, CooperativeScenario, InsertionComparison, Scene, compare_insertion,
                                insertion_not_applicable)

from .. import paper
from ..figures import png_data_uri
from ..figures.cooperative import Snapshot, endpoints_figure, segment_figure, snapshots_figure
from ..templating import render as _render

ORDER = 80
TITLE = "Cooperative insertion of a truss segment (paper Figs. 12, 14-16)"


@dataclass(frozen=True)
class CooperativeSection:
    """Both runs of the default scenario with two copies of the report's robot (None and ``error``
    set if the simulation failed; None and ``not_applicable`` set if the robot cannot do it)."""

    runs: InsertionComparison | None
    error: str
    scenario: CooperativeScenario
    scene: Scene | None                 # None when not applicable
    robot: linmodel.Robot               # each of the two (the report's, with the scenario's payload)
    snapshots: tuple[Snapshot, ...]
    paper: dict
    suspension_stiffness: float         # x direction [N/m]
    is_paper_robot: bool = False
    not_applicable: str = ""            # why two copies of this robot cannot do the insertion
    out_of_reach: bool = False          # a 3-link arm that cannot reach the stage (a failed check)


def _snapshots(res: InsertionComparison, scene: Scene, dyn: linmodel.Dynamics) -> tuple[Snapshot, ...]:
    """Start, pre-insertion, first contact and the end of the run with DDC; the slave mirrored."""
    r = res.with_ddc
    picks = [0, int(np.argmax(r.phase == PHASES.index("hold"))), int(np.argmax(r.phase >= PHASES.index("sense"))),
             len(r.t) - 1]
    labels = ["start", "pre-insertion (vision estimate)", "first contact", "inserted"]
    out = []
    for k, lab in zip(picks, labels):
        slave = link_points(dyn, r.y["qB"][k])
        slave[:, 0] = scene.d - slave[:, 0]
        out.append(Snapshot(lab, float(r.t[k]), link_points(dyn, r.y["qA"][k]), slave, np.array(r.y["seg"][k])))
    return tuple(out)


def compute(robot: linmodel.Robot | None = None) -> CooperativeSection:
    """The default scenario with and without DDC, two copies of ``robot`` (None: the paper's) with the
    scenario's payload; or why it does not apply to this robot."""
    sc = CooperativeScenario()
    base = robot if robot is not None else linmodel.paper_robot()
    r = base.with_payload(sc.scene.robot_payload)
    k = float(r.vehicle.planar_matrices()[0][0, 0])
    is_paper = base == linmodel.paper_robot()
    kind, reason = insertion_not_applicable(sc, r)
    if kind:
        return CooperativeSection(None, "", sc, None, r, (), dict(paper.INSERTION), k, is_paper, reason,
                                  kind == "reach")
    scene = Scene(sc, r)
    try:
        res = compare_insertion(sc, robot=r)
    except Exception as e:  # noqa: BLE001  a section must never break the report
        return CooperativeSection(None, str(e), sc, scene, r, (), dict(paper.INSERTION), k, is_paper)
    return CooperativeSection(res, "", sc, scene, r, _snapshots(res, scene, linmodel.derive(r)),
                              dict(paper.INSERTION), k, is_paper)


def render(result: CooperativeSection) -> str:
    figs = {}
    if result.runs is not None:
        # the scenario's targets (the paper's in the default scenario), not the paper's numbers
        sc = result.scenario
        half_weight = sc.segment.mass * result.robot.world.gravity / 2
        figs = {"snapshots": png_data_uri(snapshots_figure(result.snapshots, result.scene, result.scenario)),
                "endpoints": png_data_uri(endpoints_figure(result.runs, half_weight)),
                "segment": png_data_uri(segment_figure(result.runs, sc.stage.target_height, 90.0 - sc.stage.slant_deg))}
    return _render("cooperative.html.j2", r=result, sc=result.scenario, p=result.paper, figs=figs)
