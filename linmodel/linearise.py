"""Linearised state space of the arm on the moving vehicle (paper Eqs. 8-14).

``linearise(dynamics, q_e, qd_e)`` returns a :class:`Linearisation`: the paper's
structured pieces at the operating point and three exact Jacobian linearisations
(CasADi ``jacobian`` of the functions of :func:`linmodel.derive`; no hand-written
second copy of the dynamics):

- ``H_M, F_v`` (Eq. 10): ``H_M = H[3:, 3:]``, ``F_v = H[3:, :3]`` at ``q_e``.
- ``h_M, f_v`` (Eq. 10): the same partition of the velocity-coupling matrix
  ``h = C(q_e, qd_e)`` (Christoffel form, so ``C qd = sum h_ijk qd_j qd_k``). The
  linearised velocity term is ``d(C qd)/d qd = 2 h`` (Eq. 8's factor 2). At rest
  (``qd_e = 0``, the default) both are zero.
- ``A, B, C, D`` (Eq. 14): the computed-torque model, state ``x = [theta, theta_dot]``,
  input ``u`` the computed torque of Eq. 9 (gravity and arm velocity terms
  cancelled), output ``y = theta``.
- ``ss`` (Eq. 11): ``xdot = A x + B (u - F_v d_ddot - f_v' d_dot)``, ``y = C x``, with
  ``f_v' = d(C qd)_arm / d d_dot`` (= ``2 f_v``, zero at rest). Inputs
  ``tau1..taun, xv_ddot, yv_ddot, thv_ddot, xv_dot, yv_dot, thv_dot``.
- ``arm``: the arm rows of Eq. 2 with the vehicle motion *prescribed*, linearised
  without any controller (so gravity, including its dependence on ``theta_v``,
  stays in the plant): inputs ``tau1..taun`` (actual joint torques, deviations from
  ``tau_e``), ``x_v, y_v, theta_v``, their rates and accelerations; outputs the
  joint angles and the end-effector errors ``x_err_vehicle, y_err_vehicle``
  (tip relative to the vehicle, vehicle frame) and ``x_err_world, y_err_world``.
  This is the plant block of :mod:`design.loops.closed_loop`.
- ``full``: Eq. 2 with the suspension (free vehicle), state ``[q, qd]``, inputs the
  joint torques and the tip force ``F_x, F_y, M_z``. The vehicle at rest with the
  arm posed is generally *not* an equilibrium of the free system (the arm's weight
  tilts the vehicle): ``full_residual`` is ``qdd`` at the operating point, and the
  affine model is ``xdot = full.A dx + full.B du + [0, full_residual]``.

All states, inputs and outputs are deviations from the operating point
``(q_e, qd_e, tau_e)`` with ``tau_e = G_arm(q_e) + (C qd)_arm(q_e, qd_e)``, in SI units.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import casadi as ca
import control as ct
import numpy as np

from .dynamics import N_VEHICLE, Dynamics

__all__ = ["Linearisation", "linearise", "arm_jacobian_terms", "VEHICLE", "VEHICLE_DOT", "VEHICLE_DDOT",
           "ERRORS", "ERRORS_VEHICLE", "ERRORS_WORLD", "joint_names", "joint_rate_names",
           "torque_names"]

#: Vehicle position, rate and acceleration signal names (in this order everywhere).
VEHICLE = ("x_v", "y_v", "theta_v")
VEHICLE_DOT = ("xv_dot", "yv_dot", "thv_dot")
VEHICLE_DDOT = ("xv_ddot", "yv_ddot", "thv_ddot")
#: End-effector error outputs [m]: tip relative to the vehicle in the vehicle frame,
#: and the tip in the world frame, each minus its value at the operating point.
ERRORS_VEHICLE = ("x_err_vehicle", "y_err_vehicle")
ERRORS_WORLD = ("x_err_world", "y_err_world")
ERRORS = ERRORS_VEHICLE + ERRORS_WORLD


def joint_names(n: int) -> list[str]:
    """``theta1 .. thetan``."""
    return [f"theta{i + 1}" for i in range(n)]


def joint_rate_names(n: int) -> list[str]:
    """``theta1_dot .. thetan_dot``."""
    return [f"theta{i + 1}_dot" for i in range(n)]


def torque_names(n: int, prefix: str = "tau") -> list[str]:
    """``tau1 .. taun`` (or another prefix)."""
    return [f"{prefix}{i + 1}" for i in range(n)]


@dataclass(frozen=True, eq=False)
class Linearisation:
    """The linear models of one robot about one operating point (see the module docstring).

    Attributes
    ----------
    q_e, qd_e, tau_e : the operating point (nq,), (nq,) and its joint torques (n,).
    H_M, F_v, h_M, f_v : Eq. 10 partitions of H(q_e) and h = C(q_e, qd_e) (n x n, n x 3).
    A, B, C, D : Eq. 14 (2n x 2n, 2n x n, n x 2n, n x n).
    ss : Eq. 11 as a named ``control.StateSpace``.
    arm, full : exact Jacobian linearisations (named ``control.StateSpace``).
    full_residual : qdd of the free system at the operating point (nq,) [m/s^2, rad/s^2].
    gravity_joints : dG_arm/d theta (n x n) [N m/rad], the gravity stiffness of the joints.
    gravity_vehicle : dG_arm/d [x_v, y_v, theta_v] (n x 3) [N m/m, N m/rad].
    velocity_coupling : d(C qd)_arm / d d_dot (n x 3) (= 2 f_v).
    tip_vehicle_jacobian, tip_world_jacobian : d(error)/d q (2 x nq) [m/m, m/rad].
    """

    dynamics: Dynamics
    q_e: np.ndarray
    qd_e: np.ndarray
    tau_e: np.ndarray
    H_M: np.ndarray
    F_v: np.ndarray
    h_M: np.ndarray
    f_v: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    ss: ct.StateSpace
    arm: ct.StateSpace
    full: ct.StateSpace
    full_residual: np.ndarray
    gravity_joints: np.ndarray
    gravity_vehicle: np.ndarray
    velocity_coupling: np.ndarray
    tip_vehicle_jacobian: np.ndarray
    tip_world_jacobian: np.ndarray

    @property
    def n(self) -> int:
        return self.dynamics.n


def _vec(x: Sequence[float] | None, size: int, name: str) -> np.ndarray:
    v = np.zeros(size) if x is None else np.asarray(x, dtype=float).ravel()
    if v.size != size:
        raise ValueError(f"{name} must have {size} entries (got {v.size})")
    return v


def arm_jacobian_terms(hcg, tip_fn, n: int) -> tuple[ca.SX, ca.SX, list[ca.SX]]:
    """The arm rows of Eq. 2 with the vehicle motion prescribed, and their exact Jacobians.

    ``hcg(q, qd) -> (H, C qd, G)`` and ``tip_fn(q)`` are CasADi callables (a robot's
    :attr:`Dynamics.HCG_fn`, or the same terms with robot parameters as symbols,
    :mod:`linmodel.parametric`). Returns the state ``x = [theta, theta_dot]``, the input
    ``u = [tau, d, d_dot, d_ddot]`` (SX) and ``[df/dx, df/du, dy/dx, dy/du, dG_arm/dtheta,
    dG_arm/dd, d(C qd)_arm/dd_dot]`` with ``y = [theta, errors]`` (see :func:`linearise`).
    """
    nv = N_VEHICLE
    th, thd, tau = ca.SX.sym("th", n), ca.SX.sym("thd", n), ca.SX.sym("tau", n)
    d, dd, ddd = ca.SX.sym("d", nv), ca.SX.sym("dd", nv), ca.SX.sym("ddd", nv)
    q = ca.vertcat(d, th)
    qd = ca.vertcat(dd, thd)
    Hs, Cqd, G = hcg(q, qd)
    rhs = tau - Hs[nv:, :nv] @ ddd - Cqd[nv:] - G[nv:]
    thdd = ca.solve(Hs[nv:, nv:], rhs)
    err_v, err_w = _errors_of_tip(tip_fn(q), q)
    x_arm = ca.vertcat(th, thd)
    u_arm = ca.vertcat(tau, d, dd, ddd)
    f_arm = ca.vertcat(thd, thdd)
    y_arm = ca.vertcat(th, err_v, err_w)
    return x_arm, u_arm, [ca.jacobian(f_arm, x_arm), ca.jacobian(f_arm, u_arm),
                          ca.jacobian(y_arm, x_arm), ca.jacobian(y_arm, u_arm),
                          ca.jacobian(G[nv:], th), ca.jacobian(G[nv:], d),
                          ca.jacobian(Cqd[nv:], dd)]


def _tip_errors(dyn: Dynamics, q: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Tip relative to the vehicle in the vehicle frame, and the tip in the world (SX, 2x1 each)."""
    return _errors_of_tip(dyn.tip_fn(q), q)


def _errors_of_tip(tip: ca.SX, q: ca.SX) -> tuple[ca.SX, ca.SX]:
    c, s = ca.cos(q[2]), ca.sin(q[2])
    rel = tip - q[0:2]
    vehicle = ca.vertcat(c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1])
    return vehicle, tip


def linearise(dynamics: Dynamics, q_e: Sequence[float], qd_e: Sequence[float] | None = None
              ) -> Linearisation:
    """Linearise the dynamics of Eq. 2 about ``(q_e, qd_e)`` (Eqs. 8-14).

    Parameters
    ----------
    dynamics : from :func:`linmodel.derive`.
    q_e : operating point ``[x_v, y_v, theta_v, theta_1..theta_n]`` [m, rad]
        (typically ``dynamics.rest_state()``: vehicle at rest, arm at the nominal pose).
    qd_e : operating velocity (default zero: at rest).

    Returns
    -------
    Linearisation
        Eq. 10 partitions, Eq. 14 matrices, the Eq. 11 ``ss`` and the exact
        Jacobian linearisations ``arm`` (prescribed vehicle motion) and ``full``
        (free vehicle on its suspension). Deviation coordinates, SI units.
    """
    dyn = dynamics
    n, nq, nv = dyn.n, dyn.nq, N_VEHICLE
    q_e = _vec(q_e, nq, "q_e")
    qd_e = _vec(qd_e, nq, "qd_e")

    H = dyn.H(q_e)
    h = dyn.C(q_e, qd_e)
    H_M, F_v = H[nv:, nv:], H[nv:, :nv]
    h_M, f_v = h[nv:, nv:], h[nv:, :nv]
    _, Cqd_e, G_e = (np.asarray(x.full()).ravel() for x in dyn.HCG_fn(q_e, qd_e))
    tau_e = Cqd_e[nv:] + G_e[nv:]

    # --- Eq. 14 and the Eq. 11 model (computed torque) -------------------------------------
    Z, I = np.zeros((n, n)), np.eye(n)
    H_M_inv = np.linalg.inv(H_M)
    A = np.block([[Z, I], [Z, Z]])
    B = np.vstack([Z, H_M_inv])
    C = np.hstack([I, Z])
    D = np.zeros((n, n))

    # --- exact Jacobians: arm rows with the vehicle motion prescribed ------------------------
    x_arm, u_arm, terms = arm_jacobian_terms(dyn.HCG_fn, dyn.tip_fn, n)
    jac = ca.Function("arm_lin", [x_arm, u_arm], terms)
    x0 = np.concatenate([q_e[nv:], qd_e[nv:]])
    u0 = np.concatenate([tau_e, q_e[:nv], qd_e[:nv], np.zeros(nv)])
    Aa, Ba, Ca, Da, Gth, Gd, Vc = (np.asarray(m.full()) for m in jac(x0, u0))

    joints, rates, torques = joint_names(n), joint_rate_names(n), torque_names(n)
    states = joints + rates
    arm = ct.ss(Aa, Ba, Ca, Da, name="plant", states=states,
                inputs=torques + list(VEHICLE) + list(VEHICLE_DOT) + list(VEHICLE_DDOT),
                outputs=joints + list(ERRORS))

    B_d = np.hstack([B, -B @ F_v, -B @ Vc])
    ss = ct.ss(A, B_d, C, np.zeros((n, n + 2 * nv)), name="eq11", states=states,
               inputs=torques + list(VEHICLE_DDOT) + list(VEHICLE_DOT), outputs=joints)

    # --- exact Jacobians: the free system (Eq. 2 with the suspension) ------------------------
    qs, qds = ca.SX.sym("q", nq), ca.SX.sym("qd", nq)
    F, tau = ca.SX.sym("F", 3), ca.SX.sym("tau", n)
    qdd = dyn.fd_fn(qs, qds, ca.vertcat(ca.SX.zeros(nv), tau), F)
    xf = ca.vertcat(qs, qds)
    uf = ca.vertcat(tau, F)
    ff = ca.vertcat(qds, qdd)
    ev, ew = _tip_errors(dyn, qs)
    jf = ca.Function("full_lin", [xf, uf],
                     [ca.jacobian(ff, xf), ca.jacobian(ff, uf), qdd,
                      ca.jacobian(ev, qs), ca.jacobian(ew, qs)])
    Af, Bf, res, Jv, Jw = (np.asarray(m.full()) for m in
                           jf(np.concatenate([q_e, qd_e]), np.concatenate([tau_e, np.zeros(3)])))
    coords = list(VEHICLE) + joints
    Cf = np.vstack([np.hstack([np.eye(nq), np.zeros((nq, nq))]),
                    np.hstack([Jv, np.zeros((2, nq))]), np.hstack([Jw, np.zeros((2, nq))])])
    full = ct.ss(Af, Bf, Cf, np.zeros((nq + 4, n + 3)), name="free_vehicle",
                 states=coords + list(VEHICLE_DOT) + rates, inputs=torques + ["F_x", "F_y", "M_z"],
                 outputs=coords + list(ERRORS))

    return Linearisation(
        dynamics=dyn, q_e=q_e, qd_e=qd_e, tau_e=tau_e, H_M=H_M, F_v=F_v, h_M=h_M, f_v=f_v,
        A=A, B=B, C=C, D=D, ss=ss, arm=arm, full=full, full_residual=res.ravel(),
        gravity_joints=Gth, gravity_vehicle=Gd, velocity_coupling=Vc,
        tip_vehicle_jacobian=Jv, tip_world_jacobian=Jw)
