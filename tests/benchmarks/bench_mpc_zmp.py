"""The ZMP swing's MPC QP (``ddc zmp --controller mpc``: 60 samples in 8 move blocks, 12 states,
3 torques, two soft ZMP rows a step: 24 inputs and 120 slacks) on the paper's robot: the solver as
it runs (:class:`design.mpc.DaqpMpc`: one DAQP workspace per structure, vectors updated, the
slack-free hard form first) against DAQP set up afresh on the whole soft problem every sample
(the former path), on the QP data of every sample of the swing, in one process.

Run: ``PYTHONPATH=$PWD python -m pytest tests/benchmarks/bench_mpc_zmp.py -s``; prints median and
99th percentile solve times, the ratio, and the largest difference of the first inputs.
"""

from __future__ import annotations

import time

import daqp
import numpy as np

import linmodel
from design.mpc import DaqpMpc, simulate_zmp_mpc
from design.mpc import solvers as mpc_solvers


def _recorded():
    """``[(structure, vectors)]`` of every sample of the swing (the structure of the last refresh)."""
    rec, init, solve = [], DaqpMpc.__init__, DaqpMpc.solve

    def keep(self, v):
        rec.append((self.structure, v))
        return solve(self, v)

    DaqpMpc.solve = keep
    try:
        simulate_zmp_mpc(linmodel.derive(linmodel.paper_robot()))
    finally:
        DaqpMpc.solve, DaqpMpc.__init__ = solve, init
    return rec


def _fresh_dense(structure, v):
    """DAQP on the whole condensed soft problem, set up from nothing (the former per-sample path)."""
    dq = structure.condensed(v)
    t0 = time.perf_counter()
    bu, bl = np.concatenate([dq.w_hi, dq.up]), np.concatenate([dq.w_lo, dq.lo])
    x, _, flag, _ = daqp.solve(dq.H, dq.g, dq.C, bu, bl, np.zeros(bu.size, dtype=np.int32))
    return np.asarray(x)[:structure.nb * structure.model.sizes[1]], int(flag), time.perf_counter() - t0


def test_zmp_mpc_solve_times():
    rec = _recorded()
    ours, solver, last = [], None, None
    for structure, v in rec:
        if solver is None:
            solver = DaqpMpc(structure)
        elif structure is not last:
            solver.refresh(structure)
        last = structure
        U, status, dt = solver.solve(v)
        ours.append((U.ravel(), status, dt))
    fresh = [_fresh_dense(s, v) for s, v in rec]
    t_ours = np.array([o[2] for o in ours])
    t_fresh = np.array([f[2] for f in fresh])
    both = [i for i, (o, f) in enumerate(zip(ours, fresh)) if o[1] in mpc_solvers.SOLVED and f[1] in mpc_solvers.SOLVED]
    du = max(float(np.max(np.abs(ours[i][0] - fresh[i][0]))) for i in both)
    for name, t in (("workspace + hard form first", t_ours), ("fresh DAQP on the soft form", t_fresh)):
        print(f"{name:>28}: median {1e6 * np.median(t):8.0f} us, p99 {1e6 * np.percentile(t, 99):8.0f} us")
    print(f"median ratio {np.median(t_fresh) / np.median(t_ours):.0f}x, p99 ratio "
          f"{np.percentile(t_fresh, 99) / np.percentile(t_ours, 99):.1f}x, {len(both)} of {len(rec)} samples solved by "
          f"both, largest first-input difference {du:.2e} (torque-limit units)")
    d = np.array([np.max(np.abs(ours[i][0] - fresh[i][0])) for i in both])
    print("first-input differences above 1e-4:", int(np.sum(d > 1e-4)), "above 1e-3:", int(np.sum(d > 1e-3)))
    assert len(both) == len(rec) and du < 1e-2
