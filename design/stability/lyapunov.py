"""The paper's stability argument (Eqs. 16-19), checked numerically.

Derivation checked here (prescribed vehicle motion ``d(t)``, exact DDC). The arm rows of
Eq. 2 with ``q = [d, theta]``, partitioned as in Eq. 10 (``F_v = H[3:, :3]``,
``H_M = H[3:, 3:]``; ``f_v = C[3:, :3]``, ``h_M = C[3:, 3:]`` of the Christoffel matrix
``C(q, qd)``, full ``qd = [d_dot, theta_dot]``):

    H_M thdd + h_M thd + F_v d_dd + f_v d_dot + G_arm = tau                    (Eq. 15)

With Eq. 16's control ``tau = -K_P e - K_D e_dot + F_v d_dd + f_v d_dot + G_arm`` (exact
model, true attitude, ``e = theta - theta_d`` with constant ``theta_d``, so ``e_dot = thd``)
everything but the arm terms cancels:

    H_M e_dd + h_M e_dot + K_D e_dot + K_P e = 0.

``H_M`` does not depend on the vehicle coordinates (the arm's kinetic energy relative to
its own joints is invariant to a rigid motion of the base), so ``Hdot_M`` only involves
``theta_dot``. ``h_M`` does involve ``d_dot``: ``Gamma_ijk`` with i, j arm and k vehicle is
``1/2 (dH_ik/dq_j - dH_jk/dq_i)``, antisymmetric in (i, j); hence ``Hdot_M - 2 h_M`` stays
skew-symmetric with the vehicle moving, ``V`` of Eq. 17 has ``Vdot = -e_dot^T K_D e_dot``
(Eq. 18), and where ``e_dot = 0`` the acceleration is ``-H_M^-1 K_P e`` (Eq. 19), so by
LaSalle the error converges to zero. (The derivation above splits ``C qd`` into its
vehicle- and arm-velocity columns; the paper's "f_v" is this partition.)

What is checked: the premises over a grid (``K_P``, ``K_D`` symmetric positive definite;
``H_M`` positive definite with its eigenvalue bounds; the skew symmetry at random
velocities, vehicle velocities included), and the conclusion along nonlinear simulations
(CasADi ``cvodes`` on the arm rows of Eq. 2 built from ``linmodel.derive``'s functions, or a
shared symbolic model's, with the vehicle oscillating as in Table 2's experiment; in normalised
time ``s = t / T``, the duration ``T`` a parameter, so one build serves every run): ``V``
non-increasing, the energy balance ``V(t) - V(0) = -int e_dot^T K_D e_dot`` (Eq. 18 integrated),
and convergence.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Sequence

import casadi as ca
import numpy as np

import linmodel
from linmodel.dynamics import N_VEHICLE
from linmodel.parametric_dynamics import parameter_inputs, shared_parts

from ..zmp.shared import dynamics_of
from .grid import CertificationGrid, GridData

__all__ = ["PremiseResults", "check_premises", "LyapunovRun", "lyapunov_simulation",
           "lyapunov_runs", "LyapunovMotion"]


@dataclass(frozen=True)
class LyapunovMotion:
    """Prescribed vehicle motion ``d(t) = amplitude * sin(2 pi f t)`` per coordinate.

    Default: Table 2's experiment, 0.5 Hz, 11 deg roll (the planar ``theta_v``) and a
    2 cm horizontal and vertical sway (the paper's 2 deg pitch has no planar counterpart).
    """

    amplitude: tuple[float, float, float] = (0.02, 0.02, np.deg2rad(11.0))
    frequency_hz: float = 0.5


@dataclass(frozen=True)
class PremiseResults:
    """Premises of Eqs. 17-18 over a grid (numbers in SI).

    kp_min_eig, kd_min_eig : smallest eigenvalue of K_P, K_D (symmetric: the gains are diagonal).
    kp_symmetric, kd_symmetric : bool.
    hm_min_eig, hm_max_eig : bounds of the eigenvalues of H_M over the grid [kg m^2].
    hm_argmin, hm_argmax : grid indices where they occur.
    skew_residual : max over the grid of ``|N + N^T|_max / max(|Hdot_M|_max, |2 h_M|_max)``,
        ``N = Hdot_M - 2 h_M`` at random (seeded) joint and vehicle velocities.
    skew_scale : the largest ``|Hdot_M|_max`` seen (so the residual is not vacuous).
    """

    kp_min_eig: float
    kd_min_eig: float
    kp_symmetric: bool
    kd_symmetric: bool
    hm_min_eig: float
    hm_max_eig: float
    hm_argmin: int
    hm_argmax: int
    skew_residual: float
    skew_scale: float


@lru_cache(maxsize=32)
def _hdot_c_fn(model, N: int) -> ca.Function:
    q, qd = ca.SX.sym("q", model.nq), ca.SX.sym("qd", model.nq)
    H = model.H_fn(q)
    Hdot = ca.reshape(ca.jtimes(ca.vec(H), q, qd), model.nq, model.nq)
    C = model.C_fn(q, qd)
    return ca.Function("hdot_c", [q, qd] + parameter_inputs(model), [ca.densify(Hdot), ca.densify(C)]).map(N)


def check_premises(robot: linmodel.Robot, data: GridData, rng: np.random.Generator,
                   kp: Sequence[float] | None = None, kd: Sequence[float] | None = None,
                   velocity_scale: float = 1.0) -> PremiseResults:
    """Check the premises of the paper's Lyapunov argument on every grid point.

    Parameters
    ----------
    robot, data : the robot and :func:`design.stability.grid.evaluate_grid` on its grid.
    rng : for the random velocities (uniform in ``+-velocity_scale`` [rad/s, m/s]).
    kp, kd : gain overrides (default ``robot.controller``).
    """
    n, nv = robot.n, N_VEHICLE
    nq = n + nv
    Kp = np.diag(np.asarray(robot.controller.kp if kp is None else kp, float))
    Kd = np.diag(np.asarray(robot.controller.kd if kd is None else kd, float))
    grid: CertificationGrid = data.grid
    HM = data.H_rest[:, nv:, nv:]
    lam = np.linalg.eigvalsh(0.5 * (HM + HM.transpose(0, 2, 1)))
    P = grid.poses.shape[0]
    worst, scale = 0.0, 0.0
    for j, m in enumerate(grid.payloads):
        model, values = shared_parts(data.dynamics(robot, m))
        q = np.zeros((P, nq))
        q[:, nv:] = grid.poses
        qd = rng.uniform(-velocity_scale, velocity_scale, size=(P, nq))
        Hd, C = _hdot_c_fn(model, P)(q.T, qd.T, *values)
        Hd = np.asarray(Hd.full()).reshape(nq, P, nq).transpose(1, 0, 2)[:, nv:, nv:]
        C = np.asarray(C.full()).reshape(nq, P, nq).transpose(1, 0, 2)[:, nv:, nv:]
        Nk = Hd - 2 * C
        den = np.maximum(np.abs(Hd).max(axis=(1, 2)), np.abs(2 * C).max(axis=(1, 2)))
        res = np.abs(Nk + Nk.transpose(0, 2, 1)).max(axis=(1, 2)) / np.maximum(den, 1e-300)
        worst = max(worst, float(res.max()))
        scale = max(scale, float(np.abs(Hd).max()))
    return PremiseResults(
        kp_min_eig=float(np.linalg.eigvalsh(Kp).min()), kd_min_eig=float(np.linalg.eigvalsh(Kd).min()),
        kp_symmetric=bool(np.allclose(Kp, Kp.T)), kd_symmetric=bool(np.allclose(Kd, Kd.T)),
        hm_min_eig=float(lam[:, 0].min()), hm_max_eig=float(lam[:, -1].max()),
        hm_argmin=int(lam[:, 0].argmin()), hm_argmax=int(lam[:, -1].argmax()),
        skew_residual=worst, skew_scale=scale)


@dataclass(frozen=True, eq=False)
class LyapunovRun:
    """One simulation of the PD + gravity compensation + exact DDC loop (Eq. 16).

    Attributes
    ----------
    payload : [kg]; theta_d : set point (n,) [rad]; e0, ed0 : initial error and rate.
    t : (K,) [s]; V : (K,) Eq. 17 [J]; dissipated : (K,) ``int e_dot^T K_D e_dot`` [J].
    e : (K, n) joint errors [rad].
    max_increase : max_k (V[k+1] - V[k]) / V[0] (<= 0 up to integration error).
    balance_error : max_k |V[k] - V[0] + dissipated[k]| / V[0] (Eq. 18 integrated).
    final_ratio : V[-1] / V[0]; final_error : max |e(T)| [rad].
    decay_rate : slowest decay rate of the linearised error dynamics at the set point [1/s].
    diverged : the integrator failed or V grew without bound (a failure).
    message : why, if diverged.
    """

    payload: float
    theta_d: np.ndarray
    e0: np.ndarray
    ed0: np.ndarray
    t: np.ndarray
    V: np.ndarray
    dissipated: np.ndarray
    e: np.ndarray
    max_increase: float
    balance_error: float
    final_ratio: float
    final_error: float
    decay_rate: float
    diverged: bool
    message: str = ""


@lru_cache(maxsize=32)
def _integrator(model, samples: int, motion: LyapunovMotion) -> ca.Function:
    """CVODES over ``samples`` points of normalised time ``s = t / T`` in [0, 1]; its parameter is
    ``[theta_d, kp, kd, T]`` and, on a shared model, the robot's numbers: one build serves every
    run's duration and every robot of the model."""
    n, nv = model.n, N_VEHICLE
    th, thd, w = ca.SX.sym("th", n), ca.SX.sym("thd", n), ca.SX.sym("w")
    s = ca.SX.sym("s")
    p = ca.SX.sym("p", 3 * n + 1)        # theta_d, kp, kd, duration T [s]
    thr, kp, kd, T = p[:n], p[n:2 * n], p[2 * n:3 * n], p[3 * n]
    t = T * s
    amp = ca.DM(motion.amplitude)
    om = 2 * np.pi * motion.frequency_hz
    d = amp * ca.sin(om * t)
    dd = amp * om * ca.cos(om * t)
    ddd = -amp * om ** 2 * ca.sin(om * t)
    q, qd = ca.vertcat(d, th), ca.vertcat(dd, thd)
    H, Cqd, G = model.HCG_fn(q, qd)
    C = model.C_fn(q, qd)
    F_v, H_M = H[nv:, :nv], H[nv:, nv:]
    e = th - thr
    # Eq. 16: PD + gravity compensation + exact DDC (F_v d_dd + f_v d_dot, f_v = C[3:, :3]).
    tau = -kp * e - kd * thd + G[nv:] + F_v @ ddd + C[nv:, :nv] @ dd
    # The plant: arm rows of Eq. 2 with the vehicle motion prescribed.
    thdd = ca.solve(H_M, tau - F_v @ ddd - Cqd[nv:] - G[nv:])
    x = ca.vertcat(th, thd, w)
    ode = T * ca.vertcat(thd, thdd, ca.dot(thd, kd * thd))
    opts = {"abstol": 1e-11, "reltol": 1e-10, "max_num_steps": 50000}
    return ca.integrator("lyap_sim", "cvodes", {"x": x, "p": ca.vertcat(p, *parameter_inputs(model)), "t": s,
                                                "ode": ode}, 0.0, np.linspace(0.0, 1.0, samples), opts)


@lru_cache(maxsize=32)
def _inertia_map(model, samples: int) -> ca.Function:
    q = ca.SX.sym("q", model.nq)
    return ca.Function("H", [q] + parameter_inputs(model), [model.H_fn(q)]).map(samples)


def _decay_rate(HM: np.ndarray, kp: np.ndarray, kd: np.ndarray) -> float:
    n = kp.size
    Hi = np.linalg.inv(HM)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Hi @ np.diag(kp), -Hi @ np.diag(kd)]])
    return float(-np.linalg.eigvals(A).real.max())


def lyapunov_simulation(robot: linmodel.Robot, payload: float, theta_d: Sequence[float],
                        e0: Sequence[float], ed0: Sequence[float], *, kp: Sequence[float] | None = None,
                        kd: Sequence[float] | None = None, motion: LyapunovMotion = LyapunovMotion(),
                        duration: float | None = None, samples: int = 4001,
                        target_ratio: float = 1e-4, max_duration: float = 120.0,
                        shared: bool = False) -> LyapunovRun:
    """Simulate Eq. 16's loop on the nonlinear arm (prescribed base motion) and evaluate V (Eq. 17).

    ``duration`` default: long enough for ``V`` to fall to ``target_ratio`` at the slowest
    linearised decay rate (capped at ``max_duration`` s). ``shared``: through the robot's view of
    its structure's symbolic model (:func:`design.zmp.dynamics_of`).
    """
    n, nv = robot.n, N_VEHICLE
    dyn = dynamics_of(robot.with_payload(float(payload)), shared)
    model, values = shared_parts(dyn)
    kp = np.asarray(robot.controller.kp if kp is None else kp, float)
    kd = np.asarray(robot.controller.kd if kd is None else kd, float)
    theta_d = np.asarray(theta_d, float)
    e0, ed0 = np.asarray(e0, float), np.asarray(ed0, float)
    HM0 = dyn.H(np.concatenate([np.zeros(nv), theta_d]))[nv:, nv:]
    sigma = _decay_rate(HM0, kp, kd)
    if duration is None:
        # an unstable linearisation diverges quickly: long enough for V to grow 1e4-fold at its rate
        # (at most 10 s), not longer: a tight-tolerance run of an exploding state takes minutes
        growth = min(10.0, np.log(1e4) / (-2.0 * sigma)) if sigma < 0 else 10.0
        duration = min(max_duration, growth) if sigma <= 0 else min(max_duration, np.log(1 / target_ratio) / sigma)
    tgrid = np.linspace(0.0, duration, samples)
    F = _integrator(model, samples, motion)
    x0 = np.concatenate([theta_d + e0, ed0, [0.0]])
    p = np.concatenate([theta_d, kp, kd, [duration], *values])
    diverged, msg = False, ""
    try:
        X = np.asarray(F(x0=x0, p=p)["xf"].full())
        if not np.all(np.isfinite(X)):
            raise RuntimeError("non-finite state")
    except RuntimeError as exc:
        diverged, msg = True, f"integrator failed: {str(exc).splitlines()[0][:160]}"
        X = np.full((2 * n + 1, samples), np.nan)
    th, thd, W = X[:n].T, X[n:2 * n].T, X[2 * n]
    e = th - theta_d
    if not diverged:
        q = np.zeros((samples, dyn.nq))
        q[:, nv:] = th
        Hs = np.asarray(_inertia_map(model, samples)(q.T, *values).full()).reshape(dyn.nq, samples, dyn.nq)
        HM = Hs.transpose(1, 0, 2)[:, nv:, nv:]
        V = 0.5 * np.einsum("ki,i,ki->k", e, kp, e) + 0.5 * np.einsum("ki,kij,kj->k", thd, HM, thd)
        V0 = V[0]
        inc = float(np.max(np.diff(V)) / V0)
        bal = float(np.max(np.abs(V - V0 + W)) / V0)
        ratio = float(V[-1] / V0)
        ferr = float(np.abs(e[-1]).max())
        if ratio > 1e3:
            diverged, msg = True, f"V grew by a factor {ratio:.3g}"
    else:
        V = np.full(samples, np.nan)
        inc = bal = ratio = ferr = float("inf")
    return LyapunovRun(float(payload), theta_d, e0, ed0, tgrid, V, W, e, inc, bal, ratio, ferr,
                       sigma, diverged, msg)


def lyapunov_runs(robot: linmodel.Robot, grid: CertificationGrid, rng: np.random.Generator, *,
                  count: int = 4, error_scale: float = 0.2, rate_scale: float = 0.5,
                  **kwargs) -> list[LyapunovRun]:
    """``count`` simulations from random (seeded) initial errors, at the payload extremes
    (alternating) and random set points inside the grid's pose box."""
    n = robot.n
    runs = []
    lo, hi = grid.payload_range
    for k in range(count):
        m = hi if k % 2 == 0 else lo
        theta_d = grid.nominal + rng.uniform(-grid.pose_halfwidth, grid.pose_halfwidth, n)
        e0 = rng.uniform(-error_scale, error_scale, n)
        ed0 = rng.uniform(-rate_scale, rate_scale, n)
        runs.append(lyapunov_simulation(robot, m, theta_d, e0, ed0, **kwargs))
    return runs
