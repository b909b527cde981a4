"""The MPC's QP at horizon 20 on the paper's robot: OSQP (sparse, warm-started), DAQP and ProxSuite
(condensed, dense) and cvxpy (the same QP, Parameters not used: rebuilt each solve) in one process.

Run: ``PYTHONPATH=$PWD python -m pytest tests/benchmarks/bench_mpc.py -s``; prints median and 99th
percentile solve times and the ratios against cvxpy.
"""

from __future__ import annotations

import time

import numpy as np

import linmodel
from design.mpc import SOLVERS, MpcController, MpcSettings, QpVectors, cvxpy_reference
from design.simulation import SimulationOptions, simulator
from design.simulation.table2 import Table2Scenario, scenario_robot


def _vectors(rng, N, n, nx, k):
    """A slowly varying sequence of samples (as in a closed loop: warm starts matter)."""
    x0 = np.concatenate([0.3 * np.sin(0.01 * k + np.arange(n)), 0.05 * np.cos(0.01 * k + np.arange(n)),
                         np.zeros(n)]) + rng.normal(0, 0.01, nx)
    return QpVectors(x0=x0, d=np.tile(np.sin(0.01 * k) * np.array([0.0, 0.0, 1.5]), (N, 1)), r=np.zeros((N, nx)),
                     u_prev=np.zeros(n), u_lo=-1 - 0.4 * np.ones(n), u_hi=1 - 0.4 * np.ones(n),
                     lo=-np.ones((N, n)), hi=np.ones((N, n)))


def test_mpc_solve_times():
    sc = Table2Scenario()
    robot = scenario_robot(linmodel.paper_robot(), sc)
    sim = simulator(robot, "prescribed", True, sc.substeps, jit=False)
    P = sim.params(sc.motion(1.0), SimulationOptions(ddc=False))
    ctrl = MpcController(sim, P, MpcSettings(horizon=20))
    s = ctrl.structure
    rng = np.random.default_rng(0)
    vs = [_vectors(rng, s.N, sim.n, s.model.sizes[0], k) for k in range(500)]
    times = {}
    for name, cls in SOLVERS.items():
        solver = cls(s)
        ts = [solver.solve(v)[2] for v in vs]
        times[name] = np.array(ts[10:])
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
