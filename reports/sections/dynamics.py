"""Report section: H and G at the nominal pose, and how they were obtained."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import linmodel
from design.stability.passivity import skew_symmetry_residual

from ..templating import render as _render

ORDER = 20
TITLE = "Dynamics at the nominal pose (Eqs. 2-7)"


@dataclass(frozen=True)
class DynamicsSection:
    """H (Eq. 3) and G (Eq. 5) at the rest state, the tip there, and the skew-symmetry check."""

    coordinates: tuple[str, ...]
    joints_rad: tuple[float, ...]
    tip_m: tuple[float, float]          # world, from the vehicle CG
    H: np.ndarray
    G: np.ndarray
    H_eigenvalues: tuple[float, float]  # smallest, largest
    skew_residual: float                # relative, at a random velocity


def compute(robot: linmodel.Robot, dynamics: linmodel.Dynamics | None = None) -> DynamicsSection:
    d = dynamics or linmodel.derive(robot)
    q = d.rest_state()
    H, G = d.H(q), d.G(q)
    # A check a reader can repeat: a seeded random velocity.
    qd = np.random.default_rng(0).standard_normal(d.nq)
    eig = np.linalg.eigvalsh(H)
    tip = d.tip(q)
    return DynamicsSection(coordinates=tuple(["x_v", "y_v", "theta_v"] + [f"theta{i + 1}" for i in range(d.n)]),
                           joints_rad=tuple(float(x) for x in q[3:]), tip_m=(float(tip[0]), float(tip[1])),
                           H=H, G=G, H_eigenvalues=(float(eig.min()), float(eig.max())),
                           skew_residual=skew_symmetry_residual(d, q, qd))


def render(result: DynamicsSection) -> str:
    return _render("dynamics.html.j2", r=result)
