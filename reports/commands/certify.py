"""ddc certify: stability certificates (paper Eqs. 17-19, the sampled PID loop, the coupled loop).

Exit 0 when every required check passes, 1 when any fails, 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from linmodel import strict_json
from ..cli import seed, InputError, add_force_argument, add_quiet_argument, add_robot_argument, load_robot_arg
from ..output import OutputError, check_file, write_text
from ..progress import Progress

NAME = "certify"
HELP = "certify closed-loop stability over a pose x payload grid (Lyapunov, eigenvalues, margins, LMI)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_robot_argument(p)
    p.add_argument("--grid", type=int, default=None, metavar="N",
                   help="grid points per joint axis and on the payload axis (default: 6 per axis, 6^3 poses x 6 "
                        "payloads for 3 links; for more links the finest grid of at most 5,000 points estimated "
                        "within 60 s, 2 per axis at least; any grid at most 20,000 points and within the time and "
                        "memory limits below)")
    p.add_argument("--max-seconds", type=float, default=None, metavar="S",
                   help="refuse a grid whose run is estimated longer than S seconds (default 120)")
    p.add_argument("--max-memory-gb", type=float, default=None, metavar="GB",
                   help="refuse a grid whose run is estimated to need more than GB gigabytes (default half the "
                        "machine's memory, at most 4)")
    p.add_argument("--payload-range", nargs=2, type=float, metavar=("MIN", "MAX"), default=None,
                   help="certified payload range [kg] (default 0 to the robot's payload)")
    p.add_argument("--pose-halfwidth-deg", type=float, default=15.0, metavar="DEG",
                   help="half-width of the pose box about the nominal pose [deg] (default 15)")
    p.add_argument("--scope", default="paper,sampled,coupled",
                   help="comma-separated parts: paper, sampled, coupled (default all)")
    p.add_argument("--require-robust", action="store_true",
                   help="the common quadratic Lyapunov function (LMI) must exist too")
    p.add_argument("--seed", type=seed, default=0, help="seed of the random initial errors (default 0)")
    p.add_argument("--json", action="store_true", help="print the certificate as JSON")
    p.add_argument("--out", metavar="FILE", default=None,
                   help="write the JSON certificate to FILE (atomically); an existing file is replaced only if it "
                        "is a certificate ddc wrote, any other only with --force; never a directory")
    add_force_argument(p, "let --out replace an existing file that is not a certificate ddc wrote")
    add_quiet_argument(p)


def certificate_is_ours(head: bytes) -> bool:
    """A JSON certificate ``ddc certify`` wrote (its ``"certificate"`` key names the package)."""
    try:
        doc = json.loads(head.decode("utf-8"))
    except ValueError:
        return False
    return isinstance(doc, dict) and doc.get("certificate") == "mobile-ddc stability"


def _validate(args: argparse.Namespace) -> None:
    if args.grid is not None and args.grid < 1:
        raise InputError(f"--grid must be >= 1 (got {args.grid})")
    if args.payload_range is not None:
        lo, hi = args.payload_range
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise InputError(f"--payload-range must be finite (got {lo} {hi})")
        if lo < 0:
            raise InputError(f"--payload-range MIN must be >= 0 kg (got {lo})")
        if lo > hi:
            raise InputError(f"--payload-range MIN must be <= MAX (got {lo} > {hi})")
    for flag, value in (("--max-seconds", args.max_seconds), ("--max-memory-gb", args.max_memory_gb)):
        if value is not None and not (np.isfinite(value) and value > 0):
            raise InputError(f"{flag} must be a positive number (got {value})")
    if not (np.isfinite(args.pose_halfwidth_deg) and args.pose_halfwidth_deg >= 0):
        raise InputError(f"--pose-halfwidth-deg must be >= 0 (got {args.pose_halfwidth_deg})")
    from design.stability.certificate import SCOPES
    parts = [s.strip() for s in args.scope.split(",") if s.strip()]
    bad = [s for s in parts if s not in SCOPES]
    if bad or not parts:
        raise InputError(f"--scope must be a comma-separated subset of {','.join(SCOPES)} (got {args.scope!r})")
    args.scope_parts = tuple(parts)
    if args.out:
        check_file(args.out, args.force, certificate_is_ours)      # refused before anything is computed


def _check_budget(robot, n: int, args: argparse.Namespace):
    """The grid's estimate (:func:`design.stability.cost.certify_cost`), refused with the largest
    ``--grid`` that fits when it is over the points, memory or time limit."""
    from design.stability.cost import DEFAULT_MAX_SECONDS, certify_cost, finest_grid, memory_limit_bytes
    from design.stability.grid import MAX_GRID_POINTS, grid_points
    max_s = args.max_seconds or DEFAULT_MAX_SECONDS
    max_b = args.max_memory_gb * 2 ** 30 if args.max_memory_gb else memory_limit_bytes()
    if finest_grid(robot, n, max_s, max_b, lowest=n, scope=args.scope_parts) == n:
        return certify_cost(robot, n, scope=args.scope_parts)
    largest = finest_grid(robot, min(n - 1, 199), max_s, max_b, scope=args.scope_parts)
    hint = f"use --grid {largest} or less" if largest else "no grid fits"
    points = grid_points(robot.n, n)
    if points > MAX_GRID_POINTS:
        raise InputError(f"--grid {n} on {robot.n} joints gives {points:,} grid points, more than {MAX_GRID_POINTS:,} "
                         f"(memory grows with points x states^2); {hint}")
    c = certify_cost(robot, n, scope=args.scope_parts)
    what = (f"about {c.bytes / 2 ** 30:.1f} GB, more than the {max_b / 2 ** 30:.1f} GB of --max-memory-gb"
            if c.bytes > max_b else f"about {c.seconds:,.0f} s, more than the {max_s:g} s of --max-seconds")
    raise InputError(f"--grid {n} on {robot.n} joints ({points:,} grid points, {c.states} states per loop) is "
                     f"estimated to need {what}; {hint} (or raise the limit)")


def run(args: argparse.Namespace) -> int:
    _validate(args)
    robot = load_robot_arg(args.robot)
    import warnings
    from design.stability.certificate import certify
    from design.stability.cost import default_grid
    n = args.grid or default_grid(robot)
    cost = _check_budget(robot, n, args)
    label = f"certifying {cost.points:,} grid points"
    with Progress("certify", [(label, cost.seconds)], enabled=not args.quiet) as bar, \
            bar.stage(label), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cert = certify(robot, n, args.payload_range,
                       np.deg2rad(args.pose_halfwidth_deg), scope=args.scope_parts, seed=args.seed,
                       require_robust=args.require_robust)
    doc = cert.to_dict()
    text = strict_json.dumps(doc, indent=2)
    failed = None
    if args.out:
        try:
            write_text(args.out, text + "\n", force=args.force, ours=certificate_is_ours)
        except OutputError as e:            # the result is still printed; then one line about the file
            failed = e
    if args.json:
        sys.stdout.write(text + "\n")
    else:
        print(f"{robot.name}: {doc['verdict']} ({cert.grid.size} grid points, {cert.seconds:.1f} s)")
        for c in cert.checks:
            req = "" if c.required else " (informational)"
            print(f"  {c.verdict.upper():4s} {c.part}.{c.name}: margin {c.margin:.4g}{req}  [{c.where}]")
    if failed is not None:
        sys.stdout.flush()
        raise failed
    return 0 if cert.passed else 1
