"""Wall time of ``ddc report`` as a user runs it (a new process: imports, compilation, every section,
the figures, the write), on the paper's robot and on a 5-link arm made from ``ddc robot --example``
(targets: 15 s and 60 s), full and ``--quick``.

Run: ``pytest tests/benchmarks/bench_report.py -s``. The peer in the same run is the same full
report in one process: Table 2's forced response in one process instead of two
(``REPORT_JOBS = 1``) and nothing computed or drawn beside the rest (``reports.background``
off); the machine's load average is printed with each time, since the machine may be shared.
The package's modules are byte-compiled first, as an installed package's are.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

import linmodel
from strategies import example_arm

ROOT = Path(__file__).resolve().parents[2]

#: ``ddc report`` with Table 2's processes set first (argv[1]); the rest of argv is the command line.
_SCRIPT = ("import sys; from reports.sections import table2 as t; t.REPORT_JOBS = int(sys.argv[1]); "
           "from reports import background as b; b.available = b.available if t.REPORT_JOBS > 1 else (lambda: False); "
           "sys.argv[1:] = sys.argv[2:]; from reports.cli import console; console()")

_TIMES: dict[str, tuple[float, str]] = {}


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


@pytest.fixture(scope="module")
def bytecode() -> dict[str, str]:
    """The environment of an installed package: its modules byte-compiled (pip does so on install;
    here into the tree's ``__pycache__``), since a machine with ``PYTHONDONTWRITEBYTECODE`` set
    would otherwise compile the package's source on every run (0.3 s here)."""
    subprocess.run([sys.executable, "-m", "compileall", "-q", *(str(ROOT / p) for p in ("linmodel", "design", "reports"))],
                   check=True)
    return dict(os.environ, PYTHONPATH=str(ROOT))


def _report(tmp_path: Path, env: dict[str, str], robot: str | None, jobs: int, *extra: str) -> float:
    args = [sys.executable, "-c", _SCRIPT, str(jobs), "report", "--quiet", "--out", str(tmp_path / "out"), *extra]
    if robot is not None:
        args += ["--robot", robot]
    t0 = time.perf_counter()
    r = subprocess.run(args, env=env, capture_output=True, text=True, cwd=tmp_path)
    seconds = time.perf_counter() - t0
    assert r.returncode in (0, 1), r.stderr
    assert (tmp_path / "out" / "index.html").stat().st_size > 100_000
    return seconds


@pytest.mark.parametrize("case", ["paper", "paper-1-process", "paper-quick", "5-link", "5-link-quick"])
def test_bench_report(benchmark, tmp_path, bytecode, case):
    robot = None
    if case.startswith("5-link"):
        robot = str(tmp_path / "arm5.toml")
        Path(robot).write_text(linmodel.robot_to_toml(linmodel.robot_from_dict(example_arm(5))))
    jobs = 1 if case.endswith("1-process") else 2
    extra = ("--quick",) if case.endswith("quick") else ()
    seconds = benchmark.pedantic(_report, args=(tmp_path, bytecode, robot, jobs, *extra), rounds=1, iterations=1)
    _TIMES[case] = (seconds, _load())
    print(f"\nddc report {case}: {seconds:.1f} s (load average {_TIMES[case][1]})")
    if {"paper", "paper-1-process"} <= _TIMES.keys():
        print(f"two processes for the forced response: {_TIMES['paper-1-process'][0] / _TIMES['paper'][0]:.2f}x "
              "faster than one")
