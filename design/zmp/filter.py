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
rows with a dominant penalty), flagged ``"infeasible"``. ``step`` never raises: an
unexpected error returns the command clipped to the limits, flagged ``"error: ..."``.

:class:`design.zmp.reference.ZmpFilterReference` states the same QP in cvxpy (the
reference of the tests and the benchmark's peer).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import Sequence

import numpy as np

import linmodel
from linmodel.dynamics import tip_wrench

from .constraints import RowSpec, data_evaluator, data_function, data_layout, input_layout
from .point import footprint_world
from .qp import LeastViolatingQp, NearestCommandQp

__all__ = ["ZmpFilterSettings", "FilterResult", "ZmpFilter", "zmp_filter"]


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
    feasible : ``a`` meets every constraint to ``tol``.
    violation : largest constraint violation of ``a`` in the scaled units (0 if feasible).
    status : one of

        - ``"pass"``: the command is admissible and returned unchanged;
        - ``"solved"``: the nearest admissible command (meets every row to ``tol``, so ``feasible``);
        - ``"infeasible"``: no admissible command was found (warm and cold-started solves): the
          least-violating command is returned, ``feasible`` normally False;
        - ``"error: ..."``: an unexpected error; the command clipped to the acceleration limits.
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


def _per_joint(value, n: int, name: str) -> np.ndarray:
    v = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy() if np.ndim(value) == 0 else \
        np.asarray(value, dtype=float).ravel()
    if v.size != n or not np.all(v > 0):
        raise ValueError(f"{name} must be > 0, one value or one per joint ({n}) (got {value!r})")
    return v


def _row_spec(dynamics: linmodel.Dynamics, s: ZmpFilterSettings) -> tuple[RowSpec, tuple[float, float], np.ndarray]:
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
    if s.mode not in ("predicted", "demand"):
        raise ValueError(f"mode must be 'predicted' or 'demand' (got {s.mode!r})")
    if not s.horizon_s > 0:
        raise ValueError(f"horizon_s must be > 0 (got {s.horizon_s})")
    spec = RowSpec(bounds, accel_limit, torque_limit, robot.total_mass * robot.world.gravity,
                   s.min_normal_fraction, s.mode, s.horizon_s)
    return spec, (rear, front), weights


class ZmpFilter:
    """The tip-over QP filter of one robot (see the module docstring for the problem).

    Build once (``ZmpFilter(dynamics, settings)`` or :func:`zmp_filter`, cached), then call
    :meth:`step` every control period.
    """

    _F0 = np.zeros(3)

    def __init__(self, dynamics: linmodel.Dynamics, settings: ZmpFilterSettings | None = None):
        self.dynamics = dynamics
        self.settings = s = settings or ZmpFilterSettings()
        n, nq = self.n, self.nq = dynamics.n, dynamics.nq
        spec, self.footprint, self.weights = _row_spec(dynamics, s)
        self.bounds, self.accel_limit, self.torque_limit = spec.bounds, spec.accel_limit, spec.torque_limit
        self.weight_N = spec.weight_N
        self.m = m = spec.rows
        self._fn = data_function(dynamics, spec)
        self._sl = data_layout(n, nq, m).slices
        self._data, self.backend = data_evaluator(self._fn, s.backend)
        inp = input_layout(n, nq).split(self._data.inp)          # views of the input buffer
        self._in_q, self._in_qd, self._in_F, self._in_av, self._in_a = (inp[k] for k in ("q", "qd", "F", "av", "a"))
        out = self._evaluate(dynamics.rest_state(), np.zeros(nq), np.zeros(3), np.zeros(3), np.zeros(n)).copy()
        self._qp = NearestCommandQp(self.weights, self.accel_limit, out[self._sl["A"]], out[self._sl["l"]],
                                   out[self._sl["u"]])
        self._relaxed = LeastViolatingQp(n, m, self.weights, self.accel_limit)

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
            if out[sl["viol"]][0] <= 0.1 * self.settings.tol and self.settings.skip_admissible:
                return FilterResult(a_cmd, out[sl["tau"]].copy(),
                                    float(out[sl["zmp"]][0]), False, True, float(out[sl["viol"]][0]), "pass")
            return self._filtered(q, qd, F, av, a_cmd)
        except Exception as exc:  # never raise inside the loop
            return self._fallback(a_cmd, exc)

    def _attempt(self, solve, q, qd, F, av, a_cmd: np.ndarray) -> tuple[np.ndarray, float]:
        """``(a, violation at a)`` of one OSQP solve (infinite when OSQP reports no solution)."""
        sl, out = self._sl, self._data.out
        a, status_val = solve(out[sl["A"]], out[sl["l"]], out[sl["u"]], a_cmd)
        if status_val not in (1, 2) or not np.all(np.isfinite(a)):   # solved / solved inaccurate
            return a, float("inf")
        return a, float(self._evaluate(q, qd, F, av, a)[sl["viol"]][0])

    def _filtered(self, q, qd, F, av, a_cmd: np.ndarray) -> FilterResult:
        """The QP's answer when ``a_cmd`` is not admissible (``_data`` holds the rows at this state).

        The rows do not depend on ``a``: evaluating at a candidate leaves ``A``, ``l``, ``u`` as they are.
        """
        sl, tol = self._sl, self.settings.tol
        status = "solved"
        a, viol = self._attempt(self._qp.solve, q, qd, F, av, a_cmd)
        if not viol <= tol:
            a, viol = self._attempt(self._qp.solve_cold, q, qd, F, av, a_cmd)
        if not viol <= tol:
            out = self._data.out
            A = out[sl["A"]].reshape(self.n, self.m).T
            a = self._relaxed.solve(A, out[sl["l"]], out[sl["u"]], a_cmd)
            status = "infeasible"
            viol = float(self._evaluate(q, qd, F, av, a)[sl["viol"]][0])
        out = self._data.out
        active = bool(np.any(np.abs(a - a_cmd) > tol * self.accel_limit)) if status == "solved" else True
        return FilterResult(a, out[sl["tau"]].copy(), float(out[sl["zmp"]][0]), active, viol <= tol, viol, status)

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


_FILTERS: "weakref.WeakKeyDictionary[linmodel.Dynamics, dict]" = weakref.WeakKeyDictionary()


def zmp_filter(dynamics: linmodel.Dynamics, settings: ZmpFilterSettings | None = None) -> ZmpFilter:
    """A :class:`ZmpFilter` for ``dynamics`` and ``settings``, built once and cached per Dynamics."""
    settings = settings or ZmpFilterSettings()
    per = _FILTERS.setdefault(dynamics, {})
    key = repr(settings)
    if key not in per:
        per[key] = ZmpFilter(dynamics, settings)
    return per[key]
