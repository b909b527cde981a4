"""The sampled joint loop actually used, linearised and assembled in NumPy over a grid.

Two loops, both sampled at ``robot.controller.sample_rate_hz`` with a zero-order hold on
the torque (the controller's output is held over the sample):

``prescribed`` (:func:`prescribed_loop`)
    The arm with the vehicle motion *prescribed* (Table 2's experiment). Continuous
    plant, deviations about ``q = [0, 0, 0, theta]`` at rest:
    ``H_M dtheta_dd + dG_arm/dtheta dtheta = dtau``. The vehicle motion and therefore the
    sensor blocks and the DDC feed-forward are *outside* this loop: they filter an
    exogenous signal (their poles, the sensor low-passes and delays, are stable by
    construction and do not depend on the pose), so the loop's states are
    ``[dtheta, dtheta_dot, z, w, theta_prev]``.

``coupled`` (:func:`design.stability.coupled_loop.coupled_loop`)
    The free, compliant vehicle (Eq. 2 with the suspension) about its equilibrium, with the
    sensors and the DDC of the sampled simulator in the loop.

Controller of the *prescribed* loop (per joint): the sampled simulator's PID, linearised
(:func:`_controller`: backward-Euler integral, Tustin filtered derivative, the torque from the
current sample), plus gravity compensation ``dG_arm^model/dtheta dtheta_k``. The vehicle
motion, the sensors and the DDC are outside this loop.

Why DDC on a free vehicle needs care (:mod:`design.blocks.ddc`, "DDC on a free vehicle"):
the naive law feeds ``F_v dd_meas`` into the torque, and the torque's reaction accelerates the
vehicle by ``(H^-1)_va tau``. Per sample the loop maps the measured acceleration to itself
through ``-F_v (H^-1)_va``, whose eigenvalues are ``lambda / (1 - lambda)`` with ``lambda`` those
of ``H_vv^-1 F_v^T H_M^-1 F_v`` (in [0, 1) since H > 0). An arm heavy relative to the vehicle
(``lambda`` near 1) makes this gain exceed 1 and any measurement delay then makes the loop
diverge (:func:`ddc_loop_gain`).

All assembly is vectorised over a leading axis of N grid points: ZOH by
``scipy.linalg.expm`` of stacked block matrices, closed-loop matrices by ``matmul``,
eigenvalues by ``numpy.linalg.eigvals`` on the stack.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.linalg as sla

import linmodel
from linmodel.discrete import tustin_derivative
from linmodel.dynamics import N_VEHICLE

from .grid import GridData

__all__ = ["LoopOptions", "SampledLoop", "prescribed_loop", "zoh",
           "closed_loop_matrix", "broken_loop", "ddc_loop_gain"]


@dataclass(frozen=True)
class LoopOptions:
    """What the linear loop contains.

    Attributes
    ----------
    ddc : DDC in the coupled loop: True or ``"reaction"`` (the package's reaction-aware DDC,
        :mod:`design.blocks.ddc`), ``"naive"`` (Eq. 16 with the measured acceleration as it is),
        False or ``"off"``.
    model_payload : payload mass [kg] of the controller's internal model (DDC and gravity
        compensation); None = the true payload at each grid point (exact model).
    gravity : ``"measured"`` (Eq. 16's G at the measured attitude) or ``"nominal"``.
    ideal_sensors : None = ``robot.sensors.ideal``.
    kp, kd, ki : gain overrides (per joint); None = ``robot.controller``.
    """

    ddc: bool | str = True
    model_payload: float | None = None
    gravity: Literal["measured", "nominal"] = "measured"
    ideal_sensors: bool | None = None
    kp: tuple[float, ...] | None = None
    kd: tuple[float, ...] | None = None
    ki: tuple[float, ...] | None = None
    same_sample: bool = False


@dataclass(frozen=True, eq=False)
class SampledLoop:
    """A sampled loop in the form used for closing and for breaking it (stacked over N).

    Plant (ZOH): ``x+ = Ad x + Bd u_p``; controller/register states ``c+ = Fx x + Fc c + Fu u_p``;
    controller output ``u = Mx x + Mc c + Mu u_p`` (``Mu`` nonzero only with ideal
    sensors); closed loop ``u_p = u``. ``states`` names the columns of ``[x, c]``.
    ``Mx_inner`` is the part of ``Mx`` (gravity compensation) that stays closed on every
    joint when one loop is broken for its margins (:func:`broken_loop`).
    """

    Ad: np.ndarray
    Bd: np.ndarray
    Fx: np.ndarray
    Fc: np.ndarray
    Fu: np.ndarray
    Mx: np.ndarray
    Mc: np.ndarray
    Mu: np.ndarray
    Ts: float
    states: tuple[str, ...]
    kind: str
    continuous_A: np.ndarray
    Mx_inner: np.ndarray | None = None

    @property
    def A(self) -> np.ndarray:
        """Closed-loop transition matrices (N, nx + nc, nx + nc)."""
        return closed_loop_matrix(self)


def zoh(A: np.ndarray, B: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation of stacked ``(A, B)`` (N, n, n), (N, n, m): exact
    (``expm([[A, B], [0, 0]] Ts)``)."""
    N, n, _ = A.shape
    m = B.shape[2]
    M = np.zeros((N, n + m, n + m))
    M[:, :n, :n], M[:, :n, n:] = A * Ts, B * Ts
    E = sla.expm(M)
    return E[:, :n, :n], E[:, :n, n:]


def closed_loop_matrix(loop: SampledLoop) -> np.ndarray:
    """``[[Ad, 0], [Fx, Fc]] + [[Bd], [Fu]] (I - Mu)^-1 [Mx, Mc]`` for every grid point."""
    N, nx, _ = loop.Ad.shape
    nc = loop.Fc.shape[1]
    m = loop.Bd.shape[2]
    W = np.linalg.solve(np.eye(m) - loop.Mu, np.concatenate([loop.Mx, loop.Mc], axis=2))
    top = np.concatenate([loop.Ad, np.zeros((N, nx, nc))], axis=2)
    bot = np.concatenate([loop.Fx, loop.Fc], axis=2)
    return np.concatenate([top, bot], axis=1) + np.concatenate([loop.Bd, loop.Fu], axis=1) @ W


def broken_loop(loop: SampledLoop, k: int, joint: int) -> tuple[np.ndarray, ...]:
    """Loop transfer of ``joint`` broken at the plant's torque input, at grid point ``k``.

    Returns ``(A, B, C, D)`` of ``L = -u_joint / v`` (negative-feedback convention of
    ``control.stability_margins``): the plant gets ``v`` on that input, the other joints'
    loops (and DDC) stay closed. The loop is opened at the PID's output: gravity
    compensation (``loop.Mx_inner``) stays closed on every joint, so the plant seen by the
    PID is the gravity-compensated arm (opened before it, the loop would be open-loop
    unstable wherever gravity destabilises the arm, and the margins ambiguous).
    """
    Ad, Bd, Fx, Fc, Fu = loop.Ad[k], loop.Bd[k], loop.Fx[k], loop.Fc[k], loop.Fu[k]
    Mx, Mc, Mu = loop.Mx[k], loop.Mc[k], loop.Mu[k]
    m = Bd.shape[1]
    if loop.Mx_inner is not None:          # gravity compensation stays closed: part of the plant
        Gi = loop.Mx_inner[k]
        Mx = Mx - Gi
        Ad = Ad + Bd @ Gi
        Fx = Fx + Fu @ Gi
    e = np.zeros((m, 1))
    e[joint] = 1.0
    S = np.eye(m) - e @ e.T                  # u_p = S u + e v
    Minv = np.linalg.inv(np.eye(m) - Mu @ S)
    Wx, Wc, Wv = Minv @ Mx, Minv @ Mc, Minv @ Mu @ e   # u = Wx x + Wc c + Wv v
    Bp = np.vstack([Bd, Fu])
    A = np.block([[Ad, np.zeros((Ad.shape[0], Fc.shape[1]))], [Fx, Fc]]) + Bp @ S @ np.hstack([Wx, Wc])
    B = Bp @ (S @ Wv + e)
    C = -np.hstack([Wx, Wc])[joint:joint + 1]
    D = -Wv[joint:joint + 1]
    return A, B, C, D


def _gains(robot: linmodel.Robot, opts: LoopOptions) -> tuple[np.ndarray, ...]:
    c = robot.controller
    kp = np.asarray(opts.kp if opts.kp is not None else c.kp, float)
    kd = np.asarray(opts.kd if opts.kd is not None else c.kd, float)
    ki = np.asarray(opts.ki if opts.ki is not None else c.ki, float)
    return kp, kd, ki, float(c.derivative_filter_s), 1.0 / float(c.sample_rate_hz)


def _model_pieces(robot: linmodel.Robot, data: GridData, opts: LoopOptions, where: str
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(H, dG/dq) of the controller's internal model at the grid points."""
    if opts.model_payload is None:
        return (data.H_rest, data.dG_rest) if where == "rest" else (data.H_eq, data.dG_eq)
    from .grid import _pieces
    dyn = linmodel.derive(robot.with_payload(float(opts.model_payload)))
    q = np.zeros((data.grid.size, robot.n + N_VEHICLE))
    q[:, N_VEHICLE:] = data.grid.joints
    if where != "rest":
        q = data.q_eq
    H, dG, _ = _pieces(dyn, q)
    return H, dG


def _controller(n: int, kp, kd, ki, tf, Ts, N: int):
    """The simulator's PID acting on dtheta (:mod:`design.simulation.controller`), linearised:
    states ``c = [z, w, theta_prev]``; ``z_k = z_{k-1} - Ts dtheta_k`` (backward-Euler integral
    of ``e = -dtheta``), ``w_k = a w_{k-1} + b (dtheta_k - theta_prev)`` (Tustin filtered
    derivative, :func:`linmodel.discrete.tustin_derivative`), ``theta_prev = dtheta_k``;
    ``dtau_k = -Kp dtheta_k + Ki z_k - Kd w_k``. Returns the c update from dtheta and from c,
    and the torque from dtheta and from c."""
    a, b = tustin_derivative(tf, Ts)
    I, O = np.eye(n), np.zeros((n, n))
    Fc_th = np.vstack([-Ts * I, b * I, I])                                       # (3n, n)
    Fc_c = np.block([[I, O, O], [O, a * I, -b * I], [O, O, O]])                  # (3n, 3n)
    U_th = -np.diag(kp) - Ts * np.diag(ki) - b * np.diag(kd)                     # torque from dtheta
    U_c = np.hstack([np.diag(ki), -a * np.diag(kd), b * np.diag(kd)])            # torque from c
    return Fc_th, Fc_c, np.broadcast_to(U_th, (N, n, n)).copy(), U_c


def prescribed_loop(robot: linmodel.Robot, data: GridData, opts: LoopOptions = LoopOptions()
                    ) -> SampledLoop:
    """The sampled PID + gravity compensation loop of the arm with prescribed vehicle motion.

    Continuous plant per grid point: ``x = [dtheta, dtheta_dot]``,
    ``xdot = [[0, I], [-H_M^-1 dG_arm/dtheta, 0]] x + [0; H_M^-1] dtau``.
    """
    n, nv = robot.n, N_VEHICLE
    N = data.grid.size
    kp, kd, ki, tf, Ts = _gains(robot, opts)
    HM = data.H_rest[:, nv:, nv:]
    Gth = data.dG_rest[:, nv:, nv:]
    _, dGm = _model_pieces(robot, data, opts, "rest")
    Gth_m = dGm[:, nv:, nv:]
    HMinv = np.linalg.inv(HM)
    A = np.zeros((N, 2 * n, 2 * n))
    A[:, :n, n:] = np.eye(n)
    A[:, n:, :n] = -HMinv @ Gth
    B = np.zeros((N, 2 * n, n))
    B[:, n:, :] = HMinv
    Ad, Bd = zoh(A, B, Ts)
    Fzp_th, Fzp_c, U_th, U_c = _controller(n, kp, kd, ki, tf, Ts, N)
    Sth = np.hstack([np.eye(n), np.zeros((n, n))])
    Fx = np.broadcast_to(Fzp_th @ Sth, (N, 3 * n, 2 * n)).copy()
    Fc = np.broadcast_to(Fzp_c, (N, 3 * n, 3 * n)).copy()
    Fu = np.zeros((N, 3 * n, n))
    Mx = (U_th + Gth_m) @ Sth
    Mc = np.broadcast_to(U_c, (N, n, 3 * n)).copy()
    Mu = np.zeros((N, n, n))
    names = ([f"theta{i + 1}" for i in range(n)] + [f"theta{i + 1}_dot" for i in range(n)]
             + [f"theta{i + 1}_int" for i in range(n)] + [f"theta{i + 1}_rate_filt" for i in range(n)]
             + [f"theta{i + 1}_prev" for i in range(n)])
    return SampledLoop(Ad, Bd, Fx, Fc, Fu, Mx, Mc, Mu, Ts, tuple(names), "prescribed", A,
                       Gth_m @ Sth)


def ddc_loop_gain(data: GridData, model_H: np.ndarray | None = None) -> np.ndarray:
    """Spectral radius of the per-sample DDC self-loop ``-F_v^model (H^-1)_va`` at every grid point.

    ``H`` is the true inertia at the free vehicle's equilibrium (``data.H_eq``) and
    ``F_v^model = model_H[:, 3:, :3]`` (default the true model). With an exact model the
    eigenvalues are ``lambda / (1 - lambda)``, ``lambda = eig(H_vv^-1 F_v^T H_M^-1 F_v)``.
    Above 1, the DDC loop through the vehicle's reaction amplifies itself every sample: a
    delayed (causal) measurement of the acceleration makes the coupled loop diverge.
    """
    nv = N_VEHICLE
    H = data.H_eq
    Hm = H if model_H is None else model_H
    Hinv = np.linalg.inv(H)
    G = -Hm[:, nv:, :nv] @ Hinv[:, :nv, nv:]
    return np.abs(np.linalg.eigvals(G)).max(axis=1)
