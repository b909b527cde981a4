"""Disk margins (design.loops.disk_margins): closed forms, python-control, mu bounds, worst case."""

from __future__ import annotations

import json
import math

import control as ct
import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st

import linmodel
from design.loops.closed_loop import default_blocks
from design.loops.mu import mu_bounds, mu_upper, mu_upper_osborne
from design.loops.disk_margins import (broken_loop_of, disk_gain_phase, joint_loops_broken,
                                       loop_at_a_time_disk_margins, multiloop_disk_margin,
                                       perturbation_realisation, perturbed_closed_loop_poles,
                                       sensitivity_response)
from design.loops.frequency import continuous_joint_margins
from design.stability.disk_margin_check import nominal_sampled_loop

ROBOT = linmodel.paper_robot()


@pytest.fixture(scope="module")
def blocks():
    return default_blocks(ROBOT)


@pytest.mark.parametrize("zeta, wn", [(0.2, 1.0), (0.5, 3.0), (0.9, 0.1)])
def test_second_order_loop_balanced_closed_form(zeta, wn):
    """L = wn^2 / (s (s + 2 zeta wn)): M = (S - T)/2, |M|^2 = (1 + 4 w^2 wn^2 / |den|^2)/4, largest
    at w = wn, so alpha = 2 zeta / sqrt(1 + zeta^2) and the phase margin 2 atan(alpha / 2)."""
    loop = broken_loop_of(ct.ss(ct.tf([wn**2], [1, 2 * zeta * wn, 0])))
    m = loop_at_a_time_disk_margins(loop)[0]
    alpha = 2 * zeta / math.sqrt(1 + zeta**2)
    assert m.alpha == pytest.approx(alpha, rel=1e-9)
    assert m.frequency_rad_s == pytest.approx(wn, rel=1e-5)
    assert m.phase_margin_deg == pytest.approx(math.degrees(2 * math.atan(alpha / 2)), rel=1e-9)
    assert m.gain_margin[1] == pytest.approx((2 + alpha) / (2 - alpha), rel=1e-9)
    multi = multiloop_disk_margin(loop)
    assert multi.alpha == pytest.approx(alpha, rel=1e-9) and multi.alpha_upper == pytest.approx(alpha, rel=1e-9)


@pytest.mark.parametrize("zeta", [0.2, 0.4, 0.6])
def test_second_order_loop_complementary_sensitivity(zeta):
    """sigma = -1: M = -T, ||T|| = 1 / (2 zeta sqrt(1 - zeta^2)) at wn sqrt(1 - 2 zeta^2)."""
    wn = 2.0
    loop = broken_loop_of(ct.ss(ct.tf([wn**2], [1, 2 * zeta * wn, 0])))
    m = loop_at_a_time_disk_margins(loop, sigma=-1.0)[0]
    assert m.alpha == pytest.approx(2 * zeta * math.sqrt(1 - zeta**2), rel=1e-9)
    assert m.frequency_rad_s == pytest.approx(wn * math.sqrt(1 - 2 * zeta**2), rel=1e-5)
    alpha = m.alpha                          # sigma = -1: f = 1 + delta, a disk about 1
    assert m.gain_margin == pytest.approx((1 - alpha, 1 + alpha), rel=1e-12)


@pytest.mark.parametrize("k", [0.2, 0.5, 1.5])
def test_sampled_integrator_closed_form(k):
    """L = k / (z - 1): |M(e^{j th})| grows with th, so alpha = 2 (2 - k) / (2 + k) at Nyquist."""
    dt = 0.01
    loop = broken_loop_of(ct.ss(ct.tf([k], [1, -1], dt)))
    m = loop_at_a_time_disk_margins(loop)[0]
    assert m.alpha == pytest.approx(2 * (2 - k) / (2 + k), rel=1e-9)
    assert m.frequency_rad_s == pytest.approx(math.pi / dt, rel=1e-9)
    poles = perturbed_closed_loop_poles(loop, perturbation_realisation(m.factor, m.frequency_rad_s, dt))
    assert np.min(np.abs(poles + 1)) < 1e-6


def test_disk_phase_formula_against_the_disk_itself():
    """The phase margin is where e^{j phi} leaves the disk |delta(f)| < alpha, for any skew."""
    for sigma in (-1.0, -0.5, 0.0, 0.5, 1.0):
        for alpha in (0.1, 0.7, 1.2, 1.9):
            a, b = 0.5 * (1 - sigma), 0.5 * (1 + sigma)
            pm = disk_gain_phase(alpha, sigma)[2]
            phi = np.radians(np.linspace(0, 180, 200001))
            f = np.exp(1j * phi)
            inside = np.abs((f - 1) / (a + b * f)) < alpha
            edge = np.degrees(phi[~inside][0]) if (~inside).any() else 180.0
            assert pm == pytest.approx(edge, abs=2e-3), (sigma, alpha)


@st.composite
def siso_loops(draw):
    rng = np.random.default_rng(draw(st.integers(0, 100_000)))
    n = draw(st.integers(1, 5))
    A = rng.normal(size=(n, n)) - rng.uniform(-0.5, 2.0) * np.eye(n)   # open loop stable or not
    D = rng.normal(size=(1, 1)) * draw(st.sampled_from([0.0, 0.3]))
    L = ct.ss(A, rng.normal(size=(n, 1)), rng.uniform(0.2, 5.0) * rng.normal(size=(1, n)), D)
    return L, draw(st.booleans())


@settings(max_examples=20, deadline=None)
@given(siso_loops())
def test_disk_margins_within_classical_and_python_control(case):
    """Disk-based margins never exceed the classical ones (every phase crossover lies outside
    [g_min, g_max], every gain crossover beyond the disk's phase), and agree with
    control.disk_margins, which can only be larger on its grid."""
    L, discrete = case
    if discrete:
        L = ct.c2d(L, 0.05)
    loop = broken_loop_of(L)
    assume(loop.stable())
    m = loop_at_a_time_disk_margins(loop)[0]
    gmin, gmax = m.gain_margin
    gm, pm, _, wpc, wgc, _ = ct.stability_margins(L, returnall=True)

    def response(w):
        return complex(np.squeeze(L(np.exp(1j * w * L.dt) if discrete else 1j * w)))

    # python-control's crossovers are checked before use: on some discrete loops (its 'frd'
    # fallback) it reports gain crossovers where |L| is 0.38, phase crossovers where Im L / |L| is
    # 0.3-0.8; those within 0.1 % (its interpolation) bound the disk margin
    for g, w in zip(np.atleast_1d(gm), np.atleast_1d(wpc)):
        if np.isfinite(g) and g > 0 and w > 0 and abs(response(w).imag) <= 1e-3 * abs(response(w)):
            assert not (gmin * (1 + 1e-6) < g < gmax * (1 - 1e-6)), (g, gmin, gmax)
    for p, w in zip(np.atleast_1d(pm), np.atleast_1d(wgc)):
        if np.isfinite(p) and abs(abs(response(w)) - 1) <= 1e-3:
            assert abs(p) >= m.phase_margin_deg * (1 - 1e-6) - 1e-9
    top = math.pi / L.dt if discrete else 1e4 * max(1.0, np.abs(loop.closed_loop_A()).max())
    grid = np.concatenate([[0.0], np.geomspace(1e-4, top, 8000)])
    dm, _, _ = ct.disk_margins(L, grid)
    assert m.alpha <= dm * (1 + 1e-9)
    assert m.alpha == pytest.approx(dm, rel=5e-3)


@st.composite
def complex_matrices(draw, max_n: int = 5):
    n = draw(st.integers(1, max_n))
    rng = np.random.default_rng(draw(st.integers(0, 100_000)))
    scale = np.exp(rng.uniform(-3, 3, n))        # badly scaled rows: D-scaling matters
    return scale[:, None] * (rng.normal(size=(n, n)) + 1j * rng.normal(size=(n, n)))


@settings(max_examples=30, deadline=None)
@given(complex_matrices())
def test_mu_bounds_sandwich_and_destabilise(M):
    """rho(M) <= lower <= upper <= sigma_max(M); det(I - M Delta) = 0 with |delta_i| = 1/lower;
    with three blocks or fewer the D-scaled bound is mu itself, so the bounds meet."""
    lo, up, delta = mu_bounds(M)
    n = M.shape[0]
    assert np.abs(np.linalg.eigvals(M)).max() <= lo * (1 + 1e-9)
    assert lo <= up * (1 + 1e-9)
    assert up <= np.linalg.norm(M, 2) * (1 + 1e-9)
    assert np.allclose(np.abs(delta), 1 / lo, rtol=1e-9)
    assert abs(np.linalg.det(np.eye(n) - M @ np.diag(delta))) < 1e-8 * max(1.0, np.abs(M).max()) ** n
    if n <= 3:
        assert up - lo <= 1e-5 * up


@pytest.mark.parametrize("n", [1, 2, 3, 5])
def test_stacked_osborne_bound_is_the_one_matrix_bound_bit_for_bit(n):
    """The coarse frequency grid's bounds, all matrices at once, equal ``mu_upper(refine=False)``
    of each: badly scaled rows, zero rows and columns (Osborne skips them), all-zero matrices."""
    rng = np.random.default_rng(n)
    Ms = rng.normal(size=(120, n, n)) + 1j * rng.normal(size=(120, n, n))
    Ms[::7] *= 10.0 ** rng.uniform(-6, 6, (len(Ms[::7]), n, 1))
    if n > 1:
        Ms[::11, 0, 1:] = 0
        Ms[::13, 1:, 0] = 0
    Ms[::17] = 0
    one_at_a_time = np.array([mu_upper(M, refine=False)[0] for M in Ms])
    assert np.array_equal(mu_upper_osborne(Ms), one_at_a_time)
    assert mu_upper_osborne(Ms[:0]).shape == (0,)


@settings(max_examples=8, deadline=None)
@given(st.integers(0, 10_000), st.integers(2, 3), st.booleans())
def test_lower_below_upper_at_many_frequencies_of_random_loops(seed, n, discrete):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(2 * n, 2 * n))
    A -= (np.abs(np.linalg.eigvals(A)).max() + 0.5) * np.eye(2 * n)
    L = ct.ss(A, rng.normal(size=(2 * n, n)), rng.normal(size=(n, 2 * n)), np.zeros((n, n)))
    if discrete:
        L = ct.c2d(L, 0.1)
    loop = broken_loop_of(L)
    assume(loop.stable())
    S = sensitivity_response(loop, np.geomspace(1e-2, 10.0 if not discrete else math.pi / 0.1, 10))
    for Mk in S - 0.5 * np.eye(n):
        lo, up, _ = mu_bounds(Mk)
        assert lo <= up * (1 + 1e-9)
    m = multiloop_disk_margin(loop)
    assert m.alpha <= m.alpha_upper * (1 + 1e-9)
    assert m.alpha <= min(x.alpha for x in loop_at_a_time_disk_margins(loop)) * (1 + 1e-9)


@pytest.mark.parametrize("at", ["input", "output"])
def test_worst_case_perturbation_puts_a_pole_on_the_imaginary_axis(blocks, at):
    """The returned perturbation, realised as a real stable LTI system (gain times all-pass), closes
    the robot's continuous loop with a pole at j w* (all joints at once and one at a time)."""
    loop = joint_loops_broken(blocks, at)
    cases = [multiloop_disk_margin(loop)] + loop_at_a_time_disk_margins(loop)
    for m in cases:
        w = m.frequency_rad_s
        assert np.allclose(np.abs(m.delta[np.abs(m.delta) > 0]), m.alpha_upper, rtol=1e-9)
        for F in (perturbation_realisation(m.factor, w), m.factor):
            poles = perturbed_closed_loop_poles(loop, F)
            assert np.min(np.abs(poles - 1j * w)) < 1e-6, (m.channels, w)
    multi = cases[0]
    assert multi.alpha <= min(m.alpha for m in cases[1:]) * (1 + 1e-9)
    assert multi.mu_upper - multi.mu_lower <= 1e-6 * multi.mu_upper   # 3 joints: the bounds meet


def test_sampled_worst_case_perturbation_puts_a_pole_on_the_unit_circle():
    loop = nominal_sampled_loop(ROBOT)
    for m in [multiloop_disk_margin(loop)] + loop_at_a_time_disk_margins(loop):
        z = np.exp(1j * m.frequency_rad_s * loop.dt)
        poles = perturbed_closed_loop_poles(loop, perturbation_realisation(m.factor, m.frequency_rad_s, loop.dt))
        assert np.min(np.abs(poles - z)) < 1e-6, m.channels


def test_continuous_and_sampled_loops_agree_and_disk_is_below_classical(blocks):
    """The same loop (nominal pose, robot payload, broken at the plant input), continuous and
    sampled at 1 kHz: disk margins within 5 %; the disk phase margin below the classical one."""
    cont = joint_loops_broken(blocks, "input")
    samp = nominal_sampled_loop(ROBOT)
    mc, ms = multiloop_disk_margin(cont), multiloop_disk_margin(samp)
    assert ms.alpha == pytest.approx(mc.alpha, rel=0.05)
    assert ms.frequency_rad_s == pytest.approx(mc.frequency_rad_s, rel=0.05)
    classical = continuous_joint_margins(blocks)
    for dm, cm in zip(loop_at_a_time_disk_margins(cont), classical):
        assert dm.phase_margin_deg <= abs(cm["phase_margin_deg"]) + 1e-9


def test_unstable_nominal_loop_is_refused():
    loop = broken_loop_of(ct.ss(ct.tf([-2.0], [1, 1])))
    with pytest.raises(ValueError, match="unstable"):
        multiloop_disk_margin(loop)


def test_bode_json_carries_disk_margins_with_where_broken(capsys):
    from reports.cli import main
    assert main(["bode", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    at = [d["broken_at"] for d in doc["disk_margins"]]
    assert at[0].startswith("plant input") and at[1].startswith("plant output")
    for d in doc["disk_margins"]:
        assert d["loop"] == "continuous" and d["stable"]
        assert len(d["loop_at_a_time"]) == ROBOT.n
        assert d["multi_loop"]["mu_lower"] <= d["multi_loop"]["mu_upper"] * (1 + 1e-9)


@pytest.mark.parametrize("dt", [None, 0.01])
def test_perturbation_realisation_is_stable_and_equals_the_factor_at_its_frequency(dt):
    for w in (0.3, 50.0, 300.0):
        for ph in np.linspace(-math.pi + 1e-3, math.pi - 1e-3, 25):
            f = 0.7 * np.exp(1j * ph)
            F = perturbation_realisation(np.array([f, 1.2]), w, dt)
            p = 1j * w if dt is None else np.exp(1j * w * dt)
            G = F.C @ np.linalg.solve(p * np.eye(F.nstates) - F.A, F.B) + F.D if F.nstates else F.D
            assert np.allclose(np.diag(G), [f, 1.2], atol=1e-9) and abs(G[0, 1]) < 1e-12
            ev = np.linalg.eigvals(F.A) if F.nstates else np.zeros(0)
            assert np.all(ev.real < 0) if dt is None else np.all(np.abs(ev) < 1)
