"""Solvers of the MPC's QP (:mod:`design.mpc.problem`): OSQP on the sparse form (the default), DAQP
and ProxSuite on the condensed dense form (peers, and DAQP as an option), cvxpy as the reference.

Every ``solve`` returns ``(inputs U (Nb, nu), status, solve time [s])`` and never raises: a refused
update, a failed factorisation or an unsolved problem comes back as a status (:data:`SOLVED`
holds the good ones) with ``U`` NaN, and the caller falls back (:mod:`design.mpc.controller`).
After it, ``iterations`` holds the solver's own iteration count of that solve (OSQP's ADMM
iterations, DAQP's active-set changes over the problems it solved, ProxSuite's ``info.iter``;
0 where it failed before iterating): a measure of the solver's effort that, unlike the clock time,
is the same on every run of the same data.

OSQP (1.1.3): set up once per operating point; each sample updates only ``q, l, u`` and warm-starts
from the last solution; an operating-point refresh updates ``P`` and ``A``'s values in place when
the new matrices keep the sparsity pattern (the model's nonzeros), and sets up afresh otherwise. Its output is kept off ``stdout``
(:class:`design.zmp.qp.silenced`).
"""

from __future__ import annotations

import time

import numpy as np
import osqp
import scipy.sparse as sp

from ..zmp.qp import silenced
from .problem import BIG, QpStructure, QpVectors

__all__ = ["OsqpMpc", "DaqpMpc", "ProxsuiteMpc", "cvxpy_reference", "SOLVED", "SOLVERS"]

#: Statuses of a usable answer: OSQP's solved (1) and solved inaccurate (2), DAQP's optimal (1) and
#: soft-optimal (2); ProxSuite's solved is mapped to 1.
SOLVED = frozenset({1, 2})
#: Status of an update or a solve that raised or was refused (not a solver's own value).
FAILED = -100
#: DAQP's exit flag of a problem it proved infeasible (not retried from a fresh start).
DAQP_INFEASIBLE = -1
#: DAQP's active-set changes allowed in one solve (its Python build's default is 10,000). The
#: paper robot's samples take at most 138 over all their solves; a problem DAQP cycles on (a 2-link
#: arm sampled at 100 Hz on a stiff suspension) then fails in 1,000 and falls back, instead of
#: spending 0.7 s a sample on four attempts of 10,000 (86 s for a swing of 120 samples).
DAQP_ITER_LIMIT = 1000
#: OSQP's infinity (rows bounded by it are free; a finite large bound would be a constraint row).
OSQP_INF = 1e30


def _pattern(Az: np.ndarray) -> sp.csc_matrix:
    """The CSC pattern (ones) of the nonzeros of ``Az``."""
    mask = Az != 0
    return sp.csc_matrix((np.ones(int(mask.sum())), np.nonzero(mask)), shape=Az.shape)


class OsqpMpc:
    """OSQP on the sparse form; ``eps`` its absolute and relative tolerances, ``rho`` its initial
    step (adaptive), ``max_iter`` its iteration limit (the p99 bound of a solve)."""

    name = "osqp"

    def __init__(self, structure: QpStructure, eps: float = 1e-4, max_iter: int = 400, polish: bool = False):
        self.structure, self.iterations = structure, 0
        self._settings = dict(verbose=False, warm_starting=True, polishing=polish, eps_abs=eps, eps_rel=eps,
                              max_iter=max_iter, check_termination=10, adaptive_rho=True, scaling=10)
        self._setup()

    def _setup(self) -> None:
        """Set up at the structure's matrices; the constraint pattern is their nonzeros (a refresh
        whose matrices leave it sets up again)."""
        P, Az = self.structure.matrices()
        self._pat = _pattern(Az)
        self._pat.sort_indices()
        self._rows = self._pat.indices
        self._cols = np.repeat(np.arange(self._pat.shape[1]), np.diff(self._pat.indptr))
        A = self._pat.copy()
        A.data = Az[self._rows, self._cols]
        self._P = P
        self.problem = osqp.OSQP()
        n, mrows = self.structure.n_vars, self.structure.n_rows
        with silenced():
            self.problem.setup(P, np.zeros(n), A, -np.ones(mrows), np.ones(mrows), **self._settings)

    def refresh(self, structure: QpStructure) -> int:
        """New model matrices (same sizes and horizon): values updated in place; 0, or
        :data:`FAILED` after which the problem is set up afresh."""
        self.structure = structure
        P, Az = structure.matrices()
        try:
            with silenced():
                outside = np.count_nonzero(Az) != np.count_nonzero(Az[self._rows, self._cols])
                if P.nnz != self._P.nnz or outside:
                    raise ValueError("pattern changed")
                self.problem.update(Px=P.data, Ax=Az[self._rows, self._cols])
            self._P = P
            return 0
        except Exception:
            self._setup()
            return FAILED

    def solve(self, v: QpVectors) -> tuple[np.ndarray, int, float]:
        s = self.structure
        nu = s.model.sizes[1]
        t0 = time.perf_counter()
        self.iterations = 0
        try:
            q, l, u = s.vectors(v)
            l, u = np.where(l <= -BIG, -OSQP_INF, l), np.where(u >= BIG, OSQP_INF, u)
            with silenced():
                solver = getattr(self.problem, "_solver", None)
                if solver is not None and hasattr(solver, "update_data_vec"):
                    if solver.update_data_vec(q=q, l=l, u=u):
                        raise ValueError("update refused")
                    solver.solve()
                    x, status = np.array(solver.solution.x), int(solver.info.status_val)
                    self.iterations = int(solver.info.iter)
                else:
                    self.problem.update(q=q, l=l, u=u)
                    res = self.problem.solve(raise_error=False)
                    x, status = np.array(res.x), int(res.info.status_val)
                    self.iterations = int(res.info.iter)
        except Exception:
            self._setup()
            return np.full((s.nb, nu), np.nan), FAILED, time.perf_counter() - t0
        dt = time.perf_counter() - t0
        if status not in SOLVED or not np.all(np.isfinite(x)):
            return np.full((s.nb, nu), np.nan), status, dt
        self.z = x
        return x[s.slices[0]].reshape(s.nb, nu), status, dt


class _DaqpWorkspace:
    """One ``daqp.Model``: set up at the first call, then only its vectors updated (each solve
    starting from the last active set). General rows free on both sides (at :data:`BIG`) are left
    out; a call where one of them binds sets it up again, as does a refused update (at once, in
    the same call) or a failed solve: one that the warm start may have caused (any failure but
    "infeasible", :data:`DAQP_INFEASIBLE`: e.g. cycling from an active set the new matrices no
    longer suit) is solved again from a fresh setup in the same call."""

    def __init__(self, daqp):
        self._daqp, self._model, self._keep, self.stale = daqp, None, None, False
        self.iterations = 0

    def solve(self, H, g, C, lo, up, w_lo, w_hi) -> tuple[np.ndarray, int]:
        """``min 1/2 w' H w + g' w``, ``lo <= C w <= up``, ``w_lo <= w <= w_hi``: ``(w, DAQP's flag)``.
        After :attr:`stale` is set (new matrices, same sizes) the matrices are updated in place,
        the last active set kept as the start. :attr:`iterations`: DAQP's count of this call (0 if
        it did not get to solve; both solves' where the warm one failed)."""
        self.iterations = 0
        x, flag, warm = self._attempt(H, g, C, lo, up, w_lo, w_hi)
        if warm and flag not in SOLVED and flag != DAQP_INFEASIBLE:
            self._model = None
            x, flag, _ = self._attempt(H, g, C, lo, up, w_lo, w_hi)
        return x, flag

    def _attempt(self, H, g, C, lo, up, w_lo, w_hi) -> tuple[np.ndarray, int, bool]:
        """One solve (:meth:`solve`'s arguments): ``(w, flag, whether the workspace was reused)``."""
        keep = (up < 0.5 * BIG) | (lo > -0.5 * BIG)      # a bound at BIG less a row's offset is free too
        if self._model is not None and (np.any(keep & ~self._keep) or keep.size != self._keep.size):
            self._model = None
        if self._model is not None and self.stale and not np.any(self._keep):
            self._model = None      # new matrices, no general rows: DAQP 0.11's update then reads A out of bounds
        if self._model is not None:
            bu, bl = np.concatenate([w_hi, up[self._keep]]), np.concatenate([w_lo, lo[self._keep]])
            mats = dict(H=H, A=np.ascontiguousarray(C[self._keep])) if self.stale else {}
            try:
                flag = int(self._model.update(f=g, bupper=bu, blower=bl, **mats))
            except Exception:       # its wrapper refusing the data
                flag = -1
            if flag < 0:            # refused: set up afresh below
                self._model = None
        warm = self._model is not None
        if self._model is None:
            bu, bl = np.concatenate([w_hi, up[keep]]), np.concatenate([w_lo, lo[keep]])
            model = self._daqp.Model()
            flag = int(model.setup(H, g, np.ascontiguousarray(C[keep]), bu, bl, np.zeros(bu.size, dtype=np.int32))[0])
            if flag < 0:            # e.g. a row infeasible on its own (DAQP's setup checks)
                return np.full(H.shape[0], np.nan), flag, False
            model.settings = {"iter_limit": DAQP_ITER_LIMIT}
            self._model, self._keep = model, keep
        self.stale = False
        x, _, flag, info = self._model.solve()
        self.iterations += int(info.get("iterations", 0)) if isinstance(info, dict) else 0
        if int(flag) not in SOLVED:
            self._model = None
        return np.asarray(x), int(flag), warm


class DaqpMpc:
    """DAQP (dual active set, dense) on the condensed form, its workspaces set up at the first
    sample after a refresh and only their vectors updated after (:class:`_DaqpWorkspace`).

    With soft rows, the problem without slacks (the soft rows hard, the inputs ``U`` alone) is
    solved first: where it is feasible its solution is the soft problem's (the exact penalty,
    ``rho`` above its multipliers), in a fraction of the time (the slacks, one per row and step,
    are most of the variables and, at zero, of the active set); where it is infeasible the soft
    problem is solved. The time returned is the solver's (setups when they happen, updates and
    solves), the condensing of the vectors excluded (as for the other dense peer)."""

    name = "daqp"

    def __init__(self, structure: QpStructure):
        import daqp
        self._daqp, self.iterations = daqp, 0
        self.refresh(structure)

    def refresh(self, structure: QpStructure) -> int:
        """New model matrices: the workspaces' matrices are updated at the next sample (their
        active sets kept); new sizes set them up afresh."""
        old = getattr(self, "structure", None)
        self.structure = structure
        if old is None or old.n_vars != structure.n_vars or old.nb != structure.nb:
            self._hard, self._soft = _DaqpWorkspace(self._daqp), _DaqpWorkspace(self._daqp)
        else:
            self._hard.stale = self._soft.stale = True
        return 0

    def solve(self, v: QpVectors) -> tuple[np.ndarray, int, float]:
        s = self.structure
        nu = s.model.sizes[1]
        nU, nS = s.nb * nu, s.N * s.model.sizes[3]
        t0 = time.perf_counter()
        self.iterations = 0
        try:
            dq = s.condensed(v)
            t0 = time.perf_counter()
            flag = 0
            if nS:      # its failure of any kind is the soft problem's turn
                x, flag = self._hard.solve(dq.H[:nU, :nU], dq.g[:nU], dq.C[:nS, :nU], dq.lo[:nS], dq.up[nS:],
                                           dq.w_lo[:nU], dq.w_hi[:nU])
                self.iterations += self._hard.iterations
            if flag not in SOLVED:
                x, flag = self._soft.solve(dq.H, dq.g, dq.C, dq.lo, dq.up, dq.w_lo, dq.w_hi)
                self.iterations += self._soft.iterations
            dt = time.perf_counter() - t0
        except Exception:
            self._hard, self._soft = _DaqpWorkspace(self._daqp), _DaqpWorkspace(self._daqp)
            return np.full((s.nb, nu), np.nan), FAILED, time.perf_counter() - t0
        if flag not in SOLVED or not np.all(np.isfinite(x)):
            return np.full((s.nb, nu), np.nan), flag, dt
        return x[:nU].reshape(s.nb, nu), flag, dt


class ProxsuiteMpc:
    """ProxSuite's dense ProxQP on the condensed form, warm-started by ``update`` of the vectors."""

    name = "proxsuite"

    def __init__(self, structure: QpStructure, max_iter: int = 200):
        self.structure, self.max_iter = structure, max_iter
        self._qp, self.iterations = None, 0

    def refresh(self, structure: QpStructure) -> int:
        self.structure, self._qp = structure, None
        return 0

    def solve(self, v: QpVectors) -> tuple[np.ndarray, int, float]:
        from proxsuite import proxqp
        s = self.structure
        nu = s.model.sizes[1]
        t0 = time.perf_counter()
        self.iterations = 0
        try:
            dq = s.condensed(v)
            t0 = time.perf_counter()
            n, mc = dq.H.shape[0], dq.C.shape[0]
            if self._qp is None:
                self._qp = proxqp.dense.QP(n, 0, mc, True)
                self._qp.settings.eps_abs = 1e-6
                self._qp.settings.max_iter = self.max_iter
                self._qp.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
                self._qp.init(dq.H, dq.g, None, None, dq.C, dq.lo, dq.up, dq.w_lo, dq.w_hi)
            else:
                self._qp.update(g=dq.g, l=dq.lo, u=dq.up, l_box=dq.w_lo, u_box=dq.w_hi)
            self._qp.solve()
            x = np.array(self._qp.results.x)
            self.iterations = int(self._qp.results.info.iter)
            ok = self._qp.results.info.status == proxqp.QPSolverOutput.PROXQP_SOLVED
            dt = time.perf_counter() - t0
        except Exception:
            self._qp = None
            return np.full((s.nb, nu), np.nan), FAILED, time.perf_counter() - t0
        if not ok or not np.all(np.isfinite(x)):
            return np.full((s.nb, nu), np.nan), 0, dt
        return x[:s.nb * nu].reshape(s.nb, nu), 1, dt


#: The solver options by name.
SOLVERS = {"osqp": OsqpMpc, "daqp": DaqpMpc, "proxsuite": ProxsuiteMpc}


def cvxpy_reference(structure: QpStructure, v: QpVectors, solver: str = "CLARABEL"):
    """The same QP written in cvxpy (states, inputs and slacks as variables, the constraints as in
    the module docstring of :mod:`design.mpc.problem`): ``(z, optimal value without constants)``."""
    import cvxpy as cp
    s, m, w = structure, structure.model, structure.weights
    nx, nu, _, ns = m.sizes
    N, nb = s.N, s.nb
    U, X = cp.Variable((nb, nu)), cp.Variable((N, nx))
    S = cp.Variable((N, ns)) if ns else None
    cons, cost = ([S >= 0] if ns else []), 0
    x_prev = v.x0
    for k in range(N):
        ub = U[int(s.b_of_k[k])]
        cons.append(X[k] == m.A @ x_prev + m.B @ ub + m.E @ v.d[k] + m.f)
        if ns:
            g = m.Gx @ x_prev + m.Gu @ ub
            cons += [g >= v.lo[k] - S[k], g <= v.hi[k] + S[k]]
        Qk = w.QN if k == N - 1 else w.Q
        cost += 0.5 * cp.quad_form(X[k] - v.r[k], 0.5 * (Qk + Qk.T))
        x_prev = X[k]
    counts = np.bincount(s.b_of_k, minlength=nb)
    for b in range(nb):
        du = U[b] - (v.u_prev if b == 0 else U[b - 1])
        ur = np.zeros(nu) if v.u_ref is None else np.asarray(v.u_ref)[b]
        cost += 0.5 * (counts[b] * cp.quad_form(U[b] - ur, w.R) + cp.quad_form(du, w.Rd))
        cons += [U[b] >= v.u_lo, U[b] <= v.u_hi]
    if ns:
        cost += w.rho * cp.sum(S) + 0.5 * w.eps * cp.sum_squares(S)
    prob = cp.Problem(cp.Minimize(cost), cons)
    prob.solve(solver=solver)
    z = np.concatenate([U.value.ravel(), X.value.ravel(), S.value.ravel() if ns else np.zeros(0)])
    return z, prob
