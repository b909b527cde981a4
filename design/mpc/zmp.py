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
computed-torque feed-forward of the reference acceleration at the measured state. The tracking cost
is reported as :mod:`design.zmp.scenario` reports the filter's (``sum |a - a_cmd|_W^2 dt`` with
``a_cmd`` the tracker's command at the state and ``a`` the plant's joint accelerations) and as the
integral of the squared joint error.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

import linmodel

from ..zmp.filter import ZmpFilterSettings, zmp_filter
from ..zmp.point import footprint_world, zmp_functions
from ..zmp.scenario import (_PLANTS, ZmpRun, ZmpScenario, _endpoints, _Plant, _quintic, static_equilibrium)
from .model import scale
from .problem import BIG, MpcWeights, QpStructure, QpVectors
from .solvers import SOLVED, SOLVERS

__all__ = ["ZmpMpcSettings", "ZmpMpcRun", "simulate_zmp_mpc"]


@dataclass(frozen=True)
class ZmpMpcSettings:
    """``horizon`` samples, ``refresh`` samples between linearisations, weights per mrad^2
    (``joint_weight``), (rad/s)^2 (``rate_weight``), (torque limit)^2 (``torque_weight``,
    ``increment_weight``); ``margin`` [m] the footprint's shrink; ``rho`` the ZMP rows' l1 penalty
    (per unit of the weight, about metres); ``solver`` by name (DAQP: the dense active set solved
    every ZMP-constrained sample here, where ProxSuite within its iteration limit did not);
    ``vehicle_weight`` per (m/s)^2 and (rad/s)^2 of the vehicle's velocities (damps the suspension's
    bounce, which the joint costs alone let the torque limits and ZMP rows excite); ``blocks``
    move blocking: the default 60 samples in 8 blocks (with 20 samples in one block each the
    MPC drives the ZMP from bound to bound in the hold phase and tracks 4.5 times worse than the
    one-step filter; 60 ms sees enough of the suspension's response)."""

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


@dataclass(frozen=True)
class ZmpMpcRun:
    """The run (as :class:`design.zmp.scenario.ZmpRun`) and the MPC's solve times [s], fallbacks
    and the joint-error integral ``sum |theta - theta_ref|^2 dt`` [rad^2 s], the solver's status
    per sample."""

    run: ZmpRun
    solve_s: np.ndarray
    fallbacks: int
    joint_cost: float
    status: np.ndarray


class _Linearisation:
    """``(x, tau) -> (x_next, dxn/dx, dxn/dtau, rows, drows/dx, drows/dtau)`` of the plant step and
    the two ZMP rows (``(num - x_lo den) / (M g)``, ``(x_hi den - num) / (M g)``)."""

    def __init__(self, dyn: linmodel.Dynamics, plant: _Plant, bounds: tuple[float, float]):
        nq, n = dyn.nq, dyn.n
        x, tau = ca.SX.sym("x", 2 * nq), ca.SX.sym("tau", n)
        xn = plant.fn(x, tau)[0]
        q, qd = x[:nq], x[nq:]
        qdd = dyn.fd_fn(q, qd, ca.vertcat(ca.DM.zeros(3), tau), ca.DM.zeros(3))
        _, num, den = zmp_functions(dyn).zmp_fn(q, qd, qdd, ca.DM.zeros(3))
        Mg = dyn.robot.total_mass * dyn.robot.world.gravity
        rows = ca.vertcat(num - bounds[0] * den, bounds[1] * den - num) / Mg
        self.fn = ca.Function("zmp_mpc_lin", [x, tau], [xn, ca.jacobian(xn, x), ca.jacobian(xn, tau), rows,
                                                        ca.jacobian(rows, x), ca.jacobian(rows, tau)])

    def __call__(self, x, tau):
        return [np.asarray(v) for v in self.fn(x, tau)]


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
    return out / np.bincount(b, minlength=structure.nb)[:, None]


def simulate_zmp_mpc(dynamics: linmodel.Dynamics, scenario: ZmpScenario | None = None,
                     settings: ZmpMpcSettings | None = None) -> ZmpMpcRun:
    """The swing of :func:`design.zmp.scenario.simulate_zmp` with the MPC (module docstring)."""
    scenario, s = scenario or ZmpScenario(), settings or ZmpMpcSettings()
    robot = dynamics.robot
    n, nq, dt = dynamics.n, dynamics.nq, 1.0 / robot.controller.sample_rate_hz
    per = _PLANTS.setdefault(dynamics, {})
    plant = per.get((dt, scenario.substeps)) or per.setdefault((dt, scenario.substeps),
                                                               _Plant(dynamics, dt, scenario.substeps))
    rear, front = footprint_world(robot)
    lin = _Linearisation(dynamics, plant, (rear + s.margin, front - s.margin))
    tmap = zmp_filter(dynamics, ZmpFilterSettings(margin=0.0, backend="auto"))
    W = tmap.weights
    q0, q1 = _endpoints(robot, scenario)
    kp, kd = scenario.omega ** 2, 2 * scenario.zeta * scenario.omega
    x = np.concatenate([static_equilibrium(dynamics, q0), np.zeros(nq)])
    steps = int(round((scenario.move_s + scenario.hold_s) / dt))
    tl = np.asarray(robot.actuators.torque_limit, dtype=float)
    sx = np.concatenate([np.full(nq, 1e-3), np.full(nq, 1.0)])
    weights = _weights(s, nq, n, sx, tl)
    N = s.horizon
    rec = {k: np.zeros((steps, n)) for k in ("joints", "ref", "a_cmd", "a", "tau")}
    t_arr = np.arange(steps) * dt
    zmp_true, solve = np.zeros(steps), np.zeros(steps)
    fallback = np.zeros(steps, bool)
    statuses = np.zeros(steps, int)
    tau_prev = tmap.evaluate(x[:nq], x[nq:], np.zeros(n))["tau"]
    cache: dict[int, tuple] = {}

    def reference(i: int) -> tuple:
        """The quintic at sample ``i`` (each sample's is read by the N horizons that see it)."""
        if i not in cache:
            cache[i] = _quintic(q0, q1, scenario.move_s, i * dt)
        return cache[i]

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
        refs = [reference(k + j) for j in range(N + 1)]
        r = np.zeros((N, 2 * nq))
        for j in range(N):
            r[j, 3:nq] = refs[j + 1][0] - x_op[3:nq]
            r[j, nq + 3:] = refs[j + 1][1] - x_op[nq + 3:]
        r /= sx
        t0 = tmap.evaluate(x[:nq], x[nq:], np.zeros(n))["tau"]
        Tm = np.column_stack([tmap.evaluate(x[:nq], x[nq:], np.eye(n)[i])["tau"] - t0 for i in range(n)])
        u_ref = _blocked(structure, np.array([Tm @ refs[j][2] + t0 for j in range(N)]) - tau_op)
        v = QpVectors(x0=(x - x_op) / sx, d=np.zeros((N, 0)), r=r, u_prev=(tau_prev - tau_op) / tl,
                      u_lo=(-tl - tau_op) / tl, u_hi=(tl - tau_op) / tl,
                      lo=np.tile(-rows0, (N, 1)), hi=np.full((N, 2), BIG), u_ref=u_ref / tl)
        U, status, solve[k] = solver.solve(v)
        statuses[k] = status
        qr, vr, ar = refs[0]
        qj, vj = x[3:nq], x[nq + 3:]
        a_cmd = ar + kd * (vr - vj) + kp * (qr - qj)
        if status in SOLVED and np.all(np.isfinite(U)):
            tau = np.clip(tau_op + U[0] * tl, -tl, tl)
        else:
            fallback[k] = True
            tau = np.clip(Tm @ a_cmd + t0, -tl, tl)
        x_next, qdd, zmp_true[k] = plant(x, tau)
        a = qdd[3:nq]
        for name, val in (("joints", qj), ("ref", qr), ("a_cmd", a_cmd), ("a", a), ("tau", tau)):
            rec[name][k] = val
        cost += float(np.sum(W * (a - a_cmd) ** 2)) * dt
        jcost += float(np.sum((qj - qr) ** 2)) * dt
        x, tau_prev = x_next, tau
    err = float(np.max(np.abs(rec["joints"] - rec["ref"])))
    run = ZmpRun(t_arr, zmp_true, np.full(steps, np.nan), rec["joints"], rec["ref"], rec["a_cmd"], rec["a"],
                 rec["tau"], np.zeros(steps, bool), fallback, cost, err, True)
    return ZmpMpcRun(run=run, solve_s=solve, fallbacks=int(fallback.sum()), joint_cost=jcost, status=statuses)
