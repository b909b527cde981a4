"""Report section: the robot's parameters beside the paper's Table 1."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import linmodel

from .. import paper
from ..templating import render as _render

ORDER = 10
TITLE = "Robot parameters (paper Table 1)"

#: Table 1's columns: the robot's value, and the key of the paper's.
_KEYS = ("length", "mass", "inertia", "kp", "kd", "ki", "kfp", "kfi")


@dataclass(frozen=True)
class ParameterCell:
    """One value of the robot; ``paper`` is Table 1's value where it differs (else None)."""

    value: float
    paper: float | None


@dataclass(frozen=True)
class LinkRow:
    number: int
    cells: tuple[ParameterCell, ...]    # in the order of _KEYS
    com: float                          # fraction of the link length


@dataclass(frozen=True)
class RobotSection:
    """The robot as loaded, with Table 1's values where they differ, and its suspension's diagonals."""

    robot: linmodel.Robot
    source: str
    links: tuple[LinkRow, ...]
    stiffness: tuple[float, ...]        # x, y [N/m], theta [N m/rad]
    damping: tuple[float, ...]          # x, y [N s/m], theta [N m s/rad]
    nominal_joints_rad: tuple[float, ...]
    paper_vehicle: dict
    is_paper_robot: bool = True         # Table 1's values are shown beside the paper's robot only


def _link_row(robot: linmodel.Robot, i: int) -> LinkRow:
    link, c = robot.links[i], robot.controller
    ref = paper.TABLE1[i] if i < len(paper.TABLE1) else {}
    ours = [link.length, link.mass, link.inertia, c.kp[i], c.kd[i], c.ki[i], c.kfp[i], c.kfi[i]]
    cells = tuple(ParameterCell(float(v), None if not ref or abs(v - ref[k]) < 1e-12 else float(ref[k]))
                  for v, k in zip(ours, _KEYS))
    return LinkRow(i + 1, cells, float(link.com))


def compute(robot: linmodel.Robot, robot_source: str = "") -> RobotSection:
    K, D = robot.vehicle.planar_matrices()
    return RobotSection(robot=robot, source=robot_source or "the built-in file",
                        links=tuple(_link_row(robot, i) for i in range(robot.n)),
                        stiffness=tuple(float(k) for k in np.diagonal(K)),
                        damping=tuple(float(d) for d in np.diagonal(D)),
                        nominal_joints_rad=tuple(float(x) for x in robot.nominal_joints),
                        paper_vehicle=dict(paper.VEHICLE), is_paper_robot=robot == linmodel.paper_robot())


def render(result: RobotSection) -> str:
    return _render("robot.html.j2", r=result, robot=result.robot, v=result.robot.vehicle, pv=result.paper_vehicle)
