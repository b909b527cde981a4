"""Fast evaluation of H(q), C(q, qd) qd and G(q) (Eqs. 3-5): compiled C through ctypes.

Calling a ``casadi.Function`` from NumPy costs ~10-20 us, almost all of it argument and
result conversion, not arithmetic. This module evaluates :attr:`Dynamics.HCG_fn
<linmodel.dynamics.Dynamics.HCG_fn>` (the only copy of the dynamics) faster:

1. the symbolic outputs of ``HCG_fn`` are made dense and passed through CasADi's common
   subexpression elimination (``casadi.cse``: the same arithmetic, shared once);
2. :func:`linmodel.compile.build_library` generates C for it (and, for a batch, for
   ``Function.map(N)``), compiles it once with the system compiler and caches the shared
   library by content hash (see :mod:`linmodel.compile` for the cache folder);
3. the library's entry point is called through :class:`linmodel.compile.NativeCall`, with
   pointer tables built once to preallocated NumPy buffers: a call copies q and qd in and
   returns views of the buffers.

Where no compiler is present (or compiling or loading fails) the same optimised function is
evaluated by CasADi's SX virtual machine instead: same results, slower. The object says
which path it took in ``compiled`` (bool), ``backend`` and ``reason``.

>>> import linmodel
>>> dyn = linmodel.derive(linmodel.paper_robot())
>>> hcg = linmodel.fast_hcg(dyn)
>>> H, Cqd, G = hcg(dyn.rest_state(), [0.0] * dyn.nq)   # views, overwritten by the next call
"""

from __future__ import annotations

from typing import Sequence

import casadi as ca
import numpy as np

from .compile import NativeCall, build_library
from .dynamics import Dynamics

__all__ = ["FastHCG", "BatchHCG", "fast_hcg", "batch_hcg", "hcg_function"]

#: Optimisation flags (part of the cache key). -O1 compiles the long straight-line generated
#: code several times faster than -O2/-O3 and ran as fast here (see README, Performance).
FLAGS: tuple[str, ...] = ("-O1",)

_PREFIX = "mddc"


def hcg_function(dynamics: Dynamics) -> ca.Function:
    """``HCG_fn`` of ``dynamics`` with dense outputs and common subexpressions shared.

    The expressions are those of :attr:`Dynamics.HCG_fn` (Eqs. 3-5, C from the Christoffel
    symbols): ``casadi.cse`` only merges identical subexpressions, it adds no arithmetic.
    """
    q = ca.SX.sym("q", dynamics.nq)
    qd = ca.SX.sym("qd", dynamics.nq)
    outs = [ca.densify(e) for e in dynamics.HCG_fn(q, qd)]
    outs = ca.cse(outs)
    return ca.Function(f"{_PREFIX}_hcg", [q, qd], outs, ["q", "qd"], ["H", "Cqd", "G"])


class FastHCG:
    """``(q, qd) -> (H, C qd, G)`` (Eqs. 3-5) for one state, into preallocated arrays.

    Attributes
    ----------
    nq : number of coordinates.
    function : the optimised ``casadi.Function`` (see :func:`hcg_function`).
    compiled : True when the compiled library is used; False on the SX-VM fallback.
    backend : ``"ctypes"`` or ``"casadi-sx"``.
    reason : why the fallback was taken ("" when compiled).
    library : path of the compiled shared library, or None.
    name : the entry point's name in ``library`` (usable with ``casadi.external``).

    The returned ``H`` (nq x nq), ``Cqd`` (nq,) and ``G`` (nq,) are views of this object's
    buffers, overwritten by the next call: copy them to keep them. Not thread safe (one
    object per thread).
    """

    def __init__(self, dynamics: Dynamics, compiler: str | bool | None = None):
        nq = self.nq = dynamics.nq
        self.function = hcg_function(dynamics)
        self.name = self.function.name()
        self._in = np.zeros(2 * nq)
        self._q, self._qd = self._in[:nq], self._in[nq:]
        self._out = np.zeros(nq * nq + 2 * nq)
        self._H = self._out[:nq * nq].reshape(nq, nq).T      # CasADi stores column-major
        self._Cqd, self._G = self._out[nq * nq:nq * nq + nq], self._out[nq * nq + nq:]
        self._result = (self._H, self._Cqd, self._G)
        lib, self.reason = build_library([self.function], FLAGS, compiler)
        self.compiled = lib is not None
        self.backend = "ctypes" if self.compiled else "casadi-sx"
        self.library = lib.path if lib else None
        if lib is not None:
            self._native = NativeCall(lib, self.name, [self._q, self._qd],
                                   [self._out[:nq * nq], self._Cqd, self._G])

    def __call__(self, q: Sequence[float], qd: Sequence[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """H(q), C(q, qd) qd and G(q) at one state (views of reused buffers)."""
        try:
            self._q[:] = q
            self._qd[:] = qd
        except ValueError as e:
            raise ValueError(f"q and qd must each have {self.nq} entries ({e})") from None
        if self.compiled:
            self._native()
        else:
            H, Cqd, G = self.function(self._q, self._qd)
            self._H[:] = H.full()
            self._Cqd[:] = Cqd.full().ravel()
            self._G[:] = G.full().ravel()
        return self._result

    def __repr__(self) -> str:
        how = f"compiled {self.library}" if self.compiled else f"SX VM fallback: {self.reason}"
        return f"FastHCG(nq={self.nq}, {how})"


class BatchHCG:
    """H, C qd and G (Eqs. 3-5) for a batch of exactly N states, via ``Function.map(N)``.

    Call with ``q`` and ``qd`` of shape (N, nq); returns ``H`` (N, nq, nq), ``Cqd`` (N, nq)
    and ``G`` (N, nq), views of this object's buffers (overwritten by the next call).
    Attributes as :class:`FastHCG`, plus ``N``.
    """

    def __init__(self, dynamics: Dynamics, N: int, compiler: str | bool | None = None):
        if int(N) != N or N < 1:
            raise ValueError(f"N must be a positive integer (got {N!r})")
        self.N = N = int(N)
        nq = self.nq = dynamics.nq
        base = hcg_function(dynamics)
        self.function = base.map(N)
        self.name = self.function.name()
        # Column-major nq x N (CasADi) is row-major N x nq (NumPy): no transposes needed.
        self._q = np.zeros((N, nq))
        self._qd = np.zeros((N, nq))
        self._Hraw = np.zeros((N, nq, nq))                   # [k, j, i] = H_k[i, j]
        self._H = self._Hraw.transpose(0, 2, 1)
        self._Cqd = np.zeros((N, nq))
        self._G = np.zeros((N, nq))
        self._result = (self._H, self._Cqd, self._G)
        lib, self.reason = build_library([self.function], FLAGS, compiler)
        self.compiled = lib is not None
        self.backend = "ctypes" if self.compiled else "casadi-sx"
        self.library = lib.path if lib else None
        if lib is not None:
            self._native = NativeCall(lib, self.name, [self._q, self._qd], [self._Hraw, self._Cqd, self._G])

    def __call__(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """H, C qd and G at the N states given as rows of ``q`` and ``qd`` (N x nq each)."""
        try:
            self._q[...] = q
            self._qd[...] = qd
        except ValueError as e:
            raise ValueError(f"q and qd must each have shape ({self.N}, {self.nq}) ({e})") from None
        if self.compiled:
            self._native()
        else:
            N, nq = self.N, self.nq
            H, Cqd, G = self.function(self._q.T, self._qd.T)
            self._Hraw[...] = H.full().reshape(nq, N, nq).transpose(1, 2, 0)
            self._Cqd[...] = Cqd.full().T
            self._G[...] = G.full().T
        return self._result

    def __repr__(self) -> str:
        how = f"compiled {self.library}" if self.compiled else f"SX VM fallback: {self.reason}"
        return f"BatchHCG(N={self.N}, nq={self.nq}, {how})"


def fast_hcg(dynamics: Dynamics, compiler: str | bool | None = None) -> FastHCG:
    """A fast ``(q, qd) -> (H, C qd, G)`` for ``dynamics`` (compiled when a C compiler exists).

    Parameters
    ----------
    dynamics : the result of :func:`linmodel.derive`.
    compiler : C compiler executable; default ``$CC``, else ``gcc``, else ``cc``. A library
        already in the cache is loaded without one. ``False`` forces the SX-VM fallback.

    The first call for a robot compiles (about 0.1-2 s, cached on disk for later runs); check
    ``.compiled`` / ``.reason`` to see whether the SX-VM fallback was taken.
    """
    return FastHCG(dynamics, compiler)


def batch_hcg(dynamics: Dynamics, N: int, compiler: str | bool | None = None) -> BatchHCG:
    """H, C qd and G for batches of ``N`` states (``casadi.Function.map(N)``, compiled where
    a C compiler exists, else the SX virtual machine). See :class:`BatchHCG`."""
    return BatchHCG(dynamics, N, compiler)
