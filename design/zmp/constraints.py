r"""The tip-over filter's constraint rows, affine in the joint accelerations ``a`` (Eq. 20).

At a state ``(q, qd)`` with tip force ``F`` the vehicle's accelerations follow from the
vehicle rows of Eq. 2 (they carry no actuator):

    qdd_v = H_vv^-1 (b_v - H_vj a),      b = S + J^T F - C qd - G,
    tau   = H_jv qdd_v + H_jj a - b_j = T a + t0,

``T = H_jj - H_jv H_vv^-1 H_vj``. The rows ``l <= A a <= u`` are, in scaled units:

- two ZMP rows (lower and upper footprint bound) [N m per weight, about metres]: the moment
  about each bound ``x_b`` on the ground line of the ground reaction, ``num - x_b den``, keeps its
  sign (``x_zmp = num / den`` lies beyond ``x_b`` exactly when it changes sign, for ``den > 0``).
  ``"predicted"``: the reaction is the suspension's wrench (the model's only ground contact) at
  the next control instant, ``horizon_s`` ahead, under the torque ``tau = T a + t0`` held over
  the period as the plant holds it (:func:`_predicted_reaction`); ``"demand"``: Eq. 20 with the
  vehicle's accelerations as given (``av``);
- the vertical ground reaction ``den(a) >= f_min M g`` of Eq. 20 with the vehicle's
  accelerations as given [fraction of the weight];
- the torque rows ``|tau(a)| <= tau_max`` [fraction of the limit], when limits exist;
- the acceleration rows ``|a| <= a_max`` [fraction of the limit].

**The prediction** (``"predicted"``). The ZMP at the instant does not depend on the command;
the torque held over the next period moves the vehicle, and the ZMP at the next sample with
it. Over that period the configuration-dependent terms are frozen at the measured state
(``H``, ``C qd``, ``G``, ``J^T F``: they change by ``qd h``, a few mrad) and the suspension's
wrench is affine in the vehicle's state ``y = (q_v, qd_v)`` (springs and dampers), so ``y``
follows the affine ODE ``y' = A y + c + B tau``,

    qdd_v = M_vv (S_v(y) + r_v) + M_vj (tau + r_j),     r = J^T F - C qd - G,

``M = H^-1`` (vehicle rows), solved exactly by the series ``y(h) = y + sum_k h^k / k!
A^(k-1) y'(0)`` to order :data:`FLOW_ORDER` (truncation ``|lambda h|^11 / 11!`` relative; the
paper robot's fastest vehicle mode has ``|lambda| h = 0.72`` at 1 ms). ``y(h)`` is affine in
``tau``; the moment ``num`` is bilinear in ``y(h)`` (the lever arms move with the body) and is
linearised at ``a = 0``, ``den = S_y(h)`` is exact. On the paper robot this prediction matches the
matrix exponential of the same frozen ODE to 1e-9 m and the nonlinear model over 1 ms to 0.3 mm
(joint rates up to 2 rad/s; the arm's configuration does move over the period). A first-order
extrapolation ``Z + h dZ/dt`` instead misses the vehicle's fast damper dynamics within the
period: in the swing of :mod:`design.zmp.scenario` the true ZMP sat 9 mm beyond the bound it
was held to with ``h`` = 2 ms; this prediction holds it to 0.13 mm (sampled at the control
instants).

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


#: Order of the series for the vehicle's state one horizon ahead (see the module docstring).
FLOW_ORDER = 10


@dataclass(frozen=True)
class _Reduced:
    """The dynamics with the vehicle's accelerations eliminated: ``qdd_v = Ev a + ev``,
    ``tau = T a + t0``, ``qdd = E a + e``; for a held torque, ``qdd_v = Mvv (S_v + r_v) + Mvj (tau + r_j)``
    with ``M = H^-1`` and ``r = J^T F - C qd - G`` (symbolic)."""

    Ev: ca.SX
    ev: ca.SX
    T: ca.SX
    t0: ca.SX
    E: ca.SX
    e: ca.SX
    Mvv: ca.SX
    Mvj: ca.SX
    r: ca.SX


def _eliminate_vehicle(d: linmodel.Dynamics, F: ca.SX) -> _Reduced:
    q, qd, n = d.q, d.qd, d.n
    H, Cqd, G = d.HCG_fn(q, qd)
    r = d.J_fn(q).T @ F - Cqd - G
    b = d.S_fn(q, qd) + r
    v, j = slice(0, 3), slice(3, d.nq)
    Hvv, Hvj, Hjv, Hjj = H[v, v], H[v, j], H[j, v], H[j, j]
    Ev = -ca.solve(Hvv, Hvj)
    ev = ca.solve(Hvv, b[v])
    T = Hjj + Hjv @ Ev
    t0 = Hjv @ ev - b[j]
    # Blocks of H^-1 through the Schur complement T: (H^-1)_vj = Ev T^-1, (H^-1)_vv = Hvv^-1 + Ev T^-1 Ev^T.
    Mvj = ca.solve(T, Ev.T).T
    Mvv = ca.solve(Hvv, ca.SX.eye(3)) + Mvj @ Ev.T
    return _Reduced(Ev, ev, T, t0, ca.vertcat(Ev, ca.SX.eye(n)), ca.vertcat(ev, ca.SX.zeros(n)), Mvv, Mvj, r)


def _suspension_reaction(d: linmodel.Dynamics, y: ca.SX) -> tuple[ca.SX, ca.SX]:
    """``(num, den)`` of the ZMP of the suspension's wrench at the vehicle state ``y = (q_v, qd_v)``:
    ``x_zmp = num / den`` [N m, N], the model's only ground contact."""
    nq = d.nq
    Sv = d.S_fn(ca.vertcat(y[:3], d.q[3:nq]), ca.vertcat(y[3:], d.qd[3:nq]))[:3]
    yg = zmp_functions(d).y_ground
    return y[0] * Sv[1] + Sv[2] - (y[1] - yg) * Sv[0], Sv[1]


def _predicted_reaction(d: linmodel.Dynamics, red: _Reduced, h: float, tau: ca.SX) -> tuple[ca.SX, ca.SX]:
    """``(num, den)`` of the suspension's ZMP ``h`` ahead under the joint torque ``tau`` held (the
    configuration-dependent terms frozen): the series of the module docstring, affine in ``tau``."""
    v = slice(0, 3)
    y0 = ca.vertcat(d.q[v], d.qd[v])
    S0 = d.S_fn(d.q, d.qd)[v]
    # The suspension's wrench is affine in y: its Jacobian is constant (springs and dampers).
    Sy = ca.jacobian(d.S_fn(d.q, d.qd)[v], y0)
    A = ca.vertcat(ca.horzcat(ca.SX.zeros(3, 3), ca.SX.eye(3)), red.Mvv @ Sy)
    n = tau.numel()
    f0 = ca.vertcat(d.qd[v], red.Mvv @ (S0 + red.r[v]) + red.Mvj @ (tau + red.r[3:3 + n]))
    term = h * f0
    y = y0 + term
    for k in range(2, FLOW_ORDER + 1):
        term = (h / k) * (A @ term)
        y = y + term
    return _suspension_reaction(d, y)


def _zmp_rows(d: linmodel.Dynamics, spec: RowSpec, red: _Reduced, F: ca.SX, av: ca.SX, a: ca.SX):
    """(rows, lower, upper, zmp at a, den constant, den row) of the two ZMP rows and the normal row."""
    q, qd = d.q, d.qd
    v, j = slice(0, 3), slice(3, d.nq)
    an, bn, ad, bd = zmp_functions(d).affine_fn(q, qd, F)
    cd, rd = ad + bd[:, v] @ av, bd[:, j]  # den = cd + rd a (vehicle accelerations as given)
    xlo, xhi = spec.bounds
    sc = 1.0 / spec.weight_N
    normal = ([sc * rd], [sc * (spec.min_normal_fraction * spec.weight_N - cd)], [INF])
    if spec.mode == "demand":
        zn, zrn, zd, zrd = an + bn[:, v] @ av, bn[:, j], cd, rd
        zmp_a = (zn + zrn @ a) / (zd + zrd @ a)
    else:
        # The suspension's reaction at the next sample, linearised in the held torque at a = 0.
        tau = ca.SX.sym("tau", d.n)
        num, den = _predicted_reaction(d, red, spec.horizon_s, tau)
        at0 = lambda e: ca.substitute(e, tau, red.t0)
        zn, zrn = at0(num), at0(ca.jacobian(num, tau)) @ red.T
        zd, zrd = at0(den), at0(ca.jacobian(den, tau)) @ red.T
        zmp_a = ca.substitute(num / den, tau, red.T @ a + red.t0)
    rows = [sc * (zrn - xlo * zrd), sc * (zrn - xhi * zrd)] + normal[0]
    lo = [sc * (xlo * zd - zn), -INF] + normal[1]
    hi = [INF, sc * (xhi * zd - zn)] + normal[2]
    return rows, lo, hi, zmp_a, cd, rd


def _limit_rows(spec: RowSpec, red: _Reduced, n: int):
    """(rows, lower, upper) of the torque rows (if limited) and the acceleration rows."""
    rows, lo, hi = [], [], []
    if spec.torque_limit is not None:
        tm = spec.torque_limit if isinstance(spec.torque_limit, ca.SX) else ca.DM(spec.torque_limit)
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


def input_layout(n: int, nq: int, parameters: int = 0) -> linmodel.Layout:
    """The input vector of :func:`data_function`: state, tip wrench, vehicle accelerations, a, and
    (built on a symbolic model) its ``parameters`` entries, the robot's numbers."""
    extra = [("p", parameters)] if parameters else []
    return linmodel.Layout([("q", nq), ("qd", nq), ("F", 3), ("av", 3), ("a", n)] + extra)


def data_function(d, spec: RowSpec) -> ca.Function:
    """``[q, qd, F, av, a(, p)] -> out`` (one dense vector each; layouts :func:`input_layout`,
    :func:`data_layout`). ``d``: a :class:`linmodel.Dynamics` (the robot's numbers built in), or a
    :class:`linmodel.parametric_dynamics.SymbolicDynamics` whose parameters end the input, with
    ``spec``'s robot numbers (bounds, torque limits, weight) symbols of it: one Function for every
    robot of the structure."""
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
    inp = ca.vertcat(d.q, d.qd, F, av, a, d.parameters)
    # Dense output: generated C writes only structural nonzeros, so fill the pattern.
    return ca.Function("ddc_zmp_filter_data", [inp], [ca.densify(out)])


class _CompiledData:
    """``fn`` (one dense input, one dense output) compiled to C (cached shared library,
    :func:`linmodel.compile.build_library`) and called via ctypes on fixed buffers."""

    def __init__(self, fn: ca.Function, lib=None):
        if lib is None:
            lib, reason = build_library([fn], ("-O2",))
            if lib is None:
                raise RuntimeError(reason)
        self.lib = lib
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


def data_evaluator(fn: ca.Function, backend: str, lib=None):
    """(evaluator, backend name): ``evaluator()`` reads ``.inp`` and returns ``.out``.

    ``backend`` ``"auto"``: compiled C when a compiler works, else the CasADi virtual machine;
    ``"c"``: compiled or RuntimeError; ``"casadi"``: the virtual machine. ``lib``: ``fn``'s library
    already loaded (a compiled evaluator's ``.lib``: the buffers are new, the code is shared).
    """
    if backend not in ("auto", "c", "casadi"):
        raise ValueError(f"backend must be 'auto', 'c' or 'casadi' (got {backend!r})")
    if backend == "casadi":
        return _VirtualData(fn), "casadi"
    try:
        return _CompiledData(fn, lib), "c"
    except Exception as exc:  # no compiler, or it failed: the CasADi virtual machine
        if backend == "c":
            raise RuntimeError(f"backend 'c' requested but compiling failed: {exc}") from exc
        return _VirtualData(fn), "casadi"
