"""How accurate a simulation is, and what it measured: step halving, the energy balance, amplitudes."""

from __future__ import annotations

import numpy as np

import linmodel

from .motion import BaseMotion
from .options import SimulationOptions

__all__ = ["steady_amplitude", "step_halving_error"]


def energy_residual(dE: np.ndarray, W: np.ndarray, abs_work: float) -> tuple[np.ndarray, float]:
    """The energy balance of a run: ``E - E0 - W`` per step [J], and its scale [J], the integral of
    ``|power|`` (``abs_work``) plus ``max |E - E0|`` (so that the residual can be made relative)."""
    scale = abs_work + (float(np.max(np.abs(dE))) if dE.size else 0.0)
    return dE - W, max(scale, 1e-300)


def steady_amplitude(t: np.ndarray, y: np.ndarray, period_s: float, start_s: float,
                     periods: int) -> tuple[float, float]:
    """Amplitude of ``y`` over ``periods`` whole periods from ``start_s``.

    Returns (half peak-to-peak after removing a linear trend, amplitude of the fundamental by a
    Fourier projection). The trend removal keeps a slowly decaying integral mode from inflating
    the peak-to-peak value.
    """
    dt = t[1] - t[0]
    k0 = int(round(start_s / dt))
    m = int(round(periods * period_s / dt))
    tt, yy = t[k0:k0 + m], y[k0:k0 + m]
    if yy.size < 2:
        raise ValueError(f"window of {periods} periods from {start_s} s is outside the run")
    A = np.vstack([np.ones_like(tt), tt - tt[0]]).T
    coef, *_ = np.linalg.lstsq(A, yy, rcond=None)
    r = yy - A @ coef
    w = 2 * np.pi / period_s
    c = 2 * np.mean(yy * np.exp(-1j * w * tt))
    return 0.5 * float(r.max() - r.min()), float(abs(c))


def step_halving_error(robot: linmodel.Robot, duration_s: float, motion: BaseMotion,
                       options: SimulationOptions, substeps: int = 2, vehicle: str = "prescribed",
                       sampled: bool = True, jit: bool | None = None) -> dict[str, float]:
    """Integrator accuracy: the run with ``substeps`` against ``2 substeps`` (same noise).

    Returns the max tip-error difference [m], the largest tip error [m], and the RK4 estimate of
    the coarse run's error, ``diff * 16/15``.
    """
    from .simulator import simulate   # here: the simulator imports this module (energy_residual)

    a = simulate(robot, duration_s, motion, options, vehicle=vehicle, sampled=sampled, substeps=substeps,
                 rng=np.random.default_rng(1), jit=jit)
    b = simulate(robot, duration_s, motion, options, vehicle=vehicle, sampled=sampled, substeps=2 * substeps,
                 rng=np.random.default_rng(1), jit=jit)
    diff = float(np.max(np.abs(a.error - b.error)))
    return {"max_difference_m": diff, "estimated_error_m": diff * 16 / 15,
            "max_error_m": float(np.max(np.abs(b.error))), "substeps": substeps,
            "relative_energy_residual": a.relative_energy_residual}
