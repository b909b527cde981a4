"""Speed of the contact-state estimator (design.contact.estimate_contact) and of Fig. 11's study.

Run: ``pytest tests/benchmarks/bench_contact.py -s`` (``-s`` prints the summary table).

- ``estimate``: :func:`design.contact.estimate_contact` per call on 300 of the Fig. 11 study's
  own inputs (seed 11, force noise 0.1 N, its pose errors);
- ``cone fit``: the per-hypothesis fit that dominates the estimator, the chi-square misfit of the
  wrench by nonnegative combinations of friction-cone edges (NNLS, 3 x 4), over the 225 grid pairs
  the two-point scan fits for a bridging hypothesis: ours (matrices built at once, the
  Lawson-Hanson routine called directly), against two peers on the same fits in the same run:
  ``scipy.optimize.nnls`` one fit at a time from per-fit Python lists (as the estimator did
  before), and cvxpy (``sum_squares``, ``x >= 0``, default solver) on 20 of them;
  every answer checked against the peers';
- ``fig11``: the whole study, 1,000 trials x 6 noise levels (one round).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from scipy.optimize import nnls

import design.contact as dc
from design.contact import cone_fit, hypotheses
from design.contact.montecarlo import draw_single_contact, location_error_study

RESULTS: dict[str, float] = {}


@pytest.fixture(scope="module")
def geom():
    return dc.paper_geometry()


@pytest.fixture(scope="module")
def inputs(geom):
    """300 (wrench, believed pose) pairs of the Fig. 11 study at 0.1 N (same seed and draws)."""
    rng = np.random.default_rng(11)
    pose_sigma = (1e-3, 1e-3, math.radians(0.5))
    trials = 300
    draws = [draw_single_contact(geom, rng) for _ in range(trials)]
    pose_err = rng.normal(0.0, 1.0, (trials, 3)) * np.asarray(pose_sigma)
    noise = rng.normal(0.0, 1.0, (trials, 3)) * np.array([0.1, 0.1, 0.01])
    return [(w + noise[k], pose.moved(pose_err[k])) for k, (_, pose, _, w) in enumerate(draws)], pose_sigma


def test_estimate_per_call(benchmark, geom, inputs):
    cases, pose_sigma = inputs
    nm = dc.NoiseModel(0.1)

    def run():
        return [dc.estimate_contact(w, p, geom, noise=nm, pose_sigma=pose_sigma) for w, p in cases]

    out = benchmark.pedantic(run, rounds=3, iterations=1)
    assert len(out) == len(cases)
    RESULTS["estimate_contact per call, ms"] = 1e3 * benchmark.stats.stats.mean / len(cases)


def _scan_fits(geom):
    """The 225 grid pairs of a bridging scan (left side face x end face) and a wrench."""
    o = geom.obj
    s = o.sensor
    phi = math.atan(geom.mu)
    a1, d1, n1 = o.face("left")
    a2, d2, n2 = o.face("end")
    grids, _, ii, jj = hypotheses._scan_layout(min(o.length, 0.234), o.width, 25)
    p1 = a1 + d1 * grids[0][ii][:, None]
    p2 = a2 + d2 * grids[1][jj][:, None]
    e1 = cone_fit._edges(n1, phi)
    e2 = cone_fit._edges(n2, phi)
    w = np.array([3.0, 5.0, 0.4])
    sig = dc.NoiseModel(0.1).sigmas
    return w, sig, s, p1, p2, e1, e2


def test_cone_fit_against_peers(geom):
    w, sig, s, p1, p2, e1, e2 = _scan_fits(geom)
    m = len(p1)
    edges = ((e1[0], e1[1]), (e2[0], e2[1]))

    def ours():
        return cone_fit._fit_cones_arms(w / sig, sig[:, None], p1 - s, p2 - s, edges)

    def scipy_peer():
        out = np.empty(m)
        for k in range(m):
            cols = [(p1[k], e) for e in e1] + [(p2[k], e) for e in e2]
            A = np.array([[e[0], e[1], float((p - s)[0] * e[1] - (p - s)[1] * e[0])] for p, e in cols]).T / sig[:, None]
            r = nnls(A, w / sig)[1]
            out[k] = r * r
        return out

    def timed(f, reps):
        best = math.inf
        for _ in range(reps):
            t = time.perf_counter()
            r = f()
            best = min(best, time.perf_counter() - t)
        return r, best

    r_ours, t_ours = timed(ours, 20)
    r_scipy, t_scipy = timed(scipy_peer, 5)
    np.testing.assert_array_equal(r_ours, r_scipy)  # the same routine on the same matrices
    RESULTS["cone fit (NNLS 3x4) per fit, ours, us"] = 1e6 * t_ours / m
    RESULTS["cone fit per fit, scipy.optimize.nnls one at a time, us"] = 1e6 * t_scipy / m

    cp = pytest.importorskip("cvxpy")
    n_cv = 20
    x = cp.Variable(4, nonneg=True)
    Ap = cp.Parameter((3, 4))
    prob = cp.Problem(cp.Minimize(cp.sum_squares(Ap @ x - w / sig)))
    t = time.perf_counter()
    r_cv = []
    for k in range(n_cv):
        cols = [(p1[k], e) for e in e1] + [(p2[k], e) for e in e2]
        Ap.value = np.array([[e[0], e[1], float((p - s)[0] * e[1] - (p - s)[1] * e[0])] for p, e in cols]).T / sig[:, None]
        prob.solve()
        r_cv.append(prob.value)
    t_cv = time.perf_counter() - t
    np.testing.assert_allclose(r_ours[:n_cv], r_cv, rtol=1e-4, atol=1e-6)
    RESULTS["cone fit per fit, cvxpy, us"] = 1e6 * t_cv / n_cv


def test_fig11_study(benchmark, geom):
    st = benchmark.pedantic(lambda: location_error_study(geom), rounds=1, iterations=1)
    assert st.trials_per_level == 1000 and len(st.rms_error_m) == 6
    RESULTS["Fig. 11 study, 1000 trials x 6 levels, s"] = benchmark.stats.stats.mean


def teardown_module(module):
    print("\n\ncontact estimator benchmark")
    for k, v in RESULTS.items():
        print(f"  {k:60s} {v:10.3f}")
    us = RESULTS.get("cone fit (NNLS 3x4) per fit, ours, us")
    if us:
        for k in ("cone fit per fit, scipy.optimize.nnls one at a time, us", "cone fit per fit, cvxpy, us"):
            if k in RESULTS:
                print(f"  {k[:-4]}: {RESULTS[k] / us:.1f}x ours")
