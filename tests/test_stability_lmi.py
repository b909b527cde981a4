"""Robust LMI certificate (design.stability.lmi): a common quadratic Lyapunov
function where one is known to exist, a verified "none" where one provably cannot, the paper
robot's close vertex pair, and the a-posteriori check catching a spoiled P. Each verdict is
confirmed on an independent path (hand-built P, convex-combination argument, SciPy's
generalised symmetric eigensolver in the original coordinates, switching simulation)."""

from __future__ import annotations


import numpy as np
import pytest
import scipy.linalg as sla

import linmodel
from design.stability.certificate import certify
from design.stability.grid import certification_grid, evaluate_grid
from design.stability.period_loop import coupled_blocks, period_loop
from design.stability.lmi import a_posteriori, check_common_lyapunov, robust_lmi
from design.stability.lmi_coordinates import balance, modal_coordinates
from linmodel.discrete import bilinear_to_continuous


TS = 0.01


def _rot(r: float, th: float) -> np.ndarray:
    return r * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])


def _gen_max(P: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Independent: largest generalised eigenvalue of (A^T P A - P, P), SciPy, original coordinates."""
    return np.array([sla.eigh(a.T @ P @ a - P, P, eigvals_only=True)[-1] for a in A])


def test_known_common_P_found_with_the_best_rate():
    """A_k = S^-1 (r_k R(theta_k)) S: P* = S^T S is common, and it is the best one (the
    rotations are normal in S coordinates), so the best common rate is the slowest pole's,
    known in closed form for the Tustin map: Re = (2/Ts)(r^2 - 1) / (r^2 + 2 r cos th + 1)."""
    S = np.array([[1.0, 3.0], [0.0, 0.2]])
    rs, ths = (0.95, 0.90), (0.3, 1.1)
    A = np.stack([np.linalg.solve(S, _rot(r, t) @ S) for r, t in zip(rs, ths)])
    alpha_hand = min(-(2 / TS) * (r * r - 1) / (r * r + 2 * r * np.cos(t) + 1) for r, t in zip(rs, ths))
    res = robust_lmi(A, TS, steps=8)
    assert res.certified and res.status.startswith("optimal")
    assert res.alpha_max == pytest.approx(alpha_hand, rel=1e-9)
    assert 0.99 * alpha_hand <= res.margin <= alpha_hand * (1 + 1e-9)
    assert res.decay_upper == pytest.approx(alpha_hand, rel=1e-9)
    # the P found works (independently checked), and so does the hand-built one
    assert np.all(_gen_max(res.P, A) < 0)
    assert np.all(check_common_lyapunov(S.T @ S, A, TS) < 0)
    # P's discrete contraction per sample agrees with the slowest radius (hand: ||r R||_I = r)
    assert a_posteriori(res.P, A, TS)["rho"] == pytest.approx(max(rs), abs=2e-3)


def test_no_common_P_when_a_convex_combination_is_unstable():
    """Classic pair: C1 = [[-1, 10], [0, -1]], C2 = C1^T, each Hurwitz, their average has
    eigenvalue +4. A common P for A_k = expm(Ts C_k) would make every convex combination of
    the A_k contract in P's norm; the average does not (spectral radius > 1): none exists."""
    C1 = np.array([[-1.0, 10.0], [0.0, -1.0]])
    A = np.stack([sla.expm(TS * C1), sla.expm(TS * C1.T)])
    assert np.all(np.abs(np.linalg.eigvals(A)).max(axis=1) < 1)
    assert np.abs(np.linalg.eigvals(A.mean(axis=0))).max() > 1           # the independent proof
    res = robust_lmi(A, TS)
    assert not res.certified and res.P is None
    # verified bracket on the best common rate: lower bound from a P found, upper from the dual
    T = bilinear_to_continuous(A, TS)
    combo_bound = -np.linalg.eigvals(T.mean(axis=0)).real.max()       # any common P's rate <= this
    assert res.margin < 0 and res.margin <= combo_bound
    assert res.upper_source.startswith("dual certificate") and res.decay_upper < 0
    assert res.margin <= res.decay_upper
    assert "none exists" in res.reason
    # the candidate really achieves its (negative) rate: V grows at most that fast
    from design.stability.lmi import decay_rate
    assert decay_rate(res.candidate, T).min() == pytest.approx(res.margin, rel=1e-6)


def test_the_verdict_alone_takes_one_solve_for_a_certificate_and_a_dual_for_none():
    """``refine=False``: the margin-maximising solve first. Where a common P exists its own P
    certifies (one solve, a verified positive rate, the hand-built pair above); where none does
    (the classic pair), a verified dual certificate proves it (``hi <= 0``) within the steps, the
    margin solve's P kept as the best found."""
    S = np.array([[1.0, 3.0], [0.0, 0.2]])
    A = np.stack([np.linalg.solve(S, _rot(r, t) @ S) for r, t in ((0.95, 0.3), (0.90, 1.1))])
    yes = robust_lmi(A, TS, refine=False)
    assert yes.certified and yes.margin > 0 and yes.solves == 1 and yes.log[0][0] == "margin"
    assert np.all(_gen_max(yes.P, A) < 0)
    C1 = np.array([[-1.0, 10.0], [0.0, -1.0]])
    no = robust_lmi(np.stack([sla.expm(TS * C1), sla.expm(TS * C1.T)]), TS, refine=False)
    assert not no.certified and no.decay_upper <= 0 and "none exists" in no.reason
    assert [e[0] for e in no.log][0] == "margin" and {e[0] for e in no.log[1:]} == {"dual"}
    assert no.margin == no.log[0][3]


def test_unstable_vertex_not_attempted():
    A = np.stack([_rot(0.9, 0.2), _rot(1.01, 0.2)])
    res = robust_lmi(A, TS)
    assert res.status == "not attempted" and not res.certified and "unstable" in res.reason


def test_modal_coordinates_block_diagonalise():
    rng = np.random.default_rng(1)
    M = rng.standard_normal((6, 6)) - 3 * np.eye(6)
    W = modal_coordinates(M)
    J = np.linalg.solve(W, M @ W)
    ev = np.sort_complex(np.linalg.eigvals(M))
    # off the 1x1/2x2 diagonal blocks J vanishes
    off = np.abs(J) * (np.abs(np.subtract.outer(np.arange(6), np.arange(6))) > 1)
    assert off.max() < 1e-9 * np.abs(M).max()
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(J)), ev, atol=1e-9)
    d = balance(J[None])
    assert np.all(np.log2(d) == np.round(np.log2(d)))                    # exact powers of two


@pytest.fixture(scope="module")
def close_pair():
    """The paper robot's sampled PID loop at the nominal pose, payloads 7.5 .. 8 kg (6 points)."""
    robot = linmodel.paper_robot()
    grid = certification_grid(robot, 6, (7.5, 8.0), 0.0)
    loop = period_loop(robot, evaluate_grid(robot, grid))
    idx = np.sort(np.concatenate(coupled_blocks(loop.A)))     # the pose-dependent part, as certify
    A = loop.A[:, idx][:, :, idx]
    v = np.flatnonzero(grid.vertex_mask())
    return robot, grid, loop, A, v


def test_paper_robot_close_pair_has_common_P(close_pair):
    """By continuity a common P must exist for the close vertex pair 7.5 / 8 kg (the loop is
    robustly stable around it); the earlier unconditioned LMI reported none (margin -1.3e-4)."""
    robot, grid, loop, A, v = close_pair
    assert v.size == 2
    res = robust_lmi(A[v], loop.Ts, centre=1)
    assert res.certified, res.reason
    # the rate is positive and cannot beat the slowest pole (the integral zero Ki/Kp of joint 1)
    ki, kp = robot.controller.ki[0], robot.controller.kp[0]
    assert 0.5 * res.alpha_max < res.margin <= res.alpha_max
    assert res.alpha_max == pytest.approx(ki / kp, rel=0.01)
    # a posteriori on every grid point (the interior payloads too), two independent ways
    post = check_common_lyapunov(res.P, A, loop.Ts)
    assert post.max() < 0
    assert np.all(_gen_max(res.P, A) < 0)
    np.testing.assert_allclose(_gen_max(res.P, A), post, rtol=1e-3, atol=1e-12)
    # V decreases along a randomly switched trajectory over the grid's loops
    rng = np.random.default_rng(0)
    x = rng.standard_normal(A.shape[1])
    V = [x @ res.P @ x]
    for k in rng.integers(0, A.shape[0], 2000):
        x = A[k] @ x
        V.append(x @ res.P @ x)
    assert np.all(np.diff(V) < 0)


def test_a_posteriori_catches_spoiled_P(close_pair):
    """P + c v v^T (still positive definite) with v along a velocity state: no longer a
    Lyapunov function; the check flags it exactly where SciPy's eigensolver does."""
    robot, grid, loop, A, v = close_pair
    res = robust_lmi(A[v], loop.Ts, centre=1)
    e = np.zeros(A.shape[1])
    e[robot.n] = 1.0                                            # theta1_dot
    bad = res.P + 10 * np.linalg.eigvalsh(res.P)[-1] * np.outer(e, e)
    assert np.linalg.eigvalsh(bad)[0] > 0
    ref = _gen_max(bad, A)
    post = check_common_lyapunov(bad, A, loop.Ts)
    assert ref.max() > 0 and post.max() > 0
    np.testing.assert_array_equal(post > 0, ref > 0)
    summary = a_posteriori(bad, A, loop.Ts)
    assert summary["failures"] == int((ref > 0).sum()) and summary["rho"] > 1
    # an indefinite matrix is no Lyapunov function either
    assert np.all(check_common_lyapunov(-res.P, A, loop.Ts) == np.inf)


def test_certify_close_pair_robust_check_passes():
    """Through design.stability.certify (the caller): the robust check passes over 7.5 .. 8 kg
    at the nominal pose even when required."""
    robot = linmodel.paper_robot()
    cert = certify(robot, 3, (7.5, 8.0), 0.0, scope=("sampled",), require_robust=True)
    c = {x.name: x for x in cert.checks}["robust_common_lyapunov"]
    assert c.passed and c.margin > 0, c.note
    assert c.numbers["a_posteriori_max_eig"] < 0


def test_an_lmi_too_large_for_its_time_is_reported_not_run(monkeypatch):
    """Past the estimated time of one solve the robust LMI is not attempted: a 'not run' check
    (information, with the estimate and the reason), unless it counts for the verdict."""
    import design.stability.certificate as cert
    from design.stability.lmi import solve_seconds
    robot = linmodel.paper_robot()
    grid = certification_grid(robot, 2)
    S = np.array([[1.0, 3.0], [0.0, 0.2]])
    A = np.stack([np.linalg.solve(S, _rot(0.9, 0.2 + 0.01 * k) @ S) for k in range(grid.size)])
    monkeypatch.setattr(cert, "MAX_SOLVE_SECONDS", 0.5 * solve_seconds(int(grid.vertex_mask().sum()), 2))
    skipped = cert._robust_check(robot, grid, A, TS, False, {})
    assert skipped.verdict == "not run" and not skipped.required and not skipped.passed
    assert "not attempted" in skipped.numbers["reason"] and skipped.numbers["estimated_seconds_per_solve"] > 0
    ran = cert._robust_check(robot, grid, A, TS, True, {})
    assert ran.verdict == "pass" and ran.required
