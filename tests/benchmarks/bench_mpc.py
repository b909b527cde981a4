"""The MPC's QP at horizon 20 on the paper's robot: OSQP (sparse, warm-started), DAQP and ProxSuite
(condensed, dense) and cvxpy (the same QP, Parameters not used: rebuilt each solve) in one process,
on the QP data of 500 samples of a closed-loop Table 2 run at 1 Hz.

Run: ``PYTHONPATH=$PWD python -m pytest tests/benchmarks/bench_mpc.py -s``; prints median and 99th
percentile solve times and the ratios against cvxpy.
"""

from __future__ import annotations

import time

import numpy as np

import linmodel
from design.mpc import SOLVERS, MpcController, MpcSettings, cvxpy_reference, simulate_mpc
from design.simulation import SimulationOptions, simulator
from design.simulation.table2 import Table2Scenario, scenario_robot


def _recorded(sim, P, settings, motion, duration_s=0.6):
    """The QP data of every sample of a closed-loop Table 2 run (the warm starts see what they
    would see in the loop)."""
    ctrl = MpcController(sim, P, settings)
    rec, solve = [], ctrl.solver.solve

    def keep(v):
        rec.append(v)
        return solve(v)

    ctrl.solver.solve = keep
    simulate_mpc(sim, ctrl, duration_s, motion, SimulationOptions(ddc=False), np.random.default_rng(0))
    return ctrl.structure, rec


def test_mpc_solve_times():
    sc = Table2Scenario()
    robot = scenario_robot(linmodel.paper_robot(), sc)
    sim = simulator(robot, "prescribed", True, sc.substeps, jit=False)
    P = sim.params(sc.motion(1.0), SimulationOptions(ddc=False))
    s, vs = _recorded(sim, P, MpcSettings(horizon=20, solver="daqp"), sc.motion(1.0))
    vs = vs[100:]
    times = {}
    for name, cls in SOLVERS.items():
        solver = cls(s)
        ts = [solver.solve(v)[2] for v in vs]
        times[name] = np.array(ts[10:])
        _ = ts
    ts = []
    for v in vs[:20]:
        t0 = time.perf_counter()
        cvxpy_reference(s, v, solver="OSQP")
        ts.append(time.perf_counter() - t0)
    times["cvxpy (OSQP)"] = np.array(ts)
    ref = np.median(times["cvxpy (OSQP)"])
    for name, t in times.items():
        print(f"{name:>14}: median {1e6 * np.median(t):8.0f} us, p99 {1e6 * np.percentile(t, 99):8.0f} us, "
              f"{ref / np.median(t):6.1f}x faster than cvxpy")
    assert all(np.all(np.isfinite(t)) for t in times.values())
