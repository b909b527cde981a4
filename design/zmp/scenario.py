"""A fast arm motion with the payload, with and without the tip-over filter (Eq. 20 in the loop).

The plant is the full nonlinear model (``Dynamics.fd_fn``, vehicle on its suspension)
integrated by classical RK4 with ``substeps`` steps per control period; the joint torque
is held over the period (zero-order hold). The controller is a computed-torque tracker
of a rest-to-rest quintic from ``start`` to ``goal`` joint angles::

    a_cmd = a_ref + kd (qd_ref - qd_j) + kp (q_ref - q_j),     kp = w^2, kd = 2 zeta w,

turned into torques with the full dynamics at the measured state (``tau = T a + t0``, see
:mod:`design.zmp.filter`): the vehicle's reaction is part of the torque. Without the
filter the torque is ``tau(a_cmd)`` clipped to the actuator limits; with it, the
filter's admissible ``a`` (its torques meet the limits). The ZMP reported is the true
one: Eq. 20 with the plant's own accelerations at each sample (:func:`design.zmp.zero_moment_point`).

The default motion swings the arm with the 8 kg payload over the vehicle, from the
arm leaning back (absolute link angles 120, 90, 60 deg) to its mirror image (60, 90,
120 deg) in 0.6 s: static ZMPs -0.148 and +0.148 m, well inside the footprint, but the
payload's horizontal acceleration at 2 m height takes the ZMP to -0.86 and +1.02 m
without the filter (paper robot, footprint [-0.8, 0.8]). The filter (default
``"predicted"`` mode, :mod:`design.zmp.filter`: the true ZMP at the next control instant)
keeps the true ZMP within the shrunk footprint [-0.75, 0.75] to 0.13 mm. The ZMP is sampled
at the control instants.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field
from typing import Sequence

import casadi as ca
import numpy as np

import linmodel
from linmodel.buffered import buffered
from linmodel.compile import compile_function
from linmodel.parametric_dynamics import parameter_inputs
from linmodel.discrete import rk4_step
from linmodel.step_limit import check_rk4_step

from .point import footprint_world, zmp_functions
from .filter import ZmpFilter, ZmpFilterSettings, zmp_filter

__all__ = ["ZmpScenario", "ZmpRun", "ZmpScenarioResult", "run_zmp_scenario", "simulate_zmp", "static_equilibrium",
           "default_endpoints"]


@dataclass(frozen=True)
class ZmpScenario:
    """The motion and the tracker (SI units, radians).

    Attributes
    ----------
    start, goal : joint angles [rad], one per joint; None: :func:`default_endpoints` (for 3 links:
        120, -30, -30 deg to 60, 30, 30 deg).
    move_s : duration of the quintic [s]; hold_s : time at the goal afterwards [s].
    omega, zeta : tracker bandwidth [rad/s] and damping ratio.
    substeps : RK4 steps per control period.
    vehicle_accel : in the filter's ``"demand"`` mode, what it takes as the vehicle's acceleration:
        ``"zero"`` or ``"measured"`` (the plant's, one sample old; unstable on the paper robot, kept for
        the record).
    filter : the filter's settings.
    """

    start: tuple[float, ...] | None = None
    goal: tuple[float, ...] | None = None
    move_s: float = 0.6
    hold_s: float = 0.6
    omega: float = 20.0
    zeta: float = 1.0
    substeps: int = 4
    vehicle_accel: str = "zero"
    filter: ZmpFilterSettings = field(default_factory=ZmpFilterSettings)



@dataclass(frozen=True)
class ZmpRun:
    """One simulated run, sampled at the control instants.

    t [s]; zmp [m] (true, world x); zmp_demand [m] (the filter's prediction, nan without filter);
    joints, ref [rad] (k, n); a_cmd, a [rad/s^2] (k, n); tau [N m] (k, n);
    active, infeasible (k,) bool; tracking_cost = sum_k |a_k - a_cmd_k|_W^2 dt [(rad/s^2)^2 s];
    max_error_rad: largest joint tracking error.
    """

    t: np.ndarray
    zmp: np.ndarray
    zmp_demand: np.ndarray
    joints: np.ndarray
    ref: np.ndarray
    a_cmd: np.ndarray
    a: np.ndarray
    tau: np.ndarray
    active: np.ndarray
    infeasible: np.ndarray
    tracking_cost: float
    max_error_rad: float
    filtered: bool


@dataclass(frozen=True)
class ZmpScenarioResult:
    footprint: tuple[float, float]
    margin: float
    without_filter: ZmpRun
    with_filter: ZmpRun
    scenario: ZmpScenario

    def summary(self) -> dict:
        """The ``ddc zmp --json`` structure (metres, world frame)."""
        wo, wi = self.without_filter, self.with_filter
        return {
            "footprint": [float(self.footprint[0]), float(self.footprint[1])],
            "margin": float(self.margin),
            "without_filter": {"zmp_min": float(np.nanmin(wo.zmp)), "zmp_max": float(np.nanmax(wo.zmp))},
            "with_filter": {"zmp_min": float(np.nanmin(wi.zmp)), "zmp_max": float(np.nanmax(wi.zmp)),
                            "active_steps": int(wi.active.sum()), "infeasible_steps": int(wi.infeasible.sum())},
        }

    @property
    def inside_with_filter(self) -> bool:
        z = self.with_filter.zmp
        return bool(np.all(np.isfinite(z)) and z.min() >= self.footprint[0] and z.max() <= self.footprint[1])

    @property
    def outside_without_filter(self) -> bool:
        z = self.without_filter.zmp
        return bool(not np.all(np.isfinite(z)) or np.nanmin(z) < self.footprint[0]
                    or np.nanmax(z) > self.footprint[1])


def _quintic(q0: np.ndarray, q1: np.ndarray, T: float, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s = min(max(t / T, 0.0), 1.0)
    d = q1 - q0
    p = 10 * s**3 - 15 * s**4 + 6 * s**5
    v = (30 * s**2 - 60 * s**3 + 30 * s**4) / T if 0 < t < T else 0.0
    acc = (60 * s - 180 * s**2 + 120 * s**3) / T**2 if 0 < t < T else 0.0
    return q0 + p * d, v * d, acc * d


def static_equilibrium(dynamics: linmodel.Dynamics, joints: Sequence[float], iters: int = 20) -> np.ndarray:
    """q with the vehicle at its static deflection under the arm at ``joints`` (S + G = 0 on the vehicle rows).

    Fixed-point iteration ``q_v = K^-1 (preload - G_v(q))`` (G depends weakly on q_v).
    """
    K = dynamics.K_suspension
    robot = dynamics.robot
    preload = np.array([0.0, robot.total_mass * robot.world.gravity, 0.0])
    q = dynamics.rest_state(joints)
    for _ in range(iters):
        qv = np.linalg.solve(K, preload - dynamics.G(q)[:3])
        if np.max(np.abs(qv - q[:3])) < 1e-14:
            break
        q[:3] = qv
    return q


class _Plant:
    """``step(x, tau[, p]) -> (x_next, qdd_k, zmp_k)``: RK4 over one period; qdd and true ZMP at the
    sample. Built on a :class:`linmodel.Dynamics`, a suspension the sub-steps cannot resolve is
    refused (:func:`linmodel.step_limit.check_rk4_step`: RobotConfigError naming
    ``ZmpScenario.substeps``); built on a shared symbolic model, ``p`` is the robot's numbers, and
    :func:`simulate_zmp` checks each robot. The step is in C where a compiler works (built once per
    robot, or per structure for a shared model: :func:`_cached_plant`); ``symbolic`` keeps the SX
    Function."""

    def __init__(self, dyn, dt: float, substeps: int):
        nq, n = dyn.nq, dyn.n
        if dyn.robot is not None:
            check_rk4_step(dyn, substeps, "ZmpScenario.substeps")   # dt = 1 / controller.sample_rate_hz
        x = ca.SX.sym("x", 2 * nq)
        tau = ca.SX.sym("tau", n)
        F = ca.DM.zeros(3)
        Q = ca.vertcat(ca.DM.zeros(3), tau)

        def f(_t, xx):
            return ca.vertcat(xx[nq:], dyn.fd_fn(xx[:nq], xx[nq:], Q, F))

        h = dt / substeps
        xn = x
        for _ in range(substeps):
            xn, _ = rk4_step(f, 0.0, xn, h)
        qdd = dyn.fd_fn(x[:nq], x[nq:], Q, F)
        zx, _, den = zmp_functions(dyn).zmp_fn(x[:nq], x[nq:], qdd, F)
        zx = ca.if_else(den > 0, zx, np.nan)
        self.symbolic = ca.Function("zmp_plant_step", [x, tau] + parameter_inputs(dyn), [xn, qdd, zx])
        # C where a compiler works: the virtual machine's numbers bit for bit, 8 us a call against 61 us
        self.fn = compile_function(self.symbolic)
        self._step = buffered(self.fn)      # called once a sample: no DM conversions, the same numbers

    def __call__(self, x: np.ndarray, tau: np.ndarray, *p: np.ndarray):
        xn, qdd, z = self._step(x, tau, *p)
        return xn, qdd, float(z[0])


_PLANTS: "weakref.WeakKeyDictionary[linmodel.Dynamics, dict]" = weakref.WeakKeyDictionary()


def _cached_plant(dynamics, dt: float, substeps: int) -> _Plant:
    """The :class:`_Plant` of ``dynamics``, or of the shared model a robot's view is built on
    (:func:`design.zmp.shared_zmp_dynamics`), built once per ``(dt, substeps)``."""
    model = getattr(dynamics, "symbolic", None)
    key = model if model is not None else dynamics
    per = _PLANTS.setdefault(key, {})
    if (dt, substeps) not in per:
        per[(dt, substeps)] = _Plant(key, dt, substeps)
    return per[(dt, substeps)]


def _plant_of(dynamics, dt: float, substeps: int):
    """``step(x, tau)`` of :class:`_Plant` for ``dynamics``: its own plant, or for a robot's view of
    a shared model the model's compiled plant with the robot's numbers, its suspension checked here
    (:func:`_cached_plant`)."""
    plant = _cached_plant(dynamics, dt, substeps)
    if getattr(dynamics, "symbolic", None) is None:
        return plant
    check_rk4_step(dynamics, substeps, "ZmpScenario.substeps")
    values = dynamics.values
    return lambda x, tau: plant(x, tau, values)


def simulate_zmp(dynamics: linmodel.Dynamics, scenario: ZmpScenario, filt: ZmpFilter | None) -> ZmpRun:
    """Run the scenario once, with the filter ``filt`` in the loop or (None) without. ``dynamics``: a
    :class:`linmodel.Dynamics` or a robot's view of the shared model of its structure
    (:func:`design.zmp.shared_zmp_dynamics`: one build for every robot of the structure)."""
    robot = dynamics.robot
    n, nq = dynamics.n, dynamics.nq
    fs = robot.controller.sample_rate_hz
    dt = 1.0 / fs
    plant = _plant_of(dynamics, dt, scenario.substeps)
    q0, q1 = _endpoints(robot, scenario)
    kp, kd = scenario.omega ** 2, 2 * scenario.zeta * scenario.omega
    q = static_equilibrium(dynamics, q0)
    x = np.concatenate([q, np.zeros(nq)])
    steps = int(round((scenario.move_s + scenario.hold_s) * fs))
    tl = robot.actuators.torque_limit
    tl = np.full(n, np.inf) if tl is None else np.asarray(tl, dtype=float)
    # Without the filter the torque of a_cmd comes from the same affine map tau = T a + t0.
    tmap = filt if filt is not None else zmp_filter(dynamics, ZmpFilterSettings(margin=0.0,
                                                                                backend=scenario.filter.backend))
    W = tmap.weights
    rec = {k: np.zeros((steps, n)) for k in ("joints", "ref", "a_cmd", "a", "tau")}
    t_arr = np.arange(steps) * dt
    zmp_true = np.zeros(steps)
    zmp_dem = np.full(steps, np.nan)
    active = np.zeros(steps, bool)
    infeas = np.zeros(steps, bool)
    av = np.zeros(3)
    cost = 0.0
    for k in range(steps):
        qr, vr, ar = _quintic(q0, q1, scenario.move_s, t_arr[k])
        qj, vj = x[3:nq], x[nq + 3:]
        a_cmd = ar + kd * (vr - vj) + kp * (qr - qj)
        if filt is not None:
            res = filt.step(x[:nq], x[nq:], a_cmd, vehicle_accel=av if scenario.vehicle_accel == "measured" else None)
            a, tau = res.a, res.tau
            if not np.all(np.isfinite(tau)):
                tau = tmap.evaluate(x[:nq], x[nq:], a)["tau"]
            tau = np.clip(tau, -tl, tl)
            zmp_dem[k] = res.zmp
            active[k], infeas[k] = res.active, not res.feasible
        else:
            a = a_cmd
            tau = np.clip(tmap.evaluate(x[:nq], x[nq:], a_cmd)["tau"], -tl, tl)
        for name, val in (("joints", qj), ("ref", qr), ("a_cmd", a_cmd), ("a", a), ("tau", tau)):
            rec[name][k] = val
        cost += float(np.sum(W * (a - a_cmd) ** 2)) * dt
        x, qdd, zmp_true[k] = plant(x, tau)
        av = qdd[:3]
    err = float(np.max(np.abs(rec["joints"] - rec["ref"])))
    return ZmpRun(t_arr, zmp_true, zmp_dem, rec["joints"], rec["ref"], rec["a_cmd"], rec["a"], rec["tau"],
                  active, infeas, cost, err, filt is not None)


def default_endpoints(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The default swing for an n-link arm [rad]: absolute link angles falling evenly from 120 to
    60 deg (n = 1: 120 deg) at the start, and their mirror image about the vertical at the goal."""
    phi = np.radians(np.linspace(120.0, 60.0, n) if n > 1 else np.array([120.0]))
    goal_phi = np.pi - phi
    rel = lambda p: np.concatenate([p[:1], np.diff(p)])
    return rel(phi), rel(goal_phi)


def _endpoints(robot: linmodel.Robot, scenario: ZmpScenario) -> tuple[np.ndarray, np.ndarray]:
    n = robot.n
    s0, g0 = default_endpoints(n)
    start = s0 if scenario.start is None else np.asarray(scenario.start, float)
    goal = g0 if scenario.goal is None else np.asarray(scenario.goal, float)
    if start.size != n or goal.size != n:
        raise ValueError(f"start and goal must have one angle per joint ({n}) (got {start.size}, {goal.size})")
    return start, goal


def run_zmp_scenario(dynamics: linmodel.Dynamics, scenario: ZmpScenario | None = None,
                     filt=None) -> ZmpScenarioResult:
    """The scenario without and with the filter (same motion, tracker and plant). ``filt``: the
    filter in the loop (anything with :class:`ZmpFilter`'s ``step``, ``evaluate`` and ``weights``,
    e.g. the compiled export :class:`design.export.CompiledZmpFilter`); None: the scenario's own."""
    scenario = scenario or ZmpScenario()
    filt = zmp_filter(dynamics, scenario.filter) if filt is None else filt
    wo = simulate_zmp(dynamics, scenario, None)
    wi = simulate_zmp(dynamics, scenario, filt)
    return ZmpScenarioResult(footprint_world(dynamics.robot), scenario.filter.margin, wo, wi, scenario)
