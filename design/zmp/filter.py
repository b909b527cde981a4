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

- ``"predicted"`` (default): the true ZMP at the next control instant, ``horizon_s`` ahead
  (the control period), under the torque ``tau(a)`` held over the period as the plant holds
  it, is kept inside: the suspension's wrench then, from the vehicle's motion over the period
  with the configuration-dependent terms frozen (:mod:`design.zmp.constraints`), affine in
  ``a``; a discrete barrier on the true ZMP of the compliant model, acting through the
  suspension damping (with zero damping the row has no authority and the filter reports
  infeasible steps). In the swing of :mod:`design.zmp.scenario` the true ZMP, sampled at the
  control instants, stays within 0.13 mm of the shrunk footprint (a first-order extrapolation
  ``Z + h dZ/dt`` over 2 ms let it overshoot by 9 mm);
- ``"demand"``: Eq. 20 with the joint accelerations ``a`` and the vehicle's accelerations
  taken as given (``vehicle_accel`` argument, default zero): the ground reaction the arm
  would demand of a vehicle held still, the paper's reading. On this model the true ZMP
  then departs from the demand by the suspension's rocking (0.2 m in the scenario of
  :mod:`design.zmp.scenario`), and feeding the measured vehicle acceleration back closes
  an unstable loop (it was tried): use a margin that covers the rocking.

**Real time.** One compiled function (:mod:`design.zmp.constraints`; the CasADi
virtual machine if no C compiler is found) turns ``(q, qd, F, vehicle_accel, a)`` into
the QP's constraint matrix and bounds, and ``tau``, ZMP and constraint violation at
``a``. If the command is already admissible it is returned unchanged; otherwise OSQP,
set up once, is updated and warm-started, with polishing for accuracy at 1e-6
(:mod:`design.zmp.qp`). A solution is accepted only when, evaluated again, it meets
every row to ``tol``; if the warm-started solve does not (iteration limit, or stopped
short of the tolerance, or a false "primal infeasible", on the badly scaled rows near the
footprint's edge) the same QP is solved once more in accelerations scaled by their limits,
from a cold start with a larger iteration budget. When that fails too, no admissible
command was found: a third OSQP problem, also set up once, returns the least-violating
command (torque limits hard, slacks on the ZMP and acceleration
rows with a dominant penalty), flagged ``"infeasible"``.

**Faults.** ``step`` never raises, and never reports ``feasible`` with a number that is not
finite. Every step checks its inputs (sizes, finite) and the QP data evaluated at them: all
finite, and ``A``, ``l``, ``u`` within :data:`DATA_LIMIT` in the rows' scaled units (a state
beyond it, finite or not, is not one the model describes, and such data broke OSQP's
factorisation for every later step). Rejected inputs or data, OSQP refusing an update or
failing on the least-violating problem, or any unexpected exception return the fallback: the
command clipped to the acceleration limits (zero if not finite), ``tau`` and ``zmp`` NaN,
``feasible`` False, ``status = "error: <reason>"``. OSQP's problems are then set up again
(:meth:`ZmpFilter.reset`, about 1 ms) before the next step that solves: that step is
answered as by a new filter. A solve that breaks OSQP's state on admissible data is retried
as any failed solve, and the problems are set up again after the step. OSQP never writes to
stdout (:func:`design.zmp.qp.silenced`).

:class:`design.zmp.reference.ZmpFilterReference` states the same QP in cvxpy (the
reference of the tests and the benchmark's peer).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Sequence

import casadi as ca
import numpy as np

import linmodel
from linmodel.dynamics import tip_wrench

from .constraints import INF, RowSpec, data_evaluator, data_function, data_layout, input_layout
from .point import footprint_world
from .qp import BROKEN, SOLVED, LeastViolatingQp, NearestCommandQp

__all__ = ["ZmpFilterSettings", "FilterResult", "ZmpFilter", "zmp_filter"]


@dataclass(frozen=True)
class ZmpFilterSettings:
    """What the tip-over filter enforces (checked on construction: ValueError with the field's name).

    Attributes
    ----------
    margin : the footprint is shrunk by this on both sides [m], >= 0.
    accel_limit : joint acceleration limit, one value or one per joint [rad/s^2].
    torque_limit : per joint [N m]; None: the robot's ``actuators.torque_limit`` (absent = unlimited).
    weights : diagonal of W in the tracking cost [1/(rad/s^2)^2 relative]; None: all ones.
    min_normal_fraction : the vertical ground reaction must stay above this fraction of the weight,
        in [0, 1).
    tol : constraint tolerance of the result, in the rows' scaled units (N m per weight, about m,
        for the ZMP rows; fraction of the limit for torque and acceleration rows), > 0.
    backend : ``"auto"`` (compiled C if gcc works, else CasADi), ``"c"`` or ``"casadi"``.
    skip_admissible : return an admissible command without calling OSQP (False: solve every step,
        for benchmarks).
    mode : ``"predicted"`` (the true ZMP at the next control instant) or ``"demand"`` (Eq. 20 with
        the vehicle's accelerations as given); see the module docstring.
    horizon_s : prediction horizon of the ``"predicted"`` mode [s], > 0: the control period, over
        which the plant holds the torque (default one 1 kHz period).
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
    horizon_s: float = 0.001

    def __post_init__(self) -> None:
        checks = (("margin", self.margin, self.margin >= 0, "must be >= 0 [m] (the footprint is shrunk by it)"),
                  ("min_normal_fraction", self.min_normal_fraction, 0 <= self.min_normal_fraction < 1,
                   "must be in [0, 1) (a fraction of the weight)"),
                  ("tol", self.tol, self.tol > 0, "must be > 0"),
                  ("horizon_s", self.horizon_s, self.horizon_s > 0, "must be > 0 [s]"))
        for name, value, ok, what in checks:
            if not (np.isfinite(value) and ok):
                raise ValueError(f"ZmpFilterSettings.{name} {what} (got {value!r})")
        if self.mode not in ("predicted", "demand"):
            raise ValueError(f"ZmpFilterSettings.mode must be 'predicted' or 'demand' (got {self.mode!r})")


class FilterResult:
    """One filter step's answer.

    Attributes
    ----------
    a : admissible joint accelerations [rad/s^2] (n,).
    tau : the joint torques that produce them at this state [N m] (n,); NaN in an ``"error"`` result.
    zmp : the constrained ZMP at ``a``, world x [m]: at the next control instant (mode
        ``"predicted"``) or the demand (mode ``"demand"``); NaN in an ``"error"`` result.
    active : the filter changed the command.
    feasible : ``a`` meets every constraint to ``tol`` (never True with a non-finite number).
    violation : largest constraint violation of ``a`` in the scaled units (0 if feasible, inf on error).
    status : one of

        - ``"pass"``: the command is admissible and returned unchanged;
        - ``"solved"``: the nearest admissible command (meets every row to ``tol``, so ``feasible``);
        - ``"infeasible"``: no admissible command was found (warm and cold-started solves): the
          least-violating command is returned, ``feasible`` normally False;
        - ``"error: ..."``: the fallback (``feasible`` False): the command clipped to the
          acceleration limits (zero if it is not finite), ``tau`` and ``zmp`` NaN. The reason says
          which: an input of the wrong size or not finite, QP data not finite or out of range at
          this state (:data:`DATA_LIMIT`), or OSQP failing. The solvers are then set up again
          (:meth:`ZmpFilter.reset`): the next step is solved as by a new filter.
    """

    __slots__ = ("a", "tau", "zmp", "active", "feasible", "violation", "status")

    def __init__(self, a, tau, zmp, active, feasible, violation, status):
        self.a, self.tau, self.zmp = a, tau, zmp
        self.active, self.feasible, self.violation, self.status = active, feasible, violation, status

    def __repr__(self) -> str:
        return (f"FilterResult(status={self.status!r}, active={self.active}, feasible={self.feasible}, "
                f"zmp={self.zmp:.4f}, violation={self.violation:.2e}, a={np.round(self.a, 4)})")


#: Largest magnitude of the QP's data (``A``, ``l``, ``u`` in the rows' scaled units, bounds of
#: one-sided rows excepted) accepted: a state beyond it (a ZMP 1,000 km off, a torque a million
#: times its limit) is not one the model describes, and data that large break OSQP's factorisation.
DATA_LIMIT = 1e6


class _InvalidStep(ValueError):
    """A step's input or QP data the filter does not solve for (its message is the reason)."""


def _vector(name: str, value, size: int) -> np.ndarray:
    v = np.asarray(value, dtype=float).ravel()
    if v.size != size:
        raise _InvalidStep(f"{name} must have {size} entries (got {v.size})")
    return v


def _av(vehicle_accel) -> np.ndarray:
    if vehicle_accel is None:
        return np.zeros(3)
    v = np.asarray(vehicle_accel, dtype=float).ravel()
    if v.size != 3:
        raise ValueError(f"vehicle_accel must be [x_v'', y_v'', theta_v''] (got {v.size} entries)")
    return v


def _per_joint(value, n: int, name: str) -> np.ndarray:
    v = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy() if np.ndim(value) == 0 else \
        np.asarray(value, dtype=float).ravel()
    if v.size != n or not np.all(v > 0):
        raise ValueError(f"{name} must be > 0, one value or one per joint ({n}) (got {value!r})")
    return v


def _row_spec(dynamics, s: ZmpFilterSettings) -> tuple[RowSpec, tuple[float, float], np.ndarray]:
    """(rows' spec, footprint [m], weights): the settings checked and resolved for the robot."""
    robot, n = dynamics.robot, dynamics.n
    rear, front = footprint_world(robot)
    bounds = (rear + s.margin, front - s.margin)
    if not bounds[0] < bounds[1]:
        raise ValueError(f"margin must be < half the footprint length {0.5 * (front - rear):.4g} m "
                         f"(got {s.margin})")
    accel_limit = _per_joint(s.accel_limit, n, "accel_limit")
    tl = s.torque_limit if s.torque_limit is not None else robot.actuators.torque_limit
    torque_limit = None if tl is None else _per_joint(tl, n, "torque_limit")
    weights = np.ones(n) if s.weights is None else _per_joint(s.weights, n, "weights")
    spec = RowSpec(bounds, accel_limit, torque_limit, robot.total_mass * robot.world.gravity,
                   s.min_normal_fraction, s.mode, s.horizon_s)
    return spec, (rear, front), weights


def _symbolic_spec(model, s: ZmpFilterSettings, spec: RowSpec) -> RowSpec:
    """``spec`` with the robot's numbers (footprint, torque limits unless the settings give them, weight)
    as the symbols of the shared ``model`` (:func:`design.zmp.shared.shared_zmp_dynamics`)."""
    v = model.value
    bounds = (v("vehicle.footprint[0]") + s.margin, v("vehicle.footprint[1]") - s.margin)
    tl = spec.torque_limit
    if tl is not None and s.torque_limit is None:
        tl = ca.vertcat(*[v(f"actuators.torque_limit[{i}]") for i in range(model.n)])
    return replace(spec, bounds=bounds, torque_limit=tl, weight_N=model.total_mass * v("world.gravity"))


def _shared_data(model, s: ZmpFilterSettings, spec: RowSpec, backend: str):
    """(data Function, its compiled library or None) of ``model`` for these settings: built, and
    compiled, once per process for every robot of the structure."""
    per = model.__dict__.setdefault(_DATA_ATTR, {})
    key = (repr(replace(s, backend="auto")), spec.torque_limit is None, backend)
    if key not in per:
        fn = data_function(model, _symbolic_spec(model, s, spec))
        evaluator, _ = data_evaluator(fn, backend)
        per[key] = (fn, getattr(evaluator, "lib", None))
    return per[key]


#: Where a shared symbolic model keeps its filters' data Functions.
_DATA_ATTR = "_zmp_filter_data"


class ZmpFilter:
    """The tip-over QP filter of one robot (see the module docstring for the problem).

    Build once (``ZmpFilter(dynamics, settings)`` or :func:`zmp_filter`, cached), then call
    :meth:`step` every control period. ``dynamics``: a :class:`linmodel.Dynamics`, or a robot's
    view of a shared symbolic model (:func:`design.zmp.shared.shared_zmp_dynamics`): the data
    Function (and its compiled code) is then the structure's, its input the robot's numbers.
    """

    _F0 = np.zeros(3)
    _INPUTS = (("q", "q"), ("qd", "qd"), ("F", "tip_force"), ("av", "vehicle_accel"), ("a", "a_cmd"))

    def __init__(self, dynamics: linmodel.Dynamics, settings: ZmpFilterSettings | None = None):
        self.dynamics = dynamics
        self.settings = s = settings or ZmpFilterSettings()
        n, nq = self.n, self.nq = dynamics.n, dynamics.nq
        spec, self.footprint, self.weights = _row_spec(dynamics, s)
        self.bounds, self.accel_limit, self.torque_limit = spec.bounds, spec.accel_limit, spec.torque_limit
        self.weight_N = spec.weight_N
        self.m = m = spec.rows
        model = getattr(dynamics, "symbolic", None)
        if model is None:
            self._fn, lib, values = data_function(dynamics, spec), None, np.zeros(0)
            backend = s.backend
        else:
            self._fn, lib = _shared_data(model, s, spec, s.backend)
            backend, values = ("c" if lib is not None else "casadi"), dynamics.values
        layout = data_layout(n, nq, m)
        self._sl = layout.slices
        self._data, self.backend = data_evaluator(self._fn, backend, lib)
        inputs = input_layout(n, nq, values.size)
        self._in_sl = inputs.slices
        inp = inputs.split(self._data.inp)          # views of the input buffer
        if values.size:
            inp["p"][:] = values
        self._in_q, self._in_qd, self._in_F, self._in_av, self._in_a = (inp[k] for k in ("q", "qd", "F", "av", "a"))
        self._rest = self._evaluate(dynamics.rest_state(), np.zeros(nq), np.zeros(3), np.zeros(3), np.zeros(n)).copy()
        # A, l, u lead the output; the bounds of one-sided rows are OSQP's infinity, exempt from the limit.
        self._n_qp = self._sl["u"].stop
        assert self._sl["A"].start == 0 and self._sl["l"].start == self._sl["A"].stop == m * n
        self._out_limit = np.full(self._rest.size, np.finfo(float).max)
        self._out_limit[:self._n_qp] = np.where(np.abs(self._rest[:self._n_qp]) == INF, INF, DATA_LIMIT)
        self._scratch = np.empty_like(self._rest)
        self._stale = True
        self.reset()

    def reset(self) -> None:
        """Set OSQP's problems up again as on construction (from the data at rest): no warm start,
        no adapted step size, no factorisation left from earlier steps. :meth:`step` calls it
        itself before it next solves after an ``"error"`` step; a step after ``reset`` is
        answered as by a new filter."""
        out = self._rest
        A, l, u = out[self._sl["A"]], out[self._sl["l"]], out[self._sl["u"]]
        if not (np.all(np.abs(out[:self._n_qp]) <= self._out_limit[:self._n_qp]) and np.all(l <= u)):
            # the data at rest are out of range (an extreme robot: a 1e7 N s/m suspension gave 1e31):
            # set up on a neutral problem of the same pattern; every step loads and checks its own data
            A, l, u = np.ones_like(A), np.full_like(l, -INF), np.full_like(u, INF)
        self._qp = NearestCommandQp(self.weights, self.accel_limit, A, l, u)
        self._relaxed = LeastViolatingQp(self.n, self.m, self.weights, self.accel_limit)
        self._stale = False

    def _evaluate(self, q, qd, F, av, a) -> np.ndarray:
        self._in_q[:] = q
        self._in_qd[:] = qd
        self._in_F[:] = F
        self._in_av[:] = av
        self._in_a[:] = a
        return self._data()

    def _evaluate_at(self, a: np.ndarray) -> np.ndarray:
        """The data at the loaded state and joint accelerations ``a`` (the rows do not depend on ``a``)."""
        self._in_a[:] = a
        return self._data()

    def _checked_data(self, q, qd, F, av, a) -> np.ndarray:
        """The data at a step's inputs, or :class:`_InvalidStep` naming what is wrong with them or with it."""
        for name, value, size in (("q", q, self.nq), ("qd", qd, self.nq), ("a_cmd", a, self.n)):
            if np.size(value) != size:
                raise _InvalidStep(f"{name} must have {size} entries (got {np.size(value)})")
        out = self._evaluate(q, qd, F, av, a)
        # One comparison for all: finite everywhere, and A, l, u within DATA_LIMIT (NaN compares False).
        if not (np.isfinite(self._data.inp).all() and (np.abs(out, out=self._scratch) <= self._out_limit).all()):
            raise self._invalid(out)
        return out

    def _invalid(self, out: np.ndarray) -> _InvalidStep:
        """Why :meth:`_checked_data` rejected the loaded inputs and their data ``out``."""
        inp = self._data.inp
        bad = [name for key, name in self._INPUTS if not np.isfinite(inp[self._in_sl[key]]).all()]
        if bad:
            return _InvalidStep(f"{', '.join(bad)} not finite")
        if not np.isfinite(out).all():
            return _InvalidStep("QP data not finite at this state (the model overflows there)")
        qp = np.abs(out[:self._n_qp])[self._out_limit[:self._n_qp] < INF]     # one-sided rows' INF excepted
        return _InvalidStep(f"QP data out of range at this state (|entry| up to {qp.max():.3g} "
                            f"> {DATA_LIMIT:g}, in the rows' scaled units)")

    def qp_data(self, q: Sequence[float], qd: Sequence[float], tip_force: Sequence[float] | None = None,
                vehicle_accel: Sequence[float] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The constraint rows ``l <= A a <= u`` at a state (scaled units), as dense arrays (copies)."""
        q, qd = _vector("q", q, self.nq), _vector("qd", qd, self.nq)
        out = self._evaluate(q, qd, tip_wrench(tip_force), _av(vehicle_accel), np.zeros(self.n))
        A = out[self._sl["A"]].reshape(self.n, self.m).T.copy()
        return A, out[self._sl["l"]].copy(), out[self._sl["u"]].copy()

    def evaluate(self, q: Sequence[float], qd: Sequence[float], a: Sequence[float],
                 tip_force: Sequence[float] | None = None,
                 vehicle_accel: Sequence[float] | None = None) -> dict[str, np.ndarray | float]:
        """At a state and joint accelerations ``a``: tau and full qdd (predicted by the dynamics), the
        demanded ZMP and its denominator (vehicle accelerations as given), and the violation (copies)."""
        q, qd, a = _vector("q", q, self.nq), _vector("qd", qd, self.nq), _vector("a", a, self.n)
        out = self._evaluate(q, qd, tip_wrench(tip_force), _av(vehicle_accel), a)
        return {"tau": out[self._sl["tau"]].copy(), "qdd": out[self._sl["qdd"]].copy(),
                "zmp": float(out[self._sl["zmp"]][0]), "den": float(out[self._sl["den"]][0]),
                "violation": float(out[self._sl["viol"]][0])}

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

        Returns
        -------
        :class:`FilterResult`; its ``status`` says which answer it is (``"pass"``, ``"solved"``,
        ``"infeasible"``, or ``"error: <reason>"`` with the fallback command).
        """
        try:
            F = self._F0 if tip_force is None else tip_wrench(tip_force)
            av = self._F0 if vehicle_accel is None else _av(vehicle_accel)
            out = self._checked_data(q, qd, F, av, a_cmd)
            a_cmd = self._in_a.copy()
            sl = self._sl
            if out[sl["viol"]][0] <= 0.1 * self.settings.tol and self.settings.skip_admissible:
                return FilterResult(a_cmd, out[sl["tau"]].copy(),
                                    float(out[sl["zmp"]][0]), False, True, float(out[sl["viol"]][0]), "pass")
            if self._stale:
                self.reset()
            return self._filtered(a_cmd)
        except Exception as exc:  # never raise inside the loop
            return self._fallback(a_cmd, exc)

    def _attempt(self, solve, a_cmd: np.ndarray, statuses: list[int]) -> tuple[np.ndarray, float]:
        """``(a, violation at a)`` of one OSQP solve (infinite when OSQP reports no solution)."""
        sl, out = self._sl, self._data.out
        a, status_val = solve(out[sl["A"]], out[sl["l"]], out[sl["u"]], a_cmd)
        statuses.append(status_val)
        if status_val not in SOLVED or not np.all(np.isfinite(a)):
            return a, float("inf")
        return a, float(self._evaluate_at(a)[sl["viol"]][0])

    def _filtered(self, a_cmd: np.ndarray) -> FilterResult:
        """The QP's answer when ``a_cmd`` is not admissible (``_data`` holds the rows at this state).

        A solve that leaves OSQP's state broken (:data:`design.zmp.qp.BROKEN`) is retried as any
        other failed solve; the problems are set up again after the step.
        """
        sl, tol = self._sl, self.settings.tol
        status, statuses = "solved", []
        a, viol = self._attempt(self._qp.solve, a_cmd, statuses)
        if not viol <= tol:
            a, viol = self._attempt(self._qp.solve_cold, a_cmd, statuses)
        if not viol <= tol:
            out = self._data.out
            A = out[sl["A"]].reshape(self.n, self.m).T
            a, relaxed = self._relaxed.solve(A, out[sl["l"]], out[sl["u"]], a_cmd)
            statuses.append(relaxed)
            if relaxed in BROKEN or not np.all(np.isfinite(a)):
                raise RuntimeError(f"OSQP failed on the least-violating problem (status {relaxed})")
            status = "infeasible"
            viol = float(self._evaluate_at(a)[sl["viol"]][0])
        self._stale = not BROKEN.isdisjoint(statuses)
        out = self._data.out
        active = bool(np.any(np.abs(a - a_cmd) > tol * self.accel_limit)) if status == "solved" else True
        return FilterResult(a, out[sl["tau"]].copy(), float(out[sl["zmp"]][0]), active, viol <= tol, viol, status)

    def _fallback(self, a_cmd, exc: Exception) -> FilterResult:
        """The ``"error"`` result: the command clipped to the acceleration limits (zero if it is not a
        finite vector of n), NaN torques and ZMP; OSQP's problems are set up again before the next solve."""
        self._stale = True
        try:
            a = np.asarray(a_cmd, dtype=float).ravel()
            a = np.clip(a, -self.accel_limit, self.accel_limit) if a.size == self.n and np.isfinite(a).all() \
                else np.zeros(self.n)
        except Exception:
            a = np.zeros(self.n)
        reason = str(exc) if isinstance(exc, _InvalidStep) else f"{type(exc).__name__}: {exc}"
        return FilterResult(a, np.full(self.n, np.nan), float("nan"), True, False, float("inf"), f"error: {reason}")

    def step_torque(self, q: Sequence[float], qd: Sequence[float], tau_cmd: Sequence[float],
                    tip_force: Sequence[float] | None = None,
                    vehicle_accel: Sequence[float] | None = None) -> FilterResult:
        """As :meth:`step`, for a torque command: ``a_cmd = T^-1 (tau_cmd - t0)`` first (exact at the state).

        The tracking cost stays in joint accelerations (weights ``W``).
        """
        try:
            F = self._F0 if tip_force is None else tip_wrench(tip_force)
            out = self._checked_data(q, qd, F, self._F0, np.zeros(self.n))
            T = out[self._sl["T"]].reshape(self.n, self.n).T
            a_cmd = np.linalg.solve(T, _vector("tau_cmd", tau_cmd, self.n) - out[self._sl["t0"]])
        except Exception as exc:
            return self._fallback(np.zeros(self.n), exc)
        return self.step(q, qd, a_cmd, tip_force, vehicle_accel)


#: Where a Dynamics keeps its filters: on itself, since a filter refers to its Dynamics (in a
#: WeakKeyDictionary that reference would keep every Dynamics, and its functions, alive for good).
_FILTERS_ATTR = "_zmp_filters"


def zmp_filter(dynamics: linmodel.Dynamics, settings: ZmpFilterSettings | None = None) -> ZmpFilter:
    """A :class:`ZmpFilter` for ``dynamics`` and ``settings``, built once and cached per Dynamics.

    The cached filter is shared (its warm start too); after an ``"error"`` step it sets its
    solvers up again itself, so a fault seen by one caller does not carry over to the next.
    """
    settings = settings or ZmpFilterSettings()
    per = dynamics.__dict__.setdefault(_FILTERS_ATTR, {})
    key = repr(settings)
    if key not in per:
        per[key] = ZmpFilter(dynamics, settings)
    return per[key]
