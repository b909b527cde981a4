"""The tip-over filter's QP stated in cvxpy: the reference of the tests and the benchmark's peer.

The same rows ``l <= A a <= u`` (from :meth:`design.zmp.filter.ZmpFilter.qp_data`) and cost
``1/2 |W^(1/2) (a - a_cmd)|^2`` as Parameters (DPP), solved by Clarabel (or any cvxpy solver)
to tighter tolerances than the filter's OSQP. Not the real-time path: about 1 ms a solve.
"""

from __future__ import annotations

import numpy as np

from .constraints import INF as _INF
from .filter import ZmpFilter
from .qp import silenced

__all__ = ["ZmpFilterReference"]


class ZmpFilterReference:
    """The filter's QP in cvxpy (Parameters, DPP): the reference for tests and benchmarks.

    Only rows with finite bounds are kept: Clarabel (through cvxpy) fails on rows bounded by
    1e20, the filter's stand-in for infinity.
    """

    def __init__(self, filt: ZmpFilter, solver: str = "CLARABEL"):
        import cvxpy as cp
        self.filter = filt
        self.solver = solver
        n, m = filt.n, filt.m
        self.a = cp.Variable(n)
        self.A = cp.Parameter((m, n))
        self.l = cp.Parameter(m)
        self.u = cp.Parameter(m)
        self.a_cmd = cp.Parameter(n)
        # Which rows have a finite lower / upper bound is structural (the same at every state).
        A, l, u = filt.qp_data(filt.dynamics.rest_state(), np.zeros(filt.nq))
        self._lo = np.flatnonzero(l > -_INF / 2)
        self._hi = np.flatnonzero(u < _INF / 2)
        Aa = self.A @ self.a
        cons = [Aa[self._lo] >= self.l[self._lo], Aa[self._hi] <= self.u[self._hi]]
        W = np.sqrt(filt.weights)
        self.problem = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(cp.multiply(W, self.a - self.a_cmd))), cons)

    def solve(self, q, qd, a_cmd, tip_force=None, vehicle_accel=None) -> tuple[np.ndarray | None, str]:
        """``(a, status)``; ``a`` is None unless cvxpy reports optimal."""
        A, l, u = self.filter.qp_data(q, qd, tip_force, vehicle_accel)
        self.A.value, self.l.value, self.u.value = A, np.clip(l, -_INF, _INF), np.clip(u, -_INF, _INF)
        self.a_cmd.value = np.asarray(a_cmd, dtype=float)
        with silenced():
            # The reference must be more accurate than the filter it checks: Clarabel's default
            # gap tolerance (1e-8 relative to an objective of ~1e5) leaves argmin errors of ~1e-2.
            opts = ({"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12}
                    if self.solver == "CLARABEL" else {})
            self.problem.solve(solver=self.solver, warm_start=True, **opts)
        status = self.problem.status
        return (None if status not in ("optimal",) else np.asarray(self.a.value).copy()), status
