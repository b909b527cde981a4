"""Table 2 with the MPC in place of the PID + DDC: the simulator's plant and sensors, a Python loop.

The simulator's sampled period is three CasADi Functions (:class:`design.simulation.period_map.
PeriodMap`); here ``measure`` and ``plant_step`` run as they are and only the controller is
replaced by :class:`design.mpc.controller.MpcController`, one sample at a time: the same plant,
sensors (noise drawn as the simulator draws it), torque limits and tip-error definition as
:func:`design.simulation.table2.run_case`, so the two are compared on one footing. The MPC is not
part of the period map, so its own periodic start does not exist: with the scenario's
``periodic_start`` the run starts on the periodic steady state of the loop *without* DDC (the PID
alone, :meth:`design.simulation.Simulator.periodic_start`), the plant and sensor chain as they are
there, and the MPC takes over at ``t = 0``; the scenario's settling time precedes the two windows.
(From rest, the vehicle's 22 rad/s at the start of the 100 Hz case throws the arm whatever the
controller: the PID alone loses it too.)
"""

from __future__ import annotations

import dataclasses
import weakref
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

import linmodel
from linmodel import compile_function
from linmodel.buffered import buffered

from ..simulation.options import SimulationOptions, SimulationResult
from ..simulation.plant import plant_parameters
from ..simulation.simulator import simulator
from ..simulation.table2 import Amplitude, Table2Scenario, _windows, run_amplitude
from .controller import MpcController, MpcSettings

__all__ = ["MpcRunStats", "MpcCase", "run_mpc_case", "simulate_mpc"]


@dataclass
class MpcRunStats:
    """What the MPC did over a run: per-sample solve times [s], statuses and the solver's iteration
    counts, fallbacks, bad readings, and the preview's relative prediction error (nan for no
    preview)."""

    solve_s: np.ndarray
    status: np.ndarray
    fallbacks: int
    bad_measurements: int
    preview_error: float
    iterations: np.ndarray | None = None

    def summary(self) -> dict:
        """The run in numbers (``solve_us_*``: clock times, the only entries that differ between two
        runs of the same case)."""
        s = self.solve_s * 1e6
        it = np.zeros(1) if self.iterations is None or not self.iterations.size else self.iterations
        return {"solve_us_median": float(np.median(s)), "solve_us_p99": float(np.percentile(s, 99)),
                "solve_us_max": float(s.max()), "iterations_median": float(np.median(it)),
                "iterations_p99": float(np.percentile(it, 99)), "iterations_max": int(it.max()),
                "fallbacks": int(self.fallbacks),
                "bad_measurements": int(self.bad_measurements), "preview_relative_error": self.preview_error}


@dataclass
class MpcCase:
    """One Table 2 run with the MPC: the amplitudes (as :func:`design.simulation.table2.run_case`)
    and the MPC's statistics."""

    amplitude: Amplitude
    stats: MpcRunStats
    result: SimulationResult | None = field(default=None, repr=False)


def _output_function(sim) -> ca.Function:
    """``(x, tau, t, P) -> Y``: the simulator's per-step outputs (:meth:`Plant.outputs`) of a state."""
    x, tau = ca.SX.sym("x", sim.plant.state.size), ca.SX.sym("tau", sim.n)
    t, P = ca.SX.sym("t"), ca.SX.sym("P", sim.parameters.size)
    pm = plant_parameters(sim.parameters.split(P))
    lim = sim.parameters.split(P)["tlim"]
    sat = ca.mmax(ca.fabs(tau) >= lim * (1 - 1e-9))
    return ca.Function("mpc_outputs", [x, tau, t, P], [sim.plant.outputs(t, x, pm, tau, sat, 0.0, 0.0)])


_LOOP: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def loop_functions(sim) -> tuple:
    """``(measure, plant_step, outputs)`` of ``sim`` for a loop that calls them once a sample from
    Python, evaluated without DM conversions (:func:`linmodel.buffered.buffered`: the same
    numbers, 6 us a call of ``measure`` against 124 us), the plant's step compiled where the
    simulator is (:func:`linmodel.compile_function` with the processor's flags: the same numbers,
    6 us a call against 31 us); built once per simulator."""
    fns = _LOOP.get(sim)
    if fns is None:
        step = compile_function(sim.plant_step, None) if sim.jit else sim.plant_step
        fns = _LOOP[sim] = tuple(buffered(f) for f in (sim.measure, step, _output_function(sim)))
    return fns


def simulate_mpc(sim, ctrl: MpcController, duration_s: float, motion, options: SimulationOptions,
                 rng: np.random.Generator, corrupt=None, X0: np.ndarray | None = None
                 ) -> tuple[SimulationResult, MpcRunStats]:
    """Run the simulator's plant and sensors under ``ctrl`` for ``duration_s`` [s] from ``X0``
    (the simulator's closed-loop state: its plant and sensor-chain parts are taken; None: at rest).

    ``corrupt``: optional ``(k, m) -> m`` applied to the reading at step ``k`` (tests of bad
    measurements). Returns the run as a :class:`SimulationResult` (no energy balance: the work
    integrals belong to the compiled period) and the MPC's statistics."""
    N = int(round(duration_s / sim.dt))
    P = ctrl.P
    X = sim.initial_state(motion, options) if X0 is None else np.asarray(X0, dtype=float)
    st = sim.state.split(X)
    x, c = st["x"].copy(), st["c"].copy()
    ctrl.reset(c)
    ctrl.preview.reset_error()
    noise = sim.draw_noise(options, rng, N)
    F0 = np.zeros(3)
    measure, plant_step, out = loop_functions(sim)
    Y = np.zeros((sim.nY, N))
    solve, status, iters = np.zeros(N), np.zeros(N, dtype=int), np.zeros(N, dtype=int)
    fallbacks = bad = 0
    tau = np.asarray(ctrl.c[sim.controller_state.slices["taup"]]).copy()
    for k in range(N):
        t = k * sim.dt
        m = measure(x, tau, t, noise[:, k], F0, P)[0]
        if corrupt is not None:
            m = corrupt(k, m)
        r = ctrl.step(m)
        tau = r.tau
        solve[k], status[k], iters[k] = r.solve_s, r.status, r.iterations
        fallbacks += r.fallback
        bad += r.bad_measurement
        Y[:, k] = out(x, tau, t, P)[0]
        x = plant_step(x, tau, t, F0, P)[0]
    Xf = sim.state.join(x=x, c=ctrl.c)
    res = sim._result(Y, Xf, options, motion)
    err = ctrl.preview.relative_error() if ctrl.settings.preview != "none" else float("nan")
    return res, MpcRunStats(solve, status, fallbacks, bad, err, iters)


def run_mpc_case(robot: linmodel.Robot, scenario: Table2Scenario, frequency_hz: float,
                 settings: MpcSettings | None = None, options: SimulationOptions | None = None,
                 keep: bool = False, rng: np.random.Generator | None = None) -> MpcCase:
    """One Table 2 run with the MPC (``robot`` already carrying the scenario's payload and pose),
    measured as :func:`design.simulation.table2.run_case` measures the DDC's."""
    sim = simulator(robot, "prescribed", True, scenario.substeps)
    base = options or SimulationOptions()
    opts = dataclasses.replace(base, ddc=False, gravity_attitude=scenario.gravity_attitude)
    motion = scenario.motion(frequency_hz)
    duration = _windows(frequency_hz, scenario)[2]
    P = sim.params(motion, opts)
    ctrl = MpcController(sim, P, settings)
    rng = rng if rng is not None else np.random.default_rng([scenario.seed, int(round(frequency_hz * 1e3)), 2])
    X0 = sim.periodic_start(motion, opts) if scenario.periodic_start else None
    res, stats = simulate_mpc(sim, ctrl, duration, motion, opts, rng, X0=X0)
    amp = run_amplitude(res, scenario, frequency_hz, keep, energy_residual=float("nan"))
    return MpcCase(amp, stats, res if keep else None)
