"""Dynamic disturbance compensation (DDC, Eqs. 15-16): the feed-forward of the measured vehicle motion.

Eq. 16's feed-forward is ``tau_ff = F_v(qhat) dd_meas + f_v(qhat, qdhat) d_meas`` with
``F_v = H[3:, :3]`` and ``f_v = C[3:, :3]`` of the DDC's internal model at the measured pose.
:func:`ddc_block` is its linear form (about rest the velocity coupling is zero, so the
linear DDC is ``F_v(q_e) dd_meas``); :func:`ddc_torque`, :func:`predicted_reaction` and
:func:`external_acceleration` are the CasADi pieces of the sampled law that the simulator,
the cooperative chain and the coupled certificate share.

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
    (:func:`design.stability.period_loop.ddc_loop_gain`), so the torque is multiplied by about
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

from typing import Literal

import casadi as ca
import control as ct
import numpy as np

from linmodel.dynamics import N_VEHICLE
from linmodel.latency import reaction_latency_s
from linmodel.linearise import VEHICLE_DDOT, VEHICLE_DOT, Linearisation, torque_names
from linmodel.reaction import reaction_matrix

from .sensors import measured

__all__ = ["ddc_block", "DDCMode", "ddc_mode", "reaction_matrix", "reaction_aware_gains", "ddc_torque",
           "predicted_reaction", "external_acceleration", "reaction_latency_s"]

#: The DDC law: ``"reaction"`` (reaction-aware, the package's DDC), ``"naive"`` (Eq. 16 with the
#: measured acceleration as it is; diverges on a free vehicle), ``"reaction_lagged"`` (reaction-aware
#: without the latency predictor: for the record, it destabilises the paper's lightly damped arm
#: modes) or ``"off"``.
DDCMode = Literal["reaction", "naive", "reaction_lagged", "off"]
_DDC_MODES = ("reaction", "naive", "reaction_lagged", "off")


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
    (:func:`reaction_latency_s`): the first-order predictor that advances the measured attitude
    by its chain's latency (:func:`linmodel.latency.attitude_latency_s`), applied to the
    external acceleration. Returns ``(a_m, a_hat)``; store ``a_m`` as the next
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
    u = B @ tau_prev
    y = a_lp * lp_y + b_lp * (u + lp_u)
    if buffer.numel() > 0:
        return u, y, buffer[:N_VEHICLE], ca.vertcat(buffer[N_VEHICLE:], y)
    return u, y, y, ca.SX(0, 1)
