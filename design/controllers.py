"""The joint controller of Eq. 16 (plus Table 1's integral action) and the DDC feed-forward.

Per joint i (``notes/controller_spec.md``):

    tau_i = Kp_i e_i + Ki_i int(e_i) - Kd_i w_i + G_arm,i(qhat) [+ (F_v(qhat) dd_meas + f_v d_meas)_i]
    e_i = theta_d,i - theta_meas,i,   w_i = s / (tau_f s + 1) theta_meas,i

(derivative on the measurement with a first-order roll-off ``tau_f =
robot.controller.derivative_filter_s``), ``qhat = [0, 0, thv_hat, theta_meas]`` with
``thv_hat`` the *measured* vehicle attitude (``gravity="measured"``, Eq. 16's G) or
zero (``gravity="nominal"``: compensation at the nominal attitude).

Linear blocks (deviations about the operating point of a
:class:`linmodel.Linearisation`, for :mod:`design.closed_loop`):

- :func:`pid_block`: inputs ``theta1..n`` (encoders ideal) and ``theta_v_meas``; output
  ``tau_fb1..n``. Gravity compensation linearised: ``dG/dtheta dtheta + dG/dtheta_v thv_hat``.
- :func:`ddc_block`: inputs the measured vehicle accelerations and rates; output
  ``tau_ff1..n = F_v dd_meas + f_v' d_meas``. About rest (``qd_e = 0``) the velocity
  coupling is zero, so the linear DDC is ``F_v(q_e) dd_meas``.

Nonlinear evaluations of the same laws (CasADi functions of ``linmodel.derive``) for
time-domain work: :func:`gravity_compensation`, :func:`ddc_feedforward`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Sequence

import control as ct
import numpy as np

import linmodel
from linmodel.dynamics import N_VEHICLE
from linmodel.linearise import VEHICLE_DDOT, VEHICLE_DOT, Linearisation, joint_names, torque_names

from .sensors import measured

__all__ = ["PIDGains", "pid_block", "ddc_block", "gravity_compensation", "ddc_feedforward",
           "GravityMode"]

GravityMode = Literal["measured", "nominal", "none"]


@dataclass(frozen=True)
class PIDGains:
    """Per-joint gains (Table 1) and the derivative roll-off time constant [s]."""

    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    tau_f: float

    @classmethod
    def from_robot(cls, robot: linmodel.Robot) -> "PIDGains":
        c = robot.controller
        return cls(np.array(c.kp, float), np.array(c.ki, float), np.array(c.kd, float),
                   float(c.derivative_filter_s))


def pid_block(gains: PIDGains, lin: Linearisation, gravity: GravityMode = "measured",
              name: str = "controller") -> ct.StateSpace:
    """Linear PID with derivative on the measurement and gravity compensation (Eq. 16).

    States per joint: ``theta{i}_int`` (the integral of the error, rad s) and
    ``theta{i}_filt`` (the derivative filter's low-passed angle, rad). With the set
    point at the operating point, ``e = -dtheta``:

        tau_fb = -Kp dtheta + Ki z - Kd (dtheta - p) / tau_f + Gg,   zdot = -dtheta,
        pdot = (dtheta - p) / tau_f,
        Gg = dG_arm/dtheta dtheta + dG_arm/dtheta_v theta_v_meas   ("measured")
           = dG_arm/dtheta dtheta                                  ("nominal")
           = 0                                                     ("none")
    """
    if gravity not in ("measured", "nominal", "none"):
        raise ValueError(f"gravity must be 'measured', 'nominal' or 'none' (got {gravity!r})")
    n = lin.n
    kp, ki, kd, tf = np.diag(gains.kp), np.diag(gains.ki), np.diag(gains.kd), gains.tau_f
    I, Z = np.eye(n), np.zeros((n, n))
    Gth = lin.gravity_joints if gravity != "none" else Z
    Gv = lin.gravity_vehicle[:, 2:3] if gravity == "measured" else np.zeros((n, 1))
    # x = [z, p]; u = [dtheta, theta_v_meas]
    A = np.block([[Z, Z], [Z, -I / tf]])
    B = np.block([[-I, np.zeros((n, 1))], [I / tf, np.zeros((n, 1))]])
    C = np.hstack([ki, kd / tf])
    D = np.hstack([-kp - kd / tf + Gth, Gv])
    joints = joint_names(n)
    return ct.ss(A, B, C, D, name=name, inputs=joints + [measured("theta_v")],
                 outputs=torque_names(n, "tau_fb"),
                 states=[f"{j}_int" for j in joints] + [f"{j}_filt" for j in joints])


def ddc_block(model: Linearisation, name: str = "ddc") -> ct.StateSpace:
    """DDC feed-forward (Eqs. 15-16) as a static block from the measured vehicle motion.

    ``tau_ff = F_v dd_meas + f_v' d_meas`` with ``F_v`` and ``f_v' = d(C qd)_arm/d d_dot``
    of ``model`` (the DDC's internal model: pass a linearisation of a mismatched robot,
    e.g. ``linmodel.derive(robot.with_payload(m))``, to study model error). Inputs
    ``xv_ddot_meas, yv_ddot_meas, thv_ddot_meas, xv_dot_meas, yv_dot_meas, thv_dot_meas``.
    """
    n = model.n
    D = np.hstack([model.F_v, model.velocity_coupling])
    return ct.ss(np.zeros((0, 0)), np.zeros((0, 2 * N_VEHICLE)), np.zeros((n, 0)), D, name=name,
                 inputs=[measured(s) for s in VEHICLE_DDOT + VEHICLE_DOT],
                 outputs=torque_names(n, "tau_ff"))


def _qhat(theta_meas: Sequence[float], thv_hat: float) -> np.ndarray:
    return np.concatenate([[0.0, 0.0, float(thv_hat)], np.asarray(theta_meas, float).ravel()])


def gravity_compensation(dyn: linmodel.Dynamics, theta_meas: Sequence[float],
                         thv_hat: float = 0.0) -> np.ndarray:
    """Eq. 16's G: ``G_arm(qhat)``, ``qhat = [0, 0, thv_hat, theta_meas]`` [N m] (n,).

    ``thv_hat`` the measured vehicle attitude; pass 0 for compensation at the nominal attitude.
    """
    return dyn.G(_qhat(theta_meas, thv_hat))[N_VEHICLE:]


def ddc_feedforward(dyn: linmodel.Dynamics, theta_meas: Sequence[float], dd_meas: Sequence[float],
                    d_meas: Sequence[float] | None = None, thv_hat: float = 0.0,
                    theta_dot_meas: Sequence[float] | None = None) -> np.ndarray:
    """DDC torque ``F_v(qhat) dd_meas + f_v(qhat, qdhat) d_meas`` (Eqs. 15-16) [N m] (n,).

    ``F_v = H[3:, :3]`` and ``f_v = C[3:, :3]`` (Christoffel C) of ``dyn`` (the DDC's
    internal model), evaluated at the measured pose ``qhat`` and velocity
    ``qdhat = [d_meas, theta_dot_meas]``. ``dd_meas``, ``d_meas``: measured vehicle
    accelerations and rates ``[x, y, theta]`` [m/s^2, rad/s^2; m/s, rad/s].
    """
    n = dyn.n
    qhat = _qhat(theta_meas, thv_hat)
    tau = dyn.H(qhat)[N_VEHICLE:, :N_VEHICLE] @ np.asarray(dd_meas, float).ravel()
    if d_meas is not None:
        dv = np.asarray(d_meas, float).ravel()
        thd = np.zeros(n) if theta_dot_meas is None else np.asarray(theta_dot_meas, float).ravel()
        tau = tau + dyn.C(qhat, np.concatenate([dv, thd]))[N_VEHICLE:, :N_VEHICLE] @ dv
    return tau
