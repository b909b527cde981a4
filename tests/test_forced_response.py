"""Table 2's forced response (design.simulation.forced_response): the fit, and that it holds still."""

from __future__ import annotations


import numpy as np
import pytest

import linmodel
from design.simulation.accuracy import sinusoid_fit, sinusoid_fits, steady_amplitude
from design.simulation.forced_response import fit_periods, forced_responses
from design.simulation.table2 import Table2Scenario, scenario_robot

ROBOT = linmodel.paper_robot()


@pytest.mark.parametrize("f, amp, noise", [(0.5, 2e-3, 1e-3), (0.06, 3e-4, 2e-4), (100.0, 5e-2, 5e-2)])
def test_fit_recovers_a_sinusoid_in_noise_with_harmonics_and_drift(f, amp, noise):
    """Fundamental, a 2nd harmonic, an offset, a slow drift and white noise: the fit returns the
    fundamental's amplitude and phase, the harmonic and the noise RMS; the half peak-to-peak of a
    detrended window (the old reading) does not."""
    rng = np.random.default_rng(3)
    dt = 1e-3
    periods = fit_periods(f, 20.0)
    t = np.arange(int(round((1.0 + periods / f) / dt) + 10)) * dt
    phase = 0.7
    y = (amp * np.cos(2 * np.pi * f * t + phase) + 0.3 * amp * np.cos(4 * np.pi * f * t - 1.0)
         + 1e-3 + 2e-5 * t + noise * rng.standard_normal(t.size))
    fit = sinusoid_fit(t, y, f, 1.0, periods, harmonics=3)
    n = fit.samples
    tol = 4 * noise * np.sqrt(2 / n)                    # 4 sigma of a least-squares amplitude
    assert fit.amplitude == pytest.approx(amp, abs=tol)
    assert fit.amplitudes[1] == pytest.approx(0.3 * amp, abs=tol)
    assert fit.amplitudes[2] == pytest.approx(0.0, abs=tol)
    assert np.angle(np.exp(1j * (fit.phases_rad[0] - phase))) == pytest.approx(0.0, abs=tol / amp)
    assert fit.residual_rms == pytest.approx(noise, rel=0.05)
    assert fit.trend_per_s == pytest.approx(2e-5, abs=10 * noise / (n * dt) ** 1.5 + 1e-12)
    p2p = steady_amplitude(t, y, 1 / f, 1.0, periods)[0]
    assert abs(p2p - amp) > 10 * tol                       # noise and the harmonic inflate it


def test_fits_of_many_series_equal_numpy_lstsq_one_by_one():
    """One QR factorisation for every column: each fit's coefficients are NumPy's SVD least
    squares of that column alone (an independent solver), to rounding."""
    rng = np.random.default_rng(5)
    f, dt, periods, start = 0.1, 1e-3, 3, 0.5
    t = np.arange(int((start + periods / f) / dt) + 5) * dt
    Y = np.cos(2 * np.pi * f * t)[:, None] * rng.uniform(1e-4, 1e-2, 6) + 1e-3 * rng.standard_normal((t.size, 6))
    fits = sinusoid_fits(t, Y, f, start, periods, harmonics=3)
    k0, m = int(round(start / dt)), int(round(periods / f / dt))
    tt = t[k0:k0 + m]
    A = np.column_stack([np.ones(m), tt - tt.mean()] + [g(k * 2 * np.pi * f * tt) for k in (1, 2, 3)
                                                           for g in (np.cos, np.sin)])
    for j, fit in enumerate(fits):
        c = np.linalg.lstsq(A, Y[k0:k0 + m, j], rcond=None)[0]
        assert fit.offset == pytest.approx(c[0], rel=1e-10, abs=1e-15)
        np.testing.assert_allclose(fit.amplitudes, [np.hypot(c[2 + 2 * i], c[3 + 2 * i]) for i in range(3)],
                                   rtol=1e-9, atol=1e-14)
        alone = sinusoid_fit(t, Y[:, j], f, start, periods, harmonics=3)
        assert fit.amplitudes == pytest.approx(alone.amplitudes, rel=1e-12)


def test_a_diverged_run_has_a_nan_fit_and_leaves_the_others_alone():
    """A run that blew up (inf, then NaN) in the window: its fit is NaN throughout, its seeds'
    spread NaN (shown as diverged), and every other column's fit is the one it has alone."""
    from design.simulation.forced_response import SeedStats
    rng = np.random.default_rng(3)
    f, dt, periods, start = 0.5, 1e-3, 2, 0.5
    t = np.arange(int((start + periods / f) / dt) + 5) * dt
    Y = np.sin(2 * np.pi * f * t)[:, None] * [1e-3, 2e-3, 3e-3] + 1e-5 * rng.standard_normal((t.size, 3))
    Y[2000:, 1] = np.inf
    Y[2100:, 1] = np.nan
    fits = sinusoid_fits(t, Y, f, start, periods)
    bad = fits[1]
    assert all(np.isnan(v) for v in (*bad.amplitudes, *bad.phases_rad, bad.offset, bad.trend_per_s, bad.periodic,
                                       bad.residual_rms))
    for j in (0, 2):
        alone = sinusoid_fit(t, Y[:, j], f, start, periods)
        assert fits[j].amplitudes == pytest.approx(alone.amplitudes, rel=1e-12)
        assert fits[j].residual_rms == pytest.approx(alone.residual_rms, rel=1e-12)
    st = SeedStats((fits[0].amplitude, bad.amplitude))
    assert np.isnan(st.mean) and np.isnan(st.spread)
    assert SeedStats((0.0, 0.0)).spread == 0.0


def test_page_filters_name_what_a_nan_means():
    from reports.templating import environment
    env = environment()
    assert env.filters["mm"](float("nan")) == "diverged" and env.filters["mm"](float("inf")) == "diverged"
    assert env.filters["mm"](1.5e-3) == "1.5" and env.filters["num"](float("nan")) == "n/a"
    assert env.filters["pct"](float("nan"), ".0f", "%") == "n/a" and env.filters["pct"](0.25, ".0f", "%") == "25%"
    assert env.filters["cell"](float("nan")) == "n/a" and env.filters["cell"](0.123456) == "0.1235"
    assert env.tests["nan"](float("nan")) and not env.tests["nan"](1.0) and not env.tests["nan"](None)
    assert env.from_string("{{ 'd' if x is nan else x }}").render(x=float("nan")) == "d"


def test_fit_window_outside_the_run_is_refused():
    t = np.arange(1000) * 1e-3
    with pytest.raises(ValueError, match="outside the run"):
        sinusoid_fit(t, np.zeros_like(t), 0.5, 0.5, 2)


def _holds_still(freqs, seeds, window_s, ddcs):
    """The forced responses at ``settle_s`` 2 and 20 s: ``{(settle, ddc): [ForcedResponse]}``."""
    out = {}
    for settle in (2.0, 20.0):
        sc = Table2Scenario(settle_s=settle, seeds=seeds, fit_window_s=window_s)      # the default method
        r = scenario_robot(ROBOT, sc)
        for ddc in ddcs:
            out[settle, ddc] = forced_responses(r, sc, ddc, frequencies_hz=freqs)
    return out


def _assert_holds_still(out, ddcs):
    for ddc in ddcs:
        for a, b in zip(out[2.0, ddc], out[20.0, ddc]):
            for i in (0, 1):
                assert b.forced[i].mean == pytest.approx(a.forced[i].mean, rel=0.05), (a.frequency_hz, ddc, i)
                assert a.forced[i].spread <= 0.10 and b.forced[i].spread <= 0.10, (a.frequency_hz, ddc, i)


def test_forced_response_with_ddc_at_0_1_hz_holds_still():
    """With DDC at 0.1 Hz the forced response (x 4 um, y 13 um: far below one encoder count at
    the tip, about 0.17 mm, and below the 0.1 / 0.66 mm broadband residual) changes by at most
    5 % between settle_s 2 s and 20 s and by at most 10 % between seeds. With one run and its
    noise-only twin (the quantiser on) it spread 119-179 % over seeds; the antithetic pair with the
    quantiser off, and the start refined by shooting (``forced_method = "antithetic"``, the
    default), hold it to under 1 %."""
    _assert_holds_still(_holds_still((0.1,), 3, 10.0, (True,)), (True,))


@pytest.mark.slow
def test_forced_response_is_independent_of_settle_time_and_seed():
    """Every entry from 0.06 to 1 Hz, with and without DDC, both axes (the Table 2 scenario's
    window and 5 seeds): at most 5 % between settle_s 2 s and 20 s, at most 10 % between seeds."""
    _assert_holds_still(_holds_still((0.06, 0.1, 0.5, 1.0), 5, 20.0, (False, True)), (False, True))


def test_refined_start_never_raises_and_never_worsens_the_linear_one():
    """A 5-link arm made from the example (its loop has a mode on the unit circle, which made
    ``I - A^N`` singular): the refined start is finite, and one period later it is no farther from
    itself than the linear start is."""
    from design.simulation import SimulationOptions, simulator
    from design.simulation.periodic import linear_periodic_start
    from strategies import example_arm
    sc = Table2Scenario()
    r = scenario_robot(linmodel.robot_from_dict(example_arm(5)), sc)
    sim = simulator(r, "prescribed", True, sc.substeps)
    opts = SimulationOptions(quantise=False, ddc=True)
    motion = sc.motion(1.0)
    N = int(round(1.0 / (motion.frequency_hz * sim.dt)))
    nd = sim.state.slices["c"].stop

    def mismatch(X):
        res = sim.run(N * sim.dt, motion, opts, X0=X, noise=np.zeros((3, N)))
        return np.abs(res.final_state[:nd] - X[:nd]).max()

    X_lin = linear_periodic_start(sim, motion, opts)
    X = sim.periodic_start(motion, opts, refine=True)
    assert np.all(np.isfinite(X))
    assert mismatch(X) <= mismatch(X_lin)


@pytest.mark.slow
def test_tuned_gains_are_no_worse_in_table2():
    """The shipped tuned gains against Table 1's in Table 2's forced response (the default
    measurement, 5 seeds): no entry from 0.06 to 1 Hz, with or without DDC, x or y, is worse, and
    with DDC at 0.06 and 0.1 Hz both axes are at most 0.5 mm."""
    from reports.sections import tuning as section
    sc = Table2Scenario()
    freqs = (0.06, 0.1, 0.5, 1.0)
    for ddc in (True, False):
        before = forced_responses(scenario_robot(ROBOT, sc), sc, ddc, frequencies_hz=freqs)
        after = forced_responses(scenario_robot(section.tuned_paper_robot(), sc), sc, ddc, frequencies_hz=freqs)
        for b, a in zip(before, after):
            for i in (0, 1):
                assert a.forced[i].mean <= b.forced[i].mean, (a.frequency_hz, ddc, i)
                if ddc and a.frequency_hz <= 0.1:
                    assert a.forced[i].mean <= 0.5e-3
