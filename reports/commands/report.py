"""ddc report: the HTML design report."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..cli import add_robot_argument, load_robot_arg
from ..report import write_report

NAME = "report"
HELP = "write the self-contained HTML design report (DIR/index.html)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_robot_argument(p)
    p.add_argument("--out", metavar="DIR", type=Path, default=Path("ddc-report"),
                   help="output directory (default: ddc-report/)")


def run(args: argparse.Namespace) -> int:
    robot = load_robot_arg(args.robot)
    index = write_report(robot, args.out, robot_source=str(args.robot) if args.robot else "built-in paper robot")
    print(f"wrote {index}")
    return 0
