r"""The tip-over filter's constraint rows, affine in the joint accelerations ``a`` (Eq. 20).

At a state ``(q, qd)`` with tip force ``F`` the vehicle's accelerations follow from the
vehicle rows of Eq. 2 (they carry no actuator):

    qdd_v = H_vv^-1 (b_v - H_vj a),      b = S + J^T F - C qd - G,
    tau   = H_jv qdd_v + H_jj a - b_j = T a + t0,

``T = H_jj - H_jv H_vv^-1 H_vj``. The rows ``l <= A a <= u`` are, in scaled units:

- two ZMP rows (lower and upper footprint bound) [m, or N m per weight in mode ``"demand"``]:
  ``"predicted"``: the true ZMP one horizon ahead, ``Z + h dZ/dt(a)``, from the suspension's
  wrench on the vehicle (the model's only ground contact); ``"demand"``: Eq. 20 with the
  vehicle's accelerations as given (``av``), ``num - x_b den`` of either sign;
- the vertical ground reaction ``den(a) >= f_min M g`` [fraction of the weight];
- the torque rows ``|tau(a)| <= tau_max`` [fraction of the limit], when limits exist;
- the acceleration rows ``|a| <= a_max`` [fraction of the limit].

:func:`data_function` builds one ``casadi.Function`` ``[q, qd, F, av, a] -> out`` whose
dense output stacks (layout :func:`data_layout`) ``A`` (column-major), ``l``, ``u``, the
violation at ``a``, the constrained ZMP at ``a``, ``den``, ``tau``, the full ``qdd``,
``T`` (column-major) and ``t0``; :func:`data_evaluator` runs it compiled or in CasADi's
virtual machine. Internal to :mod:`design.zmp.filter`.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

import linmodel
from linmodel.compile import NativeCall, build_library

from .point import zmp_functions

__all__: list[str] = []

#: OSQP's infinity: the bound of a one-sided row.
INF = 1e30


@dataclass(frozen=True)
class RowSpec:
    """What shapes the rows (resolved from the filter's settings and the robot).

    bounds : the footprint shrunk by the margin [m, world x]; accel_limit, torque_limit : per
    joint [rad/s^2], [N m] (torque None: no torque rows); weight_N : M g [N];
    min_normal_fraction : of the weight; mode : ``"predicted"`` or ``"demand"``; horizon_s [s].
    """

    bounds: tuple[float, float]
    accel_limit: np.ndarray
    torque_limit: np.ndarray | None
    weight_N: float
    min_normal_fraction: float
    mode: str
    horizon_s: float

    @property
    def rows(self) -> int:
        """Number of rows: 3 ZMP / normal-force rows, the torque rows, the acceleration rows."""
        n = self.accel_limit.size
        return 3 + (0 if self.torque_limit is None else n) + n


@dataclass(frozen=True)
class _Reduced:
    """The dynamics with the vehicle's accelerations eliminated: ``qdd_v = Ev a + ev``,
    ``tau = T a + t0``, ``qdd = E a + e`` (symbolic)."""

    Ev: ca.SX
    ev: ca.SX
    T: ca.SX
    t0: ca.SX
    E: ca.SX
    e: ca.SX


def _eliminate_vehicle(d: linmodel.Dynamics, F: ca.SX) -> _Reduced:
    q, qd, n = d.q, d.qd, d.n
    H, Cqd, G = d.HCG_fn(q, qd)
    b = d.S_fn(q, qd) + d.J_fn(q).T @ F - Cqd - G
    v, j = slice(0, 3), slice(3, d.nq)
    Hvv, Hvj, Hjv, Hjj = H[v, v], H[v, j], H[j, v], H[j, j]
    Ev = -ca.solve(Hvv, Hvj)
    ev = ca.solve(Hvv, b[v])
    T = Hjj + Hjv @ Ev
    t0 = Hjv @ ev - b[j]
    return _Reduced(Ev, ev, T, t0, ca.vertcat(Ev, ca.SX.eye(n)), ca.vertcat(ev, ca.SX.zeros(n)))


def _zmp_rows(d: linmodel.Dynamics, spec: RowSpec, red: _Reduced, F: ca.SX, av: ca.SX, a: ca.SX):
    """(rows, lower, upper, zmp at a, den constant, den row) of the two ZMP rows and the normal row."""
    q, qd = d.q, d.qd
    v, j = slice(0, 3), slice(3, d.nq)
    an, bn, ad, bd = zmp_functions(d).affine_fn(q, qd, F)
    cn, rn = an + bn[:, v] @ av, bn[:, j]  # num = cn + rn a (vehicle accelerations as measured)
    cd, rd = ad + bd[:, v] @ av, bd[:, j]  # den = cd + rd a
    xlo, xhi = spec.bounds
    sc = 1.0 / spec.weight_N
    normal_lo = sc * (spec.min_normal_fraction * spec.weight_N - cd)
    if spec.mode == "demand":
        rows = [sc * (rn - xlo * rd), sc * (rn - xhi * rd), sc * rd]
        lo = [sc * (xlo * cd - cn), -INF, normal_lo]
        hi = [INF, sc * (xhi * cd - cn), INF]
        return rows, lo, hi, (cn + rn @ a) / (cd + rd @ a), cd, rd
    # The true ZMP from the suspension's wrench on the vehicle, a function of the vehicle state
    # only; its rate is affine in a through the damper: Z + h Zdot(a) within the bounds.
    Sv = d.S_fn(q, qd)[:3]
    Z = q[0] + (Sv[2] - (q[1] - zmp_functions(d).y_ground) * Sv[0]) / Sv[1]
    dZq = ca.jacobian(Z, q)[:, v]
    dZqd = ca.jacobian(Z, qd)[:, v]
    h = spec.horizon_s
    cz = Z + h * (dZq @ qd[v] + dZqd @ red.ev)
    rz = h * dZqd @ red.Ev
    return [rz, rz, sc * rd], [xlo - cz, -INF, normal_lo], [INF, xhi - cz, INF], cz + rz @ a, cd, rd


def _limit_rows(spec: RowSpec, red: _Reduced, n: int):
    """(rows, lower, upper) of the torque rows (if limited) and the acceleration rows."""
    rows, lo, hi = [], [], []
    if spec.torque_limit is not None:
        tm = ca.DM(spec.torque_limit)
        rows.append(red.T / ca.repmat(tm, 1, n))
        lo.append((-tm - red.t0) / tm)
        hi.append((tm - red.t0) / tm)
    am = ca.DM(spec.accel_limit)
    rows.append(ca.diag(1.0 / am))
    lo.append(-ca.DM.ones(n))
    hi.append(ca.DM.ones(n))
    return rows, lo, hi


def data_layout(n: int, nq: int, m: int) -> linmodel.Layout:
    """The output vector of :func:`data_function` (n joints, nq coordinates, m rows)."""
    return linmodel.Layout([("A", m * n), ("l", m), ("u", m), ("viol", 1), ("zmp", 1), ("den", 1),
                            ("tau", n), ("qdd", nq), ("T", n * n), ("t0", n)])


def input_layout(n: int, nq: int) -> linmodel.Layout:
    """The input vector of :func:`data_function`: state, tip wrench, vehicle accelerations, a."""
    return linmodel.Layout([("q", nq), ("qd", nq), ("F", 3), ("av", 3), ("a", n)])


def data_function(d: linmodel.Dynamics, spec: RowSpec) -> ca.Function:
    """``[q, qd, F, av, a] -> out`` (one dense vector each; layouts :func:`input_layout`, :func:`data_layout`)."""
    n = d.n
    F = ca.SX.sym("F", 3)
    a = ca.SX.sym("a", n)
    av = ca.SX.sym("av", 3)                # measured vehicle accelerations (exogenous)
    red = _eliminate_vehicle(d, F)
    rows, lo, hi, zmp_a, cd, rd = _zmp_rows(d, spec, red, F, av, a)
    lrows, llo, lhi = _limit_rows(spec, red, n)
    A = ca.vertcat(*rows, *lrows)
    l, u = ca.vertcat(*lo, *llo), ca.vertcat(*hi, *lhi)
    Aa = A @ a
    viol = ca.mmax(ca.vertcat(0, ca.fmax(l - Aa, Aa - u)))
    den = cd + rd @ a
    tau = red.T @ a + red.t0
    qdd = red.E @ a + red.e
    out = ca.vertcat(ca.vec(A), l, u, viol, zmp_a, den, tau, qdd, ca.vec(red.T), red.t0)
    inp = ca.vertcat(d.q, d.qd, F, av, a)
    # Dense output: generated C writes only structural nonzeros, so fill the pattern.
    return ca.Function("ddc_zmp_filter_data", [inp], [ca.densify(out)])


class _CompiledData:
    """``fn`` (one dense input, one dense output) compiled to C (cached shared library,
    :func:`linmodel.compile.build_library`) and called via ctypes on fixed buffers."""

    def __init__(self, fn: ca.Function):
        lib, reason = build_library([fn], ("-O2",))
        if lib is None:
            raise RuntimeError(reason)
        self.inp = np.zeros(fn.size1_in(0))
        self.out = np.zeros(fn.size1_out(0))
        self._call = NativeCall(lib, fn.name(), [self.inp], [self.out])

    def __call__(self) -> np.ndarray:
        self._call()
        return self.out


class _VirtualData:
    """The same interface over the CasADi virtual machine (no compiler)."""

    def __init__(self, fn: ca.Function):
        self.fn = fn
        self.inp = np.zeros(fn.size1_in(0))
        self.out = np.zeros(fn.size1_out(0))

    def __call__(self) -> np.ndarray:
        self.out[:] = self.fn(self.inp).full().ravel()
        return self.out


def data_evaluator(fn: ca.Function, backend: str):
    """(evaluator, backend name): ``evaluator()`` reads ``.inp`` and returns ``.out``.

    ``backend`` ``"auto"``: compiled C when a compiler works, else the CasADi virtual machine;
    ``"c"``: compiled or RuntimeError; ``"casadi"``: the virtual machine.
    """
    if backend not in ("auto", "c", "casadi"):
        raise ValueError(f"backend must be 'auto', 'c' or 'casadi' (got {backend!r})")
    if backend == "casadi":
        return _VirtualData(fn), "casadi"
    try:
        return _CompiledData(fn), "c"
    except Exception as exc:  # no compiler, or it failed: the CasADi virtual machine
        if backend == "c":
            raise RuntimeError(f"backend 'c' requested but compiling failed: {exc}") from exc
        return _VirtualData(fn), "casadi"
