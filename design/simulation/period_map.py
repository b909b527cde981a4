"""One period of the sampled closed loop as three CasADi Functions, and the period map's exact Jacobian.

A control period of the sampled loop (paper Eqs. 2, 16; the torque held over the period ``T``) is
the composition of

- ``measure(x, tau_prev, t, noise, F, P) -> m``: what the sensors read from the plant state ``x``
  (:func:`design.simulation.controller.sensor_readings`: the joint angles before the encoder's
  quantiser, the accelerometer and gyro with noise and bias, the attitude, and the true signals that
  ideal sensors pass on). On a free vehicle the accelerometer reads the vehicle's acceleration
  under the torque ``tau_prev`` held over the last period and the tip force ``F``;
- ``controller_step(c, m, ref, P) -> (c_next, tau, sat)``: the whole sampled controller
  (:func:`design.simulation.controller.sampled_step`: encoder, sensor low-passes, delay line,
  differences, attitude predictor, angular-acceleration estimator, PID, gravity compensation, DDC,
  torque limits); ``ref`` the joint set-point [rad] (the simulator passes ``P["thd"]``;
  ``controller_step`` does not read ``P["thd"]``); ``controller_step_ff(c, m, ref, P, tau_ff)`` is
  the same with a feed-forward torque added before the DDC and the limits (the cooperative chain's
  master/slave terms);
- ``plant_step(x, tau, t, F, P) -> (x_next, power)``: RK4 sub-steps of Eq. 2 under the held
  ``tau``, a prescribed vehicle's part then set to the motion at ``t + T``; ``power`` [W] at every
  RK4 stage (four a sub-step) for the simulator's work integrals.

The simulator's period function calls these three (SX calls inline: one fused graph). The period
map's Jacobian with respect to the dynamic state ``d = (x, c)`` is composed from the Jacobians of the
three by the chain rule (:meth:`PeriodMap.jacobian`), far cheaper than the Jacobian of the fused
graph. It is exact where the map is smooth: the torque limits (``fmin``/``fmax``) pass the torque
through inside the limits; the encoder's quantiser (``floor``) has derivative zero, so linearise with
quantisation off (parameters with ``enc = 0``: ``SimulationOptions(quantise=False)``).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from linmodel import Layout, compile_function
from linmodel.buffered import evaluate_once
from linmodel.compile import stored_function

from .controller import NOISE, ControllerModel, measurement_layout, sampled_step, sensor_readings
from .plant import Plant, plant_parameters

__all__ = ["PeriodMap", "JacobianParts"]

#: The tip force on the robot, world axes: ``F_x, F_y`` [N], ``M_z`` [N m].
FORCE = Layout([("force", 2), ("moment", 1)])


@dataclass
class JacobianParts:
    """The Jacobians of the three Functions at ``K`` points, NumPy ``(K, rows, cols)``."""

    measure: np.ndarray      # d m / d (x, tau_prev)
    controller: np.ndarray   # d c_next / d (c, m)  (tau is c_next's part taup)
    plant: np.ndarray        # d x_next / d (x, tau)


class PeriodMap:
    """The three Functions of one sampled period and the exact Jacobian of their composition.

    ``plant`` and ``model`` as the simulator built them; ``parameters`` and ``controller_state``
    the layouts of ``P`` and ``c``; ``T`` the control period [s], ``substeps`` RK4 steps in it.
    Layouts: ``plant.state`` (``x``), ``controller_state`` (``c``), :attr:`measurement` (``m``),
    :attr:`noise` (``noise``), :attr:`force` (``F``), :attr:`dynamic` (``d = (x, c)`` by part).
    """

    def __init__(self, plant: Plant, model: ControllerModel, parameters: Layout, controller_state: Layout,
                 T: float, substeps: int):
        self.plant, self.model, self.T, self.substeps = plant, model, T, substeps
        self.parameters, self.controller_state = parameters, controller_state
        self.measurement, self.noise, self.force = measurement_layout(model.n), NOISE, FORCE
        self.dynamic = Layout([*plant.state.parts, *controller_state.parts])
        self.measure = self._measure()
        self.controller_step = self._controller_step()
        self.plant_step = self._plant_step()
        self._parts: ca.Function | None = None          # derived with CSE and stored
        self._plain_parts: ca.Function | None = None    # derived as it is (small grids)
        self._step_ff: ca.Function | None = None
        self._compiled_parts: ca.Function | None = None
        self._parts_key: str | None = None
        self._maps: dict[tuple[int, bool], ca.Function] = {}

    # -- the three Functions ----------------------------------------------------------------------
    def _measure(self) -> ca.Function:
        n, plant = self.model.n, self.plant
        x, tau = ca.SX.sym("x", plant.state.size), ca.SX.sym("tau_prev", n)
        t, noise, F = ca.SX.sym("t"), ca.SX.sym("noise", NOISE.size), ca.SX.sym("F", FORCE.size)
        P = ca.SX.sym("P", self.parameters.size)
        p = self.parameters.split(P)
        sig = plant.vehicle_signals(t, x, tau, F, plant_parameters(p))
        m = sensor_readings(sig, plant.joints(x), p, noise)
        return ca.Function("measure", [x, tau, t, noise, F, P], [m],
                           ["x", "tau_prev", "t", "noise", "F", "P"], ["m"])

    def _controller_step(self, feedforward: bool = False) -> ca.Function:
        """``controller_step(c, m, ref, P)``; with ``feedforward`` ``controller_step_ff(c, m, ref, P,
        tau_ff)``: the same controller with a feed-forward torque [N m] added to the PID's before
        the DDC and the limits (a task-level term such as an expected wrench through ``J^T``)."""
        n = self.model.n
        c, m = ca.SX.sym("c", self.controller_state.size), ca.SX.sym("m", self.measurement.size)
        ref, P, ff = ca.SX.sym("ref", n), ca.SX.sym("P", self.parameters.size), ca.SX.sym("tau_ff", n)
        tau, sat, c_next = sampled_step(self.model, self.parameters.split(P), self.controller_state.split(c),
                                        self.measurement.split(m), ref, ff if feedforward else None)
        ins, names = ([c, m, ref, P, ff], ["c", "m", "ref", "P", "tau_ff"]) if feedforward else ([c, m, ref, P],
                                                                                                 ["c", "m", "ref", "P"])
        return ca.Function("controller_step_ff" if feedforward else "controller_step", ins,
                           [self.controller_state.join(**c_next), tau, sat], names, ["c_next", "tau", "sat"])

    @property
    def controller_step_ff(self) -> ca.Function:
        """``controller_step_ff(c, m, ref, P, tau_ff) -> (c_next, tau, sat)`` (built on first use)."""
        if self._step_ff is None:
            self._step_ff = self._controller_step(feedforward=True)
        return self._step_ff

    def _plant_step(self) -> ca.Function:
        plant = self.plant
        x, tau = ca.SX.sym("x", plant.state.size), ca.SX.sym("tau", self.model.n)
        t, F, P = ca.SX.sym("t"), ca.SX.sym("F", FORCE.size), ca.SX.sym("P", self.parameters.size)
        pm = plant_parameters(self.parameters.split(P))
        xs, power = plant.hold(t, x, tau, F, pm, self.T / self.substeps, self.substeps)
        # common subexpressions shared: the RK4 stages repeat the trigonometry and products of the
        # dynamics (half the instructions; the simulator's period and the exported loop inline this)
        return ca.Function("plant_step", [x, tau, t, F, P], [plant.pin(t + self.T, xs, pm), power],
                           ["x", "tau", "t", "F", "P"], ["x_next", "power"], {"cse": True})

    # -- the Jacobian -----------------------------------------------------------------------------
    def _jacobian_parts(self, store: bool = False) -> ca.Function:
        """``(x, c, t, P) ->`` the three Jacobians of :class:`JacobianParts` at zero noise and
        tip force, each of one Function at its own operating point along the period.

        ``store`` (a large grid, compiled to C): with common subexpressions eliminated (a third
        fewer instructions, so a smaller C file and a faster evaluation; on an 8-link arm the
        elimination itself takes 20 s), derived once per machine and stored
        (:func:`linmodel.compile.stored_function`, keyed by the three Functions it
        differentiates). Otherwise (a small grid, CasADi's virtual machine): derived as it is, in
        seconds, never stored (on an 8-link arm 3-6 s, where loading the stored file takes 5 s and
        the file holds 400 MB)."""
        if store and self._parts_key is None:
            self._parts, self._parts_key = stored_function(
                "period_jacobian_parts", [self.measure, self.controller_step, self.plant_step,
                                          f"substeps={self.substeps} T={self.T!r}"],
                lambda: self._derive_jacobian_parts(cse=True), 0.0)
        if store:
            return self._parts
        # always this form in the virtual machine, whatever was built before: the two forms agree
        # to rounding, and a certificate's numbers must not depend on the order of the calls
        if self._plain_parts is None:
            self._plain_parts = self._derive_jacobian_parts(cse=False)
        return self._plain_parts

    def _derive_jacobian_parts(self, cse: bool) -> ca.Function:
        """The three Jacobians by CasADi's ``jacobian`` of :attr:`measure`, :attr:`controller_step`
        and the plant's variational equations, in one Function (``cse``: with the common
        subexpressions of the three, e.g. the dynamics at the measured pose, shared)."""
        n, nx = self.model.n, self.plant.state.size
        x, c = ca.SX.sym("x", nx), ca.SX.sym("c", self.controller_state.size)
        t, P = ca.SX.sym("t"), ca.SX.sym("P", self.parameters.size)
        tau_p, m = ca.SX.sym("tau_prev", n), ca.SX.sym("m", self.measurement.size)
        tau, z3 = ca.SX.sym("tau", n), ca.DM.zeros(3)
        ref = self.parameters.split(P)["thd"]
        m_out = self.measure(x, tau_p, t, z3, z3, P)
        c_next = self.controller_step(c, m, ref, P)[0]
        jm = ca.Function("jac_measure", [x, tau_p, t, P], [ca.jacobian(m_out, ca.vertcat(x, tau_p))])
        jc = ca.Function("jac_controller", [c, m, P], [ca.jacobian(c_next, ca.vertcat(c, m))])
        jp = ca.Function("jac_plant", [x, tau, t, P], [self._plant_jacobian(x, tau, t, P)])
        # the operating point of each: the readings, then the torque, along the period
        taup = self.controller_state.split(c)["taup"]
        m_at = self.measure(x, taup, t, z3, z3, P)
        tau_at = self.controller_step(c, m_at, ref, P)[1]
        # dense outputs: converting a sparse DM to NumPy costs more than evaluating it
        outs = [ca.densify(j) for j in (jm(x, taup, t, P), jc(c, m_at, P), jp(x, tau_at, t, P))]
        return ca.Function("period_jacobian_parts", [x, c, t, P], outs, {"cse": cse})

    def _plant_jacobian(self, x, tau, t, P) -> ca.SX:
        """``d x_next / d (x, tau)`` of ``plant_step`` at zero tip force (:meth:`Plant.hold_jacobian`)."""
        pm = plant_parameters(self.parameters.split(P))
        return self.plant.hold_jacobian(t, x, tau, ca.DM.zeros(FORCE.size), pm, self.T / self.substeps,
                                        self.substeps)

    def _batch(self, K: int, compiled: bool = False) -> ca.Function:
        """The three Jacobians mapped over ``K`` points; ``compiled``: through C (once per machine,
        cached by :func:`linmodel.compile_function`; the virtual machine where no compiler works),
        about five times faster to evaluate, worth it for a certificate's thousand points."""
        if (K, compiled) not in self._maps:
            fn = self._jacobian_parts(store=compiled)
            if compiled:
                if self._compiled_parts is None:
                    self._compiled_parts = compile_function(fn, ("-O1",), key=self._parts_key)
                fn = self._compiled_parts
            self._maps[(K, compiled)] = fn.map(K)
        return self._maps[(K, compiled)]

    def jacobian(self, x: np.ndarray, c: np.ndarray, P: np.ndarray, t: float = 0.0,
                 compiled: bool = False) -> np.ndarray:
        """The period map's Jacobian ``d d_next / d d`` (K, nd, nd), ``d = (x, c)`` laid out as
        :attr:`dynamic`, at ``K`` points: ``x`` (nx, K), ``c`` (nc, K), ``P`` (nP, K), at time ``t``
        [s] with zero noise and tip force. By the chain rule through ``measure``,
        ``controller_step`` and ``plant_step`` (module docstring); ``P`` must have ``enc = 0``."""
        return self.compose(self.jacobian_parts(x, c, P, t, compiled))

    def jacobian_parts(self, x: np.ndarray, c: np.ndarray, P: np.ndarray, t: float = 0.0,
                       compiled: bool = False) -> JacobianParts:
        """The Jacobians of the three Functions at ``K`` points (arguments as :meth:`jacobian`),
        each at its own operating point along the period."""
        K = x.shape[1]
        if np.any(self.parameters.split(P)["enc"] != 0):
            raise ValueError("the encoder's quantiser has derivative zero: linearise with quantisation off "
                             "(enc = 0, SimulationOptions(quantise=False))")
        outs = _evaluate(self._batch(K, compiled), [x, c, np.full((1, K), float(t)), P])
        return JacobianParts(*(o.reshape(K, -1, o.shape[1]).transpose(0, 2, 1) for o in outs))

    def compose(self, j: JacobianParts) -> np.ndarray:
        """``A = [[dx], [dc]]`` with ``dm = [m_x, m_tau E_taup]``, ``dc = [0, c_c] + c_m dm``,
        ``dtau = dc[taup]`` and ``dx = [x_x, 0] + x_tau dtau`` (batched over the first axis)."""
        K, nx, nc = j.measure.shape[0], self.plant.state.size, self.controller_state.size
        taup = self.controller_state.slices["taup"]
        dm = np.zeros((K, self.measurement.size, self.dynamic.size))
        dm[:, :, :nx] = j.measure[:, :, :nx]
        dm[:, :, nx + taup.start:nx + taup.stop] = j.measure[:, :, nx:]
        dc = j.controller[:, :, nc:] @ dm
        dc[:, :, nx:] += j.controller[:, :, :nc]
        dx = j.plant[:, :, nx:] @ dc[:, taup, :]
        dx[:, :, :nx] += j.plant[:, :, :nx]
        return np.concatenate([dx, dc], axis=1)


def _evaluate(fn: ca.Function, args: list[np.ndarray]) -> list[np.ndarray]:
    """``fn`` at NumPy arguments without ``DM`` conversions (:func:`linmodel.buffered.evaluate_once`:
    for a Jacobian's thousands of entries they cost more than the evaluation), each output returned
    as the transpose of its (rows, cols) value: (cols, rows), C-ordered."""
    return [out.reshape(fn.size_out(i)[::-1]) for i, out in enumerate(evaluate_once(fn, *args))]


class LastJacobians:
    """Newton's Jacobian callback: the period map's Jacobian parts at the points asked for,
    composed; the parts of each point's last evaluation kept (the loop's linearisation at the
    equilibrium, to within Newton's last step, without evaluating it once more)."""

    def __init__(self, period: "PeriodMap", state: Layout, P: np.ndarray, compiled: bool):
        self.period, self.state, self.P, self.compiled = period, state, P, compiled
        self.store: list[np.ndarray] | None = None
        self.seen = np.zeros(P.shape[1], dtype=bool)

    def __call__(self, X: np.ndarray, k: np.ndarray) -> np.ndarray:
        s = self.state.split(X)
        parts = self.period.jacobian_parts(s["x"], s["c"], self.P[:, k], 0.0, self.compiled)
        arrays = (parts.measure, parts.controller, parts.plant)
        if self.store is None:
            self.store = [np.zeros((self.P.shape[1],) + a.shape[1:]) for a in arrays]
        for dest, a in zip(self.store, arrays):
            dest[k] = a
        self.seen[k] = True
        return self.period.compose(parts)

    def parts(self):
        """:class:`JacobianParts` (K, ...) when every point was evaluated, else None."""
        if self.store is None or not self.seen.all():
            return None
        return JacobianParts(*self.store)
