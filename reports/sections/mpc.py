"""Report section: the constrained MPC (design.mpc) beside DDC: Table 2, the ZMP swing, its margins."""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

import linmodel
from design.mpc import (MpcController, MpcMargins, MpcSettings, ZmpMpcRun, ZmpMpcSettings, mpc_margins,
                        run_mpc_case, simulate_zmp_mpc)
from design.simulation import SimulationOptions, simulator
from design.simulation.table2 import Amplitude, Table2Scenario, scenario_robot
from design.zmp.point import footprint_world
from design.zmp.scenario import ZmpRun

from ..figures import png_data_uri
from ..figures.mpc import iteration_figure, solve_time_figure
from ..templating import render as _render

ORDER = 62
TITLE = "Model predictive control beside DDC: Table 2, the ZMP swing and the margins of the MPC"

#: Table 2's frequencies the MPC runs at [Hz] (a Python loop per sample, about 1.3 ms a sample
#: here: each frequency costs 4-6 s), and with ``--quick``.
MPC_HZ = (1.0, 100.0)
QUICK_MPC_HZ = (100.0,)
#: ``--quick``: the MPC's runs settle and are measured over shorter times [s] (the Table 2
#: scenario's are 2 s and 1 s; the page says so).
QUICK_SETTLE_S = 0.5
QUICK_WINDOW_S = 0.5
#: Frequency grid of the margins (points up to Nyquist), and with ``--quick``.
MARGIN_POINTS = 2000
QUICK_MARGIN_POINTS = 400


@dataclass(frozen=True)
class MpcRow:
    """One Table 2 frequency: DDC's amplitude (the Table 2 section's run; None: not in its sweep)
    and the MPC's, its statistics (``MpcRunStats.summary``: solve times, fallbacks)."""

    frequency_hz: float
    ddc: Amplitude | None
    mpc: Amplitude
    stats: dict


@dataclass(frozen=True)
class MpcSection:
    """The MPC's Table 2 rows, its ZMP swing beside the one-step filter's, its margins, the QP's
    iteration counts per sample of each run (on every page: the same on every run) and the solve
    times (clock times: None on a page without timings)."""

    rows: tuple[MpcRow, ...]
    zmp: ZmpMpcRun | None
    zmp_rows: tuple[dict, ...]            # the filter's (when its section ran) and the MPC's swing
    zmp_bounds: tuple[float, float]
    margins: MpcMargins | None
    settings: MpcSettings
    zmp_settings: ZmpMpcSettings
    quick: bool
    settle_s: float                       # the MPC's Table 2 runs: settling before the windows [s]
    window_s: float                       # and the windows' least length [s]
    solve_s: dict | None
    not_run: str = ""
    seconds: float = float("nan")
    zmp_corrections: tuple[int, int] = (0, 0)   # the swing's re-solves holding the true ZMP, and their samples
    iterations: dict | None = None              # {run: the QP's iterations per sample}


@dataclass(frozen=True)
class MpcRuns:
    """What the section simulates (:func:`run_mpc`): the MPC's Table 2 cases by frequency, its
    ZMP swing (None: not run, ``not_run`` says why), its margins, the QP's solve times and
    iteration counts by run, the settle and window times used, the seconds it took."""

    cases: tuple[tuple[float, Amplitude, dict], ...]
    zmp: ZmpMpcRun | None
    not_run: str
    margins: MpcMargins | None
    solve_s: dict
    iterations: dict
    settle_s: float
    window_s: float
    seconds: float

    def merged(self, rest: "MpcRuns") -> "MpcRuns":
        """These runs with ``rest``'s Table 2 cases (:func:`run_mpc` run in two shares: these with
        the swing and the margins): the cases by frequency, the solve times and iterations in one
        call's order (the cases', then the swing's), the seconds of both."""
        cases = tuple(sorted(self.cases + rest.cases, key=lambda case: case[0]))
        order = [f"Table 2, {f:g} Hz" for f, _, _ in cases] + ["ZMP swing"]

        def joined(a: dict, b: dict) -> dict:
            both = {**a, **b}
            return {key: both[key] for key in order if key in both}
        return replace(self, cases=cases, solve_s=joined(self.solve_s, rest.solve_s),
                       iterations=joined(self.iterations, rest.iterations), seconds=self.seconds + rest.seconds)


def run_mpc(robot: linmodel.Robot, sc: Table2Scenario, static_inside: bool, dynamics: linmodel.Dynamics | None = None,
            quick: bool = False, cases: slice = slice(None), swing: bool = True) -> MpcRuns:
    """The MPC's runs on ``robot``: Table 2's ``sc`` at :data:`MPC_HZ` (``quick``:
    :data:`QUICK_MPC_HZ`, shorter settle and window), the ZMP swing (not where the static ZMP at
    rest is outside the footprint, ``static_inside`` False) and the margins. Needs no other
    section's result (so it can run beside them). ``cases``: which of the Table 2 frequencies
    run; ``swing``: whether the swing and the margins do (one share of the runs each;
    :meth:`MpcRuns.merged` joins two shares)."""
    t0 = time.perf_counter()
    settings, zs = MpcSettings(), ZmpMpcSettings()
    r = scenario_robot(robot, sc)
    found, solve, iters = [], {}, {}
    run_sc = replace(sc, settle_s=QUICK_SETTLE_S, window_s=QUICK_WINDOW_S) if quick else sc
    for f in (QUICK_MPC_HZ if quick else MPC_HZ)[cases]:
        case = run_mpc_case(r, run_sc, f, settings)
        found.append((f, case.amplitude, case.stats.summary()))
        solve[f"Table 2, {f:g} Hz"] = case.stats.solve_s
        iters[f"Table 2, {f:g} Hz"] = case.stats.iterations
    zrun, why, margins = None, "", None
    if swing and not static_inside:
        why = ("The ZMP swing with the MPC is not run: the static ZMP at the nominal pose is outside the "
               "footprint, so no torque keeps it inside.")
    elif swing:
        zrun = simulate_zmp_mpc(dynamics or linmodel.derive(robot), settings=zs)
        solve["ZMP swing"] = zrun.solve_s
        iters["ZMP swing"] = zrun.iterations
    if swing:
        margins = _margins(robot, sc, settings, QUICK_MARGIN_POINTS if quick else MARGIN_POINTS)
    return MpcRuns(cases=tuple(found), zmp=zrun, not_run=why, margins=margins, solve_s=solve, iterations=iters,
                   settle_s=run_sc.settle_s, window_s=run_sc.window_s, seconds=time.perf_counter() - t0)


def _margins(robot: linmodel.Robot, sc: Table2Scenario, settings: MpcSettings, points: int) -> MpcMargins:
    """The unconstrained MPC's margins on the Table 2 prediction model (the robot at rest)."""
    r = scenario_robot(robot, sc)
    sim = simulator(r, "prescribed", True, sc.substeps)
    P = sim.params(sc.motion(1.0), SimulationOptions(ddc=False))
    ctrl = MpcController(sim, P, replace(settings, constrained=False))
    return mpc_margins(ctrl.structure, sim.dt, points)


def _zmp_row(label: str, run: ZmpRun, fallbacks: int) -> dict:
    """A swing's line: ZMP range [m] (nan: undefined somewhere), fallbacks or infeasible steps,
    the largest joint error [rad], ``sum |theta - theta_ref|^2 dt`` [rad^2 s], the filter's measure."""
    z = run.zmp
    finite = bool(np.all(np.isfinite(z)))
    return {"label": label, "zmp_min": float(np.min(z)) if finite else float("nan"),
            "zmp_max": float(np.max(z)) if finite else float("nan"), "fallbacks": fallbacks,
            "max_error_rad": float(run.max_error_rad),
            "joint_cost": float(np.sum((run.joints - run.ref) ** 2) * (run.t[1] - run.t[0])),
            "measure": float(run.tracking_cost)}


def compute(robot: linmodel.Robot, table2=None, zmp=None, dynamics: linmodel.Dynamics | None = None,
            quick: bool = False, runs: MpcRuns | None = None) -> MpcSection:
    """``table2``, ``zmp``: the Table 2 and ZMP sections' results (their DDC rows and filter run
    shown beside; None: the scenario's defaults, no DDC beside); ``quick``: :data:`QUICK_MPC_HZ`
    and a coarser margin grid; ``runs``: :func:`run_mpc` already run (on that scenario)."""
    settings, zs = MpcSettings(), ZmpMpcSettings()
    sc = table2.table2.scenario if table2 is not None else Table2Scenario(payload_kg=robot.payload.mass)
    if runs is None:
        runs = run_mpc(robot, sc, zmp is None or zmp.static_inside, dynamics, quick)
    ddc_rows = {row.frequency_hz: row.with_ddc for row in table2.table2.rows} if table2 is not None else {}
    rows = tuple(MpcRow(f, ddc_rows.get(f), amplitude, stats) for f, amplitude, stats in runs.cases)
    zrows = []
    if runs.zmp is not None:
        if zmp is not None:
            zrows.append(_zmp_row("one-step QP filter", zmp.scenario.with_filter, int(np.sum(
                zmp.scenario.with_filter.infeasible))))
        zrows.append(_zmp_row("MPC", runs.zmp.run, runs.zmp.fallbacks))
    z = runs.zmp
    fixes = (int(z.resolves.sum()), int(np.count_nonzero(z.resolves))) if z is not None else (0, 0)
    rear, front = footprint_world(robot)
    return MpcSection(rows=rows, zmp=z, zmp_rows=tuple(zrows), zmp_bounds=(rear + zs.margin, front - zs.margin),
                      margins=runs.margins, settings=settings, zmp_settings=zs, quick=quick,
                      settle_s=runs.settle_s, window_s=runs.window_s, solve_s=runs.solve_s,
                      not_run=runs.not_run, seconds=runs.seconds, zmp_corrections=fixes,
                      iterations=runs.iterations)


def without_clock(result: MpcSection) -> MpcSection:
    """The result less its clock times (solve times, seconds), for a page that holds none."""
    rows = tuple(replace(r, stats={k: v for k, v in r.stats.items() if not k.startswith("solve_")})
                 for r in result.rows)
    return replace(result, rows=rows, solve_s=None, seconds=float("nan"))


def render(result: MpcSection) -> str:
    fig = png_data_uri(solve_time_figure(result.solve_s)) if result.solve_s else None
    it = png_data_uri(iteration_figure(result.iterations)) if result.iterations else None
    return _render("mpc.html.j2", r=result, sc=result.settings, zs=result.zmp_settings, solve_png=fig, iter_png=it)
