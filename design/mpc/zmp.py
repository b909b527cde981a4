r"""The ``ddc zmp`` swing with the MPC in place of the tracker + one-step ZMP filter (Eq. 20 along the horizon).

The scenario, plant and tracker are those of :mod:`design.zmp.scenario` (the free vehicle on its
suspension, RK4 under the held torque, a rest-to-rest quintic); here the torque comes from an MPC on
the plant step's Jacobian about the current state (refreshed every ``refresh`` samples: the swing
covers a wide range of poses), the whole state ``x = (q, qd)`` (vehicle and joints) measured as the
filter measures it. Per sample::

    min  sum_k |theta_k - theta_ref,k|^2 w_q + |theta_dot_k - theta_dot_ref,k|^2 w_v
         + |tau - tau_ref,k|^2 w_tau + |tau_k - tau_{k-1}|^2 w_dtau + rho |s|_1
    s.t. |tau| <= tau_max (hard),
         (num - x_lo den) / (M g) >= -s,  (x_hi den - num) / (M g) >= -s   (the ZMP rows, soft),

``num``, ``den`` the ZMP's numerator and denominator of Eq. 20 at sample ``k`` as functions of the
state and the torque (the plant's accelerations through the forward dynamics), linearised at the
operating point; ``x_lo``, ``x_hi`` the footprint shrunk by the margin; ``tau_ref,k`` the
computed-torque feed-forward of the reference acceleration at the measured state.

The margin is held on the *true* ZMP, not on its linear prediction: every row is shifted by the
linearisation's residual at the measured state (the exact rows there less the linearised ones), and
the rows at ``k = 1`` (the ZMP at the plant's next state: on the suspension the ZMP of a sample is a
function of the state alone, fixed by the torques before it) are tightened by the true ZMP's shortfall
under the planned torque until it is inside to :data:`ROW_TOL` (:func:`_solve_held`). The tracking cost
is reported as :mod:`design.zmp.scenario` reports the filter's (``sum |a - a_cmd|_W^2 dt`` with
``a_cmd`` the tracker's command at the state and ``a`` the plant's joint accelerations) and as the
integral of the squared joint error.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

import linmodel
from linmodel.buffered import evaluate_once

from ..zmp.filter import ZmpFilterSettings, zmp_filter
from ..zmp.point import footprint_world, zmp_functions
from ..zmp.scenario import (ZmpRun, ZmpScenario, _cached_plant, _endpoints, _Plant, _quintic, static_equilibrium)
from .model import scale, torque_scale
from .problem import BIG, MpcWeights, QpStructure, QpVectors
from .solvers import SOLVED, SOLVERS

__all__ = ["ZmpMpcSettings", "ZmpMpcRun", "simulate_zmp_mpc"]


@dataclass(frozen=True)
class ZmpMpcSettings:
    """``horizon`` samples, ``refresh`` samples between linearisations, weights per mrad^2
    (``joint_weight``), (rad/s)^2 (``rate_weight``), (torque unit)^2 (``torque_weight``,
    ``increment_weight``; the unit is the limit: :func:`design.mpc.model.torque_scale`); ``margin`` [m] the footprint's shrink; ``rho`` the ZMP rows' l1 penalty
    (per unit of the weight, about metres); ``solver`` by name (DAQP: the dense active set solved
    every ZMP-constrained sample here, where ProxSuite within its iteration limit did not);
    ``vehicle_weight`` per (m/s)^2 and (rad/s)^2 of the vehicle's velocities (damps the suspension's
    bounce, which the joint costs alone let the torque limits and ZMP rows excite); ``blocks``
    move blocking: the default 60 samples in 8 blocks (with 20 samples in one block each the
    MPC drives the ZMP from bound to bound in the hold phase and tracks 4.5 times worse than the
    one-step filter; 60 ms sees enough of the suspension's response); ``corrections`` the re-solves
    a sample may take to hold the true ZMP of its next sample inside (:func:`_solve_held`; 0: the
    linearised rows only, which let the true ZMP pass the margin by 0.18 mm on the default swing)."""

    horizon: int = 60
    refresh: int = 5
    joint_weight: float = 1.0
    rate_weight: float = 1e-3
    torque_weight: float = 1e-2
    increment_weight: float = 1e-1
    margin: float = 0.05
    rho: float = 1e5
    solver: str = "daqp"
    vehicle_weight: float = 1.0
    blocks: tuple[int, ...] | None = (1, 1, 2, 4, 8, 12, 16, 16)
    corrections: int = 4


@dataclass(frozen=True)
class ZmpMpcRun:
    """The run (as :class:`design.zmp.scenario.ZmpRun`) and the MPC's solve times [s], fallbacks
    and the joint-error integral ``sum |theta - theta_ref|^2 dt`` [rad^2 s], the solver's status
    and its re-solves (``resolves``: the corrections that held the true ZMP) per sample, and the
    solver's iterations per sample over its solves (``iterations``: the same on every run)."""

    run: ZmpRun
    solve_s: np.ndarray
    fallbacks: int
    joint_cost: float
    status: np.ndarray
    resolves: np.ndarray
    iterations: np.ndarray


class _Linearisation:
    """``(x, tau) -> (x_next, dxn/dx, dxn/dtau, rows, drows/dx, drows/dtau)`` of the plant step and
    the two ZMP rows (``(num - x_lo den) / (M g)``, ``(x_hi den - num) / (M g)``)."""

    def __init__(self, dyn: linmodel.Dynamics, plant: _Plant, bounds: tuple[float, float]):
        nq, n = dyn.nq, dyn.n
        x, tau = ca.SX.sym("x", 2 * nq), ca.SX.sym("tau", n)
        xn = plant.symbolic(x, tau)[0]
        q, qd = x[:nq], x[nq:]
        qdd = dyn.fd_fn(q, qd, ca.vertcat(ca.DM.zeros(3), tau), ca.DM.zeros(3))
        _, num, den = zmp_functions(dyn).zmp_fn(q, qd, qdd, ca.DM.zeros(3))
        Mg = dyn.robot.total_mass * dyn.robot.world.gravity
        rows = ca.vertcat(num - bounds[0] * den, bounds[1] * den - num) / Mg
        outs = [xn, ca.jacobian(xn, x), ca.jacobian(xn, tau), rows, ca.jacobian(rows, x), ca.jacobian(rows, tau)]
        # dense outputs, evaluated without DM conversions (half the time of a call of these Jacobians)
        self.fn = ca.Function("zmp_mpc_lin", [x, tau], [ca.densify(o) for o in outs])
        self.shapes = [o.shape for o in outs]
        self.rows_fn = ca.Function("zmp_mpc_rows", [x, tau], [rows])

    def __call__(self, x, tau):
        return [v.reshape(shape, order="F") for v, shape in zip(evaluate_once(self.fn, x, tau), self.shapes)]

    def rows(self, x, tau) -> np.ndarray:
        """The two ZMP rows [m] at the state ``x`` under the torque ``tau`` (the true ZMP's, Eq. 20)."""
        return evaluate_once(self.rows_fn, x, tau)[0]


def _model(lin: _Linearisation, x_op, tau_op, sx, su):
    xn, Ax, Bu, rows, Gx, Gu = lin(x_op, tau_op)
    f = xn.ravel() - x_op
    m = scale(Ax, Bu, np.zeros((x_op.size, 0)), f, Gx, Gu, sx, su, np.ones(2))
    return m, rows.ravel()


def _weights(s: ZmpMpcSettings, nq: int, n: int, sx, su) -> MpcWeights:
    w = np.full(2 * nq, 1e-6)
    w[3:nq] = s.joint_weight * (sx[3:nq] / 1e-3) ** 2
    w[nq + 3:] = s.rate_weight * sx[nq + 3:] ** 2
    w[nq:nq + 3] = s.vehicle_weight * sx[nq:nq + 3] ** 2
    Q = np.diag(w)
    return MpcWeights(Q=Q, QN=10 * Q, R=s.torque_weight * np.eye(n), Rd=s.increment_weight * np.eye(n), rho=s.rho)


def _blocked(structure: QpStructure, per_step: np.ndarray) -> np.ndarray:
    """Per-step values (N, nu) averaged over the move blocks (Nb, nu)."""
    b = structure.b_of_k
    out = np.zeros((structure.nb, per_step.shape[1]))
    np.add.at(out, b, per_step)
    return out / structure.block_counts[:, None]


def _next_rows(lin: _Linearisation, plant: _Plant, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """The two ZMP rows [m] at the plant's next state from ``x`` under ``tau`` held (Eq. 20 there)."""
    return lin.rows(plant(x, tau)[0], tau)


#: The true ZMP rows' shortfall [m] up to which a planned first torque is accepted (a float tolerance).
ROW_TOL = 1e-9


def _solve_held(solver, v: QpVectors, rows_next, corrections: int) -> tuple[np.ndarray, int, float, int, int]:
    """Solve the sample's QP and hold its ZMP rows on the *true* ZMP of the next sample.

    On the suspension the ground wrench is the springs' and dampers' (a function of the state alone),
    so the ZMP at sample ``k`` is fixed by the torques up to ``k - 1``: the first row the sample's torque
    moves is the QP's ``k = 1`` row, the ZMP at the plant's next state. ``rows_next(U)``: the two rows of
    Eq. 20 [m] there, exact (the plant's step under the planned first input, ``U`` scaled). Where a true
    row falls below zero by more than :data:`ROW_TOL` the ``k = 1`` bounds are tightened by the shortfall
    and the QP solved again (warm-started), at most ``corrections`` times; each correction shrinks the
    shortfall by the linear prediction's relative error over one sample. The last solved answer is kept.
    Returns ``(U, status, seconds, re-solves, the solver's iterations over all solves)``."""
    with np.errstate(over="ignore", invalid="ignore"):     # a diverged state: non-finite, the fallback
        U, status, dt = solver.solve(v)
    resolves, iterations = 0, int(getattr(solver, "iterations", 0))
    if v.lo.shape[0] < 2:
        return U, status, dt, resolves, iterations
    for _ in range(corrections):
        if status not in SOLVED or not np.all(np.isfinite(U)):
            break
        short = -rows_next(U)
        if short.max() <= ROW_TOL:
            break
        lo = v.lo.copy()
        lo[1] += np.maximum(short, 0.0)
        v = replace(v, lo=lo)
        with np.errstate(over="ignore", invalid="ignore"):
            U1, status1, dt1 = solver.solve(v)
        dt, resolves, iterations = dt + dt1, resolves + 1, iterations + int(getattr(solver, "iterations", 0))
        if status1 not in SOLVED or not np.all(np.isfinite(U1)):
            break
        U, status = U1, status1
    return U, status, dt, resolves, iterations


def simulate_zmp_mpc(dynamics: linmodel.Dynamics, scenario: ZmpScenario | None = None,
                     settings: ZmpMpcSettings | None = None) -> ZmpMpcRun:
    """The swing of :func:`design.zmp.scenario.simulate_zmp` with the MPC (module docstring)."""
    scenario, s = scenario or ZmpScenario(), settings or ZmpMpcSettings()
    robot = dynamics.robot
    n, nq, dt = dynamics.n, dynamics.nq, 1.0 / robot.controller.sample_rate_hz
    plant = _cached_plant(dynamics, dt, scenario.substeps)
    rear, front = footprint_world(robot)
    lin = _Linearisation(dynamics, plant, (rear + s.margin, front - s.margin))
    tmap = zmp_filter(dynamics, ZmpFilterSettings(margin=0.0, backend="auto"))
    W = tmap.weights
    q0, q1 = _endpoints(robot, scenario)
    kp, kd = scenario.omega ** 2, 2 * scenario.zeta * scenario.omega
    x = np.concatenate([static_equilibrium(dynamics, q0), np.zeros(nq)])
    steps = int(round((scenario.move_s + scenario.hold_s) / dt))
    # the torques' unit (their limits, or the largest gravity torque where the robot file has none) and their bounds
    lim = np.full(n, np.inf) if robot.actuators.torque_limit is None else np.asarray(robot.actuators.torque_limit, float)
    tl = torque_scale(robot, lim)
    sx = np.concatenate([np.full(nq, 1e-3), np.full(nq, 1.0)])
    weights = _weights(s, nq, n, sx, tl)
    N = s.horizon
    rec = {k: np.zeros((steps, n)) for k in ("joints", "ref", "a_cmd", "a", "tau")}
    zmp_true, solve = np.zeros(steps), np.zeros(steps)
    fallback = np.zeros(steps, bool)
    statuses, resolves, iters = np.zeros(steps, int), np.zeros(steps, int), np.zeros(steps, int)
    tau_prev = tmap.evaluate(x[:nq], x[nq:], np.zeros(n))["tau"]
    refs = [_quintic(q0, q1, scenario.move_s, i * dt) for i in range(steps + N + 1)]
    ref_q, ref_v, ref_a = (np.array([ref[i] for ref in refs]) for i in range(3))   # (steps + N + 1, n)
    solver = structure = None
    cost = jcost = 0.0
    for k in range(steps):
        if k % s.refresh == 0 or solver is None:
            x_op, tau_op = x.copy(), tau_prev.copy()
            model, rows0 = _model(lin, x_op, tau_op, sx, tl)
            structure = QpStructure(model, weights, N, s.blocks)
            if solver is None:
                solver = SOLVERS[s.solver](structure)
            else:
                solver.refresh(structure)
        r = np.zeros((N, 2 * nq))
        r[:, 3:nq] = ref_q[k + 1:k + N + 1] - x_op[3:nq]
        r[:, nq + 3:] = ref_v[k + 1:k + N + 1] - x_op[nq + 3:]
        r /= sx
        t0 = tmap.evaluate(x[:nq], x[nq:], np.zeros(n))["tau"]
        Tm = np.column_stack([tmap.evaluate(x[:nq], x[nq:], np.eye(n)[i])["tau"] - t0 for i in range(n)])
        u_ref = _blocked(structure, ref_a[k:k + N] @ Tm.T + t0 - tau_op)
        x0 = (x - x_op) / sx
        # the linearisation's residual at the measured state under the last torque: every row shifted by it
        resid = (lin.rows(x, tau_prev) - (rows0 + model.Gx @ x0 + model.Gu @ ((tau_prev - tau_op) / tl)))
        v = QpVectors(x0=x0, d=np.zeros((N, 0)), r=r, u_prev=(tau_prev - tau_op) / tl,
                      u_lo=np.maximum((-lim - tau_op) / tl, -BIG), u_hi=np.minimum((lim - tau_op) / tl, BIG),
                      lo=np.tile(-rows0 - resid, (N, 1)), hi=np.full((N, 2), BIG), u_ref=u_ref / tl)
        U, statuses[k], solve[k], resolves[k], iters[k] = _solve_held(
            solver, v, lambda U: _next_rows(lin, plant, x, np.clip(tau_op + U[0] * tl, -lim, lim)), s.corrections)
        qr, vr, ar = refs[k]
        qj, vj = x[3:nq], x[nq + 3:]
        a_cmd = ar + kd * (vr - vj) + kp * (qr - qj)
        if statuses[k] in SOLVED and np.all(np.isfinite(U)):
            tau = np.clip(tau_op + U[0] * tl, -lim, lim)
        else:
            fallback[k] = True
            tau = np.clip(Tm @ a_cmd + t0, -lim, lim)
        x_next, qdd, zmp_true[k] = plant(x, tau)
        a = qdd[3:nq]
        for name, val in (("joints", qj), ("ref", qr), ("a_cmd", a_cmd), ("a", a), ("tau", tau)):
            rec[name][k] = val
        cost += float(np.sum(W * (a - a_cmd) ** 2)) * dt
        jcost += float(np.sum((qj - qr) ** 2)) * dt
        x, tau_prev = x_next, tau
    err = float(np.max(np.abs(rec["joints"] - rec["ref"])))
    run = ZmpRun(np.arange(steps) * dt, zmp_true, np.full(steps, np.nan), rec["joints"], rec["ref"], rec["a_cmd"],
                 rec["a"], rec["tau"], np.zeros(steps, bool), fallback, cost, err, True)
    return ZmpMpcRun(run=run, solve_s=solve, fallbacks=int(fallback.sum()), joint_cost=jcost, status=statuses,
                     resolves=resolves, iterations=iters)
