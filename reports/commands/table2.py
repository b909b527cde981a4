"""ddc table2: the paper's Table 2 (base oscillation, with and without DDC) by nonlinear simulation."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from linmodel import strict_json
from .. import paper
from ..cli import InputError, add_controller_argument, add_quiet_argument, add_robot_argument, load_controller_arg, load_robot_arg
from ..progress import Progress

NAME = "table2"
HELP = "Table 2 by nonlinear simulation: end-effector amplitude under base oscillation, with/without DDC (mm)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_robot_argument(p)
    p.add_argument("--scenario", metavar="FILE", type=Path, default=None,
                   help="scenario TOML with a [table2] table (amplitudes, centre of rotation, pose, ...)")
    p.add_argument("--json", action="store_true",
                   help='print {"rows": [{"frequency_hz", "without_ddc", "with_ddc", "paper", "forced"}], "scenario", '
                        '"forced_response"} (mm); with --controller mpc also "mpc"')
    add_controller_argument(p, "in the loop, exported with --vehicle prescribed (the forced-response fields are the "
                               "CasADi controller's, left out)",
                            mpc="also the constrained MPC (design.mpc) beside DDC, its tip errors, peak torques and "
                                "solve times")
    p.add_argument("--mpc-solver", choices=("daqp", "osqp", "proxsuite"), default="daqp",
                   help="the MPC's QP solver (default daqp: the fastest here, see README Performance)")
    p.add_argument("--mpc-preview", choices=("hold", "harmonic", "none"), default="hold",
                   help="the MPC's base-motion preview")
    add_quiet_argument(p)


#: Seconds per frequency of the sweep (with and without DDC) on the paper's robot, two cores.
SECONDS_PER_FREQUENCY = 0.3
#: Simulated seconds per wall-clock second of the forced-response runs (paper's robot, two cores).
SIMULATED_PER_SECOND = 60.0


def forced_seconds(scenario) -> float:
    """Expected wall time of the forced-response runs: per DDC setting and seed, the run with
    everything on per frequency (its fit window) and the antithetic pair's two runs per frequency
    and two noise-only runs (the forced window), each ``settle_s`` plus that window."""
    from design.simulation.forced_response import fit_periods
    freqs = scenario.frequencies_hz
    if scenario.forced_method == "paired":
        longest = max(fit_periods(f, scenario.fit_window_s) / f for f in freqs)
        return 2 * scenario.seeds * (len(freqs) + 1) * (scenario.settle_s + longest) / SIMULATED_PER_SECOND
    whole = sum(scenario.settle_s + fit_periods(f, scenario.fit_window_s) / f for f in freqs)
    pair = sum(scenario.settle_s + fit_periods(f, scenario.forced_window_s) / f for f in freqs)
    still = scenario.settle_s + max(fit_periods(f, scenario.forced_window_s) / f for f in freqs)
    return 2 * scenario.seeds * (whole + 2 * pair + 2 * still) / SIMULATED_PER_SECOND


def paper_row(frequency_hz: float) -> dict[str, Any]:
    """The paper's Table 2 values at ``frequency_hz`` (None where it has none, or "sensor resolution")."""
    for row in paper.TABLE2:
        if abs(row["frequency_hz"] - frequency_hz) < 1e-9:
            return {"without_ddc": dict(row["without_ddc"]), "with_ddc": dict(row["with_ddc"])}
    empty = {"x_mm": None, "y_mm": None}
    return {"without_ddc": dict(empty), "with_ddc": dict(empty)}


def table2_json(result) -> dict[str, Any]:
    """The issue's JSON: rows in mm with the paper's values beside ours, and the scenario."""
    data = result.to_dict()
    for row in data["rows"]:
        row["paper"] = paper_row(row["frequency_hz"])
    return data


def run(args: argparse.Namespace) -> int:
    from design.simulation.table2 import Table2Scenario, load_table2_scenario, run_table2, scenario_robot

    robot = load_robot_arg(args.robot)
    scenario = load_table2_scenario(args.scenario, robot) if args.scenario is not None else Table2Scenario()
    controller = load_controller_arg(args.controller, mpc=True)
    with_mpc = controller == "mpc"
    if with_mpc:
        controller = None
    if controller is not None:
        _check_export(controller, scenario_robot(robot, scenario), scenario.substeps)
    forced = controller is None
    label = f"simulating {len(scenario.frequencies_hz)} frequencies with and without DDC" + (
        f" ({scenario.seeds} seeds for the forced response)" if forced else "")
    per = SECONDS_PER_FREQUENCY if controller is None else C_SECONDS_PER_FREQUENCY
    seconds = 0.5 + per * len(scenario.frequencies_hz) + (forced_seconds(scenario) if forced else 0.0)
    with Progress("table2", [(label, seconds)], enabled=not args.quiet) as bar, bar.stage(label):
        result = run_table2(robot, scenario, controller=controller, forced=forced)
    mpc = _mpc_rows(robot, scenario, args) if with_mpc else None
    if args.json:
        data = table2_json(result)
        if mpc is not None:
            for row, m in zip(data["rows"], mpc):
                row["mpc"] = m
        strict_json.dump(data, sys.stdout, indent=1)
        sys.stdout.write("\n")
        return 0
    _print(result)
    if mpc is not None:
        _print_mpc(result, mpc)
    return 0


#: Seconds per frequency with the compiled export in the loop (a Python loop over the samples).
C_SECONDS_PER_FREQUENCY = 1.0


def _check_export(controller, robot, substeps: int) -> None:
    """One line, exit 2, when the export was not made for Table 2's robot on a prescribed vehicle."""
    from design.export import ExportMismatch
    from design.simulation import BaseMotion, SimulationOptions, simulator

    try:
        sim = simulator(robot, "prescribed", True, substeps)   # the one run_table2 runs (cached)
        controller.check(sim)
        controller.load_parameters(sim, sim.params(BaseMotion(), SimulationOptions()))
    except ExportMismatch as e:
        raise InputError(f"--controller: {e}") from None


#: Seconds of simulated time per second of wall time of the MPC's Python loop (paper robot).
MPC_SPEED = 0.25


def _mpc_rows(robot, scenario, args) -> list[dict[str, Any]]:
    """The MPC's row per frequency: tip error [mm], peak torques [N m], saturation, solve times."""
    from design.mpc import MpcSettings, run_mpc_case
    from design.simulation.table2 import _windows, scenario_robot

    settings = MpcSettings(solver=args.mpc_solver, preview=args.mpc_preview)
    r = scenario_robot(robot, scenario)
    seconds = sum(_windows(f, scenario)[2] for f in scenario.frequencies_hz) / MPC_SPEED
    rows = []
    label = f"simulating {len(scenario.frequencies_hz)} frequencies with the MPC"
    with Progress("table2", [(label, seconds)], enabled=not args.quiet) as bar, bar.stage(label):
        for f in scenario.frequencies_hz:
            case = run_mpc_case(r, scenario, f, settings)
            a = case.amplitude
            rows.append({"x_mm": 1e3 * a.x, "y_mm": 1e3 * a.y, "max_torque_nm": a.max_torque,
                         "saturated_fraction": a.saturated_fraction, **case.stats.summary()})
    return rows


def _print_mpc(result, mpc: list[dict[str, Any]]) -> None:
    print("MPC beside DDC: tip error amplitude [mm], peak torques [N m], QP solve time [us]")
    print(f"{'f [Hz]':>7} | {'DDC x':>8} {'y':>8} | {'MPC x':>8} {'y':>8} | {'max |tau| MPC':>16} {'sat':>5} | "
          f"{'median':>7} {'p99':>8} {'fallbacks':>9}")
    for row, m in zip(result.rows, mpc):
        b = row.with_ddc
        taus = "/".join(f"{t:.0f}" for t in m["max_torque_nm"])
        print(f"{row.frequency_hz:>7g} | {1e3 * b.x:>8.3g} {1e3 * b.y:>8.3g} | {m['x_mm']:>8.3g} {m['y_mm']:>8.3g} | "
              f"{taus:>16} {100 * m['saturated_fraction']:>4.0f}% | {m['solve_us_median']:>7.0f} "
              f"{m['solve_us_p99']:>8.0f} {m['fallbacks']:>9d}")


def _fmt(v: float | None) -> str:
    return "*" if v is None else f"{v:.3g}"


def _print(result) -> None:
    sc = result.scenario
    print(f"Table 2: roll {sc.roll_deg:g} deg, pitch {sc.pitch_deg:g} deg, payload {sc.payload_kg:g} kg; "
          f"end-effector error amplitude [mm] ({sc.error_frame} frame)")
    print(f"{'f [Hz]':>7} | {'without DDC x':>13} {'y':>7} | {'with DDC x':>10} {'y':>7} | {'ratio':>6} | "
          f"{'paper w/o x':>11} {'y':>5} | {'paper DDC x':>11} {'y':>5} | {'max |tau| DDC [N m]':>20} {'sat':>5}")
    for row in result.rows:
        p = paper_row(row.frequency_hz)
        a, b = row.without_ddc, row.with_ddc
        taus = "/".join(f"{t:.0f}" for t in b.max_torque)
        print(f"{row.frequency_hz:>7g} | {1e3 * a.x:>13.3g} {1e3 * a.y:>7.3g} | {1e3 * b.x:>10.3g} {1e3 * b.y:>7.3g} | "
              f"{row.reduction:>6.3g} | {_fmt(p['without_ddc']['x_mm']):>11} {_fmt(p['without_ddc']['y_mm']):>5} | "
              f"{_fmt(p['with_ddc']['x_mm']):>11} {_fmt(p['with_ddc']['y_mm']):>5} | {taus:>20} "
              f"{100 * b.saturated_fraction:>4.0f}%")
    print("paper '*': down to simulated sensor resolution. sat: control steps with a joint at its torque limit.")
    _print_forced(result)
    print(f"reading: {result.notes['reading']}.")


def _print_forced(result) -> None:
    sc = result.scenario
    print(f"Forced response (excitation-frequency component, least-squares fit, noise response of a paired run "
          f"removed) and residual RMS [mm], mean over {sc.seeds} seeds (spread (max - min)/mean):")
    print(f"{'f [Hz]':>7} | {'without DDC x':>15} {'y':>15} | {'with DDC x':>15} {'y':>15} | "
          f"{'residual RMS w/o x / y':>22} | {'with DDC x / y':>17}")
    for row in result.rows:
        a, b = row.forced["without_ddc"], row.forced["with_ddc"]
        cell = lambda st: f"{1e3 * st.mean:.3g} ({100 * st.spread:.0f}%)"  # noqa: E731
        print(f"{row.frequency_hz:>7g} | {cell(a.forced[0]):>15} {cell(a.forced[1]):>15} | {cell(b.forced[0]):>15} "
              f"{cell(b.forced[1]):>15} | {1e3 * a.residual_rms[0].mean:>10.3g} / {1e3 * a.residual_rms[1].mean:<9.3g} | "
              f"{1e3 * b.residual_rms[0].mean:>7.3g} / {1e3 * b.residual_rms[1].mean:<7.3g}")
