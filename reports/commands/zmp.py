"""ddc zmp: the tip-over scenario (Eq. 20) without and with the real-time QP filter."""

from __future__ import annotations

import argparse
import json
import sys

from ..cli import add_quiet_argument, add_robot_argument, load_robot_arg
from ..progress import Progress

NAME = "zmp"
HELP = ("simulate a fast arm swing with the payload without and with the ZMP (tip-over) filter; "
        "exit 1 if the filtered ZMP leaves the footprint")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_robot_argument(p)
    p.add_argument("--json", action="store_true",
                   help='print {"footprint", "margin", "without_filter", "with_filter"} (metres, world frame)')
    add_quiet_argument(p)


#: Seconds of the derivation and both simulations on the paper's robot, two cores.
SECONDS = 0.8


def run(args: argparse.Namespace) -> int:
    import linmodel
    from design.zmp.scenario import run_zmp_scenario

    robot = load_robot_arg(args.robot)
    label = "simulating the swing without and with the filter"
    with Progress("zmp", [(label, SECONDS)], enabled=not args.quiet) as bar, bar.stage(label):
        res = run_zmp_scenario(linmodel.derive(robot))
    summary = res.summary()
    if args.json:
        sys.stdout.write(json.dumps(summary, indent=2) + "\n")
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
    return 0 if res.inside_with_filter else 1
