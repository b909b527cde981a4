"""Disk margins of the sampled joint loop, broken at the plant's torque input (all joints).

The certified sampled loop (:mod:`design.stability.period_loop`, the simulator's period map
linearised) is broken where the held torque enters the plant (every joint, ``L = -u / v``,
:func:`design.stability.period_loop.broken_loop`). Gravity compensation is part of the
controller and is opened with the loop, the same break as the continuous loop of
:func:`design.loops.disk_margins.joint_loops_broken` (``at="input"``) and as the certificate's
classical margins (``joint_margins``, one joint at a time), so they all read the same loop,
continuous and sampled. Disk margins are defined by the closed loop's sensitivity and need no
stable open loop.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

import linmodel

from ..loops.disk_margins import BrokenLoop, broken_loop_of, disk_margin_summary
from .checks import Check, _check, _point
from .grid import CertificationGrid, certification_grid, evaluate_grid
from .period_loop import LoopOptions, PeriodLoop, broken_loop, period_loop

__all__ = ["sampled_input_loop", "nominal_sampled_loop", "sampled_disk_margins", "disk_margin_check"]

#: Where the sampled loop is broken, as every margin table says it.
BROKEN_AT = "plant input (held joint torques {})"


def sampled_input_loop(loop: PeriodLoop, k: int) -> BrokenLoop:
    """The loop at grid point ``k`` broken at the plant's torque input (every joint,
    :func:`design.stability.period_loop.broken_loop`)."""
    names = tuple(f"tau{i + 1}" for i in range(loop.n))
    return broken_loop_of(broken_loop(loop, k), loop.Ts, names, BROKEN_AT.format(", ".join(names)))


def nominal_sampled_loop(robot: linmodel.Robot, options: LoopOptions = LoopOptions()) -> BrokenLoop:
    """The sampled loop at the robot's nominal pose and payload (the continuous Bode loop's point)."""
    m = robot.payload.mass
    grid = certification_grid(robot, 1, (m, m), 0.0)
    return sampled_input_loop(period_loop(robot, evaluate_grid(robot, grid), "prescribed", options), 0)


def sampled_disk_margins(loop: PeriodLoop, points: Sequence[int], sigma: float = 0.0) -> list[dict[str, Any]]:
    """:func:`design.loops.disk_margins.disk_margin_summary` at each grid point."""
    return [{"point": int(k), **disk_margin_summary(sampled_input_loop(loop, int(k)), sigma)} for k in points]


def disk_margin_check(robot: linmodel.Robot, grid: CertificationGrid, loop: PeriodLoop,
                      points: Sequence[int], options: LoopOptions = LoopOptions()) -> Check:
    """Information (not counted in the verdict): loop-at-a-time and multi-loop disk margins of
    the sampled loop broken at the plant input, at ``points`` and at the nominal pose with the
    robot's payload. Margin: the smallest multi-loop disk margin ``alpha`` (< 0 if unstable)."""
    rows = sampled_disk_margins(loop, points)
    for r in rows:
        r["where"] = _point(grid, r["point"])
    nominal = {"joints_deg": np.rad2deg(robot.nominal_joints).round(6).tolist(),
               "payload_kg": robot.payload.mass, **disk_margin_summary(nominal_sampled_loop(robot, options))}
    every = rows + [nominal]
    ok = all(r["stable"] for r in every)
    alphas = [r["multi_loop"]["disk_margin"] for r in every if r["stable"]]
    worst = min((a for a in alphas if a is not None), default=float("inf")) if ok else -1.0
    pms = [r["multi_loop"]["phase_margin_deg"] for r in every if r["stable"]]
    return _check("disk_margins", "sampled",
                  f"{len(points)} points (nominal pose, every payload) and the nominal pose with "
                  f"{robot.payload.mass:g} kg; sampled loop broken at the plant input", ok, worst,
                  {"min_multi_loop_disk_margin": worst, "min_multi_loop_phase_margin_deg": min(pms, default=None),
                   "loop": "sampled", "broken_at": nominal["broken_at"], "sigma": 0.0,
                   "points": rows, "nominal": nominal, "margin_unit": "disk margin alpha (multi-loop, balanced)"},
                  required=False,
                  note="information: disk margins (balanced, sigma = 0), every joint at once and one at a time; "
                       "gravity compensation opened with the loop, as in the continuous loop of ddc bode")
