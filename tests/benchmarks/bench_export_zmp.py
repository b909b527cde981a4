"""Speed of the exported C ZMP filter step against the Python filter in the same process.

Run: ``pytest tests/benchmarks/bench_export_zmp.py -s`` (``-s`` prints the summary table).

The inputs are the ``ddc zmp`` swing's (paper robot, default filter settings): the state and the
tracker's command at each of its 1,200 control instants, recorded with the Python filter in the
loop, then replayed in order (so the warm starts are the swing's) through

- ``C``: ``ddc_zmp_filter_step`` of the compiled export (``-O2``; OSQP's sources ``-O2`` too),
  timed inside C, each step on its own (``clock_gettime``), the sequence replayed 20 times from
  ``ddc_zmp_filter_reset``;
- ``ctypes``: the same C step called from Python (:class:`design.export.CompiledZmpFilter`);
- ``Python``: :meth:`design.zmp.ZmpFilter.step` (its QP data compiled to C, OSQP's Python interface,
  polishing), a new filter replaying the same sequence.

Medians over the steps that solve a QP (status ``solved`` or ``infeasible``; a ``pass`` step only
evaluates the data) and over all steps; ratios against ``C`` of the same steps, in this process.
"""

from __future__ import annotations

import gc
import subprocess
import time

import numpy as np
import pytest

import linmodel
from design.export import CompiledZmpFilter, OSQP_FLAGS, controller_export, export_filter, export_sources
from design.zmp import ZmpFilter, ZmpFilterSettings, ZmpScenario, simulate_zmp

CC = linmodel.compile.find_compiler(None)
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler on this machine")
RESULTS: dict[str, float] = {}

_BENCH_C = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "ddc_zmp.h"

static int cmp(const void* a, const void* b)
{
    double x = *(const double*)a, y = *(const double*)b;
    return (x > y) - (x < y);
}

int main(int argc, char** argv)
{
    enum { REPS = 20, ROW = 2 * DDC_ZMP_NQ + DDC_ZMP_N };
    FILE* f = fopen(argv[1], "rb");
    long steps, k, ns = 0, na = 0;
    int r;
    double *data, *solving, *all, sink = 0.0;
    ddc_zmp_result res;
    if (argc < 2 || !f) return 2;
    fseek(f, 0, SEEK_END);
    steps = ftell(f) / (long)(sizeof(double) * ROW);
    fseek(f, 0, SEEK_SET);
    data = malloc(sizeof(double) * ROW * steps);
    solving = malloc(sizeof(double) * REPS * steps);
    all = malloc(sizeof(double) * REPS * steps);
    if (fread(data, sizeof(double) * ROW, steps, f) != (size_t)steps) return 2;
    for (r = 0; r < REPS; ++r) {
        ddc_zmp_filter_reset();
        for (k = 0; k < steps; ++k) {
            const double* row = data + k * ROW;
            struct timespec t0, t1;
            int status;
            double dt;
            clock_gettime(CLOCK_MONOTONIC, &t0);
            status = ddc_zmp_filter_step(row, row + DDC_ZMP_NQ, NULL, NULL, row + 2 * DDC_ZMP_NQ, &res);
            clock_gettime(CLOCK_MONOTONIC, &t1);
            dt = ((double)(t1.tv_sec - t0.tv_sec) * 1e9 + (double)(t1.tv_nsec - t0.tv_nsec)) * 1e-3;
            all[na++] = dt;
            if (status > 0) solving[ns++] = dt;
            sink += res.tau[0];
        }
    }
    qsort(solving, ns, sizeof(double), cmp);
    qsort(all, na, sizeof(double), cmp);
    printf("%.6g %.6g %.6g %ld %g\n", solving[ns / 2], solving[ns * 99 / 100], all[na / 2], ns / REPS, sink);
    return 0;
}
"""


class _Recorder:
    """The Python filter in the swing, recording each step's (q, qd, a_cmd)."""

    def __init__(self, filt: ZmpFilter):
        self.filt, self.rows = filt, []
        self.weights, self.evaluate = filt.weights, filt.evaluate

    def step(self, q, qd, a_cmd, tip_force=None, vehicle_accel=None):
        self.rows.append(np.concatenate([q, qd, a_cmd]))
        return self.filt.step(q, qd, a_cmd, tip_force, vehicle_accel)


def _timed(fn, rows, split) -> tuple[np.ndarray, np.ndarray]:
    """Per-step times [us] of ``fn(row)`` over ``rows`` and whether the step solved a QP."""
    ts, solving = np.empty(len(rows)), np.zeros(len(rows), bool)
    gc.disable()
    try:
        for k, row in enumerate(rows):
            q, qd, a = split(row)
            t0 = time.perf_counter()
            res = fn(q, qd, a)
            ts[k] = time.perf_counter() - t0
            solving[k] = res.status in ("solved", "infeasible")
    finally:
        gc.enable()
    return ts * 1e6, solving


def test_zmp_filter_step_speed(tmp_path):
    dyn = linmodel.derive(linmodel.paper_robot())
    rec = _Recorder(ZmpFilter(dyn, ZmpFilterSettings()))
    simulate_zmp(dyn, ZmpScenario(), rec)
    rows = np.array(rec.rows)
    out = tmp_path / "ctrl"
    for k, v in export_sources(controller_export(dyn.robot, "free"), export_filter(dyn)).items():
        (out / k).parent.mkdir(parents=True, exist_ok=True)
        (out / k).write_text(v)
    (out / "bench.c").write_text(_BENCH_C)
    rows.astype(np.float64).tofile(tmp_path / "steps.bin")
    inc = [f"-I{out}", f"-I{out / 'osqp'}", f"-I{out / 'osqp/inc/public'}", f"-I{out / 'osqp/inc/private'}"]
    srcs = [out / "bench.c", out / "ddc_zmp.c", out / "ddc_zmp_casadi.c", *sorted((out / "osqp/src").glob("*.c")),
            *sorted((out / "osqp").glob("*workspace.c"))]
    exe = tmp_path / "bench"
    subprocess.run([CC, *OSQP_FLAGS, *inc, "-o", str(exe), *map(str, srcs), "-lm"], check=True)
    text = subprocess.run([str(exe), str(tmp_path / "steps.bin")], capture_output=True, text=True, check=True).stdout
    c_solve, c_p99, c_all, n_solving = (float(v) for v in text.split()[:4])
    nq = dyn.nq
    split = lambda r: (r[:nq], r[nq:2 * nq], r[2 * nq:])
    compiled = CompiledZmpFilter(out, dyn)
    compiled.reset()
    ct_us, ct_solving = _timed(compiled.step, rows, split)
    py_us, py_solving = _timed(ZmpFilter(dyn, ZmpFilterSettings()).step, rows, split)
    assert np.array_equal(ct_solving, py_solving) and ct_solving.sum() == n_solving
    RESULTS.update(c=c_solve, c_p99=c_p99, c_all=c_all, solving=n_solving, steps=len(rows),
                   ctypes=float(np.median(ct_us[ct_solving])), ctypes_all=float(np.median(ct_us)),
                   python=float(np.median(py_us[py_solving])), python_all=float(np.median(py_us)))
    assert c_solve <= 20.0


def teardown_module(module):
    if not RESULTS:
        return
    r = RESULTS
    print(f"\nZMP filter step on the ddc zmp swing (paper robot), median [us] (ratio to C); "
          f"{r['solving']:.0f} of {r['steps']:.0f} steps solve a QP")
    print(f"{'':>12} | {'C (in C)':>9} {'p99':>6} | {'ctypes':>14} | {'Python filter':>16}")
    print(f"{'solving':>12} | {r['c']:>9.3g} {r['c_p99']:>6.3g} | {r['ctypes']:>7.3g} ({r['ctypes'] / r['c']:>4.1f}x) | "
          f"{r['python']:>8.3g} ({r['python'] / r['c']:>4.0f}x)")
    print(f"{'all steps':>12} | {r['c_all']:>9.3g} {'':>6} | {r['ctypes_all']:>7.3g} "
          f"({r['ctypes_all'] / r['c_all']:>4.1f}x) | {r['python_all']:>8.3g} ({r['python_all'] / r['c_all']:>4.0f}x)")
