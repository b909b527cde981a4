"""ddc zmp: the tip-over scenario (Eq. 20) without and with the real-time QP filter."""

from __future__ import annotations

import argparse
import sys

from linmodel import strict_json
from ..cli import InputError, add_quiet_argument, add_robot_argument, load_robot_arg
from ..progress import Progress

NAME = "zmp"
HELP = ("simulate a fast arm swing with the payload without and with the ZMP (tip-over) filter; "
        "exit 1 if the filtered ZMP leaves the footprint")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_robot_argument(p)
    p.add_argument("--json", action="store_true",
                   help='print {"footprint", "margin", "without_filter", "with_filter"} (metres, world frame)')
    p.add_argument("--controller", nargs="+", metavar=("{filter,mpc,c}", "DIR"), default=["filter"],
                   help="filter: the tracker + one-step ZMP filter; mpc: also the MPC with the ZMP rows along "
                        "its horizon (design.mpc.zmp), side by side; c DIR: the filter's C of `ddc export "
                        "--zmp-filter --out DIR` in the loop (compiled with the system C compiler, called through "
                        "ctypes; the swing's tracker stays the scenario's)")
    add_quiet_argument(p)


#: Seconds of the derivation and both simulations on the paper's robot, two cores.
SECONDS = 0.8


#: Control periods of the swing, at most (run time grows with them: 1,200 at the paper's 1 kHz).
MAX_STEPS = 20_000


def _check_bounds(robot) -> None:
    """InputError (one line, exit 2) for a robot the swing cannot be run on in bounded time, or
    whose footprint leaves the filter no admissible ZMP; RobotConfigError (the same) for a
    suspension the swing's RK4 sub-steps cannot resolve (linmodel.step_limit)."""
    import linmodel
    from design.zmp.scenario import ZmpScenario

    sc = ZmpScenario()
    rear, front = robot.vehicle.footprint
    if not front - rear > 2 * sc.filter.margin:
        raise InputError(f"vehicle.footprint must be longer than twice the ZMP filter's margin "
                         f"({2 * sc.filter.margin:g} m) for ddc zmp (got {front - rear:g} m)")
    rate = robot.controller.sample_rate_hz
    steps = (sc.move_s + sc.hold_s) * rate
    if steps > MAX_STEPS:
        raise InputError(f"controller.sample_rate_hz = {rate:g} gives {steps:,.0f} control periods for ddc zmp's "
                         f"{sc.move_s + sc.hold_s:g} s swing, more than {MAX_STEPS:,} (a bound on run time): "
                         f"at most {MAX_STEPS / (sc.move_s + sc.hold_s):,.0f} Hz")
    linmodel.check_rk4_step(linmodel.derive(robot), sc.substeps, "ddc zmp's RK4 substeps", fixed=True)


def run(args: argparse.Namespace) -> int:
    import linmodel
    from design.zmp.scenario import run_zmp_scenario

    robot = load_robot_arg(args.robot)
    _check_bounds(robot)
    kind, compiled = _controller(args.controller, robot)
    label = "simulating the swing without and with the filter"
    with Progress("zmp", [(label, SECONDS)], enabled=not args.quiet) as bar, bar.stage(label):
        res = run_zmp_scenario(linmodel.derive(robot), filt=compiled)
    summary = res.summary()
    mpc = _mpc(robot, res, not args.quiet) if kind == "mpc" else None
    if mpc is not None:
        summary["mpc"] = mpc
    if args.json:
        sys.stdout.write(strict_json.dumps(summary, indent=2) + "\n")
    else:
        wo, wi = summary["without_filter"], summary["with_filter"]
        fp = summary["footprint"]
        print(f"footprint [{fp[0]:.3f}, {fp[1]:.3f}] m (world x), margin {summary['margin']:.3f} m")
        print(f"without filter: ZMP in [{wo['zmp_min']:.3f}, {wo['zmp_max']:.3f}] m, "
              f"max joint tracking error {res.without_filter.max_error_rad:.4f} rad")
        print(f"with filter:    ZMP in [{wi['zmp_min']:.3f}, {wi['zmp_max']:.3f}] m, "
              f"active {wi['active_steps']} of {res.with_filter.t.size} steps, infeasible {wi['infeasible_steps']}, "
              f"max joint tracking error {res.with_filter.max_error_rad:.4f} rad")
        print(f"filter tracking cost sum |a - a_cmd|_W^2 dt = {res.with_filter.tracking_cost:.4g} (rad/s^2)^2 s")
        print("ZMP kept inside the footprint with the filter" if res.inside_with_filter
              else "ZMP LEAVES the footprint with the filter")
        if mpc is not None:
            wi = res.with_filter
            print(f"with MPC:       ZMP in [{mpc['zmp_min']:.3f}, {mpc['zmp_max']:.3f}] m, max joint tracking error "
                  f"{mpc['max_error_rad']:.4f} rad, fallbacks {mpc['fallbacks']}, solve median "
                  f"{mpc['solve_us_median']:.0f} us, {mpc['resolves']} re-solves on {mpc['corrected_samples']} "
                  f"samples to hold the true ZMP")
            print(f"joint tracking cost sum |theta - theta_ref|^2 dt: filter {_joint_cost(wi):.3g}, MPC "
                  f"{mpc['joint_cost']:.3g} rad^2 s; filter's cost sum |a - a_cmd|_W^2 dt: filter "
                  f"{wi.tracking_cost:.4g}, MPC {mpc['tracking_cost']:.4g}")
    return 0 if res.inside_with_filter else 1


def _controller(values: list[str], robot):
    """``(kind, compiled filter or None)`` of ``--controller``; :class:`InputError` for anything else
    than ``filter``, ``mpc`` or ``c DIR`` (a folder that is not an export with the filter, or one
    made for another robot, included)."""
    kind, rest = values[0], values[1:]
    if kind in ("filter", "mpc") and not rest:
        return kind, None
    if kind != "c" or len(rest) != 1:
        raise InputError(f"--controller must be 'filter', 'mpc' or 'c DIR' (got {' '.join(values)!r})")
    import linmodel
    from design.export import CompiledZmpFilter, ExportError, ExportMismatch

    try:
        return kind, CompiledZmpFilter(rest[0], linmodel.derive(robot))
    except (ExportError, ExportMismatch) as e:
        raise InputError(f"--controller: {e}") from None


def _joint_cost(run) -> float:
    import numpy as np
    return float(np.sum((run.joints - run.ref) ** 2) * (run.t[1] - run.t[0]))


def _mpc(robot, res, progress: bool) -> dict:
    """The swing with the MPC (design.mpc.zmp): ZMP range [m], tracking costs, solve times [us], the
    re-solves that held the true ZMP inside the margin (and the samples that took them)."""
    import numpy as np
    import linmodel
    from design.mpc.zmp import simulate_zmp_mpc

    label = "simulating the swing with the MPC"
    with Progress("zmp", [(label, 60.0)], enabled=progress) as bar, bar.stage(label):
        m = simulate_zmp_mpc(linmodel.derive(robot), res.scenario)
    r = m.run
    return {"zmp_min": float(np.nanmin(r.zmp)), "zmp_max": float(np.nanmax(r.zmp)),
            "max_error_rad": r.max_error_rad, "tracking_cost": r.tracking_cost, "joint_cost": m.joint_cost,
            "joint_cost_filter": _joint_cost(res.with_filter), "fallbacks": m.fallbacks,
            "resolves": int(m.resolves.sum()), "corrected_samples": int(np.count_nonzero(m.resolves)),
            "solve_us_median": float(np.median(m.solve_s) * 1e6),
            "solve_us_p99": float(np.percentile(m.solve_s, 99) * 1e6)}
