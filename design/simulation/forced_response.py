"""Table 2's forced response and broadband residual, measured so that they hold still.

The amplitude of one window's peak-to-peak mixes the response forced by the base oscillation
with the sensor noise rung through the arm's lightly damped modes; with DDC the second is
the larger, and one window reads whatever that draw of the noise gives. Here, per frequency,
with and without DDC and for each of ``scenario.seeds`` noise seeds:

1. every run starts on the periodic steady state (:meth:`Simulator.periodic_start`) and lasts
   ``settle_s`` plus a window of whole periods at least ``fit_window_s`` long (at least one);
2. **the forced response**, two ways (``scenario.forced_method``):

   - ``"antithetic"`` (the default; holds still): the loop with the encoder's quantiser off
     and the draw in an antithetic pair ``n``, ``-n``, each excited run minus its noise-only run,
     the two differences averaged: the pair cancels the noise's own response and its cross term
     with the excitation (odd in ``n``), leaving the deterministic forced response to second order
     in the noise. The quantiser is left out of this part because the sensor noise dithers it
     (tip noise RMS 0.1-0.8 mm): it passes the slow forced response and adds noise, which the
     residual (4.) reports. The start is refined by shooting on the nonlinear loop
     (``periodic_start(refine=True)``: from the linear start a slow mode's transient moved y with
     DDC at 0.1 Hz by 15 % between ``settle_s`` 2 and 20 s), and the pair is fitted over whole
     periods of at least ``forced_window_s``: with the noise cancelled a short window holds still
     (with DDC at 0.06 Hz one period, 16.7 s, reads within 0.8 % of two). On the paper's robot
     every entry from 0.06 to 1 Hz then holds within 1.6 % between ``settle_s`` 2 and 20 s and
     0.9 % over seeds;
   - ``"paired"`` (cheaper: about 0.6x the simulated time): the run with everything on minus a
     run with the *same* noise draw and no base motion (common random numbers): the noise's own
     response cancels to first order, its cross term with the excitation and the quantiser's
     error, which follows each run differently, do not. With DDC at 0.06 and 0.1 Hz (forced
     responses of 2-15 um, below one encoder count at the tip, about 0.17 mm) what is left spread
     42-179 % over seeds on the paper's robot;
3. :func:`design.simulation.accuracy.sinusoid_fit` fits the fundamental, the harmonics up to
   ``harmonics`` (the roll's ``cos`` is quadratic in the amplitude), an offset and a linear
   trend over the window, to that difference (``forced``: the fundamental; ``periodic``: half
   the peak-to-peak of every harmonic together) and to the run with everything on, quantiser
   and the draw ``n`` included, over ``fit_window_s`` (``single_run``: what one run's fit reads,
   noise leakage included);
4. ``residual_rms`` is the RMS of that run minus its fitted periodic part, offset and trend:
   the broadband (noise) part of the error.

Each quantity is given as the mean over the seeds, its spread ``(max - min) / mean`` and the
values. The noise-only runs of a seed last as long as the longest window needs and serve every
frequency: each excited run reads the first samples of the same noise draw.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

import linmodel

from .accuracy import SinusoidFit, sinusoid_fits
from .options import SimulationOptions
from .motion import BaseMotion
from .simulator import simulator

if TYPE_CHECKING:
    from .table2 import Table2Scenario

__all__ = ["SeedStats", "ForcedResponse", "forced_responses", "fit_periods"]


@dataclass(frozen=True)
class SeedStats:
    """One quantity over the seeds [m]: values, mean, relative spread ``(max - min) / mean``."""

    values: tuple[float, ...]

    @property
    def mean(self) -> float:
        return float(np.mean(self.values))

    @property
    def spread(self) -> float:
        """``(max - min) / mean``; 0 for a zero mean, NaN where a run diverged (a value NaN)."""
        m = self.mean
        if not np.isfinite(m):
            return float("nan")
        return float((max(self.values) - min(self.values)) / m) if m > 0 else 0.0

    def to_dict(self, key: str) -> dict[str, Any]:
        return {f"{key}_mm": 1e3 * self.mean, f"{key}_spread": self.spread,
                f"{key}_mm_seeds": [1e3 * v for v in self.values]}


@dataclass(frozen=True)
class ForcedResponse:
    """What :func:`forced_responses` measured at one frequency, one DDC setting (x, y axes)."""

    frequency_hz: float
    ddc: bool
    periods: int
    window_s: float
    forced: tuple[SeedStats, SeedStats]
    periodic: tuple[SeedStats, SeedStats]
    single_run: tuple[SeedStats, SeedStats]
    residual_rms: tuple[SeedStats, SeedStats]
    harmonics_mm: tuple[tuple[float, ...], tuple[float, ...]]   # mean amplitude of each harmonic
    forced_periods: int             # the forced fit's window (``periods``, ``window_s``: the single run's)
    forced_window_s: float

    def to_dict(self) -> dict[str, Any]:
        """Millimetres; ``forced_x_mm``, ``forced_x_spread``, ... for x and y."""
        d: dict[str, Any] = {"periods": self.periods, "window_s": self.window_s,
                             "forced_periods": self.forced_periods, "forced_window_s": self.forced_window_s}
        for i, ax in enumerate("xy"):
            for key, st in (("forced", self.forced), ("periodic", self.periodic),
                            ("single_run", self.single_run), ("residual_rms", self.residual_rms)):
                d.update(st[i].to_dict(f"{key}_{ax}"))
            d[f"harmonics_{ax}_mm"] = list(self.harmonics_mm[i])
        return d


def fit_periods(frequency_hz: float, window_s: float) -> int:
    """Whole periods in at least ``window_s`` (at least one)."""
    return max(1, math.ceil(window_s * frequency_hz - 1e-9))


def _stats(fits: list[list[SinusoidFit]], attr: str) -> tuple[SeedStats, SeedStats]:
    return tuple(SeedStats(tuple(getattr(f[i], attr) for f in fits)) for i in (0, 1))  # type: ignore[return-value]


def forced_responses(robot: linmodel.Robot, scenario: "Table2Scenario", ddc: bool,
                     options: SimulationOptions | None = None,
                     frequencies_hz: Sequence[float] | None = None) -> list[ForcedResponse]:
    """The forced response and residual at each frequency (``robot`` already carrying the
    scenario's payload and pose), over ``scenario.seeds`` noise seeds; see the module text."""
    freqs = tuple(scenario.frequencies_hz if frequencies_hz is None else frequencies_hz)
    sim = simulator(robot, "prescribed", True, scenario.substeps)
    opts = dataclasses.replace(options or SimulationOptions(), ddc=ddc, gravity_attitude=scenario.gravity_attitude)
    periods = {f: fit_periods(f, scenario.fit_window_s) for f in freqs}
    frame = 0 if scenario.error_frame == "vehicle" else 1

    def error(res):
        return res.error if frame == 0 else res.error_world

    measure = _antithetic if scenario.forced_method == "antithetic" else _paired
    return [ForcedResponse(f, ddc, periods[f], periods[f] / f, *parts)
            for f, parts in zip(freqs, measure(sim, scenario, ddc, opts, freqs, periods, error))]


def _still(scenario: "Table2Scenario", freqs) -> "BaseMotion":
    return dataclasses.replace(scenario.motion(freqs[0]), pitch_rad=0.0, roll_rad=0.0, x_m=0.0, y_m=0.0)


def _noises(sim, opts, scenario, ddc: bool, seconds: float) -> list[np.ndarray]:
    """One draw per seed for the longest run; a shorter run reads its first samples, which is
    exactly the longer run cut short (the loop is causal), so each frequency runs only as long as
    its own window needs."""
    return [sim.draw_noise(opts, np.random.default_rng([scenario.seed, k, int(ddc), 15]),
                           int(round(seconds / sim.dt))) for k in range(scenario.seeds)]


def _parts(f: float, scenario, t_pair, pair, forced_periods: int, t_whole, whole, periods: int) -> tuple:
    """(forced, periodic, single_run, residual_rms, harmonics, forced periods, forced window) at ``f``
    from the per-seed x, y columns of the forced measurement and of the run with everything on."""
    pfits = sinusoid_fits(t_pair, np.column_stack(pair), f, scenario.settle_s, forced_periods, scenario.harmonics)
    wfits = sinusoid_fits(t_whole, np.column_stack(whole), f, scenario.settle_s, periods, scenario.harmonics)
    paired = [pfits[2 * k:2 * k + 2] for k in range(scenario.seeds)]
    single = [wfits[2 * k:2 * k + 2] for k in range(scenario.seeds)]
    harm = tuple(tuple(1e3 * float(np.mean([p[i].amplitudes[k] for p in paired]))
                       for k in range(len(paired[0][i].amplitudes))) for i in (0, 1))
    return (_stats(paired, "amplitude"), _stats(paired, "periodic"), _stats(single, "amplitude"),
            _stats(single, "residual_rms"), harm, forced_periods, forced_periods / f)


def _paired(sim, scenario, ddc, opts, freqs, periods, error) -> list[tuple]:
    """``forced_method = "paired"``: each run (everything on, linear periodic start) minus its
    noise-only twin; the fit of that difference is the forced response, the run's own the rest."""
    duration = scenario.settle_s + max(p / f for f, p in periods.items()) + 2 * sim.dt
    still = _still(scenario, freqs)
    X_still = sim.periodic_start(still, opts)
    noises = _noises(sim, opts, scenario, ddc, duration)
    noise_only = [error(sim.run(duration, still, opts, X0=X_still, noise=n)) for n in noises]
    out = []
    for f in freqs:
        motion = scenario.motion(f)
        X0 = sim.periodic_start(motion, opts)
        run_f = scenario.settle_s + periods[f] / f + 2 * sim.dt
        pair, whole = [], []
        for n, e0 in zip(noises, noise_only):
            res = sim.run(run_f, motion, opts, X0=X0, noise=n)
            e = error(res)
            k = e.shape[0]
            pair += [e[:, 0] - e0[:k, 0], e[:, 1] - e0[:k, 1]]
            whole += [e[:, 0], e[:, 1]]
        out.append(_parts(f, scenario, res.t, pair, periods[f], res.t, whole, periods[f]))
    return out


def _antithetic(sim, scenario, ddc, opts, freqs, periods, error) -> list[tuple]:
    """``forced_method = "antithetic"`` (module text): the forced part with the quantiser off, the
    noise in antithetic pairs, from the start refined by shooting, over ``forced_window_s``."""
    forced_periods = {f: fit_periods(f, scenario.forced_window_s) for f in freqs}
    duration = scenario.settle_s + max(p / f for f, p in periods.items()) + 2 * sim.dt
    still_s = scenario.settle_s + max(p / f for f, p in forced_periods.items()) + 2 * sim.dt
    still = _still(scenario, freqs)
    linear = dataclasses.replace(opts, quantise=False)     # the forced part's loop (module text, 2.)
    X_still = sim.periodic_start(still, linear)
    noises = _noises(sim, opts, scenario, ddc, max(duration, still_s))
    noise_only = [[error(sim.run(still_s, still, linear, X0=X_still, noise=sign * n)) for sign in (1.0, -1.0)]
                  for n in noises]
    out = []
    for f in freqs:
        motion = scenario.motion(f)
        X0 = sim.periodic_start(motion, opts, refine=True)     # computed with the quantiser off either way
        run_f = scenario.settle_s + periods[f] / f + 2 * sim.dt
        pair_f = scenario.settle_s + forced_periods[f] / f + 2 * sim.dt
        pair, whole = [], []             # per seed: the pair's forced x, y; the single run's x, y
        for n, (still_pos, still_neg) in zip(noises, noise_only):
            res = sim.run(run_f, motion, opts, X0=X0, noise=n)
            e = error(res)
            pos = sim.run(pair_f, motion, linear, X0=X0, noise=n)
            k = pos.t.size
            neg = error(sim.run(pair_f, motion, linear, X0=X0, noise=-n)) - still_neg[:k]
            forced = 0.5 * (error(pos) - still_pos[:k] + neg)
            pair += [forced[:, 0], forced[:, 1]]
            whole += [e[:, 0], e[:, 1]]
        out.append(_parts(f, scenario, pos.t, pair, forced_periods[f], res.t, whole, periods[f]))
    return out
