r"""The MPC joint controller: the simulator's sensor chain, a constrained QP over the horizon, and
a fallback, at every control sample (in place of the PID + DDC of Eq. 16).

Per sample, from what the sensors read (``m``, :func:`design.simulation.controller.measurement_layout`):

1. the sensor chain of the sampled controller (:func:`design.simulation.controller.sampled_sensors`:
   low-passes, delay, angular-acceleration estimate; the encoder; the PID's filtered joint rate
   ``w``), one CasADi Function :attr:`MpcController.frontend` built from the same functions the
   simulator's controller is built from;
2. the gravity compensation at the measured pose (Eq. 16's ``s_hat G_arm(qhat)``) plus the QP's
   first input: ``tau = G_c + u_0``; the QP (:mod:`design.mpc.problem`) on the prediction model of
   :func:`design.mpc.model.arm_model` from ``x_0 = [theta - theta_d, w, z]`` with the measured
   vehicle accelerations predicted over the horizon (:mod:`design.mpc.preview`), hard bounds
   ``-tau_max - G_c <= u <= tau_max - G_c``, soft joint-rate rows;
3. the torque clipped to its limits.

Cost: ``|C_tip e|^2`` per mm^2 of tip error (vehicle frame) times ``tip_weight``, small weights on
the joint errors, rates and integrals, ``torque_weight`` on ``u - u_ref`` and ``increment_weight``
on its increments, both per (torque unit)^2 (the limit: :func:`design.mpc.model.torque_scale`);
``u_ref`` the torque ``F_v dd_k`` that cancels the previewed vehicle acceleration (DDC's feed-forward along the horizon, scaled down where the limits
could not deliver it: :meth:`MpcController._feedforward`); the terminal weight is the Riccati solution of the same
stage cost (the unconstrained MPC is then the LQR of the model, whatever the horizon).

**Never raises in the loop.** A measurement that is not finite or out of range (:attr:`MpcSettings.
max_accel`, angles beyond ``pi`` of the operating point) is replaced by the last good one (and the
step flagged); a solver status other than solved, or any exception, gives the fallback command:
the last plan's next input, or (no plan left) the gravity compensation alone, clipped. Every step
returns an :class:`MpcStep` with the status, the solve time and the flags.
"""

from __future__ import annotations

import math
import time
import weakref
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np
import scipy.linalg as sla

from linmodel import N_VEHICLE
from linmodel.buffered import buffered
from linmodel.discrete import backward_euler_integral, tustin_derivative, tustin_lowpass

from ..simulation.controller import (CHANNELS, channel_time_constants, encoder, estimate, gravity_torque,
                                     sampled_sensors, select)
from .model import ScaledModel, arm_model
from .preview import predictor
from .problem import BIG, MpcWeights, QpStructure, QpVectors
from .solvers import SOLVED, SOLVERS

__all__ = ["MpcSettings", "MpcStep", "MpcController", "mpc_weights"]


@dataclass(frozen=True)
class MpcSettings:
    """The MPC's tuning (checked on construction: ValueError naming the field).

    ``horizon`` N samples; ``blocks`` move-blocking sample counts (None: none); ``tip_weight`` per
    mm^2 of tip error; ``joint_weight``, ``rate_weight``, ``integral_weight`` per mrad^2, (rad/s)^2
    and (mrad s)^2; ``torque_weight``, ``increment_weight`` per (torque unit)^2 (the limit); ``rate_limit``
    [rad/s] the joint-rate limit (soft rows; None: none, as the robot file gives none; at 100 Hz in
    Table 2 the vehicle alone swings the joints at about 20 rad/s relative to it); ``rho`` the soft
    rows' l1 penalty; ``preview`` "harmonic", "hold" or "none"; ``solver`` "daqp" (the fastest
    here, see README Performance), "osqp" or "proxsuite"; ``max_accel`` [m/s^2, rad/s^2] beyond
    which a vehicle-motion reading is out of range; ``constrained``: False drops the torque bounds
    (the linear controller whose margins are reported); ``feedforward_room``: the fraction of the
    torque left beside gravity compensation that the feed-forward reference may take (it is
    scaled down as a whole beyond it).

    The torque weight is on the torque beyond the feed-forward ``F_v dd + f_v d`` of the previewed
    vehicle motion (DDC's terms along the horizon), so it sets the feedback's softness without
    giving up the cancellation."""

    horizon: int = 20
    blocks: tuple[int, ...] | None = None
    tip_weight: float = 1.0
    joint_weight: float = 1e-3
    rate_weight: float = 1e-3
    integral_weight: float = 10.0
    torque_weight: float = 0.1
    increment_weight: float = 1.0
    rate_limit: float | None = None
    rho: float = 1e3
    preview: str = "hold"
    solver: str = "daqp"
    max_accel: float = 1e5
    constrained: bool = True
    feedforward_room: float = 1.0

    def __post_init__(self) -> None:
        positive = ("horizon", "tip_weight", "rho", "max_accel") + (("rate_limit",) if self.rate_limit is not None else ())
        for name in positive:
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"MpcSettings.{name} must be > 0 (got {v!r})")
        for name in ("joint_weight", "rate_weight", "integral_weight", "torque_weight", "increment_weight"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"MpcSettings.{name} must be >= 0 (got {v!r})")
        if self.preview not in ("harmonic", "hold", "none"):
            raise ValueError(f"MpcSettings.preview must be 'harmonic', 'hold' or 'none' (got {self.preview!r})")
        if self.solver not in SOLVERS:
            raise ValueError(f"MpcSettings.solver must be one of {sorted(SOLVERS)} (got {self.solver!r})")


@dataclass
class MpcStep:
    """One sample's answer: ``tau`` [N m] applied, ``status`` the solver's (or a negative fallback
    code), ``solve_s`` [s], ``fallback`` and ``bad_measurement`` flags, ``u_plan`` the planned
    inputs (Nb, n) [N m] beyond gravity compensation, ``iterations`` the solver's iteration count
    (:mod:`design.mpc.solvers`; 0 where no solve ran)."""

    tau: np.ndarray
    status: int
    solve_s: float
    fallback: bool
    bad_measurement: bool
    u_plan: np.ndarray = field(repr=False, default=None)
    iterations: int = 0


def mpc_weights(sm: ScaledModel, s: MpcSettings) -> MpcWeights:
    """The settings' weights in the scaled model's units, the terminal one by the Riccati equation."""
    n = sm.theta_op.size
    Ct = sm.C_tip * sm.sx[None, :] / 1e-3            # tip error in mm per scaled state
    Q = s.tip_weight * Ct.T @ Ct
    unit = np.concatenate([np.full(n, 1e-3), np.ones(n), np.full(n, 1e-3)])   # mrad, rad/s, mrad s
    w = np.concatenate([np.full(n, s.joint_weight), np.full(n, s.rate_weight), np.full(n, s.integral_weight)])
    Q += np.diag(w * (sm.sx / unit) ** 2)
    R = s.torque_weight * np.eye(n)
    Rd = s.increment_weight * np.eye(n)
    A, B = sm.model.A, sm.model.B
    try:
        QN = sla.solve_discrete_are(A, B, Q + 1e-9 * np.eye(Q.shape[0]), R + Rd)
        QN = 0.5 * (QN + QN.T)
    except (np.linalg.LinAlgError, ValueError):
        QN = Q
    return MpcWeights(Q=Q, QN=QN, R=R, Rd=Rd, rho=s.rho)


class MpcController:
    """The MPC for one simulator (sampled, prescribed vehicle) and parameter vector ``P``.

    :meth:`reset` takes the simulator's controller state at rest; :meth:`step` maps a measurement
    ``m`` to the torque (never raises)."""

    def __init__(self, sim, P: np.ndarray, settings: MpcSettings | None = None,
                 theta_op: np.ndarray | None = None, model_sim=None):
        self.sim, self.P, self.settings = sim, np.asarray(P, dtype=float), settings or MpcSettings()
        # the prediction model's simulator (prescribed vehicle): ``sim`` itself unless the
        # controller runs on a free vehicle (the cooperative chain), whose measured motion is then
        # the disturbance as on a prescribed one
        self.model_sim = sim if model_sim is None else model_sim
        s = self.settings
        n = sim.n
        self.n, self.T = n, sim.dt
        p = sim.parameters.split(self.P)
        self.tlim = np.asarray(p["tlim"], dtype=float).ravel()
        self.ref = np.asarray(p["thd"], dtype=float).ravel()
        self.theta_op = self.ref.copy() if theta_op is None else np.asarray(theta_op, dtype=float)
        self.frontend = _shared_frontend(sim)
        self.refresh(self.theta_op)
        lead = int(sim.delay_samples)
        self.preview = predictor(s.preview, s.horizon, N_VEHICLE, self.T, lead)
        self.reset(None)

    def refresh(self, theta_op: np.ndarray) -> None:
        """The operating point moved: the model and the QP's matrices are rebuilt (its vectors are
        the sample's)."""
        s = self.settings
        P0 = self.P.copy()
        P0[self.sim.parameters.slices["motion"]] = 0.0
        self.scaled = arm_model(self.model_sim, P0, theta_op, self.tlim, None if s.rate_limit is None
                                else np.full(self.n, s.rate_limit))
        self.weights = mpc_weights(self.scaled, s)
        structure = QpStructure(self.scaled.model, self.weights, s.horizon, s.blocks)
        if getattr(self, "solver", None) is None:
            self.solver = SOLVERS[s.solver](structure)
        else:
            self.solver.refresh(structure)
        self.structure = structure

    def reset(self, c0: np.ndarray | None) -> None:
        """Start again from the controller state ``c0`` (the simulator's layout; None: zeros)."""
        self.c = np.zeros(self.sim.controller_state.size) if c0 is None else np.array(c0, dtype=float)
        self.z = np.zeros(self.n)
        self.u_prev = np.zeros(self.n)
        self._plan: list[np.ndarray] = []
        self._last = None
        self.feedforward_scale = 1.0
        self._ref_rate = self._tau_ff = None

    def _read(self, m: np.ndarray) -> tuple[dict | None, bool]:
        """The front end's outputs by name, or the last good ones (and True) for a bad reading:
        one not finite or out of range, checked on the raw reading before it enters the sensor
        chain (whose low-passes and delay line would carry it on)."""
        vehicle, theta, attitude = _reading_indices(self.sim.measurement)
        # (array methods, not np.all: this runs every sample and the wrappers cost more than the test)
        ok = m.size == self.sim.measurement.size and bool(np.isfinite(m).all())
        if ok:
            ok = bool((np.abs(m[vehicle]) <= self.settings.max_accel).all()
                      and (np.abs(m[theta] - self.theta_op) <= math.pi).all()
                      and (np.abs(m[attitude]) <= math.pi / 2).all())
        vals = None
        if ok:
            try:
                out = self.frontend(self.c, m, self.P)
                vals = {k: np.asarray(v).ravel() for k, v in zip(_FRONT_OUT, out)}
            except Exception:
                vals = None
            ok = vals is not None and bool(np.isfinite(np.concatenate(list(vals.values()))).all())
        if ok:
            self._last = vals
            return vals, False
        return self._last, True

    def step(self, m: np.ndarray, ref: np.ndarray | None = None, tau_ff: np.ndarray | None = None,
             ref_rate: np.ndarray | None = None) -> MpcStep:
        """The torque for the reading ``m`` (never raises; see the module docstring).

        ``ref`` [rad] the joint set point of this sample (None: the parameters' ``thd``), moving at
        ``ref_rate`` [rad/s] over the horizon (the state reference of the QP; None: at rest);
        ``tau_ff`` [N m] a feed-forward torque added to the gravity compensation (the cooperative
        master's expected wrench through ``J^T``), inside the same limits."""
        if ref is not None:
            self.ref = np.asarray(ref, dtype=float).ravel()
        self._ref_rate = None if ref_rate is None else np.asarray(ref_rate, dtype=float).ravel()
        self._tau_ff = None if tau_ff is None else np.asarray(tau_ff, dtype=float).ravel()
        t0 = time.perf_counter()
        vals, bad = self._read(np.asarray(m, dtype=float))
        if vals is None:
            tau = np.clip(self.sim.dyn.G_fn(np.r_[np.zeros(N_VEHICLE), self.theta_op]).full().ravel()[N_VEHICLE:],
                          -self.tlim, self.tlim)
            return self._finish(tau, -2, time.perf_counter() - t0, True, True, None)
        if not bad:
            self.c = vals["c_next"]
        sm = self.scaled
        e = vals["theta"] - self.ref
        x0 = np.concatenate([e, vals["w"], self.z]) / sm.sx
        dd = self.preview.update(vals["dd"] if not bad else np.full(N_VEHICLE, np.nan))
        fvd = vals["fvd"] if self.settings.preview != "none" else np.zeros(self.n)
        d = np.hstack([dd, np.repeat(fvd[None, :], dd.shape[0], axis=0)])   # f_v d held
        Gc = vals["Gc"] if self._tau_ff is None else vals["Gc"] + self._tau_ff
        big = 1e6 if not self.settings.constrained else 1.0
        # (a never-binding limit, 10^12 N m, is no bound: at most BIG in scaled units)
        u_lo = np.maximum((-big * self.tlim - Gc) / sm.su, -BIG)
        u_hi = np.minimum((big * self.tlim - Gc) / sm.su, BIG)
        N = self.settings.horizon
        u_ref = self._feedforward(vals["Fv"].reshape(N_VEHICLE, self.n).T, d, Gc)
        ns = sm.model.sizes[3]
        v = QpVectors(x0=x0, d=d, r=self._state_reference(N, x0.size), u_prev=self.u_prev / sm.su, u_lo=u_lo, u_hi=u_hi,
                      lo=-np.ones((N, ns)), hi=np.ones((N, ns)), u_ref=u_ref / sm.su)
        try:
            # a state that has left the model's range overflows the prediction: a non-finite
            # answer, the fallback below (not a warning on the command's stderr)
            with np.errstate(over="ignore", invalid="ignore"):
                U, status, solve_s = self.solver.solve(v)
            iterations = int(getattr(self.solver, "iterations", 0))
        except Exception:       # a solver's own wrapper failing: the fallback, never an exception
            U, status, solve_s, iterations = np.full((1, self.n), np.nan), -3, 0.0, 0
        fallback = status not in SOLVED or not np.all(np.isfinite(U))
        if not fallback:
            plan = list(U * sm.su)
            self._plan = plan[1:]
            u = plan[0]
        else:
            u = self._plan.pop(0) if self._plan else np.zeros(self.n)
        tau = np.clip(Gc + u, -self.tlim, self.tlim)
        # conditional integration (anti-windup): the integral stops while a torque is at its limit
        if not bad and np.all(np.abs(tau) < self.tlim * (1 - 1e-9)):
            self.z = backward_euler_integral(self.z, e, self.T)
        return self._finish(tau, status, solve_s, fallback, bad, None if fallback else U * sm.su, iterations)

    def _state_reference(self, N: int, nx: int) -> np.ndarray:
        """(N, nx) scaled: zero, or the set point moving at ``ref_rate`` (the error to the present
        set point grows by ``ref_rate T`` a sample, the rate is ``ref_rate``)."""
        r = np.zeros((N, nx))
        if self._ref_rate is not None:
            n = self.n
            r[:, :n] = np.outer(self.T * np.arange(1, N + 1), self._ref_rate)
            r[:, n:2 * n] = self._ref_rate
            r /= self.scaled.sx[None, :]
        return r

    def _feedforward(self, Fv: np.ndarray, d: np.ndarray, Gc: np.ndarray) -> np.ndarray:
        """The input reference (Nb, n) [N m]: the torque ``F_v dd_k + f_v d`` that cancels the
        previewed vehicle motion (DDC's terms of Eq. 16 along the horizon), block-averaged, scaled down
        as a whole by ``alpha <= 1`` where it would exceed the torque left beside the gravity
        compensation (a disturbance the actuators cannot cancel is not chased: at 100 Hz in
        Table 2 it asks for about a thousand times the limits). ``alpha`` is kept in
        :attr:`feedforward_scale`."""
        ff = d[:, :N_VEHICLE] @ Fv.T + d[:, N_VEHICLE:]
        blocks = np.zeros((self.structure.nb, self.n))
        np.add.at(blocks, self.structure.b_of_k, ff)
        blocks /= self.structure.block_counts[:, None]
        room = np.maximum(self.tlim - np.abs(Gc), 0.0)
        peak = np.max(np.abs(blocks), axis=0)
        alpha = float(np.min(np.where(peak > 0, np.minimum(1.0, self.settings.feedforward_room * room
                                                              / np.maximum(peak, 1e-300)), 1.0)))
        self.feedforward_scale = alpha
        return alpha * blocks

    def _finish(self, tau, status, solve_s, fallback, bad, plan, iterations: int = 0) -> MpcStep:
        self.c[self.sim.controller_state.slices["taup"]] = tau
        Gc = self._last["Gc"] if self._last is not None else tau
        if self._tau_ff is not None and self._last is not None:
            Gc = Gc + self._tau_ff
        self.u_prev = tau - Gc
        return MpcStep(tau=tau, status=int(status), solve_s=float(solve_s), fallback=bool(fallback),
                       bad_measurement=bool(bad), u_plan=plan, iterations=int(iterations))


_FRONT_OUT = ("c_next", "theta", "w", "dd", "Gc", "Fv", "fvd")


@lru_cache(maxsize=32)
def _reading_indices(layout) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where a reading holds the vehicle's motion (accelerations, rates, velocity: bounded by
    ``max_accel``), the joint angles and the attitude (pitch, roll), as index arrays."""
    def at(*names):
        return np.concatenate([np.arange(layout.slices[k].start, layout.slices[k].stop) for k in names])
    return (at("accel", "gyro", "accel_true", "rate_true", "ang_accel", "velocity"), at("theta"),
            at("pitch", "roll"))


_FRONTENDS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _shared_frontend(sim):
    """:func:`_frontend` of ``sim``, built once per simulator and called without DM conversions
    (:func:`linmodel.buffered.buffered`, the same numbers): the controller calls it every sample."""
    fn = _FRONTENDS.get(sim)
    if fn is None:
        fn = _FRONTENDS[sim] = buffered(_frontend(sim))
    return fn


def _frontend(sim) -> ca.Function:
    """``(c, m, P) -> (c_next, theta, w, dd, Gc, Fv, fvd)``: the sampled controller's sensor chain
    (:func:`design.simulation.controller.sampled_sensors`, the encoder, the angular-acceleration
    estimator, the PID's filtered rate), the gravity compensation at the measured pose and
    ``F_v = H[arm, vehicle]`` there (Eq. 3; column-major) and DDC's velocity term
    ``f_v d = C[arm, vehicle] d`` [N m] at the measured vehicle velocity; ``c``
    in the simulator's controller layout (its ``z`` and ``taup`` are not the MPC's and pass
    through unchanged)."""
    cm, lay = sim.model, sim.controller_state
    c, m = ca.SX.sym("c", lay.size), ca.SX.sym("m", sim.measurement.size)
    P = ca.SX.sym("P", sim.parameters.size)
    p, cs, ms = sim.parameters.split(P), lay.split(c), sim.measurement.split(m)
    T = cm.T
    u = CHANNELS.join(accel=ms["accel"], rate=ms["gyro"], pitch=ms["pitch"], roll=ms["roll"])
    a_lp, b_lp = tustin_lowpass(channel_time_constants(p), T)
    meas, nxt = sampled_sensors(cm, p, cs, ms, u, (a_lp, b_lp))
    theta = select(p, ms["theta"], encoder(p, ms["theta"]))
    a_f, b_f = tustin_derivative(p["tauf"], T)
    w = a_f * cs["w"] + b_f * (theta - cs["thp"])
    dd, est_next = estimate(cm, p, meas.dd, cs["est"])
    gatt = p["gatt"]
    Gc = gatt * gravity_torque(cm, p, theta, meas.pitch, meas.roll) + (1 - gatt) * gravity_torque(cm, p, theta, 0.0, 0.0)
    parts = dict(cs)
    parts.update(nxt, w=w, thp=theta, est=est_next)
    qhat = ca.vertcat(0.0, 0.0, gatt * meas.pitch, theta)
    Fv = cm.dyn.H_fn(qhat)[N_VEHICLE:, :N_VEHICLE]
    fvd = cm.dyn.C_fn(qhat, ca.vertcat(meas.d, w))[N_VEHICLE:, :N_VEHICLE] @ meas.d
    return ca.Function("mpc_frontend", [c, m, P], [lay.join(**parts), theta, w, dd, Gc, ca.vec(Fv), fvd],
                       ["c", "m", "P"], list(_FRONT_OUT))
