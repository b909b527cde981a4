"""Report section: the stability certificate (paper Eqs. 17-19, the sampled PID loop, the coupled loop)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import linmodel
from design.stability.grid import DEFAULT_GRID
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


def compute(robot: linmodel.Robot, certificate: Certificate | None = None) -> CertifySection:
    if certificate is None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            certificate = certify(robot, REPORT_GRID, simulations=SIMULATIONS)
    return CertifySection(certificate=certificate, checks={c.name: c for c in certificate.checks},
                          report_grid=REPORT_GRID, cli_grid=CLI_GRID,
                          cli_points=CLI_GRID ** (robot.n + 1),     # every joint and the payload
                          vehicle_mass=robot.vehicle.mass, is_paper_robot=robot == linmodel.paper_robot())


def render(result: CertifySection) -> str:
    return _render("certify.html.j2", r=result, cert=result.certificate, c=result.checks,
                   poles_png=png_data_uri(poles_figure(result.certificate)))
