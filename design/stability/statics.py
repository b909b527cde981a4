"""Can the design stand? The static checks of a certificate, at every grid point.

A loop that is stable about a point that is not an equilibrium, that tips the vehicle over
or that needs more torque than the actuators have certifies nothing. These checks use the
free vehicle's equilibrium of :func:`design.stability.grid.evaluate_grid` (Newton's method on
the suspension's balance, the arm held at the grid pose):

``equilibrium``
    Newton's residual below :data:`~design.stability.grid.EQUILIBRIUM_TOL` (relative to the
    weight) at every point; a point where it is not found has no equilibrium to stand on.
``static_tip_over``
    The zero-moment point at rest (Eq. 20 with ``qd = qdd = 0``: where the suspension's force
    meets the ground) inside the footprint shrunk by the ZMP filter's margin (``margin``
    of :class:`design.zmp.ZmpFilterSettings`) [m].
``holding_torque``
    The torques that hold the arm, ``G_arm`` at the equilibrium, within ``actuators.torque_limit`` [N m] (passes with a note when no limits are given).
``ddc_peak_torque`` (information)
    The largest joint torques of the Table 2 runs with DDC, and the fraction of samples at a
    limit, per frequency: how much of the actuators the disturbance rejection uses.
"""

from __future__ import annotations

import numpy as np

import linmodel
from linmodel.dynamics import N_VEHICLE

from ..zmp.filter import ZmpFilterSettings
from ..zmp.point import footprint_world, zero_moment_point
from .checks import Check, _check, _point
from .grid import EQUILIBRIUM_TOL, GridData

__all__ = ["equilibrium_check_numbers", "static_zmp", "tip_over_bounds", "holding_torques", "table2_peak_torques",
           "statics_checks", "ddc_torque_check"]


def equilibrium_check_numbers(data: GridData) -> dict:
    """The equilibrium's residuals and deflections over the grid (SI; the rotation also in deg)."""
    rel = data.eq_residuals
    k = int(np.argmax(rel)) if rel.size else 0
    defl = np.abs(data.q_eq[:, :N_VEHICLE]).max(axis=0) if rel.size else np.zeros(N_VEHICLE)
    return {"max_relative_residual": float(rel.max()) if rel.size else 0.0, "tolerance": EQUILIBRIUM_TOL,
            "not_found_points": int((~data.eq_converged).sum()), "newton_iterations": data.eq_iterations,
            "worst_index": k, "max_deflection_x_m": float(defl[0]), "max_deflection_y_m": float(defl[1]),
            "max_rotation_deg": float(np.rad2deg(defl[2])),
            "margin_unit": "log10(tolerance / max residual)"}


def static_zmp(robot: linmodel.Robot, data: GridData) -> np.ndarray:
    """(N,) the zero-moment point [m, world x] at every grid point's equilibrium, at rest."""
    grid = data.grid
    out = np.empty(grid.size)
    zero = np.zeros(robot.n + N_VEHICLE)
    P = grid.poses.shape[0]
    for j, m in enumerate(grid.payloads):
        dyn = data.dynamics(robot, m)
        for i in range(j * P, (j + 1) * P):
            out[i] = zero_moment_point(dyn, data.q_eq[i], zero, zero)
    return out


def tip_over_bounds(robot: linmodel.Robot, margin: float | None = None) -> tuple[float, float]:
    """The footprint shrunk by the ZMP filter's margin (its default unless given) [m]."""
    rear, front = footprint_world(robot)
    m = ZmpFilterSettings().margin if margin is None else margin
    return rear + m, front - m


def holding_torques(data: GridData) -> np.ndarray:
    """(N, n) ``|G_arm|`` at the equilibrium [N m]: the torque that gravity compensation (or the
    integral) must supply to hold the arm still."""
    return np.abs(data.G_eq[:, N_VEHICLE:])


def table2_peak_torques(robot: linmodel.Robot, scenario) -> list[dict]:
    """Per Table 2 frequency (``robot`` already carrying the scenario's payload and pose), the
    largest |tau| per joint with DDC [N m] and the saturated fraction."""
    from ..simulation.table2 import run_case   # simulation imports nothing of stability: no cycle, lazily
    rows = []
    for f in scenario.frequencies_hz:
        a = run_case(robot, scenario, f, True)
        rows.append({"frequency_hz": float(f), "max_torque_nm": [float(v) for v in a.max_torque],
                     "saturated_fraction": float(a.saturated_fraction)})
    return rows


def statics_checks(robot: linmodel.Robot, data: GridData, extras: dict) -> list[Check]:
    """The required static checks (module docstring) over every point of ``data.grid``."""
    grid = data.grid
    w = f"all {grid.size} grid points"
    nums = equilibrium_check_numbers(data)
    worst = nums["max_relative_residual"]
    checks = [_check("equilibrium", "statics", w, bool(data.eq_converged.all()),
                     float(np.log10(EQUILIBRIUM_TOL / max(worst, 1e-300))),
                     {**nums, "worst_point": _point(grid, nums["worst_index"])},
                     note="free vehicle on its suspension, the arm held at each grid pose: Newton's method on "
                          "K q_v - [0, M g, 0] + G_v(q) = 0" +
                          ("" if data.eq_converged.all() else
                           f"; no equilibrium found at {nums['not_found_points']} points"))]
    z = static_zmp(robot, data)
    lo, hi = tip_over_bounds(robot)
    extras["static_zmp"] = z
    margin = np.minimum(z - lo, hi - z)
    margin = np.where(np.isfinite(margin), margin, -np.inf)
    k = int(np.argmin(margin))
    checks.append(_check("static_tip_over", "statics", w, bool(margin.min() >= 0), float(margin[k]),
                         {"zmp_range_m": [float(np.nanmin(z)), float(np.nanmax(z))], "allowed_m": [lo, hi],
                          "footprint_m": list(footprint_world(robot)), "outside_points": int((margin < 0).sum()),
                          "worst_point": _point(grid, k), "margin_unit": "m inside the allowed range"},
                         note="the zero-moment point at rest (Eq. 20, qd = qdd = 0) inside the footprint "
                              "shrunk by the ZMP filter's margin"))
    checks.append(_holding_check(robot, data))
    return checks


def _holding_check(robot: linmodel.Robot, data: GridData) -> Check:
    grid = data.grid
    tau = holding_torques(data)
    peak = tau.max(axis=0) if tau.size else np.zeros(robot.n)
    lim = robot.actuators.torque_limit
    if lim is None:
        return _check("holding_torque", "statics", f"all {grid.size} grid points", True, float("inf"),
                      {"max_holding_torque_nm": peak.tolist(), "torque_limit_nm": None,
                       "margin_unit": "fraction of the limit left"},
                      note="no actuators.torque_limit given: the torques are reported, not limited")
    lim = np.asarray(lim, float)
    frac = 1.0 - tau / lim
    k, j = np.unravel_index(int(np.argmin(frac)), frac.shape)
    return _check("holding_torque", "statics", f"all {grid.size} grid points", bool(frac.min() >= 0),
                  float(frac[k, j]),
                  {"max_holding_torque_nm": peak.tolist(), "torque_limit_nm": lim.tolist(),
                   "worst_joint": int(j) + 1, "over_limit_points": int((frac < 0).any(axis=1).sum()),
                   "worst_point": _point(grid, int(k)), "margin_unit": "fraction of the limit left"},
                  note="G_arm at the equilibrium: the torque that holds the arm still")


def ddc_torque_check(robot: linmodel.Robot) -> Check:
    """Information: the Table 2 runs with DDC (the robot's payload and pose), peak torques vs limits."""
    from ..simulation.table2 import Table2Scenario, scenario_robot
    scenario = Table2Scenario(payload_kg=robot.payload.mass, nominal_deg=tuple(np.rad2deg(robot.nominal_joints)))
    rows = table2_peak_torques(scenario_robot(robot, scenario), scenario)
    lim = robot.actuators.torque_limit
    peak = np.max([r["max_torque_nm"] for r in rows], axis=0)
    sat = max(r["saturated_fraction"] for r in rows)
    margin = float(np.min(1.0 - peak / np.asarray(lim, float))) if lim is not None else float("inf")
    return _check("ddc_peak_torque", "statics", f"Table 2's {len(rows)} frequencies with DDC", sat == 0.0,
                  margin, {"runs": rows, "max_torque_nm": peak.tolist(),
                           "torque_limit_nm": None if lim is None else list(lim),
                           "max_saturated_fraction": sat, "margin_unit": "fraction of the limit left"},
                  required=False,
                  note="information: the torques DDC asks for under the Table 2 disturbance (applied torques "
                       "are clipped at the limits; a saturated fraction above 0 means DDC ran out of torque)")
