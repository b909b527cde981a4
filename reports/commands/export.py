"""ddc export: the designed controller as a dependency-free C99 source tree (CasADi-generated step)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..cli import InputError, add_force_argument, add_robot_argument, load_robot_arg
from ..output import EXPORT_WRITTEN_BY, MARKER, check_report_dir, report_dir

NAME = "export"
HELP = ("write the sampled joint controller (sensor filters, estimators, PID, gravity compensation, DDC, "
        "torque limits) as C99: ddc.h API, CasADi-generated step, example main.c, CMakeLists.txt, README.md; "
        "with --zmp-filter also the tip-over QP filter (OSQP's embedded C)")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_robot_argument(p)
    p.add_argument("--out", metavar="DIR", type=Path, default=Path("ddc-controller"),
                   help="output directory (default: ddc-controller/), written atomically: a new or empty "
                        f"directory, or one an earlier ddc export wrote (marker file {MARKER}) with --force; any "
                        "other directory or a file is refused (exit 2), never overwritten")
    add_force_argument(p, "replace an earlier export in --out DIR (only a directory ddc export wrote, holding "
                          "nothing added since, e.g. no build/ folder; never another directory or a file)")
    p.add_argument("--payload-kg", metavar="KG", type=float, default=None,
                   help="the robot's payload mass [kg] instead of the robot file's (0 for `ddc insert --controller "
                        "c DIR`: its robots carry the segment, no payload of their own)")
    p.add_argument("--vehicle", choices=("free", "prescribed"), default="free",
                   help="free (default): the robot on its compliant vehicle, reaction-aware DDC; prescribed: a "
                        "vehicle whose motion is imposed, Eq. 16 as printed (what `ddc table2 --controller c DIR` "
                        "runs)")
    p.add_argument("--zmp-filter", action="store_true",
                   help="also the ZMP (tip-over) QP filter of `ddc zmp` (default settings) as embedded C: ddc_zmp.h "
                        "(ddc_zmp_filter_step, ddc_zmp_filter_step_torque after ddc_step), CasADi's QP data, OSQP's "
                        "generated solvers in osqp/ (not re-entrant: OSQP's workspaces are global); what `ddc zmp "
                        "--controller c DIR` runs")


def run(args: argparse.Namespace) -> int:
    check_report_dir(args.out, args.force, EXPORT_WRITTEN_BY)        # refused before anything is computed
    from design.export import controller_export, export_sources

    robot = load_robot_arg(args.robot)
    if args.payload_kg is not None:
        if not args.payload_kg >= 0:
            raise InputError(f"--payload-kg must be >= 0 (got {args.payload_kg:g})")
        robot = robot.with_payload(args.payload_kg)
    filt = None
    if args.zmp_filter:
        import linmodel
        from design.export.zmp_export import export_filter

        filt = export_filter(linmodel.derive(robot))
    files = export_sources(controller_export(robot, args.vehicle), filt)
    with report_dir(args.out, args.force, EXPORT_WRITTEN_BY) as tmp:
        for name, text in files.items():
            (tmp / name).parent.mkdir(parents=True, exist_ok=True)      # osqp/ of the ZMP filter
            (tmp / name).write_text(text, encoding="utf-8")
    extra = ", ZMP filter" if args.zmp_filter else ""
    print(f"wrote {args.out}/ ({args.vehicle} vehicle, {robot.n} joints, {robot.controller.sample_rate_hz:g} Hz{extra}): "
          f"cmake -S {args.out} -B {args.out}/build && cmake --build {args.out}/build && {args.out}/build/example")
    return 0
