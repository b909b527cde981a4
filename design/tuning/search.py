"""``tune()``: the gains that minimise the worst-case tip error subject to the specification.

The search runs on the linear model (:mod:`design.tuning.linear`) over the logarithms of the
gains (``kp, kd, ki`` per joint, the derivative filter [s], the estimator bandwidth [Hz]) in the
box of :func:`_bounds` about the starting gains: SciPy's SLSQP (the objective over its starting
value, the constraints' normalised violations :func:`violations`, held :data:`SEARCH_MARGIN`
inside, as inequalities, finite differences) for 60 % of ``max_evaluations``, then Nelder-Mead
on the objective plus 1000 times the sum of the violations from the better of its result and the
start for the rest
(``time_limit_s`` a safety). The best point any evaluation met with every constraint
:data:`SEARCH_MARGIN` inside, to four significant digits, is the result (else the best one that
holds every constraint with the margin spent, else the best penalised one); the same robot and
specification give the same gains. It is then
checked exactly: the multi-loop disk margin with its ``mu`` bounds and refined peak
(:func:`design.loops.disk_margins.multiloop_disk_margin`); with ``spec.no_worse``, the forced
response at Table 2's frequencies in the band on the nonlinear sampled loop
(:func:`design.tuning.verify.nonlinear_check`, the violation ``no_worse_nonlinear``: the largest
ratio to the start's minus 1); and, with ``spec.certify``, the certificate over the default box
(:func:`design.stability.certify`) on the tuned robot. Each runs only when the ones before hold.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from scipy.optimize import minimize
from threadpoolctl import threadpool_limits

import linmodel

from ..simulation.table2 import Table2Scenario, scenario_robot
from .linear import (Evaluation, Gains, LinearDesign, evaluate_gains, final_margin, gains_of, linear_design,
                     robot_with_gains)
from .spec import TuningSpec
from .verify import NonlinearCheck, nonlinear_check

__all__ = ["TuningResult", "tune", "violations", "constraint_parts", "band_frequencies", "CONSTRAINTS"]

#: The constraints, in the order :func:`violations` returns them.
CONSTRAINTS = ("disk_margin", "damping", "torque_noise", "no_worse")
#: The Nelder-Mead phase's weight on the violations (objective ratios are of order 1): at 100 the
#: paper's robot ended 0.0005 outside ``no_worse`` on one thread's BLAS rounding, at 1000 inside.
_PENALTY = 1000.0
#: The response to a change of gravity is held no worse where the start's is at least this
#: fraction of its largest over the band.
GRAVITY_FLOOR = 0.1
#: The derivative filter's time constant is at least this many sample periods.
MIN_FILTER_PERIODS = 2.0
#: The estimator's bandwidth is at most this fraction of the sample rate.
MAX_ESTIMATOR_FRACTION = 0.1
#: Significant digits of the tuned gains.
DIGITS = 4
#: The share of the evaluation budget (and of the time limit) SLSQP has.
SLSQP_SHARE = 0.6
#: A normalised violation up to this counts as met (the SLSQP's constraint tolerance).
FEASIBLE_TOL = 1e-6
#: The search holds every normalised violation at most minus this, so that the result, rounded to
#: :data:`DIGITS` digits (a relative change of up to 5e-5 per gain), still meets the specification.
SEARCH_MARGIN = 1e-3
#: Stand-in cost of an unstable or failing gain set.
_UNSTABLE = 1e6


def band_frequencies(spec: TuningSpec, scenario: Table2Scenario) -> np.ndarray:
    """Log-spaced frequencies of the band [Hz] plus Table 2's inside it."""
    lo, hi = spec.band_hz
    f = np.logspace(math.log10(lo), math.log10(hi), spec.band_points)
    t2 = [x for x in scenario.frequencies_hz if lo <= x <= hi]
    return np.unique(np.r_[f, t2])


def violations(e: Evaluation, start: Evaluation, d: LinearDesign, spec: TuningSpec,
               alpha: float | None = None, table2_hz: tuple[float, ...] = ()) -> dict[str, float]:
    """Each constraint's normalised violation (> 0 violated, <= 0 met), the worst of its parts
    (:func:`constraint_parts`)."""
    return {k: float(v.max()) for k, v in constraint_parts(e, start, d, spec, alpha, table2_hz).items()}


def constraint_parts(e: Evaluation, start: Evaluation, d: LinearDesign, spec: TuningSpec,
                     alpha: float | None = None, table2_hz: tuple[float, ...] = ()) -> dict[str, np.ndarray]:
    """Every constraint's normalised violations, one per part (SLSQP takes them apart):
    ``disk_margin`` (the search's estimate, or the exact ``alpha``), ``damping``,
    ``torque_noise`` (3 sigma over the fraction of the torque limit, per joint), ``no_worse``
    (forced response over the start's with and without DDC, and the response to a change of
    gravity, over ``1 - no_worse_margin``, per axis and frequency of ``table2_hz``; all of the
    band when empty)."""
    a = e.disk_margin_bound if alpha is None else alpha
    req = spec.min_disk_margin
    out = {"disk_margin": np.array([(req - a) / req if req > 0 else -a]),
           "damping": np.array([(spec.min_damping - e.damping) / max(spec.min_damping, 1e-3)])}
    if d.torque_limit is not None and spec.torque_noise_fraction > 0:
        out["torque_noise"] = 3 * e.torque_rms / (spec.torque_noise_fraction * d.torque_limit) - 1
    else:
        out["torque_noise"] = np.array([-1.0])
    if spec.no_worse:
        tiny = 1e-12
        k = np.isin(d.band_hz, table2_hz) if table2_hz else np.ones(d.band_hz.size, bool)
        r = np.r_[(e.forced_with[k] / np.maximum(start.forced_with[k], tiny)).ravel(),
                  (e.forced_without[k] / np.maximum(start.forced_without[k], tiny)).ravel(),
                  _gravity_ratios(e.gravity_response, start.gravity_response, k)]
        out["no_worse"] = r - (1 - spec.no_worse_margin)
    else:
        out["no_worse"] = np.array([-1.0])
    return out


def _gravity_ratios(after: np.ndarray, before: np.ndarray, k: np.ndarray) -> np.ndarray:
    """``after / before`` of the response to a change of gravity (freqs, 2) at the frequencies
    ``k``, per axis, where ``before`` is at least :data:`GRAVITY_FLOOR` of its largest value over
    the band on that axis (a notch of the starting response is not a level to hold)."""
    keep = (before >= GRAVITY_FLOOR * before.max(axis=0, keepdims=True)) & k[:, None]
    return (after[keep] / before[keep]).ravel()


@dataclass
class TuningResult:
    """The tuned gains and the figures before and after (linear), the exact margins, the certificate."""

    robot: linmodel.Robot
    start: Gains
    gains: Gains
    before: Evaluation
    after: Evaluation
    violations_after: dict[str, float]
    alpha_before: float
    alpha_after: float
    certificate: Any = None
    evaluations: int = 0
    seconds: float = 0.0
    band_hz: np.ndarray = field(default_factory=lambda: np.zeros(0))
    nonlinear: NonlinearCheck | None = None

    @property
    def feasible(self) -> bool:
        return all(v <= FEASIBLE_TOL for v in self.violations_after.values()) and self.certified is not False

    @property
    def certified(self) -> bool | None:
        return None if self.certificate is None else bool(self.certificate.passed)

    @property
    def binding(self) -> str | None:
        """The violated constraint with the largest normalised violation (None if all hold)."""
        worst = max(self.violations_after.items(), key=lambda kv: kv[1])
        if worst[1] > FEASIBLE_TOL:
            return worst[0]
        if self.certified is False:
            return "certificate (" + self.certificate.verdict.removeprefix("not certified: ") + ")"
        return None

    @property
    def tuned_robot(self) -> linmodel.Robot:
        return robot_with_gains(self.robot, self.gains)


def _budget(count: list[int], evaluations: int, at: float) -> Callable[..., None]:
    """A SciPy callback that stops the optimiser after ``evaluations`` evaluations (``count[0]``)
    or at the wall-clock time ``at``, whichever comes first."""
    def callback(*args: Any, **kwargs: Any) -> None:
        if count[0] >= evaluations or time.perf_counter() > at:
            raise StopIteration
    return callback


def _search(both: Callable, count: list[int], x0: np.ndarray, bounds: list, spec: TuningSpec, t0: float,
            say: Callable[[str], None]) -> None:
    """SLSQP on (objective, constraints) from ``x0`` for :data:`SLSQP_SHARE` of the evaluation
    budget, then Nelder-Mead on the penalised objective from the better of its result and the
    start for the rest (each also stopped at its share of ``time_limit_s``); ``both`` records the
    best points itself. Without the clock stopping it, the result depends on the robot and the
    specification alone."""
    def cost(x: np.ndarray) -> float:
        xc = np.clip(x, [b[0] for b in bounds], [b[1] for b in bounds])
        f, v = both(xc)
        return f + _PENALTY * float(np.maximum(v, 0.0).sum()) + float(np.sum((x - xc) ** 2))

    say("local search (SLSQP)")
    first = int(SLSQP_SHARE * spec.max_evaluations)
    sq = minimize(lambda x: both(x)[0], x0, method="SLSQP", bounds=bounds,
                  constraints=[{"type": "ineq", "fun": lambda x: -both(x)[1]}],
                  options={"maxiter": 500, "ftol": 1e-6, "eps": 1e-4},
                  callback=_budget(count, first, t0 + SLSQP_SHARE * spec.time_limit_s))
    start = sq.x if cost(sq.x) <= cost(x0) else x0
    left = spec.max_evaluations - count[0]
    if left > 0 and time.perf_counter() < t0 + spec.time_limit_s:
        say("local search (Nelder-Mead, penalised)")
        minimize(cost, start, method="Nelder-Mead", callback=_budget(count, spec.max_evaluations,
                                                                     t0 + spec.time_limit_s),
                 options={"maxfev": left, "xatol": 1e-4, "fatol": 1e-7, "adaptive": True})


def _rounded(g: Gains) -> Gains:
    """The gains to :data:`DIGITS` significant digits (a robot file a person reads; every check
    after the search is made on these)."""
    r = lambda v: float(f"{v:.{DIGITS}g}")  # noqa: E731
    return Gains(tuple(map(r, g.kp)), tuple(map(r, g.kd)), tuple(map(r, g.ki)), r(g.derivative_filter_s),
                 r(g.estimator_bandwidth_hz))


def _bounds(start: Gains, spec: TuningSpec, n: int, sample_rate_hz: float) -> list[tuple[float, float]]:
    """The search box in log coordinates: ``spec.gain_range`` about the start for the gains and
    the derivative filter, the filter no faster than :data:`MIN_FILTER_PERIODS` sample periods
    (the sampled loop runs its Tustin image); ``spec.bandwidth_range_hz`` for the estimator, at
    most :data:`MAX_ESTIMATOR_FRACTION` of the sample rate (each interval widened to hold the
    start)."""
    lo, hi = (math.log(v) for v in spec.gain_range)
    x0 = start.vector()
    b = [(x + lo, x + hi) for x in x0[:3 * n]]
    tf_lo = max(x0[3 * n] + lo, math.log(MIN_FILTER_PERIODS / sample_rate_hz))
    b.append((min(tf_lo, x0[3 * n]), x0[3 * n] + hi))
    blo = math.log(spec.bandwidth_range_hz[0])
    bhi = math.log(min(spec.bandwidth_range_hz[1], MAX_ESTIMATOR_FRACTION * sample_rate_hz))
    return b + [(min(blo, x0[-1]), max(bhi, x0[-1]))]


def tune(robot: linmodel.Robot, spec: TuningSpec = TuningSpec(), scenario: Table2Scenario | None = None,
         progress: Callable[[str], None] | None = None) -> TuningResult:
    """Tune ``robot``'s gains to ``spec`` (module docstring). ``scenario``: the base oscillation
    of the objective (default Table 2's amplitudes with the robot's own payload and pose). ``progress(stage)`` is
    called as each stage starts. BLAS runs on one thread meanwhile: the search's path follows the
    last bits of the linear model, which another thread count rounds differently, and the same
    robot and specification must give the same gains on any machine."""
    with threadpool_limits(limits=1, user_api="blas"):
        return _tune(robot, spec, scenario, progress)


def _tune(robot: linmodel.Robot, spec: TuningSpec, scenario: Table2Scenario | None,
          progress: Callable[[str], None] | None) -> TuningResult:
    t0 = time.perf_counter()
    say = progress or (lambda stage: None)
    scenario = scenario or Table2Scenario(payload_kg=robot.payload.mass)
    r = scenario_robot(robot, scenario)
    band = band_frequencies(spec, scenario)
    t2 = tuple(f for f in scenario.frequencies_hz if spec.band_hz[0] <= f <= spec.band_hz[1])
    motion = np.array([scenario.x_m, scenario.y_m, math.radians(scenario.pitch_deg)])
    d = linear_design(r, band, motion, spec.noise_sigmas)
    n = r.n
    start = gains_of(r)
    before = evaluate_gains(d, start)
    count = [0]

    bounds = _bounds(start, spec, n, r.controller.sample_rate_hz)
    lo_b, hi_b = [b[0] for b in bounds], [b[1] for b in bounds]
    cache: dict[bytes, tuple[float, np.ndarray]] = {}
    # the best point met with every constraint SEARCH_MARGIN inside, the best met with every
    # constraint held (the margin spent), the best penalised one: the result, in that order
    seen = {"feasible": (math.inf, None), "held": (math.inf, None), "any": (math.inf, None)}

    def both(x: np.ndarray) -> tuple[float, np.ndarray]:
        key = np.asarray(x, float).tobytes()
        if key not in cache:
            count[0] += 1
            try:
                e = evaluate_gains(d, Gains.from_vector(x, n))
            except (np.linalg.LinAlgError, ValueError):
                e = None
            if e is None or not e.stable:
                cache[key] = (_UNSTABLE, np.full(len(CONSTRAINTS), 10.0))
            else:
                v = violations(e, before, d, spec, table2_hz=t2)
                cache[key] = (e.objective / before.objective, np.array([v[c] for c in CONSTRAINTS]) + SEARCH_MARGIN)
            f, v = cache[key]
            pen = f + _PENALTY * float(np.maximum(v, 0.0).sum())
            if v.max() <= FEASIBLE_TOL and f < seen["feasible"][0]:
                seen["feasible"] = (f, np.array(x, float))
            if v.max() - SEARCH_MARGIN <= FEASIBLE_TOL and f < seen["held"][0]:
                seen["held"] = (f, np.array(x, float))
            if pen < seen["any"][0]:
                seen["any"] = (pen, np.array(x, float))
        return cache[key]

    _search(both, count, np.clip(start.vector(), lo_b, hi_b), bounds, spec, t0, say)
    best = next(seen[k][1] for k in ("feasible", "held", "any") if seen[k][1] is not None)
    gains = _rounded(Gains.from_vector(np.clip(best, lo_b, hi_b), n))
    say("exact disk margins")
    after = evaluate_gains(d, gains)
    a_before, a_after = final_margin(d, start).alpha, final_margin(d, gains).alpha
    v = violations(after, before, d, spec, alpha=a_after, table2_hz=t2)
    result = TuningResult(robot, start, gains, before, after, v, a_before, a_after, None, count[0], 0.0, band)
    if spec.no_worse and t2 and all(x <= FEASIBLE_TOL for x in v.values()):
        say("nonlinear check (Table 2 frequencies)")
        result.nonlinear = nonlinear_check(r, robot_with_gains(r, gains), scenario, t2)
        v["no_worse_nonlinear"] = result.nonlinear.violation
    if spec.certify and all(x <= FEASIBLE_TOL for x in v.values()):
        say("certificate of the tuned gains")
        from ..stability.certificate import certify
        result.certificate = certify(robot_with_gains(robot, gains))
    result.seconds = time.perf_counter() - t0
    return result
