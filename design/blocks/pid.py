"""The joint feedback of Eq. 16 (plus Table 1's integral action) as a linear block.

Per joint i:

    tau_i = Kp_i e_i + Ki_i int(e_i) - Kd_i w_i + G_arm,i(qhat) [+ DDC: :mod:`design.blocks.ddc`]
    e_i = theta_d,i - theta_meas,i,   w_i = s / (tau_f s + 1) theta_meas,i

(derivative on the measurement with a first-order roll-off ``tau_f =
robot.controller.derivative_filter_s``), ``qhat = [0, 0, thv_hat, theta_meas]`` with
``thv_hat`` the *measured* vehicle attitude (``gravity="measured"``, Eq. 16's G) or
zero (``gravity="nominal"``: compensation at the nominal attitude).

:func:`pid_block` linearises it about the operating point of a
:class:`linmodel.Linearisation` (for :mod:`design.loops.closed_loop`): inputs
``theta1..n`` (encoders ideal) and ``theta_v_meas``; output ``tau_fb1..n``. Gravity
compensation linearised: ``dG/dtheta dtheta + dG/dtheta_v thv_hat``. The sampled
simulator runs the nonlinear law (:mod:`design.simulation`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import control as ct
import numpy as np

import linmodel
from linmodel.linearise import Linearisation, joint_names, torque_names

from .sensors import measured

__all__ = ["PIDGains", "pid_block", "GravityMode"]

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
