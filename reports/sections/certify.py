"""Report section: the stability certificate (paper Eqs. 17-19, the sampled PID loop, the coupled loop)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import linmodel
from design.stability.cost import default_grid
from design.stability.grid import DEFAULT_GRID, grid_points
from design.stability.certificate import Certificate, Check, certify
from design.stability.lyapunov import LyapunovMotion

from ..figures import png_data_uri
from ..figures.certify import poles_figure
from ..templating import render as _render

ORDER = 45
TITLE = "Stability certificate (Eqs. 17-19 and beyond)"

#: Points per axis in the report (``ddc certify`` defaults to 6: 1,296 points).
REPORT_GRID = 4
CLI_GRID = DEFAULT_GRID
SIMULATIONS = 2
#: ``ddc report --quick``: points per axis and V(t) simulations.
QUICK_GRID = 3
QUICK_SIMULATIONS = 1
#: With more links the report's grid is coarser (down to 2 per axis, the box's vertices), so that it
#: holds at most this many points: the paper's robot's 4^4 (``ddc certify`` checks the finer grid).
REPORT_MAX_POINTS = 256


def report_points_per_axis(n_links: int, quick: bool = False) -> int:
    """Points per axis of the report's certificate grid for an ``n_links`` arm (joints and payload)."""
    g = QUICK_GRID if quick else REPORT_GRID
    while g > 2 and grid_points(n_links, g) > REPORT_MAX_POINTS:
        g -= 1
    return g


@dataclass(frozen=True)
class CertifySection:
    """The certificate on the report's reduced grid, its checks by name."""

    certificate: Certificate
    checks: dict[str, Check]
    report_grid: int
    cli_grid: int
    cli_points: int                     # grid points of ``ddc certify``'s default grid
    vehicle_mass: float
    is_paper_robot: bool
    motion: LyapunovMotion = field(default_factory=LyapunovMotion)   # of the V(t) simulations


def compute(robot: linmodel.Robot, certificate: Certificate | None = None, quick: bool = False) -> CertifySection:
    """The certificate on ``report_points_per_axis`` points per axis (``quick``: coarser, one V(t)
    simulation, without the informational peak torques of Table 2's cases)."""
    grid = report_points_per_axis(robot.n, quick)
    if certificate is None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            # quick: no informational peak-torque runs (Table 2's cases again; its section shows the torques)
            certificate = certify(robot, grid, simulations=QUICK_SIMULATIONS if quick else SIMULATIONS,
                                  ddc_torque=not quick)
    return CertifySection(certificate=certificate, checks={c.name: c for c in certificate.checks},
                          report_grid=grid, cli_grid=default_grid(robot),
                          cli_points=grid_points(robot.n, default_grid(robot)),
                          vehicle_mass=robot.vehicle.mass, is_paper_robot=robot == linmodel.paper_robot())


def render(result: CertifySection) -> str:
    return _render("certify.html.j2", r=result, cert=result.certificate, c=result.checks,
                   poles_png=png_data_uri(poles_figure(result.certificate)))
