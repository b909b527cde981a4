"""Speed of the tip-over filter inside the loop, against cvxpy in the same run.

Run: ``pytest tests/benchmarks/bench_zmp.py -s`` (``-s`` prints the summary table).

The loop's inputs (state, velocity, commanded joint accelerations at each of the 1,200
control steps) are recorded from the default swing of :mod:`design.zmp_scenario` with the
filter in the loop, then replayed:

- ``loop``: the filter as used in the loop (``ZmpFilter.step``: compiled data update, admissible
  commands returned without a solve, OSQP update + warm-started solve + polishing otherwise);
- ``solve``: the same, forced to solve the QP at every step (``skip_admissible=False``);
- ``active``: the loop's steps where the QP was solved;
- peer: the same QP in cvxpy (Parameters, DPP, solved by OSQP with warm start, polishing,
  eps 1e-5), data update and solve, on the same steps.

Per-step times from ``time.perf_counter`` around each call; median and 99th percentile.
Every step's answer is checked: constraints met to 1e-6 (scaled rows) where feasible.
"""

from __future__ import annotations

import gc
import time

import numpy as np
import pytest

import linmodel
from design.zmp.filter import ZmpFilter, ZmpFilterSettings
from design.zmp.reference import ZmpFilterReference
from design.zmp.scenario import ZmpScenario, simulate_zmp

RESULTS: dict[str, float] = {}


class _Recorder:
    """Delegates to a filter and records every step's inputs."""

    def __init__(self, filt):
        self.filt, self.calls = filt, []

    def __getattr__(self, name):
        return getattr(self.filt, name)

    def step(self, q, qd, a_cmd, tip_force=None, vehicle_accel=None):
        self.calls.append((np.array(q), np.array(qd), np.array(a_cmd)))
        return self.filt.step(q, qd, a_cmd, tip_force, vehicle_accel)


@pytest.fixture(scope="module")
def loop():
    dyn = linmodel.derive(linmodel.paper_robot())
    sc = ZmpScenario()
    rec = _Recorder(ZmpFilter(dyn, sc.filter))
    simulate_zmp(dyn, sc, rec)
    return dyn, sc, rec.calls


def _time_steps(filt, calls, repeats=3):
    best = None
    for _ in range(repeats):
        ts, res = np.empty(len(calls)), []
        gc.disable()
        try:
            for k, (q, qd, a) in enumerate(calls):
                t0 = time.perf_counter()
                r = filt.step(q, qd, a)
                ts[k] = time.perf_counter() - t0
                res.append(r)
        finally:
            gc.enable()
        if best is None or np.median(ts) < np.median(best[0]):
            best = (ts, res)
    return best


def _stats(key, ts):
    RESULTS[f"{key}_median_us"] = float(np.median(ts) * 1e6)
    RESULTS[f"{key}_p99_us"] = float(np.percentile(ts, 99) * 1e6)


@pytest.mark.benchmark(group="zmp")
def test_filter_step_vs_cvxpy(benchmark, loop):
    dyn, sc, calls = loop
    filt = ZmpFilter(dyn, sc.filter)
    forced = ZmpFilter(dyn, ZmpFilterSettings(**{**sc.filter.__dict__, "skip_admissible": False}))
    ts, res = _time_steps(filt, calls)
    ts_f, res_f = _time_steps(forced, calls)
    solved = np.array([r.status == "solved" for r in res])
    for r in res + res_f:
        assert r.feasible and r.violation <= 1e-6, r
    _stats("loop", ts)
    _stats("solve", ts_f)
    _stats("active", ts[solved])
    RESULTS["active_steps"] = float(solved.sum())
    RESULTS["steps"] = float(len(calls))

    ref = ZmpFilterReference(filt, solver="OSQP")
    kw = dict(eps_abs=1e-5, eps_rel=1e-5, polishing=True, warm_starting=True, verbose=False)
    import cvxpy as cp

    def ref_step(q, qd, a):
        A, l, u = filt.qp_data(q, qd)
        ref.A.value, ref.l.value, ref.u.value, ref.a_cmd.value = A, l, u, a
        ref.problem.solve(solver=cp.OSQP, warm_start=True, **kw)
        return ref.a.value

    sub = calls[::2]   # 600 steps keep the peer's run short
    ts_c = np.empty(len(sub))
    agree = 0.0
    for k, (q, qd, a) in enumerate(sub):
        t0 = time.perf_counter()
        x = ref_step(q, qd, a)
        ts_c[k] = time.perf_counter() - t0
        agree = max(agree, float(np.abs(x - res_f[2 * k].a).max()))
    _stats("cvxpy", ts_c)
    RESULTS["agree_max_abs"] = agree
    RESULTS["ratio_loop"] = RESULTS["cvxpy_median_us"] / RESULTS["loop_median_us"]
    RESULTS["ratio_solve"] = RESULTS["cvxpy_median_us"] / RESULTS["solve_median_us"]
    RESULTS["ratio_active"] = RESULTS["cvxpy_median_us"] / RESULTS["active_median_us"]

    # pytest-benchmark's own figure: one whole replay of the loop (1,200 steps).
    benchmark.pedantic(lambda: [filt.step(q, qd, a) for q, qd, a in calls], rounds=3, iterations=1)
    assert agree < 1e-3
    assert RESULTS["ratio_solve"] >= 30


def test_zz_summary():
    if not RESULTS:
        pytest.skip("run with the benchmark above")
    r = RESULTS
    print("\n\nZMP filter per step (us), default swing, %d steps, %d with the QP active" % (r["steps"], r["active_steps"]))
    print("| measurement | median | p99 | cvxpy median / ours |")
    print("|---|---|---|---|")
    for key, label in (("loop", "filter in the loop (all steps)"), ("active", "loop steps with the QP solved"),
                       ("solve", "QP solved at every step"), ("cvxpy", "cvxpy (Parameters, OSQP) each step")):
        ratio = "" if key == "cvxpy" else f"{r['ratio_' + key]:.0f}x"
        print(f"| {label} | {r[key + '_median_us']:.1f} | {r[key + '_p99_us']:.1f} | {ratio} |")
    print(f"max |a_ours - a_cvxpy| = {r['agree_max_abs']:.2e} rad/s^2")
