"""How accurate a simulation is, and what it measured: step halving, the energy balance, amplitudes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_triangular

import linmodel

from .motion import BaseMotion
from .options import SimulationOptions

__all__ = ["steady_amplitude", "step_halving_error", "SinusoidFit", "sinusoid_fit", "sinusoid_fits"]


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


@dataclass(frozen=True)
class SinusoidFit:
    """A least-squares fit ``y ~ c0 + c1 (t - t_mid) + sum_k a_k cos(k w t + phi_k)`` over a window.

    ``amplitudes[k - 1]`` is ``a_k`` (``k = 1`` the fundamental, at the fitted frequency),
    ``periodic`` half the peak-to-peak of the fitted periodic part (every harmonic),
    ``residual_rms`` the RMS of what the fit leaves (the broadband part). Units of ``y``.
    """

    amplitudes: tuple[float, ...]
    phases_rad: tuple[float, ...]
    offset: float
    trend_per_s: float
    periodic: float
    residual_rms: float
    samples: int

    @property
    def amplitude(self) -> float:
        """The fundamental's amplitude."""
        return self.amplitudes[0]


def sinusoid_fit(t: np.ndarray, y: np.ndarray, frequency_hz: float, start_s: float, periods: int,
                 harmonics: int = 3) -> SinusoidFit:
    """Fit a sinusoid at ``frequency_hz`` and its harmonics ``2..harmonics`` (those below the
    Nyquist frequency of ``t``'s step), with an offset and a linear trend, to ``y`` over
    ``periods`` whole periods from ``start_s`` (:func:`sinusoid_fits` of one series).

    The trend absorbs a slow drift (an integral mode) that would otherwise leak into the
    fundamental of a short window; over whole periods the regressors are nearly orthogonal.
    """
    return sinusoid_fits(t, np.asarray(y)[:, None], frequency_hz, start_s, periods, harmonics)[0]


def sinusoid_fits(t: np.ndarray, Y: np.ndarray, frequency_hz: float, start_s: float, periods: int,
                  harmonics: int = 3) -> list[SinusoidFit]:
    """:func:`sinusoid_fit` of every column of ``Y`` (N, k) sampled at ``t`` (N,), with one
    factorisation: least squares by a QR decomposition of the regressors (``numpy.linalg.qr``;
    over whole periods, with the trend centred, they are well conditioned). A column with a sample
    that is not finite in the window (a run that diverged) gets a fit whose values are all NaN."""
    dt = t[1] - t[0]
    k0 = int(round(start_s / dt))
    m = int(round(periods / frequency_hz / dt))
    tt, YY = t[k0:k0 + m], np.asarray(Y, float)[k0:k0 + m]
    if YY.shape[0] < m or m < 4:
        raise ValueError(f"window of {periods} periods from {start_s} s is outside the run")
    w = 2 * np.pi * frequency_hz
    ks = [k for k in range(1, max(1, harmonics) + 1) if k == 1 or k * frequency_hz < 0.5 / dt]
    cols = [np.ones_like(tt), tt - tt.mean()]
    for k in ks:
        cols += [np.cos(k * w * tt), np.sin(k * w * tt)]
    A = np.column_stack(cols)
    Q, R = np.linalg.qr(A)
    # a run that diverged (a sample not finite in the window) has no fit: every value NaN
    finite = np.isfinite(YY).all(axis=0)
    if finite.all():
        C = solve_triangular(R, Q.T @ YY)
    else:
        C = np.full((A.shape[1], YY.shape[1]), np.nan)
        C[:, finite] = solve_triangular(R, Q.T @ YY[:, finite])
    fits = []
    for j in range(YY.shape[1]):
        c, yy = C[:, j], YY[:, j]
        per = A[:, 2:] @ c[2:]
        r = yy - A @ c
        amp = tuple(float(np.hypot(c[2 + 2 * i], c[3 + 2 * i])) for i in range(len(ks)))
        ph = tuple(float(np.arctan2(-c[3 + 2 * i], c[2 + 2 * i])) for i in range(len(ks)))
        fits.append(SinusoidFit(amp, ph, float(c[0]), float(c[1]), 0.5 * float(per.max() - per.min()),
                                float(np.sqrt(np.mean(r * r))), int(m)))
    return fits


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
