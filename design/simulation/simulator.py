"""Nonlinear time-domain simulation under the sampled joint controller with DDC (paper Eqs. 2, 15, 16).

The plant (:mod:`design.simulation.plant`) is the full nonlinear model of :func:`linmodel.derive`
on a prescribed (Table 2) or a free (suspension) vehicle; the controller
(:mod:`design.simulation.controller`, continuous form in :mod:`design.simulation.continuous`) is
Eq. 16 with integral action, gravity compensation, DDC, the sensor chain and the torque limits.

Integration: classical RK4 with ``substeps`` fixed steps per control period, the whole closed-loop
period (sensors, controller update, RK4 sub-steps: :mod:`design.simulation.period_map`'s three
Functions, inlined) one CasADi ``Function``, compiled with the system C compiler where one works
with a C loop over a whole run (:func:`linmodel.compile.compile_stepper`, cached per robot and
structure), else run over chunks with ``mapaccum`` in the SX virtual machine. Accuracy is stated by
:func:`design.simulation.step_halving_error` (the same run with twice the sub-steps) and checked
along every run by an energy balance ``E(t) - E(0) - W(t)`` (``SimulationResult.energy_residual``).
"""

from __future__ import annotations

import atexit
import dataclasses
import math
import threading
from typing import Callable, Sequence

import casadi as ca
import numpy as np

import linmodel
from linmodel import N_VEHICLE, CompileError, Layout, compiler_available
from linmodel.discrete import rk4_step
from linmodel.buffered import buffered, evaluate_once
from linmodel.compile import compile_stepper
from linmodel.latency import estimator_latency_s
from linmodel.parametric_dynamics import parametric_dynamics
from linmodel.step_limit import check_rk4_step

from ..blocks import thv_ddot_filter, tracking_filter
from . import periodic
from .accuracy import energy_residual
from .equilibrium import Equilibrium, newton_fixed_point
from .continuous import continuous_controller, continuous_layout, continuous_rest_state
from .controller import ControllerModel, sampled_layout, sampled_rest_state
from .motion import BaseMotion, motion_function
from .options import SimulationOptions, SimulationResult, tip_force_samples
from .parameters import parameter_layout, parameter_vector
from .period_map import LastJacobians, PeriodMap
from .plant import Plant, plant_parameters, work_integrals

__all__ = ["Simulator", "simulator", "simulate", "jit_available"]

#: The compiled period's loop over a run: the time, noise and tip force new each period, the parameters fixed.
_PER_PERIOD = (True, True, True, False)

#: The energy balance's integrals carried with the controller: the work ``W`` [J], the integral of
#: ``|power|`` [J] and the energy at the start ``E0`` [J].
ENERGY = Layout([("W", 1), ("absP", 1), ("E0", 1)])


def jit_available() -> bool:
    """True where CasADi's ``shell`` compiler (the system ``gcc``/``cc``) builds a function."""
    return compiler_available()


@dataclasses.dataclass
class _Symbols:
    """The symbolic inputs of the period function and their parts by name."""

    x: ca.SX          # plant state
    c: ca.SX          # controller state
    e: ca.SX          # energy balance (ENERGY)
    t: ca.SX
    noise: ca.SX      # sensor white noise [accel x, accel y, rate]
    F: ca.SX          # tip force on the robot, world [F_x, F_y, M_z]
    P: ca.SX          # parameters
    p: dict           # P by name
    cs: dict          # c by name
    es: dict          # e by name


class Simulator:
    """The compiled closed loop of one robot and one structure (vehicle mode, sampling, sub-steps).

    Build with :func:`simulator` (cached). ``run`` is cheap; everything that would change the
    compiled graph is fixed here: ``vehicle`` ("prescribed" or "free"), ``sampled``, ``substeps``,
    the sensor delay in whole samples, and ``chunk`` (steps per ``mapaccum`` call). The state
    ``X`` of the closed loop is laid out as :attr:`state`: the plant's ``x`` (``q``, ``qd``), the
    controller's ``c`` (:attr:`controller_state`) and the energy balance's ``W``, ``absP``, ``E0``.

    Sampled mode: the period is the three Functions :attr:`measure` ``(x, tau_prev, t, noise, F,
    P) -> m`` (:attr:`measurement`), :attr:`controller_step` ``(c, m, ref, P) -> (c_next, tau,
    sat)`` and :attr:`plant_step` ``(x, tau, t, F, P) -> (x_next, power)``
    (:mod:`design.simulation.period_map`); ``step_fn`` calls them (inlined) with ``ref = P["thd"]``.
    :meth:`period_jacobian` is the exact Jacobian of their composition, :meth:`equilibrium` its
    fixed point.

    ``payload_parameter``: the plant's payload mass (and the gravity compensation's, the robot's
    own model) is the run-time ``P["payload"]`` instead of ``robot.payload.mass`` (``H``, ``C``,
    ``G`` and the energies are affine in it), so one build covers every payload of a certificate.
    ``geometry_parameter`` (implies ``payload_parameter``): the physical numbers too (``P["geometry"]``,
    :func:`linmodel.parametric_dynamics.geometry_names`), one build for every robot of a structure;
    it linearises, it does not :meth:`run` (its ``robot`` is the structure), and its caller checks
    each robot's RK4 step.

    On a free vehicle the RK4 step ``dt / substeps`` must resolve the suspension's fastest mode
    (:func:`linmodel.step_limit.check_rk4_step`, at the nominal pose, with no payload where the
    payload is a run-time parameter: the lightest robot has the fastest modes), else
    :class:`linmodel.RobotConfigError` names the keys, the mode and the steps; ``substeps_key``
    names where ``substeps`` came from in that message (``substeps_fixed``: the caller's cannot be
    changed), None skips the check (a caller that takes the controller step and integrates
    nothing, :func:`design.export.controller_export`). A prescribed vehicle does not integrate the
    suspension: no check.
    """

    def __init__(self, robot: linmodel.Robot, vehicle: str = "prescribed", sampled: bool = True,
                 substeps: int = 2, chunk: int = 2000, jit: bool | None = None,
                 dynamics: linmodel.Dynamics | None = None, payload_parameter: bool = False,
                 substeps_key: str | None = "substeps", substeps_fixed: bool = False,
                 geometry_parameter: bool = False):
        if vehicle not in ("prescribed", "free"):
            raise ValueError(f"vehicle must be 'prescribed' or 'free' (got {vehicle!r})")
        if substeps < 1:
            raise ValueError(f"substeps must be >= 1 (got {substeps})")
        self.robot, self.vehicle, self.sampled, self.substeps, self.chunk = robot, vehicle, sampled, substeps, chunk
        self.dyn = dynamics if dynamics is not None else linmodel.derive(robot)
        n, nq = robot.n, robot.n + N_VEHICLE
        self.n, self.nq = n, nq
        self.dt = 1.0 / robot.controller.sample_rate_hz
        self.delay_samples = int(round(robot.sensors.delay_s / self.dt)) if sampled else 0
        self.jit = jit_available() if jit is None else jit
        if geometry_parameter:
            payload_parameter, substeps_key = True, None    # the caller checks each robot's step
            dyn0, dyn1 = parametric_dynamics(n, 0.0), parametric_dynamics(n, 1.0)
        else:
            dyn0, dyn1 = linmodel.derive(robot.with_payload(0.0)), linmodel.derive(robot.with_payload(1.0))
        if vehicle == "free" and substeps_key is not None:
            check_rk4_step(dyn0 if payload_parameter else self.dyn, substeps, substeps_key, substeps_fixed)
        self.payload_parameter, self.geometry_parameter = payload_parameter, geometry_parameter
        self.runs = not geometry_parameter      # the structure's build: its robot's numbers are not a robot's
        self.plant = Plant(robot, self.dyn, vehicle == "free", motion_function(),
                           (dyn0, dyn1) if payload_parameter else None)
        self.model = ControllerModel(dyn=dyn0 if geometry_parameter else self.dyn, dyn0=dyn0, dyn1=dyn1, free=vehicle == "free",
                                     estimator=self._estimator(), T=self.dt, delay=self.delay_samples,
                                     payload_parameter=payload_parameter)
        self.parameters = parameter_layout(n, geometry_parameter)
        self.controller_state = (sampled_layout(self.model) if sampled
                                 else continuous_layout(self.model, robot.sensors.delay_s))
        self.state = Layout([("x", self.plant.state.size), ("c", self.controller_state.size),
                             *ENERGY.parts])
        self.outputs = self.plant.output_layout()
        self.period = (PeriodMap(self.plant, self.model, self.parameters, self.controller_state, self.dt, substeps)
                       if sampled else None)
        if self.period is not None:
            # the three Functions of one sampled period (:mod:`design.simulation.period_map`)
            self.measure, self.controller_step, self.plant_step = (
                self.period.measure, self.period.controller_step, self.period.plant_step)
            self.measurement = self.period.measurement
        self._build()

    def params(self, motion: BaseMotion, options: SimulationOptions) -> np.ndarray:
        """The run-time parameter vector (:attr:`parameters`) for ``motion`` and ``options``."""
        return parameter_vector(self.robot, self.vehicle, self.sampled, self.dt, motion, options,
                                self.geometry_parameter)

    # -- building the period function ---------------------------------------------------------
    def _estimator(self) -> tuple | None:
        """The angular-acceleration tracking filter, built for non-ideal sensors (bypassed at run
        time when they are ideal): Tustin at the sample rate, or its continuous form."""
        sens = dataclasses.replace(self.robot.sensors, ideal=False)
        if sens.thv_ddot_estimator != "tracking":
            return None
        if self.sampled:
            return tuple(ca.DM(m) for m in thv_ddot_filter(sens, self.dt))
        return tuple(ca.DM(m) for m in tracking_filter(sens.estimator_bandwidth_hz, estimator_latency_s(sens)))

    def _symbols(self) -> _Symbols:
        x = ca.SX.sym("x", self.plant.state.size)
        c = ca.SX.sym("xc", self.controller_state.size)
        e = ca.SX.sym("energy", ENERGY.size)
        P = ca.SX.sym("P", self.parameters.size)
        return _Symbols(x=x, c=c, e=e, t=ca.SX.sym("t"), noise=ca.SX.sym("noise", 3), F=ca.SX.sym("F", 3), P=P,
                        p=self.parameters.split(P), cs=self.controller_state.split(c), es=ENERGY.split(e))

    def _build(self) -> None:
        """``step_fn(X, t, noise, F, P) -> (X_next, Y)`` over one control period, ``init_fn(X, t, P)``
        (the state at rest where ``X`` is: filters settled), and the compiled ``step_fn_c``."""
        s = self._symbols()
        period = self._sampled_period if self.sampled else self._continuous_period
        x_next, c_next, e_next, y_out, c0 = period(s)
        X = ca.vertcat(s.x, s.c, s.e)
        X_next = ca.vertcat(x_next, c_next, e_next)
        self.nX, self.nY = X.numel(), y_out.numel()
        self.step_fn = ca.Function("ddc_step", [X, s.t, s.noise, s.F, s.P], [X_next, y_out],
                                   ["X", "t", "noise", "F", "P"], ["X_next", "Y"])
        # initial state: in the prescribed mode the vehicle part follows the motion at t; no tip force
        pm = plant_parameters(s.p)
        x_fix = self.plant.pin(s.t, s.x, pm)
        xc0 = ca.vertcat(self.controller_state.join(symbolic=True, **c0),
                         ENERGY.join(symbolic=True, E0=self.plant.energy(s.t, s.x, pm)))
        xc0 = ca.substitute(ca.substitute(xc0, s.x, x_fix), s.F, ca.SX.zeros(3))
        self.init_fn = ca.Function("ddc_init", [X, s.t, s.P], [ca.vertcat(x_fix, xc0)])
        self.step_fn_c, self._stepper = self.step_fn, None
        if self.jit:
            try:
                self.step_fn_c, self._stepper = compile_stepper(self.step_fn, _PER_PERIOD, enabled=True)
            except CompileError:  # no working compiler: the SX virtual machine
                self.jit = False
        self._maps: dict[int, ca.Function] = {}
        self._buffered_maps: dict[int, object] = {}
        self._batched: dict[tuple[str, int], ca.Function] = {}
        self._step_compiled: ca.Function | None = None
        self._jac: tuple[ca.Function, ca.Function] | None = None
        self._A: dict[bytes, np.ndarray] = {}

    def _sampled_period(self, s: _Symbols) -> tuple:
        """One control period: the controller's update at ``t``, then the plant under the held
        torque. Returns ``(x_next, c_next, energy_next, outputs, controller state at rest)``."""
        plant, pm, period = self.plant, plant_parameters(s.p), self.period
        m = period.measure(s.x, s.cs["taup"], s.t, s.noise, s.F, s.P)
        c_next, tau, sat = period.controller_step(s.c, m, s.p["thd"], s.P)
        Ek = plant.energy(s.t, s.x, pm)
        xs, power = period.plant_step(s.x, tau, s.t, s.F, s.P)
        W, absP = work_integrals(power, self.dt / self.substeps, s.es["W"], s.es["absP"])
        y_out = plant.outputs(s.t, s.x, pm, tau, sat, Ek - s.es["E0"], s.es["W"])
        sig = plant.vehicle_signals(s.t, s.x, s.cs["taup"], s.F, pm)
        c0 = sampled_rest_state(self.model, s.p, s.cs, sig, plant.joints(s.x))
        return (xs, c_next, ENERGY.join(W=W, absP=absP, E0=s.es["E0"]), y_out, c0)

    def _continuous_period(self, s: _Symbols) -> tuple:
        """One control period of the continuous closed loop: one RHS with the controller inside,
        RK4 over the plant, controller and energy states together. Returns as :meth:`_sampled_period`."""
        plant, pm, delay_s = self.plant, plant_parameters(s.p), self.robot.sensors.delay_s
        zeros = ca.SX.zeros(self.n)
        loop = Layout([("x", plant.state.size), ("c", self.controller_state.size), *ENERGY.parts])

        def rhs(ti, X):
            v = loop.split(X)
            c = self.controller_state.split(v["c"])
            sig = plant.vehicle_signals(ti, v["x"], zeros, s.F, pm)
            tau, sat, cdot = continuous_controller(self.model, s.p, c, sig, plant.joints(v["x"]), delay_s)
            xdot, pw, _ = plant.rhs(ti, v["x"], tau, s.F, pm)
            Xdot = loop.join(x=xdot, c=self.controller_state.join(**cdot), W=pw, absP=ca.fabs(pw))
            return Xdot, tau, sat

        X = ca.vertcat(s.x, s.c, s.e)
        _, tau, sat = rhs(s.t, X)
        Ek = plant.energy(s.t, s.x, pm)
        h = self.dt / self.substeps
        for i in range(self.substeps):
            X, _ = rk4_step(rhs, s.t + i * h, X, h)
        v = loop.split(X)
        y_out = plant.outputs(s.t, s.x, pm, tau, sat, Ek - s.es["E0"], s.es["W"])
        sig0 = plant.vehicle_signals(s.t, s.x, zeros, s.F, pm)
        c0 = continuous_rest_state(s.p, s.cs, sig0, plant.joints(s.x), delay_s)
        return plant.pin(s.t + self.dt, v["x"], pm), v["c"], ca.vertcat(v["W"], v["absP"], v["E0"]), y_out, c0

    def _map(self, N: int) -> ca.Function:
        if N not in self._maps:
            self._maps[N] = self.step_fn_c.mapaccum("ddc_sim", N, [0], [0])
        return self._maps[N]

    def _buffered_map(self, N: int):
        """:meth:`_map` called through its buffers (:func:`linmodel.buffered.buffered`: the same
        numbers, no DM conversions of the chunk's states and outputs)."""
        if N not in self._buffered_maps:
            self._buffered_maps[N] = buffered(self._map(N))
        return self._buffered_maps[N]

    # -- state helpers ---------------------------------------------------------------------------
    def initial_state(self, motion: BaseMotion, options: SimulationOptions, q0: Sequence[float] | None = None,
                      qd0: Sequence[float] | None = None, z0: Sequence[float] | None = None,
                      t0: float = 0.0) -> np.ndarray:
        """The closed-loop state at rest (or at q0, qd0) with every filter at its steady state;
        ``z0`` the PID integrals."""
        q = self.dyn.rest_state() if q0 is None else np.asarray(q0, dtype=float)
        qd = np.zeros(self.nq) if qd0 is None else np.asarray(qd0, dtype=float)
        c = self.controller_state.join(**({} if z0 is None else {"z": z0}))
        X = self.state.join(x=self.plant.state.join(q=q, qd=qd), c=c)
        return self.init_fn(X, t0, self.params(motion, options)).full().ravel()

    def periodic_start(self, motion: BaseMotion, options: SimulationOptions, refine: bool = False) -> np.ndarray:
        """Initial state on the periodic steady state of the closed loop linearised about rest;
        ``refine``: then shooting on the nonlinear loop (:func:`design.simulation.periodic.periodic_start`)."""
        return periodic.periodic_start(self, motion, options, refine)

    def _period_jacobian(self) -> tuple[ca.Function, ca.Function]:
        """dX_next/dX, and the directional derivative dX_next/dP . dP (one forward sweep)."""
        if self._jac is None:
            Xs = ca.SX.sym("X", self.nX)
            ts = ca.SX.sym("t")
            Ps, dPs = ca.SX.sym("P", self.parameters.size), ca.SX.sym("dP", self.parameters.size)
            Xn, _ = self.step_fn(Xs, ts, ca.DM.zeros(3), ca.DM.zeros(3), Ps)
            self._jac = (ca.Function("period_map_jac_x", [Xs, ts, Ps], [ca.jacobian(Xn, Xs)]),
                         ca.Function("period_map_jac_p", [Xs, ts, Ps, dPs], [ca.jtimes(Xn, Ps, dPs)]))
        return self._jac

    # -- the period map's linearisation and equilibrium (sampled mode) ---------------------------
    def _period_map(self) -> PeriodMap:
        if self.period is None:
            raise ValueError("the period map's Functions are built in the sampled mode (sampled=True)")
        return self.period

    def period_jacobian(self, X: np.ndarray, P: np.ndarray, t: float = 0.0,
                        compiled: bool = False) -> tuple[np.ndarray, Layout]:
        """The exact Jacobian of the period map ``d_{k+1} = F(d_k)`` with respect to the dynamic
        state ``d = (x, c)`` (plant and controller, laid out by part as the returned Layout; the
        energy integrals do not act on it) at ``K`` states ``X`` (nX, K) (:attr:`state`) and
        parameters ``P`` (nP, K) or (nP,), at time ``t`` [s], zero noise and tip force.

        Composed by the chain rule from the Jacobians of :attr:`measure`,
        :attr:`controller_step` and :attr:`plant_step` (:class:`design.simulation.period_map.
        PeriodMap`), batched. ``P`` must have the encoder's quantiser off (``enc = 0``:
        ``SimulationOptions(quantise=False)``; ``floor`` has derivative zero). Inside the torque
        limits the torque passes through. ``compiled``: evaluate through C (:meth:`design.simulation.
        period_map.PeriodMap.jacobian`). Returns ``(A (K, nd, nd), layout of d)``.
        """
        period = self._period_map()
        X2, P2 = self._batch_args(X, P)
        s = self.state.split(X2)
        return period.jacobian(s["x"], s["c"], P2, t, compiled), period.dynamic

    def equilibrium(self, q_guess: np.ndarray, P: np.ndarray, tol: float = 1e-9,
                    max_iter: int = 30, compiled: bool = False,
                    no_fixed_point: np.ndarray | None = None) -> Equilibrium:
        """The closed loop's equilibrium near ``q_guess`` (nq,) or (nq, K) under ``P`` (nP,) or
        (nP, K) (quantisation off): Newton on ``d = F(d)`` over the dynamic state
        (:func:`design.simulation.equilibrium.newton_fixed_point`, the Jacobian of
        :meth:`period_jacobian`, least squares where ``I - A`` is singular) from the state at
        rest at ``q_guess`` (every filter settled, :attr:`init_fn`), at ``t = 0`` with zero noise
        and tip force. ``tol`` on ``max |F(d) - d|`` (the state's units: rad, m, N m, ...).
        ``no_fixed_point`` (K,): points known to have no equilibrium, linearised at the rest state
        and not iterated (e.g. gravity beyond the torque limits)."""
        self._period_map()
        q = np.asarray(q_guess, dtype=float).reshape(self.nq, -1)
        K = max(q.shape[1], np.asarray(P).reshape(self.parameters.size, -1).shape[1])
        X2, P2 = self._batch_args(np.zeros((self.nX, K)), P)
        X2[self.state.slices["x"]][self.plant.state.slices["q"]] = q
        init = self._batch_of("init", K)
        X0 = init(X2, 0.0, P2).full()
        last = LastJacobians(self.period, self.state, P2, compiled)
        X, res, ok, it = newton_fixed_point(lambda Xk, k: self._step_at_rest(Xk, P2[:, k], compiled), last,
                                            X0, self.period.dynamic.size, tol, max_iter, no_fixed_point)
        E0 = self.state.split(init(X, 0.0, P2).full())["E0"]
        X[self.state.slices["W"]], X[self.state.slices["absP"]], X[self.state.slices["E0"]] = 0.0, 0.0, E0
        return Equilibrium(X=X, residual=res, converged=ok, iterations=it, jacobian=last.parts())

    def _step_at_rest(self, X: np.ndarray, P: np.ndarray, compiled: bool = False) -> np.ndarray:
        """One period from the states ``X`` (nX, K) at ``t = 0``, zero noise and tip force;
        ``compiled``: through C even where the simulator runs in the virtual machine (a
        certificate's Newton solve on a thousand points)."""
        K = X.shape[1]
        zeros = np.zeros((3, K))
        # through the Function's buffers: the same numbers as a call, without its DM conversions
        out = evaluate_once(self._batch_of("step_c" if compiled else "step", K), X, np.zeros((1, K)), zeros, zeros,
                            np.asarray(P, float).reshape(-1, K))[0]
        return np.ascontiguousarray(out.reshape(-1, K, order="F"))

    def _batch_of(self, which: str, K: int) -> ca.Function:
        """``init_fn``, ``step_fn_c`` or (``"step_c"``) ``step_fn`` compiled, mapped over ``K`` points
        (built once per ``K``: a certificate scan calls them many times)."""
        key = (which, K)
        if key not in self._batched:
            if which == "init":
                fn = self.init_fn
            elif which == "step_c" and not self.jit:
                if self._step_compiled is None:
                    self._step_compiled = compile_stepper(self.step_fn, _PER_PERIOD)[0]
                fn = self._step_compiled
            else:
                fn = self.step_fn_c
            self._batched[key] = fn.map(K)
        return self._batched[key]

    def _batch_args(self, X: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``X`` as (nX, K) and ``P`` as (nP, K) (a single parameter vector repeated)."""
        X2 = np.array(X, dtype=float).reshape(self.nX, -1)
        P2 = np.asarray(P, dtype=float).reshape(self.parameters.size, -1)
        return X2, np.array(np.broadcast_to(P2, (P2.shape[0], X2.shape[1])))

    def _reset_energy(self, X: np.ndarray, P: np.ndarray, t0: float = 0.0) -> np.ndarray:
        """Zero the work integrals and store E(t0, x) as E0."""
        X = X.copy()
        E0 = self.state.split(self.init_fn(X, t0, P).full().ravel())["E0"]
        X[self.state.slices["W"]], X[self.state.slices["absP"]], X[self.state.slices["E0"]] = 0.0, 0.0, E0
        return X

    # -- running ------------------------------------------------------------------------------
    def run(self, duration_s: float, motion: BaseMotion | None = None,
            options: SimulationOptions | None = None, rng: np.random.Generator | None = None,
            X0: np.ndarray | None = None,
            tip_force: Callable[[np.ndarray], np.ndarray] | np.ndarray | Sequence[float] | None = None,
            noise: np.ndarray | None = None) -> SimulationResult:
        """Simulate ``duration_s`` seconds from ``X0`` (default: at rest, filters settled).

        ``tip_force``: force acting on the robot at the tip, world frame (the package's sign of ``F`` in Eq. 2), ``[F_x, F_y(, M_z)]``
        constant, an (N, 2|3) array per control step, or a callable ``t -> (N, 2|3)``; held over
        each control period. ``rng`` draws the sensor noise (default ``default_rng(0)``);
        ``noise``: the noise itself instead, (3, >= N) as :meth:`draw_noise` gives (its first N
        samples), so that runs of different lengths share one draw.
        """
        motion = motion or BaseMotion()
        options = options or SimulationOptions()
        rng = rng if rng is not None else np.random.default_rng(0)
        N = int(round(duration_s / self.dt))
        t = np.arange(N) * self.dt
        P = self.params(motion, options)
        X = self.initial_state(motion, options) if X0 is None else self._reset_energy(np.asarray(X0), P)
        noise = self.draw_noise(options, rng, N) if noise is None else np.asarray(noise, float)[:, :N]
        if noise.shape != (3, N):
            raise ValueError(f"noise must be (3, >= {N}) for {duration_s} s (got {noise.shape})")
        F = tip_force_samples(tip_force, t, N)
        if self._stepper is not None:     # the whole run in one call of the compiled loop
            X, (Yt,) = self._stepper(X, [t.reshape(1, -1), noise, F, np.asarray(P, float)], N)
            return self._result(np.ascontiguousarray(Yt.T), X, options, motion)
        Ys = []
        C = self.chunk
        Pm = None
        for k0 in range(0, N, C):
            k1 = min(k0 + C, N)
            m = k1 - k0
            if Pm is None or Pm.shape[1] != m:
                Pm = np.repeat(np.asarray(P, float).reshape(-1, 1), m, axis=1)   # the map takes P per step
            Xall, Y = self._buffered_map(m)(X, t[k0:k1], noise[:, k0:k1], F[:, k0:k1], Pm)
            X = Xall[-self.nX:].copy()
            Ys.append(Y.reshape((self.nY, m), order="F"))
        Y = np.hstack(Ys) if Ys else np.zeros((self.nY, 0))
        return self._result(Y, X, options, motion)

    def draw_noise(self, options: SimulationOptions, rng: np.random.Generator, N: int) -> np.ndarray:
        """White sensor noise (3, N) [accel x, accel y, rate]: per-sample standard deviation
        ``density sqrt(fs / 2)`` of the one-sided densities; zero with ideal sensors or unsampled."""
        ideal = self.robot.sensors.ideal if options.ideal is None else options.ideal
        fs = 1.0 / self.dt
        sig = np.array([self.robot.sensors.accel_noise_density * options.accel_noise] * 2
                       + [self.robot.sensors.gyro_noise_density * options.gyro_noise])
        sig = sig * math.sqrt(fs / 2) * options.noise * (0.0 if ideal else 1.0)
        return rng.standard_normal((3, N)) * sig[:, None] if (self.sampled and sig.any()) else np.zeros((3, N))

    def _result(self, Y: np.ndarray, X: np.ndarray, options, motion) -> SimulationResult:
        if not self.runs:
            raise ValueError("a simulator with the geometry as a parameter runs through shared_simulator(robot)")
        y = {k: v.T for k, v in self.outputs.split(Y).items()}
        dE, W = y["dE"][:, 0], y["W"][:, 0]
        res, scale = energy_residual(dE, W, float(self.state.split(X)["absP"][0]))
        q_nom = self.dyn.rest_state(self._setpoint(options))
        tip_nom = self.dyn.tip(q_nom)
        error = y["tip_rel"] - tip_nom  # vehicle at rest: relative position = tip - CG, frame = world
        error_world = y["tip_world"] - tip_nom
        return SimulationResult(t=y["t"][:, 0], q=y["q"], qd=y["qd"], tau=y["tau"], tip=y["tip"], error=error,
                                error_world=error_world, saturated=y["saturated"][:, 0] > 0.5,
                                energy_residual=res, energy_scale=scale, final_state=X, dt=self.dt,
                                options=options, motion=motion)

    def _setpoint(self, options: SimulationOptions) -> np.ndarray:
        return self.robot.nominal_joints if options.setpoint is None else np.asarray(options.setpoint)


_CACHE: dict[tuple, Simulator] = {}
_LOCK = threading.Lock()
_CLEANUP: list[bool] = []


def simulator(robot: linmodel.Robot, vehicle: str = "prescribed", sampled: bool = True, substeps: int = 2,
              chunk: int = 2000, jit: bool | None = None, payload_parameter: bool = False,
              substeps_key: str = "substeps", substeps_fixed: bool = False,
              geometry_parameter: bool = False) -> Simulator:
    """The compiled :class:`Simulator` for this robot and structure (built once per process;
    ``substeps_key``, ``substeps_fixed``: how the step check's message names ``substeps``)."""
    key = (robot, vehicle, sampled, substeps, chunk, jit, payload_parameter, geometry_parameter)
    with _LOCK:
        if key not in _CACHE:
            _CACHE[key] = Simulator(robot, vehicle, sampled, substeps, chunk, jit,
                                    payload_parameter=payload_parameter, substeps_key=substeps_key,
                                    substeps_fixed=substeps_fixed, geometry_parameter=geometry_parameter)
            if not _CLEANUP:
                # registered after the compiler's temp-dir removal, so it runs first: the compiled
                # functions release their files before the directory goes
                atexit.register(_CACHE.clear)
                _CLEANUP.append(True)
        return _CACHE[key]


def simulate(robot: linmodel.Robot, duration_s: float, motion: BaseMotion | None = None,
             options: SimulationOptions | None = None, *, vehicle: str = "prescribed", sampled: bool = True,
             substeps: int = 2, rng: np.random.Generator | None = None, periodic_start: bool = False,
             tip_force=None, jit: bool | None = None) -> SimulationResult:
    """One closed-loop run (Eqs. 2, 16): a convenience over :func:`simulator` and :meth:`Simulator.run`.

    ``jit``: None compiles where a compiler works; False uses the SX virtual machine (no compile
    time, slower steps: the better choice for short runs).
    """
    sim = simulator(robot, vehicle, sampled, substeps, jit=jit)
    motion = motion or BaseMotion()
    options = options or SimulationOptions()
    X0 = sim.periodic_start(motion, options) if periodic_start else None
    return sim.run(duration_s, motion, options, rng=rng, X0=X0, tip_force=tip_force)
