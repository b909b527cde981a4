"""Least-resistance planner and quasi-static insertion (design.contact.planner)."""

from __future__ import annotations

import json
import math

import cvxpy as cp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from design.contact.errors import ContactError
from design.contact.geometry import InsertionGeometry, ObjectGeometry, Pose, SiteGeometry, paper_geometry
from design.contact.states import ContactState, configure_state
from design.contact.wrench import NoiseModel
from design.contact.planner import (PlannerParams, least_resistance_direction, quasi_static_step,
                                      simulate_insertion)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=3, max_size=3), st.integers(0, 2), st.integers(0, 10**6))
def test_projection_matches_cvxpy(goal, m, seed):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(m, 3))
    relief, length = 0.1, 0.5  # well scaled, so that the reference solver is accurate to 1e-7
    d = least_resistance_direction(np.array(goal), A, relief, length)
    x = cp.Variable(3)
    W = np.diag([1.0, 1.0, length])
    cons = [A @ x >= relief] if m else []
    # Clarabel at tight tolerances: its default gap left 3e-6 errors where the goal is already admissible
    cp.Problem(cp.Minimize(cp.sum_squares(W @ (x - np.array(goal)))), cons).solve(
        solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    np.testing.assert_allclose(d, x.value, atol=1e-6)


def test_projection_hand_case():
    # a floor contact under the origin (normal +y, no arm): the downward goal is stopped, lateral kept
    d = least_resistance_direction(np.array([1e-3, -1e-3, 0.0]), np.array([[0.0, 1.0, 0.0]]), relief=1e-4)
    np.testing.assert_allclose(d, [1e-3, 1e-4, 0.0], atol=1e-15)


def _corner_on_top():
    g = InsertionGeometry(ObjectGeometry(0.04, 0.2), SiteGeometry(0.05, 0.05), 0.3)
    return g, configure_state(ContactState.CORNER_ON_SITE, g, variant="BL@top_left", tilt=0.05, param=0.9)


def test_quasi_static_stick_and_slide_by_hand():
    g, pose = _corner_on_top()
    k = 2000.0
    stiff = (k, 1e9)  # rotation locked: a point contact under a translating spring
    n = np.array([math.sin(0.05), math.cos(0.05)])  # top surface normal in the object frame, world = (0, 1)
    del n
    # push 1 mm down and 0.2 mm across: spring force (0.4, -2) N is inside the cone (0.4 <= 0.3 * 2): stick
    new, cs, _ = quasi_static_step(pose, pose.moved([2e-4, -1e-3, 0.0]), g, stiff)
    np.testing.assert_allclose(new.array, pose.array, atol=1e-9)
    F = sum(c.force for c in cs)
    F_world = np.array([[math.cos(0.05), -math.sin(0.05)], [math.sin(0.05), math.cos(0.05)]]) @ F
    np.testing.assert_allclose(F_world, [-0.4, 2.0], atol=1e-6)
    # 1.5 mm across: 3 N > 0.6 N, it slides; friction 0.6 N leaves 0.3 mm of spring stretch: moves 1.2 mm
    new, cs, _ = quasi_static_step(pose, pose.moved([1.5e-3, -1e-3, 0.0]), g, stiff)
    assert new.x - pose.x == pytest.approx(1.2e-3, abs=1e-8)
    assert new.y == pytest.approx(pose.y, abs=1e-9)


def test_contact_modes_are_tried_in_order_of_preference():
    """The quasi-static step takes the first consistent mode in this order: every mode once, fewer
    active contacts first, then fewer sliding, ties in enumeration order (as the minimum of
    ``(active, sliding)`` over all consistent modes, the first found among equals)."""
    import itertools

    from design.contact.planner import _modes_in_preference
    for n in range(4):
        order = _modes_in_preference(n)
        assert sorted(order) == sorted(itertools.product(range(4), repeat=n))
        keys = [(sum(1 for m in modes if m), sum(1 for m in modes if m >= 2)) for modes in order]
        assert keys == sorted(keys)
        for key in set(keys):        # within a key, enumeration order
            same = [modes for modes, k in zip(order, keys) if k == key]
            assert same == sorted(same)
    assert _modes_in_preference(2)[:3] == ((0, 0), (0, 1), (1, 0))


def test_insertion_recovers_from_pose_error_beyond_clearance():
    g = paper_geometry()
    # the robot believes the site 5 mm from where it is (clearance 6 mm): it lands on the top surface
    r = simulate_insertion(g, 0.0, math.radians(1.0), pose_error=(5e-3, 0.0, 0.0), noise=NoiseModel(0.05),
                           rng=np.random.default_rng(2))
    assert r.success and r.depth >= g.site.depth - 1e-3
    assert r.peak_force < PlannerParams().force_limit
    blind = simulate_insertion(g, 0.0, math.radians(1.0), pose_error=(5e-3, 0.0, 0.0), planner="blind")
    assert not blind.success


def test_bad_input():
    g = InsertionGeometry(ObjectGeometry(0.06, 0.2), SiteGeometry(0.05, 0.05), 0.3)
    with pytest.raises(ContactError, match="cannot be inserted"):
        simulate_insertion(g, 0.0, 0.0)
    with pytest.raises(ContactError, match="planner.step"):
        PlannerParams(step=-1.0)
    with pytest.raises(ContactError, match="planner must be"):
        simulate_insertion(paper_geometry(), 0.0, 0.0, planner="magic")


def test_cli_json_keys_and_errors(capsys):
    from reports.cli import main
    assert main(["contact", "--json", "--trials", "3", "--runs", "0", "--noise", "0", "0.1"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("noise_n", "rms_error_m", "trials_per_level", "state_accuracy"):
        assert key in out
    assert out["trials_per_level"] == 3 and out["noise_n"] == [0.0, 0.1] and len(out["state_accuracy"]) == 2
    assert main(["contact", "--trials", "0"]) == 2
    assert main(["contact", "--noise", "-1"]) == 2
    assert "must be" in capsys.readouterr().err


def test_report_section_builds(monkeypatch):
    import matplotlib
    matplotlib.use("Agg")
    import linmodel
    from reports.sections import contact as sec
    monkeypatch.setattr(sec, "REPORT_TRIALS", 5)
    monkeypatch.setattr(sec, "REPORT_RUNS", 1)
    html = sec.render(sec.compute(linmodel.paper_robot()))
    assert "Fig. 11" in html and "<img" in html and "success rate" in html


def test_loop_options_by_hand():
    """planner_step(None) is the no-contact step; learn=False keeps the correction; corner_search moves a
    belief that has a top-surface corner inside the mouth to corner_search outside the edge (hand case)."""
    from design.contact.estimator import ContactEstimate
    from design.contact.geometry import relative_pose, world_pose
    from design.contact.planner import planner_step, update_correction
    g = paper_geometry()
    raw = world_pose(Pose(0.0, 0.003, 0.0), g.site)
    corr = np.array([1e-3, 0.0, 0.0])
    none = ContactEstimate(ContactState.NONE, 1.0, {}, "", None, None, (), (), 0.0)
    a, b = planner_step(None, raw, corr, g), planner_step(none, raw, corr, g)
    np.testing.assert_allclose(a.delta, b.delta, atol=0)
    np.testing.assert_allclose(a.correction, corr, atol=0)
    # BR believed at x_s = +25 mm, y_s = 0 but felt on top_right (mouth edge at +28 mm): search 4 mm
    est = ContactEstimate(ContactState.CORNER_ON_SITE, 0.9, {}, "BR@top_right", np.array([0.025, 0.0]), None,
                          ((np.array([0.025, 0.0]), np.array([0.0, 1.0])),), (), 0.0)
    base = world_pose(Pose(0.0, 0.0, 0.0), g.site)
    c = update_correction(est, base, np.zeros(3), g, PlannerParams(), corner_search=4e-3)
    rel = relative_pose(base.moved(c), g.site)
    assert rel.x + 0.025 == pytest.approx(0.028 + 0.004, abs=1e-12) and rel.y == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(update_correction(est, base, np.zeros(3), g, PlannerParams()), 0.0, atol=1e-15)
    kept = planner_step(est, base, np.zeros(3), g, learn=False)
    np.testing.assert_allclose(kept.correction, 0.0, atol=0)
    assert kept.rows.shape == (1, 3)
