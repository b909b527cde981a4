"""The cooperative insertion with the MPC (:mod:`design.mpc`) as the master's joint controller.

The chain is stepped sample by sample as for a compiled export (:class:`design.cooperative.
chain_loop.ChainLoop`): the chain's readings, set points and master/slave terms of Fig. 12, then
each robot's joint controller, then the plant. Here

- the master (A) runs :class:`design.mpc.MpcController` on its readings: the set point ``ref`` of
  the planner moving at its planned rate ``thd_rateA`` (the QP's state reference over the
  horizon), the expected wrench ``-J^T F_expected`` added to the gravity compensation (the PID's
  set-point-rate term ``kd thd_rate`` of ``tau_ff`` is the PID's, left out), the torque limits
  hard. Its prediction model is the arm on a prescribed vehicle (:func:`design.mpc.arm_model`):
  the master's measured vehicle motion is the previewed disturbance, the grasp's unmodelled
  wrench is taken up by the integral; the model is refreshed when the set point has moved
  ``refresh_rad`` from its operating point;
- the slave (B) runs the package's sampled controller (:func:`design.simulation.controller.
  sampled_step`, the force-controlled role as in the fused step).

Both follow :meth:`ChainLoop.use`'s interface. Every MPC step is kept (:attr:`MpcMaster.steps`).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..mpc import MpcController, MpcSettings
from ..simulation.controller import sampled_step
from ..simulation.simulator import simulator
from .chain import ChainModel

__all__ = ["MpcMaster", "SampledJoint", "MpcMasterStats", "COOPERATIVE_MPC"]

#: The MPC's tuning as the cooperative master: as soft as the package's PID. The unconstrained law
#: (:func:`design.mpc.linear_mpc` on the paper's robot at the start pose) has position gains of
#: 66/27/12 N m/rad on the diagonal (the PID's kp: 80/110/150), rate gains 39/12/4.5 N m s/rad
#: (kd: 7/6/9), integral gains 12/5/3 N m/(rad s) and keeps 8 % of its last input (the increment
#: weight). With the Table 2 tuning (:class:`design.mpc.MpcSettings`'s defaults) the master's torque
#: steps, about 38 N m a sample on joint 1 at rest through encoder quantisation, shook the segment
#: (6 N at rest in the wrist-sensed wrench, the planner's contact threshold 1 N); the former
#: cooperative tuning (tip 1e-4, torque 1, increment 100, integral 0.1: position gains
#: 1957/831/402, integral 10,807/5,728/3,085, 80 % of the last input kept) rang at the descent's
#: set-point ramp (joint 2 at twice the PID's rate, the segment at 1 m/s^2): 2.2 N at 5.54 s, a
#: contact detected before any contact. With this one the wrench stays below 0.52 N before the
#: first contact (the PID: 0.80 N).
COOPERATIVE_MPC = MpcSettings(tip_weight=1e-8, joint_weight=1e-8, integral_weight=1e-12, torque_weight=1.0,
                              increment_weight=0.1)


class SampledJoint:
    """The package's joint controller (:func:`design.simulation.controller.sampled_step` of the
    chain's free-vehicle controller model) as one Function ``(c, m, ref, tau_ff, P) -> (tau,
    c_next)``, one sample a call."""

    def __init__(self, model: ChainModel):
        _, ctrl, _ = model.parts
        lay, ml, pl = model.joint, ctrl.measurement, ctrl.parameters
        n = ctrl.robot.n
        c, m = ca.SX.sym("c", lay.size), ca.SX.sym("m", ml.size)
        ref, ff, P = ca.SX.sym("ref", n), ca.SX.sym("tau_ff", n), ca.SX.sym("P", pl.size)
        tau, _, c_next = sampled_step(model.controller, pl.split(P), lay.split(c), ml.split(m), ref, ff)
        self.fn = ca.Function("coop_joint_step", [c, m, ref, ff, P], [tau, lay.join(**c_next)])
        z = np.zeros
        self.x, self.m, self.ref, self.tau_ff, self.tau = z(lay.size), z(ml.size), z(n), z(n), z(n)
        self.P = z(pl.size)

    def load_parameters(self, side, P_robot: np.ndarray) -> None:
        """The robot's controller parameters (:func:`design.simulation.parameters.parameter_layout`)."""
        self.P = np.asarray(P_robot, dtype=float)

    def step(self) -> int:
        """One sample: ``tau`` and the next state ``x`` from ``x``, ``m``, ``ref``, ``tau_ff``; status 0."""
        tau, c_next = self.fn(self.x, self.m, self.ref, self.tau_ff, self.P)
        self.tau[:] = np.asarray(tau).ravel()
        self.x[:] = np.asarray(c_next).ravel()
        return 0


@dataclass
class MpcMasterStats:
    """The master MPC over a run: per-sample torques [N m], solve times [s], statuses and the
    solver's iteration counts, the fallbacks, bad readings and operating-point refreshes."""

    tau: np.ndarray
    solve_s: np.ndarray
    status: np.ndarray
    fallbacks: int
    bad_measurements: int
    refreshes: int
    iterations: np.ndarray | None = None

    def summary(self, torque_limit: np.ndarray | None) -> dict:
        """The ``ddc insert --controller mpc --json`` entry of one run (``torque_limit`` None: the
        robot file gives none, so every torque is within it)."""
        s = self.solve_s * 1e6
        peak = np.max(np.abs(self.tau), axis=0)
        within = torque_limit is None or bool(np.all(np.abs(self.tau) <= np.asarray(torque_limit) * (1 + 1e-12)))
        return {"peak_torque_nm": [float(v) for v in peak],
                "torque_limit_nm": None if torque_limit is None else [float(v) for v in torque_limit],
                "within_limits": within,
                "solve_us_median": float(np.median(s)), "solve_us_p99": float(np.percentile(s, 99)),
                "iterations_median": float(np.median(self.iterations)) if self.iterations is not None else None,
                "fallbacks": int(self.fallbacks), "bad_measurements": int(self.bad_measurements),
                "refreshes": int(self.refreshes)}


class MpcMaster:
    """The master's MPC in :meth:`ChainLoop.use`'s interface (module docstring). ``settings``: the
    MPC's; ``refresh_rad`` [rad]: the set point's move from the operating point that rebuilds the
    prediction model."""

    def __init__(self, model: ChainModel, settings: MpcSettings | None = None, refresh_rad: float = 0.05,
                 substeps: int = 2):
        _, ctrl, _ = model.parts
        robot = ctrl.robot
        self.settings, self.refresh_rad = settings or COOPERATIVE_MPC, refresh_rad
        # layouts and sensor chain of a free-vehicle controller (the chain's), model on a prescribed one
        self.sim = simulator(robot, "free", True, substeps, jit=False, substeps_key="[run] substeps")
        self.model_sim = simulator(robot, "prescribed", True, substeps)
        if list(self.sim.controller_state.parts) != list(model.joint.parts):
            raise ValueError(f"the MPC's controller state {list(self.sim.controller_state.parts)} is not the "
                             f"chain's {list(model.joint.parts)}")
        n, z = robot.n, np.zeros
        self.x, self.m = z(model.joint.size), z(ctrl.measurement.size)
        self.ref, self.tau_ff, self.tau = z(n), z(n), z(n)
        self.rate, self.kd = z(n), z(n)
        self.mpc: MpcController | None = None
        self.steps: list = []
        self.refreshes = 0

    def load_parameters(self, side, P_robot: np.ndarray) -> None:
        """The robot's controller parameters; the MPC is built at the next sample from them."""
        self.P = np.asarray(P_robot, dtype=float)
        self.kd = np.asarray(self.sim.parameters.split(self.P)["kd"], dtype=float).ravel()
        self.mpc = None

    def start_interval(self, pc: dict) -> None:
        """The planner's interval: the set point's rate (the QP's reference)."""
        self.rate = np.asarray(pc["thd_rateA"], dtype=float).ravel()

    def step(self) -> int:
        """One sample (never fails: the MPC's own fallback; status 0 to the loop)."""
        if self.mpc is None:
            self.mpc = MpcController(self.sim, self.P, self.settings, theta_op=self.ref.copy(),
                                     model_sim=self.model_sim)
            self.mpc.reset(self.x)
        elif np.max(np.abs(self.ref - self.mpc.theta_op)) > self.refresh_rad:
            self.mpc.theta_op = self.ref.copy()
            self.mpc.refresh(self.mpc.theta_op)
            self.refreshes += 1
        self.mpc.c = self.x.copy()
        r = self.mpc.step(self.m, ref=self.ref, tau_ff=self.tau_ff - self.kd * self.rate, ref_rate=self.rate)
        self.steps.append(r)
        self.tau[:] = r.tau
        self.x[:] = self.mpc.c
        return 0

    def stats(self) -> MpcMasterStats:
        """What the MPC did over the run so far."""
        st = self.steps
        return MpcMasterStats(tau=np.array([s.tau for s in st]), solve_s=np.array([s.solve_s for s in st]),
                              status=np.array([s.status for s in st]), fallbacks=sum(s.fallback for s in st),
                              bad_measurements=sum(s.bad_measurement for s in st), refreshes=self.refreshes,
                              iterations=np.array([s.iterations for s in st], dtype=int))
