"""ddc robot: print the paper's robot file, or check and echo a robot file."""

from __future__ import annotations

import argparse
import sys

import linmodel

from ..cli import add_robot_argument, load_robot_arg

NAME = "robot"
HELP = "print the built-in robot file (--example) or validate one (--robot FILE)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--example", action="store_true", help="print the paper's robot TOML, with comments")
    add_robot_argument(p)


def run(args: argparse.Namespace) -> int:
    if args.example or args.robot is None:
        sys.stdout.write(linmodel.example_toml())
        return 0
    robot = load_robot_arg(args.robot)
    sys.stdout.write(linmodel.robot_to_toml(robot))
    return 0
