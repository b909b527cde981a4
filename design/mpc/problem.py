r"""The MPC's quadratic program: a linear prediction model over a horizon, sparse and condensed.

Model (deviations from an operating point, one sample ``T`` a step; :mod:`design.mpc.model`)::

    x_{k+1} = A x_k + B u_{b(k)} + E d_k + f,        k = 0 .. N-1,

``x`` the state, ``u`` the input held over the move block ``b(k)`` (move blocking: ``blocks``
sample counts summing to ``N``; one block a sample by default), ``d`` the previewed disturbance
(the vehicle's accelerations), ``f`` the model's affine residual at the operating point.

Cost and constraints::

    min  1/2 [sum_{k=1}^{N} |x_k - r_k|_Q^2 (Q_N at k = N) + sum_b n_b |u_b - u_ref,b|_R^2
              + sum_b |u_b - u_{b-1}|_Rd^2 + eps |s|^2] + rho sum s
    s.t. u_lo <= u_b <= u_hi                                     (hard: the torque limits)
         lo_k - s_k <= Gx x_k + Gu u_{b(k)} <= hi_k + s_k,  s_k >= 0,  k = 0 .. N-1   (soft)

``u_{-1}`` the input applied at the last sample, ``n_b`` the block's length, ``u_ref`` an input
reference (the feed-forward that cancels the previewed disturbance, :mod:`design.mpc.controller`). The soft rows (joint
rates, the ZMP) carry the exact (l1) penalty ``rho``: for ``rho`` above the largest multiplier of
the hard-constrained problem, its solution is the hard one whenever that one exists; the problem
is feasible for every state. ``eps |s|^2`` (tiny) keeps the Hessian positive definite for the dense
active-set solver.

:class:`QpStructure` stacks it in OSQP's form ``min 1/2 z' P z + q' z, l <= Az z <= u`` with
``z = [u_0 .. u_{Nb-1}, x_1 .. x_N, s_0 .. s_{N-1}]`` (sparse; the matrices depend on the model only,
the vectors on ``x_0``, ``d``, ``r``, ``u_{-1}`` and the bounds), and :meth:`QpStructure.condensed`
the dense form in ``w = [U, S]`` after eliminating the states.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

__all__ = ["LinearModel", "MpcWeights", "QpStructure", "QpVectors", "DenseQp"]

#: A bound that never binds (finite: cvxpy's Clarabel path fails on 1e20 rows).
BIG = 1e9


#: The sample of one structure at which the condensed vectors switch from the free response's
#: recursion to stored products (:meth:`QpStructure._free_response_products`).
PRODUCTS_AT = 20


@dataclass
class LinearModel:
    """The sampled prediction model ``x+ = A x + B u + E d + f`` and its soft rows ``Gx x + Gu u``.

    ``A`` (nx, nx), ``B`` (nx, nu), ``E`` (nx, nd), ``f`` (nx,); ``Gx`` (ns, nx), ``Gu`` (ns, nu).
    ``names``: the state's names (for reports)."""

    A: np.ndarray
    B: np.ndarray
    E: np.ndarray
    f: np.ndarray
    Gx: np.ndarray
    Gu: np.ndarray
    names: tuple[str, ...] = ()

    @property
    def sizes(self) -> tuple[int, int, int, int]:
        """``(nx, nu, nd, ns)``."""
        return self.A.shape[0], self.B.shape[1], self.E.shape[1], self.Gx.shape[0]


@dataclass
class MpcWeights:
    """``Q`` (nx, nx) stage, ``QN`` terminal, ``R`` and ``Rd`` (nu, nu) input and increment weights,
    ``rho`` the l1 penalty of the soft rows (per unit of violation), ``eps`` their tiny quadratic."""

    Q: np.ndarray
    QN: np.ndarray
    R: np.ndarray
    Rd: np.ndarray
    rho: float = 1e4
    eps: float = 1e-3


@dataclass
class QpVectors:
    """The data of one sample: ``x0`` (nx,), ``d`` (N, nd), ``r`` (N, nx) the state reference at
    ``k = 1 .. N``, ``u_prev`` (nu,), ``u_lo``/``u_hi`` (nu,), soft bounds ``lo``/``hi`` (N, ns),
    ``u_ref`` (Nb, nu) the input reference (None: zero)."""

    x0: np.ndarray
    d: np.ndarray
    r: np.ndarray
    u_prev: np.ndarray
    u_lo: np.ndarray
    u_hi: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    u_ref: np.ndarray | None = None


@dataclass
class DenseQp:
    """The condensed QP ``min 1/2 w' H w + g' w``, ``lo <= C w <= up``, ``w = [U, S]``, with bounds
    ``w_lo <= w <= w_hi`` (inputs and ``S >= 0``) apart from the general rows ``C`` (the soft rows
    twice: ``G w + S >= lo``, ``G w - S <= hi``)."""

    H: np.ndarray
    g: np.ndarray
    C: np.ndarray
    lo: np.ndarray
    up: np.ndarray
    w_lo: np.ndarray
    w_hi: np.ndarray


def _block_index(N: int, blocks: tuple[int, ...] | None) -> np.ndarray:
    """``b(k)`` for ``k = 0 .. N-1`` (ValueError when the blocks do not sum to N)."""
    if not blocks:
        return np.arange(N)
    if any(b < 1 for b in blocks) or sum(blocks) != N:
        raise ValueError(f"move blocks must be positive and sum to the horizon {N} (got {list(blocks)})")
    return np.repeat(np.arange(len(blocks)), blocks)


@dataclass
class QpStructure:
    """The stacked QP of one model, horizon and weights (module docstring); matrices built by
    :meth:`matrices`, vectors by :meth:`vectors`."""

    model: LinearModel
    weights: MpcWeights
    N: int
    blocks: tuple[int, ...] | None = None
    b_of_k: np.ndarray = field(init=False)
    block_counts: np.ndarray = field(init=False, repr=False)
    _cond: dict | None = field(init=False, default=None, repr=False)

    def __post_init__(self) -> None:
        if self.N < 1:
            raise ValueError(f"horizon N must be >= 1 (got {self.N})")
        self.b_of_k = _block_index(self.N, self.blocks)
        self.block_counts = np.bincount(self.b_of_k).astype(float)     # steps in each block

    # -- sizes --------------------------------------------------------------------------------
    @property
    def nb(self) -> int:
        return self.block_counts.size

    @property
    def n_vars(self) -> int:
        nx, nu, _, ns = self.model.sizes
        return self.nb * nu + self.N * nx + self.N * ns

    @property
    def slices(self) -> tuple[slice, slice, slice]:
        """Of ``z``: the inputs, the states, the slacks."""
        nx, nu, _, ns = self.model.sizes
        a, b = self.nb * nu, self.nb * nu + self.N * nx
        return slice(0, a), slice(a, b), slice(b, b + self.N * ns)

    def _u_sel(self) -> np.ndarray:
        """(N nu, Nb nu): the input of step k picked from the blocks."""
        nu = self.model.sizes[1]
        S = np.zeros((self.N, self.nb))
        S[np.arange(self.N), self.b_of_k] = 1.0
        return np.kron(S, np.eye(nu))

    def _increment(self) -> np.ndarray:
        """(Nb nu, Nb nu): ``D U = [u_0, u_1 - u_0, ...]`` (``u_{-1}`` enters the vector)."""
        nu = self.model.sizes[1]
        return np.kron(np.eye(self.nb) - np.eye(self.nb, k=-1), np.eye(nu))

    def _input_hessian(self) -> np.ndarray:
        w = self.weights
        counts = np.bincount(self.b_of_k, minlength=self.nb)
        D = self._increment()
        return np.kron(np.diag(counts.astype(float)), w.R) + D.T @ np.kron(np.eye(self.nb), w.Rd) @ D

    def _input_reference_term(self, v: QpVectors) -> np.ndarray:
        """``n_b R u_ref,b`` stacked (the linear cost of the input reference)."""
        if v.u_ref is None:
            return np.zeros(self.nb * self.model.sizes[1])
        return (self.block_counts[:, None] * (np.asarray(v.u_ref) @ self.weights.R.T)).ravel()

    def _state_weight(self) -> np.ndarray:
        nx = self.model.sizes[0]
        Qb = np.kron(np.eye(self.N), self.weights.Q)
        Qb[-nx:, -nx:] = self.weights.QN
        return Qb

    # -- the sparse form ----------------------------------------------------------------------
    def matrices(self) -> tuple[sp.csc_matrix, np.ndarray]:
        """``(P, Az)``: the upper triangle of the Hessian (CSC, its pattern fixed by the weights)
        and the dense constraint matrix (rows: dynamics N nx, inputs Nb nu, soft lower N ns,
        soft upper N ns, slacks N ns)."""
        m, w = self.model, self.weights
        nx, nu, _, ns = m.sizes
        N, nz = self.N, self.n_vars
        su, sx, ss = self.slices
        P = np.zeros((nz, nz))
        P[su, su] = self._input_hessian()
        P[sx, sx] = self._state_weight()
        P[ss, ss] = w.eps * np.eye(N * ns)
        Az = np.zeros((self.n_rows, nz))
        Us = self._u_sel()
        # dynamics: x_{k+1} - A x_k - B u_b(k) = E d_k + f (+ A x0 at k = 0)
        Az[:N * nx, sx] = np.eye(N * nx) - np.kron(np.eye(N, k=-1), m.A)
        Az[:N * nx, su] = -np.kron(np.eye(N), m.B) @ Us
        r0 = N * nx
        Az[r0:r0 + self.nb * nu, su] = np.eye(self.nb * nu)
        r1 = r0 + self.nb * nu
        G = np.zeros((N * ns, nz))
        G[:, sx] = np.kron(np.eye(N, k=-1), m.Gx)
        G[:, su] = np.kron(np.eye(N), m.Gu) @ Us
        Az[r1:r1 + N * ns] = G
        Az[r1:r1 + N * ns, ss] = np.eye(N * ns)
        Az[r1 + N * ns:r1 + 2 * N * ns] = G
        Az[r1 + N * ns:r1 + 2 * N * ns, ss] = -np.eye(N * ns)
        Az[r1 + 2 * N * ns:, ss] = np.eye(N * ns)
        return sp.csc_matrix(np.triu(P)), Az

    @property
    def n_rows(self) -> int:
        nx, nu, _, ns = self.model.sizes
        return self.N * nx + self.nb * nu + 3 * self.N * ns

    def vectors(self, v: QpVectors) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q, l, u)`` of one sample (the matrices unchanged)."""
        m, w = self.model, self.weights
        nx, nu, _, ns = m.sizes
        N = self.N
        su, sx, ss = self.slices
        q = np.zeros(self.n_vars)
        q[sx] = -(self._state_weight() @ v.r.ravel())
        q[su.start:su.start + nu] = -(w.Rd @ v.u_prev)
        q[su] -= self._input_reference_term(v)
        q[ss] = w.rho
        dyn = (v.d @ m.E.T + m.f).ravel()
        dyn[:nx] += m.A @ v.x0
        x0_soft = np.zeros(N * ns)
        x0_soft[:ns] = m.Gx @ v.x0
        lo_s, hi_s = v.lo.ravel() - x0_soft, v.hi.ravel() - x0_soft
        big = np.full(N * ns, BIG)
        ub_lo, ub_hi = np.tile(v.u_lo, self.nb), np.tile(v.u_hi, self.nb)
        l = np.concatenate([dyn, ub_lo, lo_s, -big, np.zeros(N * ns)])
        u = np.concatenate([dyn, ub_hi, big, hi_s, big])
        return q, l, u

    # -- the condensed form -------------------------------------------------------------------
    def _input_response(self) -> tuple[np.ndarray, np.ndarray]:
        """``(Sx (N, nx, nx), Su (N, nx, Nb nu))``: ``x_{k+1} = Sx_k x0 + Su_k U`` (no disturbance),
        by the recursion ``Su_k = A Su_{k-1} + B S_k`` (``S_k`` picks the block of step k): N small
        products instead of the block-Toeplitz matrix of :meth:`prediction`."""
        m, N = self.model, self.N
        nx, nu = m.sizes[0], m.sizes[1]
        Sx, Su = np.empty((N, nx, nx)), np.zeros((N, nx, self.nb * nu))
        Ak, prev = np.eye(nx), np.zeros((nx, self.nb * nu))
        for k in range(N):
            Ak = m.A @ Ak
            cur = m.A @ prev
            b = int(self.b_of_k[k])
            cur[:, b * nu:(b + 1) * nu] += m.B
            Sx[k], Su[k], prev = Ak, cur, cur
        return Sx, Su

    def prediction(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``X = Sx x0 + Su U + Sw w`` with ``X = [x_1 .. x_N]``, ``w = [E d_k + f]_k``:
        ``(Sx (N nx, nx), Su (N nx, Nb nu), Sw (N nx, N nx))``."""
        m, N = self.model, self.N
        nx = m.sizes[0]
        Sx, Su = self._input_response()
        powers = np.concatenate([np.eye(nx)[None], Sx[:-1]])          # A^0 .. A^(N-1)
        lag = np.subtract.outer(np.arange(N), np.arange(N))
        blocks = np.where((lag >= 0)[:, :, None, None], powers[np.clip(lag, 0, None)], 0.0)
        Sw = blocks.transpose(0, 2, 1, 3).reshape(N * nx, N * nx)
        return Sx.reshape(N * nx, nx), Su.reshape(N * nx, -1), Sw

    def _condensed_matrices(self) -> dict:
        """What the condensed form takes from the model only (cached: built once per structure),
        block by block (the stage weight is block-diagonal)."""
        if getattr(self, "_cond", None) is None:
            m, wt = self.model, self.weights
            nx, nu, _, ns = m.sizes
            N, nU, nS = self.N, self.nb * nu, self.N * ns
            Sx, Su = self._input_response()
            Qk = np.broadcast_to(wt.Q, (N, nx, nx)).copy()
            Qk[-1] = wt.QN
            SuQ = np.einsum("kai,kab->ikb", Su, Qk)                  # (nU, N, nx): Su' Qb by blocks
            H = np.zeros((nU + nS, nU + nS))
            H[:nU, :nU] = np.einsum("ikb,kbj->ij", SuQ, Su) + self._input_hessian()
            H[nU:, nU:] = wt.eps * np.eye(nS)
            # soft rows: G_k = Gx x_k (k >= 1 from X; k = 0 from x0) + Gu u_b(k)
            Gu = np.zeros((N, ns, nU))
            Gu[1:] = np.einsum("sa,kaj->ksj", m.Gx, Su[:-1])
            Gu = Gu.reshape(nS, nU) + np.kron(np.eye(N), m.Gu) @ self._u_sel()
            C = np.zeros((2 * nS, nU + nS))
            C[:nS, :nU], C[:nS, nU:] = Gu, np.eye(nS)
            C[nS:, :nU], C[nS:, nU:] = Gu, -np.eye(nS)
            self._cond = dict(Sx=Sx.reshape(N * nx, nx), SuQ=SuQ.reshape(nU, N * nx), H=0.5 * (H + H.T), C=C,
                              samples=0)
        return self._cond

    def _free_response_products(self, cm: dict) -> None:
        """The free response ``X = Sx x0 + Sw w`` (``U = 0``, ``w = E d + f``) enters the vectors
        only through ``SuQ X`` and the soft rows' ``G_x x_k``: their products with ``Sx`` and
        ``Sw``, two matrix-vector products a sample instead of the N steps of the recursion. Built
        at a structure's :data:`PRODUCTS_AT`-th sample: they cost about as much as that many
        samples of the recursion, so a structure re-linearised within a few samples (the ZMP
        swing's, every 5) keeps the recursion."""
        nx, N = self.model.sizes[0], self.N
        Sw = self.prediction()[2]
        G_rows = np.kron(np.eye(max(N - 1, 0)), self.model.Gx)          # G_x x_k, k = 1 .. N-1
        cm.update(g_x0=cm["SuQ"] @ cm["Sx"], g_w=cm["SuQ"] @ Sw,
                  soft_x0=G_rows @ cm["Sx"][:(N - 1) * nx], soft_w=G_rows @ Sw[:(N - 1) * nx])

    def _free_response(self, v: QpVectors) -> np.ndarray:
        """(N, nx): the states under ``U = 0``, ``x_{k+1} = A x_k + E d_k + f`` from ``x0``."""
        m = self.model
        w = v.d @ m.E.T + m.f
        X = np.empty((self.N, m.sizes[0]))
        x = v.x0
        for k in range(self.N):
            x = X[k] = m.A @ x + w[k]
        return X

    def condensed(self, v: QpVectors) -> DenseQp:
        """The dense QP in ``w = [U, S]`` of the same problem (states eliminated); the matrices
        are built once per structure, the vectors per sample."""
        m, wt = self.model, self.weights
        nx, nu, _, ns = m.sizes
        nU, nS = self.nb * nu, self.N * ns
        cm = self._condensed_matrices()
        cm["samples"] += 1
        if cm["samples"] == PRODUCTS_AT:
            self._free_response_products(cm)
        g = np.empty(nU + nS)
        if "g_w" in cm:
            w = (v.d @ m.E.T + m.f).ravel()
            g[:nU] = cm["g_x0"] @ v.x0 + cm["g_w"] @ w - cm["SuQ"] @ v.r.ravel()
            soft = (cm["soft_x0"] @ v.x0 + cm["soft_w"] @ w).reshape(self.N - 1, ns)
        else:
            free = self._free_response(v)
            g[:nU] = cm["SuQ"] @ (free.ravel() - v.r.ravel())
            soft = free[:-1] @ m.Gx.T
        g[:nu] -= wt.Rd @ v.u_prev
        g[:nU] -= self._input_reference_term(v)
        g[nU:] = wt.rho
        g0 = np.zeros((self.N, ns))
        g0[0] = m.Gx @ v.x0
        g0[1:] = soft
        g0 = g0.ravel()
        # (filled in place: a sample's concatenations and tiles cost more than its products)
        lo, up, w_lo, w_hi = np.empty(2 * nS), np.empty(2 * nS), np.empty(nU + nS), np.empty(nU + nS)
        np.subtract(v.lo.ravel(), g0, out=lo[:nS])
        lo[nS:] = -BIG
        up[:nS] = BIG
        np.subtract(v.hi.ravel(), g0, out=up[nS:])
        w_lo[:nU].reshape(self.nb, nu)[:] = v.u_lo
        w_lo[nU:] = 0.0
        w_hi[:nU].reshape(self.nb, nu)[:] = v.u_hi
        w_hi[nU:] = BIG
        return DenseQp(H=cm["H"], g=g, C=cm["C"], lo=lo, up=up, w_lo=w_lo, w_hi=w_hi)

    def objective(self, z: np.ndarray, v: QpVectors) -> float:
        """The sparse problem's cost at ``z`` (constants dropped), to compare solvers."""
        P, _ = self.matrices()
        q, _, _ = self.vectors(v)
        Pf = P + sp.triu(P, 1).T
        return float(0.5 * z @ (Pf @ z) + q @ z)
