"""ddc bode: closed-loop responses from vehicle motion to end-effector error, with and without DDC."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from linmodel import strict_json
from ..cli import InputError, add_force_argument, add_robot_argument, load_robot_arg
from ..output import OutputError, check_file, png_is_ours, svg_is_ours, write_bytes

NAME = "bode"
HELP = "Bode responses from vehicle motion to end-effector error with and without DDC (Table 2)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_robot_argument(p)
    p.add_argument("--out", metavar="FILE", type=Path, default=None,
                   help="write the figure (PNG or SVG by the suffix), atomically; an existing file is replaced "
                        "only if ddc wrote it (its creator tag), any other only with --force; never a directory")
    add_force_argument(p, "let --out replace an existing file that ddc did not write")
    p.add_argument("--json", action="store_true",
                   help='print {"rows": [...], "margins": [...]} to stdout (gains in SI: m/rad, m/m)')
    p.add_argument("--freq", metavar="HZ", type=float, nargs="+", default=None,
                   help="frequencies to report [Hz] (default: Table 2's 0.06 0.1 0.5 1 100)")


#: How a file that ``--out`` may replace without ``--force`` is recognised (the figures' creator tag).
_OURS = {"png": png_is_ours, "svg": svg_is_ours}


def run(args: argparse.Namespace) -> int:
    from design.loops.frequency import TABLE2_HZ, bode_data, bode_json

    freqs = args.freq if args.freq is not None else list(TABLE2_HZ)
    for f in freqs:
        if not (math.isfinite(f) and f > 0):
            raise InputError(f"--freq must be finite and > 0 Hz (got {f:g})")
    fmt = None
    if args.out is not None:
        fmt = args.out.suffix.lower().lstrip(".")
        if fmt not in ("png", "svg"):
            raise InputError(f"--out must end in .png or .svg (got {str(args.out)!r})")
        check_file(args.out, args.force, _OURS[fmt])       # refused before anything is computed
    robot = load_robot_arg(args.robot)
    data = bode_data(robot, freqs)
    failed = None
    if args.out is not None:
        from ..figures import figure_bytes
        from ..figures.bode import bode_figure
        try:
            write_bytes(args.out, figure_bytes(bode_figure(data), fmt, dpi=120), force=args.force, ours=_OURS[fmt])
        except OutputError as e:            # the result is still printed; then one line about the figure
            failed = e
    if args.json:
        strict_json.dump(bode_json(data), sys.stdout, indent=1)
        sys.stdout.write("\n")
    else:
        _print_table(data)
    if failed is not None:
        sys.stdout.flush()
        raise failed
    return 0


def _print_table(data) -> None:
    print(f"{'f [Hz]':>8} {'input':>8} {'output':>14} {'without DDC':>12} {'with DDC':>12} {'ratio':>9}")
    for r in data.rows():
        w, d = r["gain_without_ddc"], r["gain_with_ddc"]
        ratio = w / d if d > 0 else math.inf
        print(f"{r['frequency_hz']:>8g} {r['input']:>8} {r['output']:>14} {w:>12.4g} {d:>12.4g} {ratio:>9.3g}")
