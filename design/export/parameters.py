"""What the exported controller keeps of the simulator's parameter vector, and what it bakes in.

The sampled controller ``controller_step(c, m, ref, P) -> (c_next, tau, sat)`` of
:class:`design.simulation.period_map.PeriodMap` (paper Eq. 16 with the sensor chain, Table 1's
gains) reads a parameter vector ``P`` laid out for the whole simulation: base motion, sensor
biases and the set-point are the simulator's, never read by the controller. The export keeps

- **in a parameter struct** (``ddc_parameters``, filled by ``ddc_init`` with the design's values,
  changeable between steps): every part of ``P`` the step reads, found from the Function's own
  dependency structure (gains ``kp``, ``kd``, ``ki`` [N m/rad, N m s/rad, N m/(rad s)], the
  derivative filter ``tauf`` [s], the torque limits ``tlim`` [N m], the sensors' bandwidths
  ``abw``, ``gbw`` [Hz], the encoder step ``enc`` [rad], the attitude predictor's horizon ``tlat``
  [s], the DDC switches and the DDC model's payload ``m_model`` [kg]);
- **baked in**: the robot's dynamics (the CasADi expressions of Eqs. 2-7, the DDC's model), the
  sample period, the sensor delay in whole samples, the tracking filter's matrices, and the
  ``ideal``-sensors switch (:data:`BAKED`). Baking ``ideal`` removes the true-signal channels from
  the measurement: a deployed controller reads only its encoders, accelerometer, gyro and
  attitude (:meth:`ControllerExport.measurement`).

Both are from the same Function: the exported step is ``controller_step`` with the baked values
substituted (SX constant folding), never a second controller.
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass

import casadi as ca
import numpy as np

import linmodel
from linmodel import Layout

from ..simulation.controller import sampled_rest_state
from ..simulation.motion import BaseMotion
from ..simulation.options import SimulationOptions
from ..simulation.plant import VehicleSignals
from ..simulation.simulator import Simulator

__all__ = ["BAKED", "ControllerExport", "ExportMismatch", "controller_export", "robot_fingerprint"]

#: Parts of the simulator's parameter vector baked into the export (the rest that the step reads
#: goes into the parameter struct).
BAKED = ("ideal",)


class ExportMismatch(ValueError):
    """An export used for a run it was not made for (robot, vehicle mode or a baked parameter)."""


def robot_fingerprint(robot: linmodel.Robot) -> str:
    """SHA-256 of the robot file without its nominal pose (the set-point is an input of the step,
    everything else of the file may be baked into the controller)."""
    text = linmodel.robot_to_toml(dataclasses.replace(robot, nominal=linmodel.Nominal()))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _used_parts(layout: Layout, symbol: ca.SX, outputs: ca.SX) -> list[tuple[str, int]]:
    """The parts of ``layout`` (of which ``symbol`` is the vector) that ``outputs`` depends on."""
    used = []
    for name, size in layout.parts:
        sl = layout.slices[name]
        if size and any(ca.depends_on(outputs, symbol[i]) for i in range(sl.start, sl.stop)):
            used.append((name, size))
    return used


@dataclass(frozen=True)
class ControllerExport:
    """The controller step of one robot and vehicle mode, reduced for deployment.

    ``step(c, m, ref, p, tau_ff) -> (c_next, tau, sat)``: ``c`` the controller state
    (:attr:`state`), ``m`` the readings the step uses (:attr:`measurement`), ``ref`` the joint
    set-point [rad], ``p`` the parameter struct (:attr:`parameters`, design values
    :attr:`defaults`), ``tau_ff`` a feed-forward torque [N m] added before the DDC and the limits
    (``controller_step_ff``; zero: ``controller_step``);
    ``rest(m, p) -> c``: the state at rest at the readings ``m`` (the simulator's
    ``sampled_rest_state``: every filter settled on them, the gravity compensation at the measured
    pose held, the integrals zero; ``ddc_reset``);
    ``rest_state`` the state ``ddc_init`` sets (every filter settled at the nominal pose, vehicle
    at rest); ``baked`` the values of :data:`BAKED`; ``full_parameters``, ``full_measurement`` the
    simulator's layouts these are cut from (by name: :class:`design.export.CompiledController`
    fills the struct from a run's ``P`` and refuses one that differs from a baked value).
    """

    robot: linmodel.Robot
    vehicle: str
    step: ca.Function
    rest: ca.Function
    state: Layout
    measurement: Layout
    parameters: Layout
    defaults: np.ndarray
    rest_state: np.ndarray
    baked: dict[str, float]
    full_parameters: Layout
    full_measurement: Layout

    @property
    def n(self) -> int:
        return self.robot.n

    @property
    def sample_rate_hz(self) -> float:
        return float(self.robot.controller.sample_rate_hz)

    @property
    def fingerprint(self) -> str:
        return robot_fingerprint(self.robot)


def controller_export(robot: linmodel.Robot, vehicle: str = "free",
                      simulator: Simulator | None = None) -> ControllerExport:
    """The deployable form of the sampled controller of ``robot`` on a ``vehicle`` ("free": on its
    suspension, the reaction-aware DDC; "prescribed": a vehicle whose motion is imposed, Eq. 16
    as printed), built from the simulator's ``controller_step`` (``simulator``: reuse one)."""
    sim = (simulator if simulator is not None
           else Simulator(robot, vehicle, sampled=True, jit=False, substeps_key=None))   # nothing integrated
    if sim.vehicle != vehicle or not sim.sampled or sim.robot != robot:
        raise ValueError(f"the simulator must be of this robot, sampled, on a {vehicle} vehicle (got {sim.vehicle})")
    period = sim._period_map()
    full_p, full_m, state = period.parameters, period.measurement, period.controller_state
    options = SimulationOptions()
    P0 = sim.params(BaseMotion(), options)
    c, m = ca.SX.sym("c", state.size), ca.SX.sym("m", full_m.size)
    ref, P = ca.SX.sym("ref", robot.n), ca.SX.sym("P", full_p.size)
    p0 = full_p.split(P0)
    baked = {k: float(p0[k][0]) for k in BAKED}
    P_baked = full_p.join(**{k: (ca.DM(p0[k]) if k in baked else P[full_p.slices[k]]) for k in full_p.slices})
    outs = period.controller_step(c, m, ref, P_baked)
    every = ca.vertcat(*outs)
    params = Layout([(k, s) for k, s in _used_parts(full_p, P, every) if k not in baked])
    meas = Layout(_used_parts(full_m, m, every))
    p_red, m_red = ca.SX.sym("p", params.size), ca.SX.sym("m", meas.size)
    # the unused entries of P and m are zeros: the step does not depend on them
    P_in = ca.substitute(P_baked, P, full_p.join(symbolic=True, **params.split(p_red)))
    m_in = full_m.join(symbolic=True, **meas.split(m_red))
    tau_ff = ca.SX.sym("tau_ff", robot.n)
    step = ca.Function("ddc_casadi_step", [c, m_red, ref, p_red, tau_ff],
                       list(period.controller_step_ff(c, m_in, ref, P_in, tau_ff)),
                       ["c", "m", "ref", "p", "tau_ff"], ["c_next", "tau", "sat"])
    rest_fn = _rest_function(period, m_red, p_red, full_m.split(m_in), full_p.split(P_in))
    X0 = sim.initial_state(BaseMotion(), options)
    rest = sim.state.split(X0)["c"]
    defaults = params.join(**{k: p0[k] for k in params.slices})
    return ControllerExport(robot=robot, vehicle=vehicle, step=step, rest=rest_fn, state=state, measurement=meas, parameters=params,
                            defaults=defaults, rest_state=np.asarray(rest, dtype=float), baked=baked,
                            full_parameters=full_p, full_measurement=full_m)


def _rest_function(period, m_red: ca.SX, p_red: ca.SX, m: dict, p: dict) -> ca.Function:
    """``(m, p) -> c``: :func:`design.simulation.controller.sampled_rest_state` at the readings
    ``m`` taken as the vehicle's motion (no noise; the readings carry their biases, so none is
    added), the vehicle at rest, the integrals zero."""
    n = period.model.n
    sig = VehicleSignals(accel=m["accel"], rate=m["gyro"], pitch=m["pitch"], roll=m["roll"],
                         ang_accel=ca.SX.zeros(1), velocity=ca.SX.zeros(2))
    c = {"z": ca.SX.zeros(n), "taup": ca.SX.sym("taup", n)}   # the readings do not depend on the torque
    c0 = sampled_rest_state(period.model, p, c, sig, m["theta"])
    return ca.Function("ddc_casadi_rest", [m_red, p_red], [period.controller_state.join(symbolic=True, **c0)],
                       ["m", "p"], ["c"])
