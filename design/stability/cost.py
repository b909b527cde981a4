"""What a certificate will cost before it starts: seconds and bytes, from the grid and the loops' size.

Most of a certificate on a fine grid is the Jacobian of each loop's period map
(:mod:`design.stability.period_loop`) evaluated at every grid point, about once per loop and
point plus Newton's few steps where an equilibrium exists; its cost is the Jacobian Function's
instruction count times the time per instruction. Measured on the 2-core machine of the README
(Limits): CasADi's virtual machine about :data:`VM_SECONDS_PER_INSTRUCTION`, compiled C about
:data:`COMPILED_SPEEDUP` times faster. The grid's arrays hold about :data:`ARRAYS_PER_POINT`
(states x states) float64 matrices per point over the loops kept; the fixed part (the loops' SX
graphs, the Lyapunov and Table 2 simulations) grows with the free loop's Jacobian.

C is worth it only where its compilation stays small: a Jacobian of more than
:data:`COMPILE_MAX_INSTRUCTIONS` (a 5-link arm's free loop has 1.3 million) makes a C file that
``gcc -O1`` compiles for minutes in gigabytes (a 5-link arm: over 5 minutes and 3.7 GB), so such
loops stay in the virtual machine whatever the grid.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import lru_cache
from typing import Sequence

import linmodel

from .grid import DEFAULT_GRID, DEFAULT_MAX_POINTS, MAX_GRID_POINTS, grid_points

__all__ = ["CertifyCost", "certify_cost", "loop_instructions", "compile_worth_it", "finest_grid", "default_grid",
           "memory_limit_bytes", "DEFAULT_MAX_SECONDS", "DEFAULT_GRID_SECONDS", "COMPILE_MIN_POINTS",
           "COMPILE_MAX_INSTRUCTIONS"]

#: Seconds per instruction of a Jacobian evaluated by CasADi's virtual machine (6-7 ns measured).
VM_SECONDS_PER_INSTRUCTION = 7e-9
#: Compiled C (``-O1``) against the virtual machine on the same Function.
COMPILED_SPEEDUP = 5.0
#: Jacobian evaluations per loop and grid point: one, plus Newton's steps where it iterates.
EVALUATIONS_PER_POINT = 1.3
#: Loops of a full certificate: the prescribed vehicle, and on the free vehicle the package's
#: DDC and the two information laws (naive, lagged).
FREE_LOOPS = 3
#: (states x states) float64 arrays held per grid point over the loops (measured: 9 on the
#: paper's robot, 1,296 -> 4,096 points).
ARRAYS_PER_POINT = 10
#: Fixed part: bytes per Jacobian instruction held (the SX graphs: measured 230) and a base.
BYTES_PER_INSTRUCTION, BASE_BYTES = 230, 300e6
#: Fixed part: seconds per free-loop Jacobian instruction (simulations grow with the robot's
#: dynamics as the Jacobian does; 6 us measured on 3 and 8 links) and a base.
FIXED_SECONDS_PER_INSTRUCTION, BASE_SECONDS = 6e-6, 5.0

#: Grids of at least this many points evaluate through C (when :func:`compile_worth_it`).
COMPILE_MIN_POINTS = 1000
#: No C for a Jacobian with more instructions than this (the free loop's, as derived).
COMPILE_MAX_INSTRUCTIONS = 600_000

#: ``ddc certify`` refuses a grid whose estimate is longer than this unless told otherwise [s].
DEFAULT_MAX_SECONDS = 120.0
#: The default grid is the finest (up to :data:`DEFAULT_GRID` per axis) estimated within this [s].
DEFAULT_GRID_SECONDS = 60.0


@dataclass(frozen=True)
class CertifyCost:
    """An estimate: ``points`` of the grid, ``states`` of the largest loop, whether its Jacobians
    go through C, ``seconds`` (the fixed part and the grid's, on the README's 2-core machine,
    without a first compilation) and peak ``bytes``."""

    points: int
    states: int
    compiled: bool
    seconds: float
    bytes: float


@lru_cache(maxsize=32)
def loop_instructions(robot: linmodel.Robot) -> tuple[int, int | None, int]:
    """``(prescribed, free, states)``: the instructions of the prescribed and the free loop's
    Jacobian as derived for the virtual machine (``free`` None where the free vehicle cannot be
    simulated: :func:`linmodel.step_limit`'s refusal, raised by a certificate that needs it), and
    the loops' states. Derives them (the loop simulators and the derivations are cached: a
    certificate that follows reuses them)."""
    from .period_loop import loop_simulator
    period = loop_simulator(robot, "prescribed")._period_map()
    pre = int(period._jacobian_parts(store=False).n_instructions())
    try:
        free = int(loop_simulator(robot, "free")._period_map()._jacobian_parts(store=False).n_instructions())
    except linmodel.RobotConfigError:
        free = None
    return pre, free, int(period.dynamic.size)


def _free_size(robot: linmodel.Robot) -> int:
    pre, free, _ = loop_instructions(robot)
    return free if free is not None else 3 * pre        # the free loop is about three times larger


def compile_worth_it(robot: linmodel.Robot, points: int) -> bool:
    """Whether the loops' Jacobians go through C on a grid of ``points``: a large grid, and a
    Jacobian small enough to compile in seconds (module docstring)."""
    return points >= COMPILE_MIN_POINTS and _free_size(robot) <= COMPILE_MAX_INSTRUCTIONS


def certify_cost(robot: linmodel.Robot, n_per_axis: int, information: bool = True,
                 scope: Sequence[str] = ("paper", "sampled", "coupled")) -> CertifyCost:
    """The estimate for ``certify(robot, n_per_axis, information=..., scope=...)`` (module
    docstring): the prescribed loop for ``sampled``, for ``coupled`` the free loop with the
    package's DDC and, with ``information``, the two information laws."""
    points = grid_points(robot.n, n_per_axis)
    pre, _, states = loop_instructions(robot)
    free = _free_size(robot)
    compiled = compile_worth_it(robot, points)
    work = (pre if "sampled" in scope else 0) + \
        ((FREE_LOOPS if information else 1) * free if "coupled" in scope else 0)
    per_point = EVALUATIONS_PER_POINT * work * VM_SECONDS_PER_INSTRUCTION
    if compiled:
        per_point /= COMPILED_SPEEDUP
    seconds = BASE_SECONDS + FIXED_SECONDS_PER_INSTRUCTION * free + points * per_point
    nbytes = BASE_BYTES + BYTES_PER_INSTRUCTION * (pre + free) + points * ARRAYS_PER_POINT * 8.0 * states ** 2
    return CertifyCost(points, states, compiled, float(seconds), float(nbytes))


def finest_grid(robot: linmodel.Robot, up_to: int, max_seconds: float, max_bytes: float,
                max_points: int = MAX_GRID_POINTS, lowest: int = 1, information: bool = True,
                scope: Sequence[str] = ("paper", "sampled", "coupled")) -> int | None:
    """The most points per axis in ``[lowest, up_to]`` whose grid has at most ``max_points``
    points and is estimated (:func:`certify_cost`) within ``max_seconds`` and ``max_bytes``;
    None if none is."""
    for g in range(int(up_to), int(lowest) - 1, -1):
        if grid_points(robot.n, g) <= max_points:      # counted first: cheap, and g may be huge
            cost = certify_cost(robot, g, information, scope)
            if cost.seconds <= max_seconds and cost.bytes <= max_bytes:
                return g
    return None


def default_grid(robot: linmodel.Robot) -> int:
    """Points per axis of ``ddc certify``'s default grid: the finest of at most
    :data:`DEFAULT_GRID` per axis, :data:`DEFAULT_MAX_POINTS` points and an estimate of
    :data:`DEFAULT_GRID_SECONDS` within :func:`memory_limit_bytes` (2 per axis at least: the
    box's vertices)."""
    return finest_grid(robot, DEFAULT_GRID, DEFAULT_GRID_SECONDS, memory_limit_bytes(),
                       min(DEFAULT_MAX_POINTS, MAX_GRID_POINTS), lowest=3) or 2


def memory_limit_bytes() -> float:
    """The memory a certificate may plan for: half the machine's physical memory, at most 4 GiB
    (a run shares the machine)."""
    try:
        physical = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        physical = 8 * 2 ** 30
    return float(min(0.5 * physical, 4 * 2 ** 30))
