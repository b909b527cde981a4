"""ddc sweep: many robot variants through the analyses, on local cores (joblib) or a Dask cluster.

Writes DIR/table.parquet (a row per variant), DIR/table.csv with ``--csv``, DIR/report.html,
DIR/sweep.toml (the sweep file run) and DIR/variants/ (one stored result per variant: a rerun computes only what is missing). Exit 0
when the table and report are written (failing or error variants are results, in the table);
2 on a bad sweep file or option (one line; nothing computed).
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from ..cli import InputError, add_force_argument, add_quiet_argument

NAME = "sweep"
HELP = "design sweep: robot variants (a TOML sweep file) through linear/certify/table2/zmp, resumable"

_ADDRESS = re.compile(r"(tcp://|tls://|inproc://)?[A-Za-z0-9_.\-\[\]:]+:\d+")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", metavar="SPEC", type=Path, nargs="?", default=None,
                   help="the sweep file (TOML; `ddc sweep --example` prints one)")
    p.add_argument("--out", metavar="DIR", type=Path, default=None,
                   help="output folder (default: SPEC's name + '-sweep'): new, or an earlier sweep's (marker file "
                        ".mobile-ddc-sweep), where only the missing variants are computed (with --force: all of "
                        "them again); any other folder, --force or not, is refused")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--jobs", metavar="N", type=int, default=1,
                       help="local worker processes (joblib's loky pool; 1: this process)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="run the tasks on a Dask cluster: a scheduler address (tcp://host:port), or local:N "
                            "to start a LocalCluster of N workers on 127.0.0.1")
    add_force_argument(p, "recompute every variant in an earlier sweep's --out DIR, replacing its stored results "
                          "(never another folder)")
    p.add_argument("--csv", action="store_true", help="also write DIR/table.csv")
    p.add_argument("--map", metavar="KEY", nargs=2, default=None,
                   help="the two swept keys of the report's pass/fail map (default: the first two)")
    p.add_argument("--extract", metavar="HASH",
                   help="print the robot file of the variant with this hash (or a unique prefix) and stop")
    p.add_argument("--example", action="store_true", help="print the shipped example sweep file and stop")
    add_quiet_argument(p)


def _scheduler(text: str | None) -> str | None:
    if text is None:
        return None
    if text.startswith("local:"):
        count = text.split(":", 1)[1]
        if not count.isdigit() or int(count) < 1:
            raise InputError(f"--scheduler local:N needs a whole number N >= 1 (got {text!r})")
        return text
    if not _ADDRESS.fullmatch(text):
        raise InputError(f"--scheduler must be a scheduler address such as tcp://127.0.0.1:8786, or local:N (got {text!r})")
    return text


def _extract(spec, prefix: str) -> int:
    import linmodel
    hits = [v for v in spec.variants if v.hash.startswith(prefix.lower())]
    if len(hits) != 1:
        raise InputError(f"--extract {prefix!r} matches {len(hits)} variants of {spec.source} (needs exactly one)")
    v = hits[0]
    shown = ", ".join(f"{k} = {x:g}" for k, x in zip(spec.keys, v.values))
    sys.stdout.write(f"# variant {v.index} ({v.hash}) of sweep {spec.source}: {shown}\n")
    sys.stdout.write(linmodel.robot_to_toml(spec.robot(v)))
    return 0


def run(args: argparse.Namespace) -> int:
    from design.sweep import example_sweep_toml, load_sweep

    if args.example:
        sys.stdout.write(example_sweep_toml())
        return 0
    if args.spec is None:
        raise InputError("sweep: the sweep file SPEC is required (or --example)")
    if args.jobs < 1:
        raise InputError(f"--jobs must be >= 1 (got {args.jobs})")
    scheduler = _scheduler(args.scheduler)
    spec = load_sweep(args.spec)
    if args.extract:
        return _extract(spec, args.extract)
    if args.map:
        bad = [k for k in args.map if k not in spec.keys]
        if bad:
            raise InputError(f"--map {bad[0]!r} is not a swept key of {spec.source} (swept: {', '.join(spec.keys)})")
    return _run(spec, args, scheduler)


def _run(spec, args, scheduler) -> int:
    import linmodel
    from design.sweep import SweepStore, StoreError, result_table, run_sweep
    from design.sweep.store import atomic_write

    out = args.out or Path(f"{args.spec.stem}-sweep")
    try:
        store = SweepStore(out)
    except StoreError as e:
        raise InputError(str(e)) from None
    # the sweep file beside its results: its seed and grids are what the hashes were made of
    atomic_write(out / "sweep.toml", Path(spec.source).read_bytes())
    done = run_sweep(spec, store, jobs=args.jobs, scheduler=scheduler, progress=not args.quiet,
                     recompute=args.force)
    table = result_table(spec, store.records(spec, done.records))
    import io

    import pyarrow.csv
    import pyarrow.parquet as pq
    buf = io.BytesIO()
    pq.write_table(table, buf)
    atomic_write(out / "table.parquet", buf.getvalue())
    if args.csv:
        buf = io.BytesIO()
        pyarrow.csv.write_csv(table, buf)
        atomic_write(out / "table.csv", buf.getvalue())
    from ..sweep_report import sweep_page
    html = sweep_page(spec, table, map_keys=tuple(args.map) if args.map else None,
                      version=linmodel.__version__)
    atomic_write(out / "report.html", html.encode("utf-8"))
    errors = table.num_rows - table.column("error").null_count
    print(f"wrote {out / 'table.parquet'}{' and table.csv' if args.csv else ''}, {out / 'report.html'}: "
          f"{len(spec.variants)} variants ({done.computed} computed, {done.stored_before} found stored, "
          f"{errors} errors) in {done.seconds:.1f} s")
    return 0
