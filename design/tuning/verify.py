"""The tuned gains checked on the nonlinear sampled loop: the forced response no worse than the start's.

The search's model is linear and continuous (:mod:`design.tuning.linear`); Table 2 is measured on
the nonlinear sampled simulation. Where the two differ (the roll's second-order terms, a
feed-forward cancellation the linear model reads too well) a gain set can meet ``no_worse`` on
the model and miss it in Table 2. So, for the starting and the tuned gains, at each Table 2
frequency in the band, with and without DDC: the deterministic forced response, the run of
Table 2's ``"antithetic"`` method with the noise at zero (the quantiser off, the start refined by
shooting on the nonlinear loop, the fundamental of the fit over whole periods of at least
``forced_window_s`` after ``settle_s``), x and y in the scenario's error frame [m].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

import linmodel

from ..simulation.accuracy import sinusoid_fits
from ..simulation.forced_response import fit_periods
from ..simulation.options import SimulationOptions
from ..simulation.simulator import simulator
from ..simulation.table2 import Table2Scenario

__all__ = ["NonlinearCheck", "deterministic_forced", "nonlinear_check"]


@dataclass(frozen=True)
class NonlinearCheck:
    """The deterministic forced responses [m], (frequencies, DDC on/off, x/y), before and after."""

    frequencies_hz: tuple[float, ...]
    before: np.ndarray
    after: np.ndarray

    @property
    def ratios(self) -> np.ndarray:
        """``after / before`` per entry (an entry the start holds below 1 nm counts as 1 nm; a run
        that did not give a finite amplitude, inf)."""
        r = self.after / np.maximum(self.before, 1e-9)
        return np.where(np.isfinite(r), r, np.inf)

    @property
    def worst(self) -> tuple[float, float, bool, int]:
        """(largest ratio, its frequency [Hz], with DDC, axis 0 = x, 1 = y)."""
        r = self.ratios
        i, j, k = np.unravel_index(int(np.argmax(r)), r.shape)
        return float(r[i, j, k]), self.frequencies_hz[i], j == 0, int(k)

    @property
    def violation(self) -> float:
        """The largest ``after / before - 1`` (> 0: an entry is worse)."""
        return self.worst[0] - 1.0

    def to_dict(self) -> dict:
        """Millimetres, (frequency, x/y) lists; a non-finite value is None."""
        def mm(a: np.ndarray) -> list:
            return [[float(1e3 * v) if np.isfinite(v) else None for v in row] for row in a]
        ratio = self.worst[0]
        return {"frequencies_hz": list(self.frequencies_hz),
                "before_with_ddc_mm": mm(self.before[:, 0]), "before_without_ddc_mm": mm(self.before[:, 1]),
                "after_with_ddc_mm": mm(self.after[:, 0]), "after_without_ddc_mm": mm(self.after[:, 1]),
                "worst_ratio": ratio if np.isfinite(ratio) else None}


def deterministic_forced(robot: linmodel.Robot, scenario: Table2Scenario,
                         frequencies_hz: Sequence[float]) -> np.ndarray:
    """The forced response [m] (frequencies, DDC on/off, x/y) of ``robot`` (the scenario's payload
    and pose already on it) without noise: the module text's run."""
    sim = simulator(robot, "prescribed", True, scenario.substeps)
    frame = 0 if scenario.error_frame == "vehicle" else 1
    out = np.zeros((len(frequencies_hz), 2, 2))
    for j, ddc in enumerate((True, False)):
        opts = SimulationOptions(ddc=ddc, gravity_attitude=scenario.gravity_attitude, quantise=False, noise=0.0)
        for i, f in enumerate(frequencies_hz):
            motion = scenario.motion(f)
            periods = fit_periods(f, scenario.forced_window_s)
            X0 = sim.periodic_start(motion, opts, refine=True)
            res = sim.run(scenario.settle_s + periods / f + 2 * sim.dt, motion, opts, X0=X0)
            e = res.error if frame == 0 else res.error_world
            fits = sinusoid_fits(res.t, e[:, :2], f, scenario.settle_s, periods, scenario.harmonics)
            out[i, j] = [fits[0].amplitude, fits[1].amplitude]
    return out


def nonlinear_check(before: linmodel.Robot, after: linmodel.Robot, scenario: Table2Scenario,
                    frequencies_hz: Sequence[float]) -> NonlinearCheck:
    """:func:`deterministic_forced` for the starting and the tuned robot."""
    freqs = tuple(float(f) for f in frequencies_hz)
    return NonlinearCheck(freqs, deterministic_forced(before, scenario, freqs),
                          deterministic_forced(after, scenario, freqs))
