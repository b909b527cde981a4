r"""A real-time QP filter that keeps the zero-moment point inside the footprint (Eq. 20).

At a state ``(q, qd)`` (and tip force ``F``), given the controller's commanded joint
accelerations ``a_cmd`` (or torques), the filter returns the nearest admissible command

.. math::

    \min_a \tfrac12 (a - a_{cmd})^T W (a - a_{cmd})
    \quad \text{s.t.} \quad
    x_{lo} \le z(a) \le x_{hi},\;
    den(a) \ge f_{min} M g,\;
    |\tau(a)| \le \tau_{max},\; |a| \le a_{max}

with ``[x_lo, x_hi]`` the footprint shrunk by ``margin`` on both sides, ``z`` the
zero-moment point (below) and ``den`` the vertical ground reaction of Eq. 20 (kept
above a fraction ``f_min`` of the weight, so the ZMP exists). Every row is affine in
``a``: a QP.

**Joint torques and the vehicle's accelerations.** The vehicle is not actuated; the
vehicle rows of Eq. 2 carry no actuator, so at the measured state the full dynamics
predict the vehicle's accelerations as an affine function of the joint accelerations,

    qdd_v = H_vv^-1 (b_v - H_vj a),      b = S + J^T F - C qd - G,
    tau   = H_jv qdd_v + H_jj a - b_j = T a + t0,

``T = H_jj - H_jv H_vv^-1 H_vj`` (positive definite). The torque rows and the returned
``tau`` use this prediction (exact at the instant within the model).

**Which ZMP.** With the vehicle's accelerations predicted this way, the whole-system
ZMP at the instant does *not* depend on the command at all: the only ground contact is
the suspension, whose wrench ``S_v(q_v, qd_v)`` is fixed by its deflection and rate, and
``x_zmp = x_v + (S_theta - (y_v - y_g) S_x) / S_y`` (tested against Eq. 20). A joint
torque moves the vehicle, and through the damper the ZMP's *rate*: ``dz/dt = dZ/dq_v qd_v
+ dZ/dqd_v qdd_v(a)`` is affine in ``a``. Two modes (``ZmpFilterSettings.mode``):

- ``"predicted"`` (default): the ZMP one horizon ahead, ``z = Z + h dZ/dt(a)``
  (``h = horizon_s``), is kept inside: a discrete barrier on the true ZMP of the
  compliant model, acting through the suspension damping (with zero damping the row has
  no authority and the filter reports infeasible steps);
- ``"demand"``: Eq. 20 with the joint accelerations ``a`` and the vehicle's accelerations
  taken as given (``vehicle_accel`` argument, default zero): the ground reaction the arm
  would demand of a vehicle held still, the paper's reading. On this model the true ZMP
  then departs from the demand by the suspension's rocking (0.2 m in the scenario of
  :mod:`design.zmp_scenario`), and feeding the measured vehicle acceleration back closes
  an unstable loop (it was tried): use a margin that covers the rocking.

**Real time.** One compiled function (CasADi codegen, loaded with ctypes; the CasADi
virtual machine if no C compiler is found) turns ``(q, qd, F, vehicle_accel, a)`` into
the QP's constraint matrix and bounds, and ``tau``, ZMP and constraint violation at
``a``. If the command is already admissible it is returned unchanged; otherwise OSQP,
set up once, is updated and warm-started, with polishing for accuracy at 1e-6. When the
QP is infeasible (no admissible command exists) a second OSQP problem, also set up once,
returns the least-violating command: torque limits hard (physics), slacks on the ZMP
and acceleration rows with a dominant penalty; the result is flagged. ``step`` never
raises: an unexpected error returns the command clipped to the limits, flagged.
OSQP 1.x may print "Polishing not needed" on stdout despite ``verbose=False``: the
solve runs with ``sys.stdout`` swapped for a null stream.

:class:`ZmpFilterReference` states the same QP in cvxpy (the reference of the tests and
the benchmark's peer).
"""

from __future__ import annotations

import io
import sys
import weakref
from dataclasses import dataclass
from typing import Sequence

import casadi as ca
import numpy as np
import osqp
import scipy.sparse as sp

import linmodel
from linmodel.compile import NativeCall, build_library
from linmodel.dynamics import tip_wrench

from .point import footprint_world, zmp_functions

__all__ = ["ZmpFilterSettings", "FilterResult", "ZmpFilter", "ZmpFilterReference", "zmp_filter"]

_INF = 1e30  # OSQP's infinity


@dataclass(frozen=True)
class ZmpFilterSettings:
    """What the tip-over filter enforces.

    Attributes
    ----------
    margin : the footprint is shrunk by this on both sides [m].
    accel_limit : joint acceleration limit, one value or one per joint [rad/s^2].
    torque_limit : per joint [N m]; None: the robot's ``actuators.torque_limit`` (absent = unlimited).
    weights : diagonal of W in the tracking cost [1/(rad/s^2)^2 relative]; None: all ones.
    min_normal_fraction : the vertical ground reaction must stay above this fraction of the weight.
    tol : constraint tolerance of the result, in the rows' scaled units (m for the ZMP rows,
        fraction of the limit for torque and acceleration rows).
    backend : ``"auto"`` (compiled C if gcc works, else CasADi), ``"c"`` or ``"casadi"``.
    skip_admissible : return an admissible command without calling OSQP (False: solve every step,
        for benchmarks).
    mode : ``"predicted"`` (the true ZMP ``horizon_s`` ahead) or ``"demand"`` (Eq. 20 with the
        vehicle's accelerations as given); see the module docstring.
    horizon_s : prediction horizon of the ``"predicted"`` mode [s] (default two 1 kHz periods).
    """

    margin: float = 0.05
    accel_limit: float | Sequence[float] = 200.0
    torque_limit: Sequence[float] | None = None
    weights: Sequence[float] | None = None
    min_normal_fraction: float = 0.05
    tol: float = 1e-6
    backend: str = "auto"
    skip_admissible: bool = True
    mode: str = "predicted"
    horizon_s: float = 0.002


class FilterResult:
    """One filter step's answer.

    Attributes
    ----------
    a : admissible joint accelerations [rad/s^2] (n,).
    tau : the joint torques that produce them at this state [N m] (n,).
    zmp : the constrained ZMP at ``a``, world x [m]: one horizon ahead (mode ``"predicted"``) or the
        demand (mode ``"demand"``).
    active : the filter changed the command.
    feasible : an admissible command existed and ``a`` meets every constraint to ``tol``.
    violation : largest constraint violation of ``a`` in the scaled units (0 if feasible).
    status : ``"pass"`` (command admissible), ``"solved"``, ``"infeasible"`` (least-violating
        command returned), or ``"error: ..."``.
    """

    __slots__ = ("a", "tau", "zmp", "active", "feasible", "violation", "status")

    def __init__(self, a, tau, zmp, active, feasible, violation, status):
        self.a, self.tau, self.zmp = a, tau, zmp
        self.active, self.feasible, self.violation, self.status = active, feasible, violation, status

    def __repr__(self) -> str:
        return (f"FilterResult(status={self.status!r}, active={self.active}, feasible={self.feasible}, "
                f"zmp={self.zmp:.4f}, violation={self.violation:.2e}, a={np.round(self.a, 4)})")


def _av(vehicle_accel) -> np.ndarray:
    if vehicle_accel is None:
        return np.zeros(3)
    v = np.asarray(vehicle_accel, dtype=float).ravel()
    if v.size != 3:
        raise ValueError(f"vehicle_accel must be [x_v'', y_v'', theta_v''] (got {v.size} entries)")
    return v


class _Null(io.TextIOBase):
    def write(self, s: str) -> int:
        return len(s)


_NULL = _Null()


def _per_joint(value, n: int, name: str) -> np.ndarray:
    v = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy() if np.ndim(value) == 0 else \
        np.asarray(value, dtype=float).ravel()
    if v.size != n or not np.all(v > 0):
        raise ValueError(f"{name} must be > 0, one value or one per joint ({n}) (got {value!r})")
    return v


class _Compiled:
    """A casadi.Function with one dense input and one dense output, compiled to C (cached
    shared library, :func:`linmodel.compile.build_library`) and called via ctypes."""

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


class _Virtual:
    """The same interface over the CasADi virtual machine (no compiler)."""

    def __init__(self, fn: ca.Function):
        self.fn = fn
        self.inp = np.zeros(fn.size1_in(0))
        self.out = np.zeros(fn.size1_out(0))

    def __call__(self) -> np.ndarray:
        self.out[:] = self.fn(self.inp).full().ravel()
        return self.out


class ZmpFilter:
    """The tip-over QP filter of one robot (see the module docstring for the problem).

    Build once (``ZmpFilter(dynamics, settings)`` or :func:`zmp_filter`, cached), then call
    :meth:`step` every control period.
    """

    def __init__(self, dynamics: linmodel.Dynamics, settings: ZmpFilterSettings | None = None):
        self.dynamics = dynamics
        self.settings = s = settings or ZmpFilterSettings()
        robot = dynamics.robot
        n, nq = self.n, self.nq = dynamics.n, dynamics.nq
        rear, front = footprint_world(robot)
        self.footprint = (rear, front)
        self.bounds = (rear + s.margin, front - s.margin)
        if not self.bounds[0] < self.bounds[1]:
            raise ValueError(f"margin must be < half the footprint length {0.5 * (front - rear):.4g} m "
                             f"(got {s.margin})")
        self.accel_limit = _per_joint(s.accel_limit, n, "accel_limit")
        tl = s.torque_limit if s.torque_limit is not None else robot.actuators.torque_limit
        self.torque_limit = None if tl is None else _per_joint(tl, n, "torque_limit")
        self.weights = np.ones(n) if s.weights is None else _per_joint(s.weights, n, "weights")
        self.weight_N = robot.total_mass * robot.world.gravity
        if s.mode not in ("predicted", "demand"):
            raise ValueError(f"mode must be 'predicted' or 'demand' (got {s.mode!r})")
        if not s.horizon_s > 0:
            raise ValueError(f"horizon_s must be > 0 (got {s.horizon_s})")
        nt = 0 if self.torque_limit is None else n
        self.m = 3 + nt + n
        self._build_data_function()
        self._setup_osqp()
        self._setup_relaxed()

    # -- the data function -------------------------------------------------------------
    def _build_data_function(self) -> None:
        d, n, nq, s = self.dynamics, self.n, self.nq, self.settings
        q, qd = d.q, d.qd
        F = ca.SX.sym("F", 3)
        a = ca.SX.sym("a", n)
        av = ca.SX.sym("av", 3)                # measured vehicle accelerations (exogenous)
        H, Cqd, G = d.HCG_fn(q, qd)
        b = d.S_fn(q, qd) + d.J_fn(q).T @ F - Cqd - G
        v = slice(0, 3)
        j = slice(3, nq)
        Hvv, Hvj, Hjv, Hjj = H[v, v], H[v, j], H[j, v], H[j, j]
        Ev = -ca.solve(Hvv, Hvj)
        ev = ca.solve(Hvv, b[v])
        T = Hjj + Hjv @ Ev
        t0 = Hjv @ ev - b[j]
        E = ca.vertcat(Ev, ca.SX.eye(n))
        e = ca.vertcat(ev, ca.SX.zeros(n))
        an, bn, ad, bd = zmp_functions(d).affine_fn(q, qd, F)
        cn, rn = an + bn[:, v] @ av, bn[:, j]  # num = cn + rn a (vehicle accelerations as measured)
        cd, rd = ad + bd[:, v] @ av, bd[:, j]  # den = cd + rd a
        xlo, xhi = self.bounds
        sc = 1.0 / self.weight_N
        if s.mode == "demand":
            rows = [sc * (rn - xlo * rd), sc * (rn - xhi * rd), sc * rd]
            lo = [sc * (xlo * cd - cn), -_INF, sc * (s.min_normal_fraction * self.weight_N - cd)]
            hi = [_INF, sc * (xhi * cd - cn), _INF]
            zmp_a = (cn + rn @ a) / (cd + rd @ a)
        else:
            # The true ZMP from the suspension's wrench on the vehicle, a function of the vehicle state
            # only; its rate is affine in a through the damper: Z + h Zdot(a) within the bounds.
            Sv = d.S_fn(q, qd)[:3]
            Z = q[0] + (Sv[2] - (q[1] - zmp_functions(d).y_ground) * Sv[0]) / Sv[1]
            dZq = ca.jacobian(Z, q)[:, v]
            dZqd = ca.jacobian(Z, qd)[:, v]
            h = s.horizon_s
            cz = Z + h * (dZq @ qd[v] + dZqd @ ev)
            rz = h * dZqd @ Ev
            rows = [rz, rz, sc * rd]
            lo = [xlo - cz, -_INF, sc * (s.min_normal_fraction * self.weight_N - cd)]
            hi = [_INF, xhi - cz, _INF]
            zmp_a = cz + rz @ a
        if self.torque_limit is not None:
            tm = ca.DM(self.torque_limit)
            rows.append(T / ca.repmat(tm, 1, n))
            lo.append((-tm - t0) / tm)
            hi.append((tm - t0) / tm)
        am = ca.DM(self.accel_limit)
        rows.append(ca.diag(1.0 / am))
        lo.append(-ca.DM.ones(n))
        hi.append(ca.DM.ones(n))
        A = ca.vertcat(*rows)
        l, u = ca.vertcat(*lo), ca.vertcat(*hi)
        Aa = A @ a
        viol = ca.mmax(ca.vertcat(0, ca.fmax(l - Aa, Aa - u)))
        den = cd + rd @ a
        tau = T @ a + t0
        qdd = E @ a + e
        m = self.m
        # Output layout: A column-major (OSQP's CSC data of a dense pattern), l, u, violation, zmp, den,
        # tau, qdd, T (column-major), t0.
        out = ca.vertcat(ca.vec(A), l, u, viol, zmp_a, den, tau, qdd, ca.vec(T), t0)
        inp = ca.vertcat(q, qd, F, av, a)
        # Dense output: generated C writes only structural nonzeros, so fill the pattern.
        fn = ca.Function("ddc_zmp_filter_data", [inp], [ca.densify(out)])
        o = 0
        self._sl = {}
        for key, size in (("A", m * n), ("l", m), ("u", m), ("viol", 1), ("zmp", 1), ("den", 1),
                          ("tau", n), ("qdd", nq), ("T", n * n), ("t0", n)):
            self._sl[key] = slice(o, o + size)
            o += size
        self._fn = fn
        self.backend = "casadi"
        if s.backend in ("auto", "c"):
            try:
                self._data = _Compiled(fn)
                self.backend = "c"
            except Exception as exc:  # no compiler, or it failed: the CasADi virtual machine
                if s.backend == "c":
                    raise RuntimeError(f"backend 'c' requested but compiling failed: {exc}") from exc
                self._data = _Virtual(fn)
        elif s.backend == "casadi":
            self._data = _Virtual(fn)
        else:
            raise ValueError(f"backend must be 'auto', 'c' or 'casadi' (got {s.backend!r})")
        sl = self._data.inp
        self._in_q, self._in_qd = sl[0:nq], sl[nq:2 * nq]
        self._in_F, self._in_av, self._in_a = sl[2 * nq:2 * nq + 3], sl[2 * nq + 3:2 * nq + 6], sl[2 * nq + 6:]

    def _evaluate(self, q, qd, F, av, a) -> np.ndarray:
        self._in_q[:] = q
        self._in_qd[:] = qd
        self._in_F[:] = F
        self._in_av[:] = av
        self._in_a[:] = a
        return self._data()

    def qp_data(self, q: Sequence[float], qd: Sequence[float], tip_force: Sequence[float] | None = None,
                vehicle_accel: Sequence[float] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The constraint rows ``l <= A a <= u`` at a state (scaled units), as dense arrays (copies)."""
        out = self._evaluate(q, qd, tip_wrench(tip_force), _av(vehicle_accel), np.zeros(self.n))
        A = out[self._sl["A"]].reshape(self.n, self.m).T.copy()
        return A, out[self._sl["l"]].copy(), out[self._sl["u"]].copy()

    def evaluate(self, q: Sequence[float], qd: Sequence[float], a: Sequence[float],
                 tip_force: Sequence[float] | None = None,
                 vehicle_accel: Sequence[float] | None = None) -> dict[str, np.ndarray | float]:
        """At a state and joint accelerations ``a``: tau and full qdd (predicted by the dynamics), the
        demanded ZMP and its denominator (vehicle accelerations as given), and the violation (copies)."""
        out = self._evaluate(q, qd, tip_wrench(tip_force), _av(vehicle_accel), a)
        return {"tau": out[self._sl["tau"]].copy(), "qdd": out[self._sl["qdd"]].copy(),
                "zmp": float(out[self._sl["zmp"]][0]), "den": float(out[self._sl["den"]][0]),
                "violation": float(out[self._sl["viol"]][0])}

    # -- OSQP ----------------------------------------------------------------------------
    def _osqp_settings(self) -> dict:
        return dict(verbose=False, warm_starting=True, polishing=True, eps_abs=1e-5, eps_rel=1e-5,
                    polish_refine_iter=5, max_iter=2000, check_termination=5)

    def _setup_osqp(self) -> None:
        n, m = self.n, self.m
        q0 = self.dynamics.rest_state()
        out = self._evaluate(q0, np.zeros(self.nq), np.zeros(3), np.zeros(3), np.zeros(n)).copy()
        Ad = out[self._sl["A"]].reshape(n, m).T
        self._A_pat = sp.csc_matrix((np.ones(m * n), np.tile(np.arange(m), n), np.arange(0, m * n + 1, m)),
                                    shape=(m, n))
        A = self._A_pat.copy()
        A.data = Ad.T.ravel().copy()
        self._P = sp.csc_matrix(np.diag(self.weights))
        self._qp = osqp.OSQP()
        self._qp.setup(self._P, np.zeros(n), A, out[self._sl["l"]], out[self._sl["u"]], **self._osqp_settings())
        self._neg_w = -self.weights

    def _setup_relaxed(self) -> None:
        """The least-violating problem: x = [a, s_z, s_acc]; torque rows hard, the rest softened.

        Rows: the 3 ZMP rows with the slack s_z (metres), the torque rows unchanged, the acceleration
        rows twice (``a/a_max + s_acc >= -1``, ``a/a_max - s_acc <= 1``), and ``s >= 0``. This problem is
        always feasible (T is invertible, so any torque in the box is reachable). Cost: ``|s|^2`` plus a
        tracking term 1e-6 times smaller (normalised by the limits), which only breaks ties.
        """
        n, m = self.n, self.m
        nt = m - 3 - n
        self._m2 = 3 + nt + 3 * n + 1
        self._nv2 = 2 * n + 1
        self._ptrack = 1e-6 * self.weights / (self.weights.max() * self.accel_limit ** 2)
        P2 = sp.csc_matrix(np.diag(np.concatenate([self._ptrack, np.ones(n + 1)])))
        mask = self._relaxed_A(np.ones((m, n))) != 0
        self._A2_mask_T = mask.T
        rows, cols = np.nonzero(mask.T)          # column-major order of the pattern
        pattern = sp.csc_matrix((np.ones(cols.size), (cols, rows)), shape=mask.shape)
        pattern.sort_indices()
        self._qp2 = osqp.OSQP()
        self._qp2.setup(P2, np.zeros(self._nv2), pattern, np.full(self._m2, -_INF), np.full(self._m2, _INF),
                        **self._osqp_settings())

    def _relaxed_A(self, A: np.ndarray) -> np.ndarray:
        n, m = self.n, self.m
        nt = m - 3 - n
        r = 3 + nt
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

    def _solve_relaxed(self, out: np.ndarray, a_cmd: np.ndarray) -> np.ndarray:
        n, m = self.n, self.m
        r = m - n
        A = out[self._sl["A"]].reshape(n, m).T
        l, u = out[self._sl["l"]], out[self._sl["u"]]
        A2 = self._relaxed_A(A)
        l2 = np.concatenate([l[:r], l[r:], np.full(n, -_INF), np.zeros(n + 1)])
        u2 = np.concatenate([u[:r], np.full(n, _INF), u[r:], np.full(n + 1, _INF)])
        q2 = np.concatenate([-self._ptrack * a_cmd, np.zeros(n + 1)])
        self._qp2.update(q=q2, l=l2, u=u2, Ax=A2.T[self._A2_mask_T])
        old = sys.stdout
        sys.stdout = _NULL
        try:
            res = self._qp2.solve(raise_error=False)
        finally:
            sys.stdout = old
        x = res.x[:n]
        if not np.all(np.isfinite(x)):
            raise RuntimeError(f"relaxed QP failed ({res.info.status})")
        return x.copy()

    # -- the loop ----------------------------------------------------------------------
    def step(self, q: Sequence[float], qd: Sequence[float], a_cmd: Sequence[float],
             tip_force: Sequence[float] | None = None,
             vehicle_accel: Sequence[float] | None = None) -> FilterResult:
        """The nearest admissible joint accelerations to ``a_cmd`` at ``(q, qd)`` (never raises).

        Parameters
        ----------
        q, qd : measured coordinates and velocities, all nq (vehicle and joints).
        a_cmd : the controller's joint accelerations [rad/s^2] (n,).
        tip_force : force on the robot at the tip, ``[F_x, F_y]`` or ``[F_x, F_y, M_z]`` (world).
        vehicle_accel : measured ``[x_v'', y_v'', theta_v'']`` for the ZMP; None: zero (the demand of
            the arm on a vehicle held still by its suspension).
        """
        try:
            F = self._F0 if tip_force is None else tip_wrench(tip_force)
            av = self._F0 if vehicle_accel is None else vehicle_accel
            out = self._evaluate(q, qd, F, av, a_cmd)
            if not np.all(np.isfinite(self._data.inp)):
                raise ValueError("state, command, tip force or vehicle_accel is not finite")
            a_cmd = self._in_a.copy()
            sl = self._sl
            tol = self.settings.tol
            if out[sl["viol"]][0] <= 0.1 * tol and self.settings.skip_admissible:
                return FilterResult(a_cmd, out[sl["tau"]].copy(),
                                    float(out[sl["zmp"]][0]), False, True, float(out[sl["viol"]][0]), "pass")
            a, status_val = self._solve(out)
            status = "solved"
            if status_val not in (1, 2) or not np.all(np.isfinite(a)):   # solved / solved inaccurate
                a = self._solve_relaxed(out, a_cmd)
                status = "infeasible"
            out = self._evaluate(q, qd, F, av, a)
            viol = float(out[sl["viol"]][0])
            feasible = viol <= tol
            if status == "solved" and not feasible:
                status = "inaccurate"
            active = bool(np.any(np.abs(a - a_cmd) > tol * self.accel_limit)) if status == "solved" else True
            return FilterResult(a, out[sl["tau"]].copy(), float(out[sl["zmp"]][0]), active, feasible, viol, status)
        except Exception as exc:  # never raise inside the loop
            return self._fallback(a_cmd, exc)

    _F0 = np.zeros(3)

    def _solve(self, out: np.ndarray) -> tuple[np.ndarray, int]:
        """Update OSQP's data in place and solve (warm-started from the previous solution).

        OSQP 1.x's Python ``update``/``solve`` wrappers cost ~20 us per call in bookkeeping (constant
        look-ups, a results namespace, a derivative cache); the compiled solver object they wrap is
        called directly when it is there, the public API otherwise.
        """
        sl = self._sl
        q = self._neg_w * self._in_a
        old = sys.stdout
        sys.stdout = _NULL
        try:
            solver = getattr(self._qp, "_solver", None)
            if solver is not None and hasattr(solver, "update_data_vec"):
                solver.update_data_vec(q=q, l=out[sl["l"]], u=out[sl["u"]])
                solver.update_data_mat(P_x=None, P_i=None, A_x=out[sl["A"]], A_i=None)
                solver.solve()
                return np.array(solver.solution.x), int(solver.info.status_val)
            self._qp.update(q=q, l=out[sl["l"]], u=out[sl["u"]], Ax=out[sl["A"]])
            res = self._qp.solve(raise_error=False)
            return np.array(res.x), int(res.info.status_val)
        finally:
            sys.stdout = old

    def _fallback(self, a_cmd, exc: Exception) -> FilterResult:
        try:
            a = np.clip(np.asarray(a_cmd, dtype=float).ravel(), -self.accel_limit, self.accel_limit)
            if a.size != self.n or not np.all(np.isfinite(a)):
                a = np.zeros(self.n)
        except Exception:
            a = np.zeros(self.n)
        return FilterResult(a, np.full(self.n, np.nan), float("nan"), True, False, float("inf"),
                            f"error: {type(exc).__name__}: {exc}")

    def step_torque(self, q: Sequence[float], qd: Sequence[float], tau_cmd: Sequence[float],
                    tip_force: Sequence[float] | None = None,
                    vehicle_accel: Sequence[float] | None = None) -> FilterResult:
        """As :meth:`step`, for a torque command: ``a_cmd = T^-1 (tau_cmd - t0)`` first (exact at the state).

        The tracking cost stays in joint accelerations (weights ``W``).
        """
        try:
            F = self._F0 if tip_force is None else tip_wrench(tip_force)
            out = self._evaluate(q, qd, F, np.zeros(3), np.zeros(self.n))
            T = out[self._sl["T"]].reshape(self.n, self.n).T
            a_cmd = np.linalg.solve(T, np.asarray(tau_cmd, dtype=float) - out[self._sl["t0"]])
        except Exception as exc:
            return self._fallback(np.zeros(self.n), exc)
        return self.step(q, qd, a_cmd, tip_force, vehicle_accel)


class ZmpFilterReference:
    """The filter's QP in cvxpy (Parameters, DPP): the reference for tests and benchmarks.

    Only rows with finite bounds are kept (Clarabel fails on rows bounded by 1e20: PITFALLS).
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
        old = sys.stdout
        sys.stdout = _NULL
        try:
            # The reference must be more accurate than the filter it checks: Clarabel's default
            # gap tolerance (1e-8 relative to an objective of ~1e5) leaves argmin errors of ~1e-2.
            opts = ({"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12}
                    if self.solver == "CLARABEL" else {})
            self.problem.solve(solver=self.solver, warm_start=True, **opts)
        finally:
            sys.stdout = old
        status = self.problem.status
        return (None if status not in ("optimal",) else np.asarray(self.a.value).copy()), status


_FILTERS: "weakref.WeakKeyDictionary[linmodel.Dynamics, dict]" = weakref.WeakKeyDictionary()


def zmp_filter(dynamics: linmodel.Dynamics, settings: ZmpFilterSettings | None = None) -> ZmpFilter:
    """A :class:`ZmpFilter` for ``dynamics`` and ``settings``, built once and cached per Dynamics."""
    settings = settings or ZmpFilterSettings()
    per = _FILTERS.setdefault(dynamics, {})
    key = repr(settings)
    if key not in per:
        per[key] = ZmpFilter(dynamics, settings)
    return per[key]
