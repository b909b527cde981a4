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

DDC on a free vehicle: the reaction-aware law
---------------------------------------------
With the vehicle *prescribed* (Table 2: the base is driven, its motion does not depend on
the arm) Eq. 16's feed-forward ``tau_ff = F_v dd_meas + f_v d_meas`` is all there is. On a
*free* compliant vehicle (the cooperative task; the coupled certificate) the vehicle's
acceleration contains the reaction to the arm's own torque. Eq. 2 gives, with
``M = H(q)`` and ``B = (M^-1)[vehicle rows, arm columns]`` (3 x n),

    dd = a_ext + B tau,

``a_ext`` the vehicle acceleration zero joint torque would leave (suspension, gravity,
velocity terms, tip force). :func:`ddc_torque` implements two laws:

``"naive"`` (Eq. 16 as printed, with a measured acceleration)
    ``tau_k = tau_rest,k + F_v dd_meas,k``. A sampled measurement can only see the torque
    already applied, ``dd_meas,k = a_ext + B tau_{k-1}`` (delayed and low-passed further
    by the sensor chain), so the loop ``tau -> reaction -> measurement -> tau`` has the
    per-sample gain ``F_v B``. With the Schur complement ``S = H_M - F_v H_vv^-1 F_v^T``,
    ``B = -H_vv^-1 F_v^T S^-1`` and the eigenvalues of ``F_v B`` are ``-lambda / (1 - lambda)``,
    ``lambda`` those of ``H_M^-1 F_v H_vv^-1 F_v^T`` (in [0, 1) since H > 0): the share of
    the arm's inertia that the vehicle's inertia cannot hold. For the paper's 10 kg vehicle
    carrying the arm and an 8 kg payload ``lambda`` reaches 0.90-0.97, the gain 9-35
    (:func:`design.stability_linear.ddc_loop_gain`), so the torque is multiplied by about
    -10 to -35 every sample: the loop diverges at the highest frequencies the sampling can
    carry (period-map eigenvalue 2.81 near 237 Hz at the nominal pose with 8 kg, in the
    nonlinear simulation and its linearisation alike; 1.77 to 3.07 over the 1,296 points of
    the default grid, every one unstable). Only the unrealisable measurement *after* the torque update (an
    algebraic loop) is stable: there ``tau = tau_rest + F_v (a_ext + B tau)`` exactly.
``"reaction"`` (the package's DDC on a free vehicle)
    Three steps, each answering one failure:

    1. *Remove the own reaction.* The model predicts the own-torque part of the
       measurement, ``B tau_{k-1}``, passes it through the *same* low-pass and delay as
       the accelerometer and gyro (:func:`predicted_reaction`) and subtracts it:
       ``a_m = dd_meas - filtered(B tau_prev)`` is the measured *external* acceleration
       (exactly so in the linearisation when the model is exact).
    2. *Add the current reaction back algebraically.* ``tau = tau_rest + F_v (a + B tau) +
       f_v d_meas``, i.e. ``tau = (I - F_v B)^-1 (tau_rest + F_v a + f_v d_meas)``.
       ``I - F_v B = H_M S^-1``, so ``(I - F_v B)^-1 = S H_M^-1`` (eigenvalues ``1 - lambda``,
       well conditioned), and the arm rows of Eq. 2, ``S thdd = tau - F_v a_ext - ...``,
       become ``H_M thdd = tau_rest + F_v (a - a_ext) - ...``: with ``a = a_ext`` the arm is
       decoupled exactly and behaves as on a prescribed base (whose loop is certified).
       Step 1 without step 2 (``tau = tau_rest + F_v a_m``) is not enough: the arm then
       sees the free-base inertia ``S`` while the feed-forward of ``a_ext`` (which at low
       frequency balances ``-B tau``) comes back through ``F_v`` and ``B`` with the same
       gain ``F_v B``: max |z| = 3.20 on the default grid, every point unstable (3.7 in the
       earlier continuous-sensor model of the certificate; with step 3 but not step 2, 4.81).
    3. *Predict the external acceleration over the sensor latency.* ``a_m`` lags ``a_ext``
       by ``L = delay + 1/(2 pi f)`` (+ T/2 for the differenced gyro):
       :func:`reaction_latency_s`. At low frequency the vehicle hardly moves, so
       ``a_ext ~ -B tau`` and the residual ``F_v (a_m - a_ext) ~ F_v B (tau - tau(t - L))``
       acts as a first-order lag of time constant ``|F_v B| L`` (up to 35 x 2.3 ms = 80 ms)
       on the torque in ``F_v B``'s dominant direction; Table 1's gains leave the arm modes near 0.25 Hz damped
       at only ``zeta ~ 0.06``, and that lag makes them grow (+0.05 1/s at the nominal pose,
       565 of 1,296 grid points unstable, max |z| = 1.00019: mode ``"reaction_lagged"``). The first-order
       predictor ``a = a_m + (L / T)(a_m - a_m,prev)`` (:func:`external_acceleration`, the
       attitude predictor's idea) leaves a residual of second order in ``L``, and the coupled
       loop is stable on the whole default grid (max |z| = 0.99999687, set by the integral
       modes as without DDC; the 0.25 Hz arm modes decay at 0.070 1/s against 0.097 1/s
       without DDC). With ideal sensors ``L = 0``.

    For a prescribed vehicle ``B = 0`` (the base's motion does not respond to the arm) and
    the law *is* the naive one: Table 2's results do not depend on the choice.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Sequence

import control as ct
import numpy as np

import linmodel
from linmodel.dynamics import N_VEHICLE
from linmodel.linearise import VEHICLE_DDOT, VEHICLE_DOT, Linearisation, joint_names, torque_names
from linmodel.latency import reaction_latency_s
from linmodel.reaction import reaction_matrix

from .sensors import measured

__all__ = ["PIDGains", "pid_block", "ddc_block", "gravity_compensation", "ddc_feedforward",
           "GravityMode", "DDCMode", "ddc_mode", "reaction_matrix", "reaction_aware_gains", "ddc_torque",
           "predicted_reaction", "external_acceleration", "reaction_latency_s"]

GravityMode = Literal["measured", "nominal", "none"]
#: The DDC law: ``"reaction"`` (reaction-aware, the package's DDC), ``"naive"`` (Eq. 16 with the
#: measured acceleration as it is; diverges on a free vehicle), ``"reaction_lagged"`` (reaction-aware
#: without the latency predictor: for the record, it destabilises the paper's lightly damped arm
#: modes) or ``"off"``.
DDCMode = Literal["reaction", "naive", "reaction_lagged", "off"]
_DDC_MODES = ("reaction", "naive", "reaction_lagged", "off")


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


# --- DDC on a free vehicle: the reaction-aware law (module docstring) ---------------------------

def ddc_mode(ddc: "bool | str | None") -> str:
    """Normalise a DDC option: ``True`` -> ``"reaction"`` (the package's DDC), ``False``/``None`` ->
    ``"off"``, or one of :data:`DDCMode`'s strings as given."""
    if ddc is True:
        return "reaction"
    if ddc is False or ddc is None:
        return "off"
    if isinstance(ddc, str) and ddc in _DDC_MODES:
        return ddc
    raise ValueError(f"ddc must be True, False or one of {_DDC_MODES} (got {ddc!r})")


def reaction_aware_gains(H_model: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The linear form of the reaction-aware DDC (module docstring), batched over leading axes.

    Returns ``(F_v, B, W)`` of the DDC's internal model ``H_model`` (..., nq, nq):
    ``F_v = H[3:, :3]``, ``B`` of :func:`reaction_matrix` and ``W = (I - F_v B)^-1 = S H_M^-1``,
    so that about rest (``f_v d = 0``) the law is
    ``dtau = W (dtau_rest + F_v (dd_meas - filtered(B dtau_prev)))``.
    """
    H = np.asarray(H_model, float)
    n = H.shape[-1] - N_VEHICLE
    Fv = H[..., N_VEHICLE:, :N_VEHICLE]
    B = reaction_matrix(H)
    W = np.linalg.inv(np.eye(n) - Fv @ B)
    return Fv, B, W


def external_acceleration(dd_meas, reaction_seen, a_prev, lead):
    """The measured external vehicle acceleration and its latency-compensated prediction.

    ``a_m = dd_meas - reaction_seen`` (the measurement without the model's filtered own-torque
    reaction), ``a_hat = a_m + lead (a_m - a_prev)`` with ``lead = latency / T`` per channel
    (:func:`reaction_latency_s`): the first-order predictor of the attitude (controller_spec.md),
    applied to the external acceleration. Returns ``(a_m, a_hat)``; store ``a_m`` as the next
    ``a_prev``. Works on NumPy arrays and CasADi expressions alike.
    """
    a_m = dd_meas - reaction_seen
    return a_m, a_m + lead * (a_m - a_prev)


def ddc_torque(tau_rest, F_v, accel, fv_d=0.0, *, B=None, on=1.0, aware=1.0):
    """The DDC torque as a CasADi expression (module docstring; Eqs. 15-16) [N m] (n,).

    Parameters
    ----------
    tau_rest : the torque without DDC (PID + gravity compensation + any task terms) (n,).
    F_v : the model's ``H[3:, :3]`` at the measured pose (n x 3).
    accel : the vehicle acceleration fed forward (3,): ``dd_meas`` for the naive law, the
        predicted external acceleration ``a_hat`` of :func:`external_acceleration` for the
        reaction-aware one.
    fv_d : the velocity term ``f_v(qhat, qdhat) d_meas`` (n,).
    B : the model's :func:`reaction_matrix` at the measured pose (3 x n); None = naive law.
    on : 1 with DDC, 0 without (may be a symbolic run-time parameter).
    aware : 1 reaction-aware, 0 naive (may be symbolic: one compiled graph for both).

    With ``B``: ``(I - on aware F_v B)^-1 (tau_rest + on (F_v accel + fv_d))``, the algebraic loop
    of the current torque's reaction solved exactly; without: ``tau_rest + on (F_v accel + fv_d)``.
    """
    import casadi as ca
    if B is None:
        return tau_rest + on * (F_v @ accel + fv_d)
    n = F_v.shape[0]
    return ca.solve(ca.DM.eye(n) - (on * aware) * (F_v @ B), tau_rest + on * (F_v @ accel + fv_d))


def predicted_reaction(B, tau_prev, lp_y, lp_u, buffer, a_lp, b_lp):
    """The model's prediction of the measured own-torque reaction (CasADi, one sample).

    ``u = B tau_prev`` (the reaction of the torque held over the last period, which is what the
    sampled accelerometer and the differenced gyro see) goes through the sensor chain: the
    Tustin low-pass ``y_k = a y_{k-1} + b (u_k + u_{k-1})`` of each channel (x, y: the
    accelerometer's; theta: the gyro's) and a whole-sample delay ``buffer`` (3 * delay entries,
    oldest first; empty for no delay).

    Returns ``(u, y, seen, buffer_next)``: store ``y`` and ``u`` as the next ``lp_y``, ``lp_u``;
    ``seen`` is the delayed filtered prediction to subtract from the measurement (use ``u``
    instead with ideal sensors).
    """
    import casadi as ca
    u = B @ tau_prev
    y = a_lp * lp_y + b_lp * (u + lp_u)
    if buffer.numel() > 0:
        return u, y, buffer[:N_VEHICLE], ca.vertcat(buffer[N_VEHICLE:], y)
    return u, y, y, ca.SX(0, 1)
