"""Speed of the exported C controller step against the CasADi controller in the same process.

Run: ``pytest tests/benchmarks/bench_export.py -s`` (``-s`` prints the summary table).

For the paper's robot and an 8-link arm, both on a free vehicle (the default export):

- ``c``: one ``ddc_step`` of the compiled export (``-O2``), timed inside C: a tight loop of
  batches of 100 steps on recorded-like readings (noise on the encoders and the vehicle
  sensors), ``clock_gettime`` around each batch; the median per step over the batches;
- ``ctypes``: the same step called from Python (:class:`design.export.CompiledController`),
  per call: the C step plus the ctypes call overhead;
- ``casadi``: one call of the controller ``Function`` (``PeriodMap.controller_step``) from
  Python with NumPy arguments;
- ``vm``: the same Function as the simulator's software-in-the-loop evaluates it (CasADi's
  virtual machine on fixed buffers, no conversions).

Ratios are against ``c`` of the same robot, measured in this process.
"""

from __future__ import annotations

import gc
import subprocess
import time

import numpy as np
import pytest

import linmodel
from design.export import CompiledController, controller_export, export_sources
from design.export.software_in_loop import _Buffered
from design.simulation import BaseMotion, SimulationOptions, simulator

RESULTS: dict[str, dict[str, float]] = {}
CC = linmodel.compile.find_compiler(None)
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler on this machine")

_BENCH_C = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "ddc.h"

static int cmp(const void* a, const void* b)
{
    double x = *(const double*)a, y = *(const double*)b;
    return (x > y) - (x < y);
}

int main(void)
{
    enum { BATCHES = 400, PER = 100 };
    static double t[BATCHES];
    ddc_state s;
    ddc_measurement m[PER];
    ddc_reference r;
    ddc_output out;
    double sink = 0.0;
    int b, k, i;
    unsigned seed = 1u;
    ddc_init(&s);
    for (k = 0; k < PER; ++k) {
        double* v = (double*)&m[k];
        for (i = 0; i < (int)(sizeof(ddc_measurement) / sizeof(double)); ++i) {
            seed = seed * 1103515245u + 12345u;
            v[i] = 1e-3 * ((double)(seed >> 16 & 0x7fff) / 32768.0 - 0.5);
        }
        for (i = 0; i < DDC_N_JOINTS; ++i) m[k].theta[i] += 0.5;
    }
    for (i = 0; i < DDC_N_JOINTS; ++i) { r.theta[i] = 0.5; r.tau_ff[i] = 0.0; }
    for (b = 0; b < BATCHES; ++b) {
        struct timespec t0, t1;
        clock_gettime(CLOCK_MONOTONIC, &t0);
        for (k = 0; k < PER; ++k) {
            ddc_step(&s, &m[k], &r, &out);
            sink += out.tau[0];
        }
        clock_gettime(CLOCK_MONOTONIC, &t1);
        t[b] = ((double)(t1.tv_sec - t0.tv_sec) * 1e9 + (double)(t1.tv_nsec - t0.tv_nsec)) / PER;
    }
    qsort(t, BATCHES, sizeof t[0], cmp);
    printf("%.6g %.6g %g\n", t[BATCHES / 2] * 1e-3, t[BATCHES * 99 / 100] * 1e-3, sink);
    return 0;
}
"""


def _arm(n: int) -> linmodel.Robot:
    links = [{"length": 0.3 + 0.05 * i, "mass": 1.0 + 0.3 * i, "inertia": 0.02 + 0.01 * i, "com": 0.5}
             for i in range(n)]
    gains = {"kp": [400.0] * n, "kd": [40.0] * n, "ki": [100.0] * n, "kfp": [1.0] * n, "kfi": [1.0] * n}
    return linmodel.robot_from_dict({
        "vehicle": {"mass": 12.0, "inertia": 1.3, "stiffness": [2e5, 2e5, 2e5], "damping": [1e3, 1e3, 1e3],
                    "mount": [0.1, -0.05]},
        "links": links, "payload": {"mass": 2.0}, "controller": gains})


ROBOTS = {"paper": linmodel.paper_robot(), "8 links": _arm(8)}


def _per_call(fn, repeats: int = 2000) -> np.ndarray:
    ts = np.empty(repeats)
    gc.disable()
    try:
        for k in range(repeats):
            t0 = time.perf_counter()
            fn()
            ts[k] = time.perf_counter() - t0
    finally:
        gc.enable()
    return ts * 1e6


@pytest.mark.parametrize("name", list(ROBOTS))
def test_step_speed(name, tmp_path):
    robot = ROBOTS[name]
    sim = simulator(robot, "free", True, 2, jit=False)
    export = controller_export(robot, "free", sim)
    out = tmp_path / "ctrl"
    out.mkdir()
    for k, v in export_sources(export).items():
        (out / k).write_text(v)
    (out / "bench.c").write_text(_BENCH_C)
    exe = tmp_path / "bench"
    subprocess.run([CC, "-std=c99", "-O2", f"-I{out}", "-o", str(exe), str(out / "bench.c"), str(out / "ddc.c"),
                    str(out / "ddc_casadi.c"), "-lm"], check=True)
    c_median, c_p99 = (float(v) for v in subprocess.run([str(exe)], capture_output=True, text=True,
                                                         check=True).stdout.split()[:2])
    ctl = CompiledController(out)
    ctl.ref[:] = robot.nominal_joints
    ctl.m[:robot.n] = robot.nominal_joints
    ctypes_us = _per_call(ctl.step)
    P = sim.params(BaseMotion(), SimulationOptions())
    c0, m0 = export.rest_state, np.zeros(sim.measurement.size)
    m0[:robot.n] = robot.nominal_joints
    ref = robot.nominal_joints
    step = sim.controller_step
    casadi_us = _per_call(lambda: step(c0, m0, ref, P), 500)
    outs = [np.zeros(step.size1_out(i)) for i in range(3)]
    vm = _Buffered(step, [np.array(c0), m0, np.array(ref), P], outs)
    vm_us = _per_call(vm)
    assert np.allclose(outs[1], step(c0, m0, ref, P)[1].full().ravel())
    RESULTS[name] = {"c": c_median, "c_p99": c_p99, "ctypes": float(np.median(ctypes_us)),
                     "casadi": float(np.median(casadi_us)), "vm": float(np.median(vm_us))}
    assert c_median <= (2.0 if name == "paper" else 10.0)


def teardown_module(module):
    if not RESULTS:
        return
    print("\nexported controller step, median per step [us] (ratio to the C step)")
    print(f"{'robot':>8} | {'C (in C)':>9} {'p99':>6} | {'ctypes':>14} | {'CasADi call':>16} | {'CasADi VM':>14}")
    for name, r in RESULTS.items():
        print(f"{name:>8} | {r['c']:>9.3g} {r['c_p99']:>6.3g} | {r['ctypes']:>7.3g} ({r['ctypes'] / r['c']:>4.1f}x) | "
              f"{r['casadi']:>8.3g} ({r['casadi'] / r['c']:>4.0f}x) | {r['vm']:>7.3g} ({r['vm'] / r['c']:>4.0f}x)")
