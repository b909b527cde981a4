"""The tip-over filter's two OSQP problems, each set up once and updated in place every step.

- :class:`NearestCommandQp`: ``min 1/2 (a - a_cmd)^T W (a - a_cmd)`` s.t. ``l <= A a <= u``,
  warm-started from the previous solution, polished for accuracy at 1e-6. In joint
  accelerations the problem is badly scaled (ZMP rows of ~5e-3 m per rad/s^2 against
  bounds of ~1, accelerations up to the limit of ~200 rad/s^2): near the edge of the
  admissible set OSQP may stop at its iteration limit, short of ``tol``, or even declare a
  feasible problem primal infeasible. :meth:`NearestCommandQp.solve_cold` then solves the
  same QP in the accelerations scaled by their limits, ``a = a_max x`` (every variable
  within [-1, 1], the acceleration rows the identity), from a cold start with a 20 times
  larger iteration budget: a second OSQP problem, set up once.
- :class:`LeastViolatingQp`: when no admissible command exists, the least-violating one:
  torque limits hard (physics), slacks on the ZMP and acceleration rows with a dominant
  penalty.

**Failures.** Every update and solve reports OSQP's status value, or :data:`REJECTED` when
OSQP refused the new data (a "Problem data validation" or "new KKT matrix is not
quasidefinite" error): after that the factorisation is unusable, and :data:`BROKEN` lists the
statuses after which the filter sets the problems up again (:meth:`ZmpFilter.reset
<design.zmp.filter.ZmpFilter.reset>`).

**Output.** OSQP 1.x prints "Polishing not needed" and its errors despite ``verbose=False``,
through Python's ``sys.stdout`` in this build and through C's ``stdout`` in others: every
setup, update and solve runs inside :func:`silenced`, which swaps ``sys.stdout`` for a null
stream *and* points file descriptor 1 at the null device (flushing C's buffers before and
after), so nothing reaches ``--json`` output either way. Internal to :mod:`design.zmp.filter`.
"""

from __future__ import annotations

import ctypes
import io
import os
import sys

import numpy as np
import osqp
import scipy.sparse as sp

from .constraints import INF

__all__: list[str] = []

#: OSQP's iteration limit of a warm-started solve, and of the cold-started second attempt.
MAX_ITER = 2000
RETRY_MAX_ITER = 20 * MAX_ITER


#: Status of an update OSQP refused (not one of OSQP's own status values).
REJECTED = -1
#: Statuses after which a problem's state is not to be trusted: the update refused, dual
#: infeasible (impossible for these strictly convex QPs: a numerical breakdown), non-convex
#: (the factorisation failed), interrupted, unsolved.
BROKEN = frozenset({REJECTED, 5, 6, 9, 10, 11})
#: Solved and solved inaccurate.
SOLVED = frozenset({1, 2})


class _Null(io.TextIOBase):
    def write(self, s: str) -> int:
        return len(s)


NULL = _Null()

try:
    _fflush = ctypes.CDLL(None).fflush
    _fflush.argtypes = [ctypes.c_void_p]
except (OSError, AttributeError):   # no C library to flush: Python's stream only
    _fflush = None
_DEVNULL_FD: list[int] = []


class silenced:
    """Context manager: ``sys.stdout`` and file descriptor 1 to the null device (not thread-safe:
    descriptor 1 is the process's). Where fd 1 cannot be duplicated, only ``sys.stdout`` is swapped."""

    __slots__ = ("_py", "_fd")

    def __enter__(self) -> "silenced":
        self._py, sys.stdout = sys.stdout, NULL
        self._fd = None
        try:
            if not _DEVNULL_FD:
                _DEVNULL_FD.append(os.open(os.devnull, os.O_WRONLY))
            if _fflush is not None:
                _fflush(None)           # what C code wrote before goes where it was going
            self._fd = os.dup(1)
            os.dup2(_DEVNULL_FD[0], 1)
        except OSError:
            self._fd = None
        return self

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            if _fflush is not None:
                _fflush(None)           # C's buffered output of the solver, to the null device
            os.dup2(self._fd, 1)
            os.close(self._fd)
        sys.stdout = self._py


def _update_solve(problem: "osqp.OSQP", q, l, u, A_x) -> tuple[np.ndarray, int]:
    """Update ``problem``'s q, l, u and A's values and solve: ``(x, OSQP status_val)``, or
    ``(nan, REJECTED)`` when OSQP refuses the data (run inside :func:`silenced`).

    OSQP 1.x's Python ``update``/``solve`` wrappers cost ~20 us per call in bookkeeping
    (constant look-ups, a results namespace, a derivative cache) and drop the update's error
    code; the compiled solver object they wrap is called directly when it is there, the
    public API otherwise.
    """
    solver = getattr(problem, "_solver", None)
    if solver is not None and hasattr(solver, "update_data_vec"):
        if solver.update_data_vec(q=q, l=l, u=u) or solver.update_data_mat(P_x=None, P_i=None, A_x=A_x, A_i=None):
            return np.full(problem.n, np.nan), REJECTED
        solver.solve()
        return np.array(solver.solution.x), int(solver.info.status_val)
    try:
        problem.update(q=q, l=l, u=u, Ax=A_x)
    except Exception:
        return np.full(problem.n, np.nan), REJECTED
    res = problem.solve(raise_error=False)
    return np.array(res.x), int(res.info.status_val)


def _setup(P, q, A, l, u, **settings) -> "osqp.OSQP":
    problem = osqp.OSQP()
    with silenced():
        problem.setup(P, q, A, l, u, **settings)
    return problem


def osqp_settings() -> dict:
    """The settings of both problems (OSQP 1.x names: ``warm_starting``, ``polishing``; 0.6 had
    ``warm_start``, ``polish``)."""
    return dict(verbose=False, warm_starting=True, polishing=True, eps_abs=1e-5, eps_rel=1e-5,
                polish_refine_iter=5, max_iter=MAX_ITER, check_termination=5)


class NearestCommandQp:
    """The filter's QP; ``A`` enters as its column-major dense data (a dense CSC pattern)."""

    def __init__(self, weights: np.ndarray, accel_limit: np.ndarray, A_colmajor: np.ndarray,
                 l: np.ndarray, u: np.ndarray):
        n, m = weights.size, l.size
        self.n, self.m = n, m
        pattern = sp.csc_matrix((np.ones(m * n), np.tile(np.arange(m), n), np.arange(0, m * n + 1, m)),
                                shape=(m, n))
        A = pattern.copy()
        A.data = A_colmajor.copy()
        self._qp = _setup(sp.csc_matrix(np.diag(weights)), np.zeros(n), A, l, u, **osqp_settings())
        self._neg_w = -weights
        # The scaled problem in x = a / a_max: P = s diag(w a_max^2) (s normalises it to <= 1).
        self._a_max = accel_limit
        self._col_scale = accel_limit[:, None]             # column j of A times a_max_j
        ws = weights * accel_limit ** 2
        self._q_scale = -weights * accel_limit / ws.max()
        A_s = pattern.copy()
        A_s.data = (A_colmajor.reshape(n, m) * self._col_scale).ravel()
        self._scaled = _setup(sp.csc_matrix(np.diag(ws / ws.max())), np.zeros(n), A_s, l, u,
                              **{**osqp_settings(), "warm_starting": False, "max_iter": RETRY_MAX_ITER})

    def solve(self, A_colmajor: np.ndarray, l: np.ndarray, u: np.ndarray,
              a_cmd: np.ndarray) -> tuple[np.ndarray, int]:
        """Update OSQP's data in place and solve (warm-started): ``(a, status)`` (OSQP's
        ``status_val``, or :data:`REJECTED`)."""
        with silenced():
            return _update_solve(self._qp, self._neg_w * a_cmd, l, u, A_colmajor)

    def solve_cold(self, A_colmajor: np.ndarray, l: np.ndarray, u: np.ndarray,
                   a_cmd: np.ndarray) -> tuple[np.ndarray, int]:
        """The same QP in ``x = a / a_max`` from a cold start with ``RETRY_MAX_ITER`` iterations:
        the second attempt when the warm-started one ends short of the tolerance or unsolved.
        Returns ``(a, status)``."""
        Ax = (A_colmajor.reshape(self.n, self.m) * self._col_scale).ravel()
        with silenced():
            x, status = _update_solve(self._scaled, self._q_scale * a_cmd, l, u, Ax)
        return x * self._a_max, status


class LeastViolatingQp:
    """The least-violating problem: x = [a, s_z, s_acc]; torque rows hard, the rest softened.

    Rows: the 3 ZMP rows with the slack s_z (metres), the torque rows unchanged, the
    acceleration rows twice (``a/a_max + s_acc >= -1``, ``a/a_max - s_acc <= 1``), and
    ``s >= 0``. This problem is always feasible (T is invertible, so any torque in the box is
    reachable). Cost: ``|s|^2`` plus a tracking term 1e-6 times smaller (normalised by the
    limits), which only breaks ties.
    """

    def __init__(self, n: int, m: int, weights: np.ndarray, accel_limit: np.ndarray):
        self.n, self.m = n, m
        nt = m - 3 - n
        self._m2 = 3 + nt + 3 * n + 1
        self._ptrack = 1e-6 * weights / (weights.max() * accel_limit ** 2)
        P2 = sp.csc_matrix(np.diag(np.concatenate([self._ptrack, np.ones(n + 1)])))
        mask = self._matrix(np.ones((m, n))) != 0
        self._mask_T = mask.T
        rows, cols = np.nonzero(mask.T)          # column-major order of the pattern
        pattern = sp.csc_matrix((np.ones(cols.size), (cols, rows)), shape=mask.shape)
        pattern.sort_indices()
        self._qp = _setup(P2, np.zeros(2 * n + 1), pattern, np.full(self._m2, -INF), np.full(self._m2, INF),
                          **osqp_settings())

    def _matrix(self, A: np.ndarray) -> np.ndarray:
        n, m = self.n, self.m
        r = m - n                                # the 3 ZMP rows and the torque rows
        acc = A[r:]
        A2 = np.zeros((r + 3 * n + 1, 2 * n + 1))
        A2[:r, :n] = A[:r]
        A2[0, n], A2[1, n], A2[2, n] = 1.0, -1.0, 1.0
        A2[r:r + n, :n] = acc
        A2[r:r + n, n + 1:] = np.eye(n)
        A2[r + n:r + 2 * n, :n] = acc
        A2[r + n:r + 2 * n, n + 1:] = -np.eye(n)
        A2[r + 2 * n:, n:] = np.eye(n + 1)
        return A2

    def solve(self, A: np.ndarray, l: np.ndarray, u: np.ndarray, a_cmd: np.ndarray) -> tuple[np.ndarray, int]:
        """The least-violating joint accelerations for the rows ``l <= A a <= u`` (A dense m x n):
        ``(a, status)`` (OSQP's ``status_val``, or :data:`REJECTED`)."""
        n, m = self.n, self.m
        r = m - n
        A2 = self._matrix(A)
        l2 = np.concatenate([l[:r], l[r:], np.full(n, -INF), np.zeros(n + 1)])
        u2 = np.concatenate([u[:r], np.full(n, INF), u[r:], np.full(n + 1, INF)])
        q2 = np.concatenate([-self._ptrack * a_cmd, np.zeros(n + 1)])
        with silenced():
            x, status = _update_solve(self._qp, q2, l2, u2, A2.T[self._mask_T])
        return x[:n].copy(), status
