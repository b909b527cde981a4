"""Closed-loop linear models from vehicle motion to end-effector error, with and without DDC.

The loop (Fig. 2, Eqs. 15-16) is built with ``control.interconnect`` from named blocks,
connected by signal name, so any block can be swapped for one with the same signal names:

- ``plant``: :attr:`linmodel.Linearisation.arm`, the arm rows of Eq. 2 linearised with the
  vehicle motion prescribed. Inputs ``tau1..n``, ``x_v, y_v, theta_v``, ``xv_dot, ...``,
  ``xv_ddot, ...``; outputs ``theta1..n`` and the end-effector errors.
- ``sensors``: :func:`design.blocks.sensors.sensor_block` (vehicle motion -> ``*_meas``).
- ``controller``: :func:`design.blocks.pid.pid_block` (``theta*``, ``theta_v_meas`` -> ``tau_fb*``).
- ``ddc``: :func:`design.blocks.ddc.ddc_block` (measured motion -> ``tau_ff*``).
- ``torque_sum``: ``tau = tau_fb + tau_ff`` (without DDC: ``tau = tau_fb``).

Vehicle position inputs. The plant needs the vehicle's acceleration, so the response to
a position ``d`` alone is ``G(s) = G_p(s) + s G_v(s) + s^2 G_a(s)`` (position, rate and
acceleration channels of the interconnection, :attr:`ClosedLoop.motion`). It is realised
exactly, on the same states, by :func:`from_derivative_inputs`
(``B = B_p + A B_v + A^2 B_a``, ``D = D_p + C B_v + C A B_a``; valid when ``D_v = D_a = 0``
and ``C B_a = 0``, which holds because the errors are outputs of a mechanical plant of
relative degree two). The states of :attr:`ClosedLoop.ss` are therefore those of the
interconnection shifted by a combination of the vehicle motion.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import control as ct
import numpy as np

import linmodel
from linmodel.linearise import (ERRORS, VEHICLE, VEHICLE_DDOT, VEHICLE_DOT, Linearisation,
                                joint_names, linearise, torque_names)

from ..blocks.ddc import ddc_block
from ..blocks.pid import GravityMode, PIDGains, pid_block
from ..blocks.sensors import SensorModel, sensor_block

__all__ = ["Blocks", "ClosedLoop", "default_blocks", "closed_loop", "closed_loops",
           "from_derivative_inputs", "joint_loop", "MOTION_INPUTS", "motion_interconnection",
           "joint_loop_interconnection"]

#: Inputs of :attr:`ClosedLoop.motion`: the vehicle's position, rate and acceleration.
MOTION_INPUTS = VEHICLE + VEHICLE_DOT + VEHICLE_DDOT


@dataclass(frozen=True)
class Blocks:
    """The named blocks of the loop; swap one with ``blocks.replace(ddc=my_block)``."""

    plant: ct.StateSpace
    controller: ct.StateSpace
    ddc: ct.StateSpace
    sensors: ct.StateSpace
    n: int
    linearisation: Linearisation | None = None
    sensor_model: SensorModel | None = None
    notes: dict = field(default_factory=dict)

    def replace(self, **blocks: ct.StateSpace) -> "Blocks":
        return replace(self, **blocks)


@dataclass(frozen=True)
class ClosedLoop:
    """A closed loop: ``motion`` (9 inputs, ``MOTION_INPUTS``) and ``ss`` (inputs ``x_v, y_v, theta_v``).

    Outputs of both: ``x_err_vehicle, y_err_vehicle, x_err_world, y_err_world`` [m] and
    ``theta1..n`` [rad], deviations from the operating point.
    """

    motion: ct.StateSpace
    ss: ct.StateSpace
    with_ddc: bool
    blocks: Blocks

    def response(self, frequencies_hz) -> np.ndarray:
        """Complex response from ``x_v, y_v, theta_v`` at frequencies [Hz], (outputs, 3, freqs).

        Evaluated as ``G_p + s G_v + s^2 G_a`` on :attr:`motion` (accurate to ~1e-13 of the
        largest gain); :attr:`ss` gives the same to ~1e-8 (its ``A^2 B`` columns mix the
        sensors' fast poles, ~5e3 rad/s, with the loop's slow ones).
        """
        w = 2 * np.pi * np.asarray(frequencies_hz, dtype=float)
        m = self.motion
        G = np.asarray(m.frequency_response(w).complex).reshape(m.noutputs, m.ninputs, w.size)
        s = 1j * w
        k = len(VEHICLE)
        return G[:, :k] + s * G[:, k:2 * k] + s**2 * G[:, 2 * k:3 * k]


def default_blocks(robot: linmodel.Robot, dynamics: linmodel.Dynamics | None = None, *,
                   q_e: np.ndarray | None = None, sensors: SensorModel | None = None,
                   ideal_sensors: bool | None = None, model_payload: float | None = None,
                   gravity: GravityMode = "measured", pade_order: int = 3,
                   linearisation: Linearisation | None = None) -> Blocks:
    """The package's blocks for ``robot`` about ``q_e`` (default: vehicle at rest, nominal pose).

    Parameters
    ----------
    sensors : the sensor assumptions (default: ``robot.sensors``; ``ideal_sensors``
        overrides the file's ``ideal`` flag).
    model_payload : the payload mass [kg] of the DDC's internal model (default: the
        robot's own, an exact model). The plant and the gravity compensation keep the
        true robot.
    gravity : gravity compensation from the measured attitude, the nominal attitude, or none.
    linearisation : reuse a linearisation of ``robot`` (skips one derivation).
    """
    lin = linearisation
    if lin is None:
        dyn = dynamics or linmodel.derive(robot)
        lin = linearise(dyn, dyn.rest_state() if q_e is None else q_e)
    if model_payload is None or float(model_payload) == robot.payload.mass:
        model = lin
    else:
        mdyn = linmodel.derive(robot.with_payload(model_payload))
        model = linearise(mdyn, lin.q_e, lin.qd_e)
    sm = sensors or SensorModel.from_robot(robot, ideal=ideal_sensors, pade_order=pade_order)
    return Blocks(plant=lin.arm, controller=pid_block(PIDGains.from_robot(robot), lin, gravity),
                  ddc=ddc_block(model), sensors=sensor_block(sm), n=lin.n, linearisation=lin,
                  sensor_model=sm, notes={"gravity": gravity,
                                          "model_payload": robot.payload.mass if model_payload is None
                                          else float(model_payload)})


def _torque_sum(n: int, with_ddc: bool) -> ct.StateSpace:
    I = np.eye(n)
    ins = torque_names(n, "tau_fb") + (torque_names(n, "tau_ff") if with_ddc else [])
    D = np.hstack([I, I]) if with_ddc else I
    return ct.ss(np.zeros((0, 0)), np.zeros((0, D.shape[1])), np.zeros((n, 0)), D,
                 name="torque_sum", inputs=ins, outputs=torque_names(n))


def from_derivative_inputs(sys: ct.StateSpace, positions: list[str], rates: list[str],
                           accels: list[str], names: list[str] | None = None) -> ct.StateSpace:
    """Exact realisation of ``G_p + s G_v + s^2 G_a`` with position inputs only.

    ``positions[k]``, ``rates[k]`` and ``accels[k]`` are the input names of one signal, its
    derivative and its second derivative (a name may be ``None``: that channel is absent).
    Returns a system on the same states with inputs ``names`` (default ``positions``):
    ``B = B_p + A B_v + A^2 B_a``, ``D = D_p + C B_v + C A B_a``.

    Raises
    ------
    ValueError
        If the response to the position is improper (``D_v``, ``D_a`` or ``C B_a`` nonzero).
    """
    A, B, C, D = (np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
    idx = {name: k for k, name in enumerate(sys.input_labels)}
    nx = A.shape[0]
    cols_B, cols_D = [], []
    scale = max(1.0, np.abs(C).max() * max(np.abs(B).max(), 1.0))
    for p, v, a in zip(positions, rates, accels):
        b = np.zeros(nx)
        dcol = np.zeros(C.shape[0])
        if p is not None:
            b = b + B[:, idx[p]]
            dcol = dcol + D[:, idx[p]]
        if v is not None:
            if np.abs(D[:, idx[v]]).max(initial=0) > 1e-12 * scale:
                raise ValueError(f"input {v!r} has a direct feedthrough: the response to {p!r} is improper")
            b = b + A @ B[:, idx[v]]
            dcol = dcol + C @ B[:, idx[v]]
        if a is not None:
            if (np.abs(D[:, idx[a]]).max(initial=0) > 1e-12 * scale
                    or np.abs(C @ B[:, idx[a]]).max(initial=0) > 1e-9 * scale):
                raise ValueError(f"input {a!r} reaches the outputs with relative degree < 2: "
                                 f"the response to {p!r} is improper")
            b = b + A @ (A @ B[:, idx[a]])
            dcol = dcol + C @ (A @ B[:, idx[a]])
        cols_B.append(b)
        cols_D.append(dcol)
    Bn = np.column_stack(cols_B) if cols_B else np.zeros((nx, 0))
    Dn = np.column_stack(cols_D) if cols_D else np.zeros((C.shape[0], 0))
    return ct.ss(A, Bn, C, Dn, name=f"{sys.name}_positions", states=list(sys.state_labels),
                 inputs=list(names or positions), outputs=list(sys.output_labels))


def motion_interconnection(blocks: Blocks, with_ddc: bool = True) -> ct.LinearICSystem:
    """The ``control.interconnect`` behind :attr:`ClosedLoop.motion` (its block list and maps)."""
    n = blocks.n
    syslist = [blocks.plant, blocks.sensors, blocks.controller, _torque_sum(n, with_ddc)]
    if with_ddc:
        syslist.append(blocks.ddc)
    outputs = list(ERRORS) + joint_names(n)
    return ct.interconnect(syslist, inplist=list(MOTION_INPUTS), outlist=outputs,
                           inputs=list(MOTION_INPUTS), outputs=outputs,
                           name="closed_loop_ddc" if with_ddc else "closed_loop", check_unused=False)


def closed_loop(blocks: Blocks, with_ddc: bool = True) -> ClosedLoop:
    """The closed loop of ``blocks`` (Eqs. 15-16), with or without the DDC feed-forward.

    Blocks are connected by signal name with ``control.interconnect``; the external
    inputs ``MOTION_INPUTS`` go to every block input of that name (plant and sensors).
    """
    motion = motion_interconnection(blocks, with_ddc)
    motion = ct.ss(motion.A, motion.B, motion.C, motion.D, name=motion.name,
                   states=list(motion.state_labels), inputs=list(motion.input_labels),
                   outputs=list(motion.output_labels))
    pos = from_derivative_inputs(motion, list(VEHICLE), list(VEHICLE_DOT), list(VEHICLE_DDOT))
    return ClosedLoop(motion=motion, ss=pos, with_ddc=with_ddc, blocks=blocks)


def closed_loops(robot: linmodel.Robot, **kwargs) -> dict[str, ClosedLoop]:
    """``{"without_ddc": ..., "with_ddc": ...}`` on the same blocks (``kwargs`` to :func:`default_blocks`)."""
    blocks = default_blocks(robot, **kwargs)
    return {"without_ddc": closed_loop(blocks, False), "with_ddc": closed_loop(blocks, True)}


def joint_loop_interconnection(blocks: Blocks, joint: int) -> ct.LinearICSystem:
    """The ``control.interconnect`` behind :func:`joint_loop` (before its sign: ``L = -sys``)."""
    n = blocks.n
    if not 0 <= joint < n:
        raise ValueError(f"joint must be in 0..{n - 1} (got {joint})")
    name = torque_names(n)[joint]
    plant = blocks.plant.copy()
    plant.update_names(inputs=["loop_in" if s == name else s for s in plant.input_labels])
    summ = _torque_sum(n, False)
    summ.update_names(outputs=["loop_out" if s == name else s for s in summ.output_labels])
    return ct.interconnect([plant, blocks.controller, summ], inplist=["loop_in"],
                           outlist=["loop_out"], inputs=["loop_in"], outputs=["loop_out"],
                           check_unused=False, name=f"loop_{name}")


def joint_loop(blocks: Blocks, joint: int) -> ct.StateSpace:
    """Loop transfer ``L_i(s)`` of joint ``joint`` (0-based), broken at the plant's torque input.

    The other joint loops stay closed; vehicle motion is zero, so the sensors and DDC (a
    feed-forward of the prescribed vehicle motion, outside the loop) do not enter. Sign: negative feedback, ``L = -tau_i,out / tau_i,in``,
    the convention of ``control.stability_margins`` (SISO, one loop at a time).
    """
    name = torque_names(blocks.n)[joint] if 0 <= joint < blocks.n else ""
    sys = joint_loop_interconnection(blocks, joint)
    return ct.ss(sys.A, sys.B, -sys.C, -sys.D, name=f"L_{name}", states=list(sys.state_labels),
                 inputs=[f"{name}_in"], outputs=[f"{name}_loop"])
