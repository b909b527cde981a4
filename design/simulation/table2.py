"""The paper's Table 2 experiment: base oscillation with and without DDC, by nonlinear simulation.

Scenario (Sujan & Meggiolaro, "Simulation Results"): base oscillations of roll amplitude 11 deg
and pitch amplitude 2 deg at 0.06, 0.1, 0.5, 1 and 100 Hz, an 8 kg payload, the PID joint
controller with gravity compensation, with and without dynamic disturbance compensation (DDC).

The paper's model is planar and does not say how it takes two angles. Our reading (the default,
changeable in a scenario file): the arm works in the vehicle's longitudinal plane; the *pitch* is
the in-plane rotation ``theta_v`` (about ``centre_m``, default the vehicle CG); the *roll* tilts
that plane about its x axis, which scales the in-plane gravity by ``cos(roll)`` (an effective
gravity ``g cos(roll(t))``; the out-of-plane component acts on nothing in a planar model). Both
follow ``sin(2 pi f t)`` in phase. The controller's gravity compensation uses the measured pitch
and roll (``gravity_attitude = "measured"``) or neither (``"nominal"``).

Steady state. Table 1's integral gains give closed-loop modes with time constants of minutes
(and one lightly damped mode near 0.25 Hz with a ~10 s time constant). Each run therefore starts
on the periodic steady state of the sampled closed loop linearised about rest
(:meth:`design.simulation.Simulator.periodic_start`), which removes every transient to first
order in the amplitude; after ``settle_s`` two successive windows of whole periods (each at least
``window_s`` long) are measured, and their agreement is reported. The amplitude is half the
peak-to-peak of the end-effector error (after removing a linear trend) in the last window; the
fundamental (Fourier) amplitude is reported too.

Forced response (``run_table2(forced=True)``, ``ddc table2``): that one window's amplitude
mixes the forced response with sensor noise rung through the lightly damped modes, which with
DDC is the larger part and changes with the seed and the window. The excitation-frequency
component is therefore also measured by a least-squares fit over whole periods, the noise's
response cancelled by antithetic pairs of runs with the quantiser off (``forced_method``, the
default; or subtracted by a paired run), over ``seeds`` seeds, and the broadband residual
reported apart as an RMS
(:mod:`design.simulation.forced_response`).

Scenario file: a TOML file with one ``[table2]`` table of the keys of :class:`Table2Scenario`
(validated by :func:`linmodel.config.build`; errors are :class:`linmodel.RobotConfigError`).
"""

from __future__ import annotations

import dataclasses
import sys
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import linmodel
from linmodel.config import RobotConfigError, build, in_range, read_toml, spec
from linmodel.discrete import MAX_SUBSTEPS

from .accuracy import steady_amplitude
from .forced_response import ForcedResponse, forced_responses
from .motion import BaseMotion
from .options import SimulationOptions, SimulationResult
from .shared import shared_simulator
from .simulator import simulator

__all__ = ["Table2Scenario", "Amplitude", "Table2Row", "Table2Result", "load_table2_scenario",
           "table2_scenario_from_dict", "scenario_robot", "run_table2", "run_case", "run_amplitude"]


def _one_of(*choices: str):
    def rule(v: Any) -> str | None:
        return None if v in choices else "must be " + " or ".join(repr(c) for c in choices)
    return rule


def _finite_nonneg(v: Any) -> str | None:
    return None if v >= 0 else "must be >= 0"


@dataclass(frozen=True)
class Table2Scenario:
    """The base-oscillation experiment (defaults: the paper's)."""

    frequencies_hz: tuple[float, ...] = spec([0.06, 0.1, 0.5, 1.0, 100.0], rule="positive",
                                             doc="base oscillation frequencies", unit="Hz")
    roll_deg: float = spec(11.0, rule="nonnegative", doc="roll amplitude: in-plane gravity g cos(roll)")
    pitch_deg: float = spec(2.0, rule="nonnegative", doc="pitch amplitude: the in-plane rotation theta_v")
    x_m: float = spec(0.0, rule="nonnegative", doc="amplitude of a horizontal vehicle translation", unit="m")
    y_m: float = spec(0.0, rule="nonnegative", doc="amplitude of a vertical vehicle translation", unit="m")
    centre_m: tuple[float, ...] = spec([0.0, 0.0], length=2,
                                       doc="centre of rotation in the vehicle frame, from the CG", unit="m")
    payload_kg: float = spec(8.0, rule="nonnegative", doc="end-point payload")
    nominal_deg: tuple[float, ...] | None = spec(None, length="links",
                                                 doc="nominal joint angles (absent: the robot file's)")
    error_frame: str = spec("vehicle", rule=_one_of("vehicle", "world"),
                            doc="tip error relative to the vehicle (vehicle frame) or in the world")
    gravity_attitude: str = spec("measured", rule=_one_of("measured", "nominal"),
                                 doc="gravity compensation at the measured or the nominal attitude")
    settle_s: float = spec(2.0, rule="nonnegative", doc="simulated before the first window", unit="s")
    window_s: float = spec(1.0, rule="positive", doc="minimum window length (whole periods)", unit="s")
    seed: int = spec(0, rule="nonnegative", doc="sensor-noise seed")
    substeps: int = spec(2, rule=in_range(1, MAX_SUBSTEPS, "RK4 steps per period: a bound on build time"),
                         doc="RK4 steps per control period")
    periodic_start: bool = spec(True, doc="start on the linearised periodic steady state")
    seeds: int = spec(5, rule=in_range(1, 100, "runs per frequency: a bound on run time"),
                      doc="noise seeds of the forced-response measurement")
    fit_window_s: float = spec(20.0, rule=in_range(1e-3, 3600.0, "simulated time per run"),
                               doc="minimum window of the fit of the run with everything on (one run's fit, "
                                   "the residual; whole periods)", unit="s")
    forced_method: str = spec("antithetic", rule=_one_of("paired", "antithetic"),
                              doc="how the forced response is measured: 'antithetic' (the quantiser off, "
                                  "antithetic noise pairs, the start refined by shooting: holds still) or 'paired' "
                                  "(each run minus its noise-only twin: about 0.6x the simulated time, spreads over "
                                  "seeds where the forced response is below an encoder count)")
    forced_window_s: float = spec(2.0, rule=in_range(1e-3, 3600.0, "simulated time per run"),
                                  doc="minimum window of the forced-response fit (whole periods; the "
                                      "antithetic pair cancels the noise, so a short window holds still)", unit="s")
    harmonics: int = spec(3, rule=in_range(1, 20, "a bound on the fit's columns"),
                          doc="harmonics in the forced-response fit (1: the fundamental only)")

    def motion(self, frequency_hz: float) -> BaseMotion:
        return BaseMotion(frequency_hz=frequency_hz, pitch_rad=math.radians(self.pitch_deg),
                          roll_rad=math.radians(self.roll_deg), x_m=self.x_m, y_m=self.y_m,
                          centre_m=(self.centre_m[0], self.centre_m[1]))

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


def table2_scenario_from_dict(data: dict[str, Any], robot: linmodel.Robot, source: str = "") -> Table2Scenario:
    """Validate a parsed scenario file (``{"table2": {...}}``) for ``robot``."""
    prefix = f"{source}: " if source else ""
    try:
        for key in data:
            if key != "table2":
                raise RobotConfigError(f"{key} is not a known section; did you mean 'table2'?")
        table = data.get("table2", {})
        if not isinstance(table, dict):
            raise RobotConfigError(f"table2 must be a table (got {table!r})")
        return build(Table2Scenario, table, "table2", {"links": robot.n})
    except RobotConfigError as e:
        raise RobotConfigError(f"{prefix}{e}") from None


def load_table2_scenario(path: str | Path, robot: linmodel.Robot) -> Table2Scenario:
    """Load and validate a Table 2 scenario TOML file (RobotConfigError on bad content)."""
    return table2_scenario_from_dict(read_toml(path), robot, str(path))


def scenario_robot(robot: linmodel.Robot, scenario: Table2Scenario) -> linmodel.Robot:
    """The robot with the scenario's payload and nominal pose (the description itself is unchanged)."""
    r = robot.with_payload(scenario.payload_kg)
    if scenario.nominal_deg is not None:
        r = dataclasses.replace(r, nominal=linmodel.Nominal(joints=tuple(math.radians(v) for v in scenario.nominal_deg)))
    return r


@dataclass
class Amplitude:
    """Steady-state end-effector error amplitudes of one run [m] and what else it measured."""

    x: float
    y: float
    x_previous: float          # the window before (agreement check)
    y_previous: float
    x_fundamental: float
    y_fundamental: float
    max_torque: list[float]    # per joint, |tau| over the windows [N m]
    saturated_fraction: float  # of control steps with a joint at its limit
    energy_residual: float = 0.0   # relative (see SimulationResult)
    result: SimulationResult | None = field(default=None, repr=False)

    @property
    def window_agreement(self) -> float:
        """Largest relative change of the amplitude between the two windows."""
        return max(abs(a - b) / max(abs(a), 1e-15) for a, b in ((self.x, self.x_previous), (self.y, self.y_previous)))


@dataclass
class Table2Row:
    frequency_hz: float
    without_ddc: Amplitude
    with_ddc: Amplitude
    #: ``{"without_ddc": ForcedResponse, "with_ddc": ...}`` when measured (``run_table2(forced=True)``).
    forced: dict[str, ForcedResponse] | None = None

    @property
    def reduction(self) -> float:
        """Amplitude ratio without/with DDC (the larger of the x and y amplitudes)."""
        return max(self.without_ddc.x, self.without_ddc.y) / max(self.with_ddc.x, self.with_ddc.y, 1e-15)


@dataclass
class Table2Result:
    scenario: Table2Scenario
    rows: list[Table2Row]
    robot: linmodel.Robot
    notes: dict[str, str]

    def to_dict(self) -> dict[str, Any]:
        """Rows in mm, as ``ddc table2 --json`` prints them (without the paper's values, which reports add)."""
        def mm(a: Amplitude) -> dict[str, float]:
            return {"x_mm": 1e3 * a.x, "y_mm": 1e3 * a.y}
        rows = []
        for r in self.rows:
            row: dict[str, Any] = {"frequency_hz": r.frequency_hz, "without_ddc": mm(r.without_ddc),
                                   "with_ddc": mm(r.with_ddc)}
            if r.forced is not None:
                row["forced"] = {k: v.to_dict() for k, v in r.forced.items()}
            rows.append(row)
        out: dict[str, Any] = {"rows": rows, "scenario": self.scenario_dict()}
        if any(r.forced is not None for r in self.rows):
            out["forced_response"] = {"method": FORCED_METHOD, "seeds": self.scenario.seeds,
                                      "fit_window_s": self.scenario.fit_window_s,
                                      "forced_method": self.scenario.forced_method,
                                      "forced_window_s": self.scenario.forced_window_s,
                                      "harmonics": self.scenario.harmonics, "settle_s": self.scenario.settle_s}
        return out

    def scenario_dict(self) -> dict[str, Any]:
        d = self.scenario.to_dict()
        r = self.robot
        d.update({"nominal_joints_deg": [math.degrees(v) for v in r.nominal_joints],
                  "sample_rate_hz": r.controller.sample_rate_hz,
                  "sensors": "ideal" if r.sensors.ideal else "robot file [sensors] (noise, bias, low-pass, delay, encoder)",
                  "reading": self.notes["reading"]})
        return d


def _windows(frequency_hz: float, scenario: Table2Scenario) -> tuple[float, int, float]:
    period = 1.0 / frequency_hz
    periods = max(1, math.ceil(scenario.window_s / period - 1e-9))
    return period, periods, scenario.settle_s + 2 * periods * period


def run_case(robot: linmodel.Robot, scenario: Table2Scenario, frequency_hz: float, ddc: bool,
             options: SimulationOptions | None = None, keep: bool = False,
             rng: np.random.Generator | None = None, controller=None, shared: bool = False) -> Amplitude:
    """One Table 2 run (``robot`` already carrying the scenario's payload and pose). ``controller``:
    None (the CasADi controller) or a compiled export (:class:`design.export.CompiledController`,
    run in the loop by :func:`design.export.run_in_loop`). ``shared``: through the one build of
    the robot's structure (:func:`design.simulation.shared.shared_simulator`: a sweep's variants)."""
    sim = (shared_simulator if shared else simulator)(robot, "prescribed", True, scenario.substeps)
    base = options or SimulationOptions()
    opts = dataclasses.replace(base, ddc=ddc, gravity_attitude=scenario.gravity_attitude)
    motion = scenario.motion(frequency_hz)
    duration = _windows(frequency_hz, scenario)[2]
    X0 = sim.periodic_start(motion, opts) if scenario.periodic_start else None
    rng = rng if rng is not None else np.random.default_rng([scenario.seed, int(round(frequency_hz * 1e3)), int(ddc)])
    if controller is None:
        res = sim.run(duration, motion, opts, rng=rng, X0=X0)
    else:
        from ..export.software_in_loop import run_in_loop  # design.export builds on this package
        res = run_in_loop(sim, controller, duration, motion, opts, rng=rng, X0=X0)
    return run_amplitude(res, scenario, frequency_hz, keep)


def run_amplitude(res, scenario: Table2Scenario, frequency_hz: float, keep: bool = False,
                  energy_residual: float | None = None) -> Amplitude:
    """Table 2's reading of one run ``res`` (:class:`SimulationResult`) at ``frequency_hz``: the
    amplitude in two successive windows of whole periods after ``scenario.settle_s``, peak torques
    and the fraction of samples at a limit over them. ``energy_residual``: default the run's."""
    period, periods, _ = _windows(frequency_hz, scenario)
    err = res.error if scenario.error_frame == "vehicle" else res.error_world
    w1 = scenario.settle_s
    w2 = w1 + periods * period
    a1 = [steady_amplitude(res.t, err[:, i], period, w1, periods) for i in (0, 1)]
    a2 = [steady_amplitude(res.t, err[:, i], period, w2, periods) for i in (0, 1)]
    k0 = int(round(w1 / res.dt))
    return Amplitude(x=a2[0][0], y=a2[1][0], x_previous=a1[0][0], y_previous=a1[1][0],
                     x_fundamental=a2[0][1], y_fundamental=a2[1][1],
                     max_torque=[float(v) for v in np.max(np.abs(res.tau[k0:]), axis=0)],
                     saturated_fraction=float(np.mean(res.saturated[k0:])),
                     energy_residual=res.relative_energy_residual if energy_residual is None else energy_residual,
                     result=res if keep else None)

_READING = ("pitch = in-plane vehicle rotation theta_v about the centre of rotation; roll tilts the arm's "
            "plane, scaling the in-plane gravity by cos(roll); both sinusoidal and in phase")


#: How the forced response is measured (``ddc table2 --json``'s ``forced_response.method``).
FORCED_METHOD = ("amplitude of the excitation-frequency component: least-squares fit of the fundamental, "
                 "its harmonics, an offset and a linear trend over whole periods after settle_s, each run "
                 "started on the periodic steady state; forced_method 'antithetic' (the default): the "
                 "quantiser off, the seed's noise n and -n, each run minus its noise-only run, the two "
                 "averaged (the noise response and its cross term with the excitation cancel), "
                 "over at least forced_window_s, from the start refined by shooting on the nonlinear loop; "
                 "'paired': each run minus a run with the same noise draw and no base motion (the noise "
                 "response cancels to first order); "
                 "single_run, residual_rms: the run with everything on, its fit over at least fit_window_s "
                 "and the RMS of what the fit leaves; mean, spread (max - min)/mean and values over the seeds")


def _forced(r: linmodel.Robot, scenario: Table2Scenario, options: SimulationOptions | None,
            n_jobs: int) -> dict[str, list]:
    """The forced responses without and with DDC, in ``min(n_jobs, 2)`` processes."""
    keys = (("without_ddc", False), ("with_ddc", True))
    if n_jobs <= 1:
        return {key: forced_responses(r, scenario, ddc, options) for key, ddc in keys}
    args = [(r, scenario, ddc, options) for _, ddc in keys]
    if sys.platform == "linux":
        # forked workers inherit the imported package and the simulators built so far (a fresh
        # interpreter imports python-control and the rest again: 1.6-2 s before its first step)
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor
        with ProcessPoolExecutor(max_workers=min(n_jobs, 2), mp_context=multiprocessing.get_context("fork")) as pool:
            out = list(pool.map(forced_responses, *zip(*args)))
    else:
        import joblib   # the workers build their own simulators (CasADi functions do not cross processes)
        out = joblib.Parallel(n_jobs=min(n_jobs, 2), backend="loky")(joblib.delayed(forced_responses)(*a) for a in args)
    return {key: v for (key, _), v in zip(keys, out)}


def run_table2(robot: linmodel.Robot, scenario: Table2Scenario | None = None,
               options: SimulationOptions | None = None, keep: bool | set[float] = False,
               controller=None, forced: bool = False, n_jobs: int = 1, shared: bool = False) -> Table2Result:
    """Table 2 by nonlinear simulation: every frequency with and without DDC.

    ``robot``: the robot file's description (the scenario sets payload and nominal pose).
    ``options``: sensor/model settings (default: the robot file's sensors, exact DDC model).
    ``keep``: keep the time series (True, or the set of frequencies to keep) for plots.
    ``controller``: as :func:`run_case` (the compiled export of a prescribed vehicle in the loop).
    ``forced``: also measure the forced response and the residual over ``scenario.seeds``
    seeds (:func:`design.simulation.forced_response.forced_responses`, in :attr:`Table2Row.forced`).
    ``n_jobs``: processes for the forced response (2: without and with DDC at once, forked from
    this one on Linux, else joblib's loky workers; the same numbers as one process, each series
    keeps its seeds). ``shared``: as :func:`run_case`.
    """
    scenario = scenario or Table2Scenario()
    r = scenario_robot(robot, scenario)
    rows = []
    fr = _forced(r, scenario, options, n_jobs) if forced else None
    for i, f in enumerate(scenario.frequencies_hz):
        k = keep if isinstance(keep, bool) else (f in keep)
        rows.append(Table2Row(f, run_case(r, scenario, f, False, options, k, controller=controller, shared=shared),
                              run_case(r, scenario, f, True, options, k, controller=controller, shared=shared),
                              None if fr is None else {key: v[i] for key, v in fr.items()}))
    notes = {"reading": _READING,
             "error": f"end-effector error in the {scenario.error_frame} frame "
                      + ("(tip relative to the vehicle CG, vehicle axes, minus its nominal value)"
                         if scenario.error_frame == "vehicle" else "(tip world position minus its nominal one)"),
             "steady_state": "periodic start from the linearised sampled loop; two successive windows of whole periods"}
    return Table2Result(scenario, rows, r, notes)
