"""ddc report: the HTML design report.

Exit 0 when every required check passes (the summary lists them), 1 when the report was written
and a required check failed, 2 on bad input (nothing computed, nothing written), 3 when the
report was written but a section could not be computed (its error is on the page).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from ..cli import INTERNAL_ERROR, InputError, add_force_argument, add_quiet_argument, add_robot_argument, load_robot_arg
from ..output import check_report_dir
from ..report import report_progress, report_time, write_report

NAME = "report"
HELP = "write the self-contained HTML design report (DIR/index.html)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_robot_argument(p)
    p.add_argument("--out", metavar="DIR", type=Path, default=Path("ddc-report"),
                   help="output directory (default: ddc-report/): a new or empty directory, or one an earlier "
                        "ddc report wrote (marker file .mobile-ddc-report) with --force; any other directory "
                        "or a file is refused (exit 2)")
    add_force_argument(p, "replace an earlier report in --out DIR (only a directory ddc report wrote, holding "
                          "nothing added since; never another directory or a file)")
    p.add_argument("--stamp", action="store_true",
                   help="name the time of the run and each section's seconds on the page (by default the page "
                        "holds no clock time: the same robot gives the same bytes); the environment variable "
                        "SOURCE_DATE_EPOCH (seconds since 1970 UTC) names that time instead, without timings "
                        "unless --stamp")
    p.add_argument("--quick", action="store_true",
                   help="a faster, coarser report for iterating on a design: coarser grids, fewer noise seeds and "
                        "a shorter fit window for the forced response, fewer trials (said so on the page)")
    add_quiet_argument(p)


def run(args: argparse.Namespace) -> int:
    try:
        stamp = report_time(args.stamp, os.environ.get("SOURCE_DATE_EPOCH"))
    except ValueError as e:
        raise InputError(str(e)) from None
    check_report_dir(args.out, args.force)          # refused before anything is computed
    robot = load_robot_arg(args.robot)
    check_simulated_suspension(robot)
    source = str(args.robot) if args.robot else "built-in paper robot"
    with report_progress(enabled=not args.quiet) as progress:
        index, page = write_report(robot, args.out, robot_source=source, force=args.force, stamp=stamp,
                                   timings=args.stamp, progress=progress, quick=args.quick)
    print(f"wrote {index}")
    for c in page.checks:
        if not c.passed:
            print(f"required check failed: {c.name}" + (f" ({c.detail})" if c.detail else ""))
    for title, error in page.errors:
        print(f"ddc: error: report section '{title}' could not be computed: {error}", file=sys.stderr)
    if page.errors:
        return INTERNAL_ERROR
    return 0 if page.passed else 1


def check_simulated_suspension(robot) -> None:
    """RobotConfigError (one line, exit 2, nothing computed) for a suspension the report's free-vehicle
    simulations cannot resolve with their fewest RK4 sub-steps (the certificate's, the insertion's
    default: 2 a period; linmodel.step_limit), instead of sections failing one by one."""
    import linmodel
    from design.stability import SUBSTEPS

    linmodel.check_rk4_step(linmodel.derive(robot.with_payload(0.0)), SUBSTEPS, "the report's RK4 substeps",
                            fixed=True)
