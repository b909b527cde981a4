"""Contact states, forward wrench model and estimator (design.contact), Eqs. 21-25.

Independent references: wrenches and contact points worked by hand; round trips
from hypothesis-drawn geometry, states and forces through the forward model.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st

from design.contact.detection import detect_contacts
from design.contact.errors import ContactError, ContactGeometryError, InfeasibleWrenchError
from design.contact.estimator import estimate_contact
from design.contact.geometry import InsertionGeometry, ObjectGeometry, Pose, SiteGeometry
from design.contact.states import ContactState, classify_contacts, configure_state, state_normals_world
from design.contact.wrench import (Contact, NoiseModel, WrenchReading, combine_wrenches, equilibrium_residual,
                                   forward_wrench)
from design.contact.montecarlo import location_error, location_error_study

EXACT = dict(noise=NoiseModel(0.0), pose_sigma=(1e-6, 1e-6, 1e-6))


def hand_geom(slant: float = 0.0) -> InsertionGeometry:
    # object 40 mm x 200 mm, sensor at its far end; slot 50 mm x 50 mm
    return InsertionGeometry(ObjectGeometry(0.04, 0.2), SiteGeometry(0.05, 0.05, slant=slant), 0.3)


# -- one hand-worked case per state -----------------------------------------------
def test_state1_hand():
    g = hand_geom()
    # tilted 0.05 rad, end face on the right mouth edge MR at x_o = -0.02 + 0.75 * 0.04 = +0.01
    pose = configure_state(ContactState.EDGE_ON_END, g, variant="MR", tilt=0.05, param=0.75)
    (pair,) = detect_contacts(pose, g, tol=1e-9)
    np.testing.assert_allclose(pair.point, [0.01, 0.0], atol=1e-12)
    assert classify_contacts([pair])[0] == ContactState.EDGE_ON_END
    w = forward_wrench([pair.with_forces(10.0, 0.0)], g.obj)
    # by hand: F = (0, 10) N; M = (0.01 - 0)*10 - (0 - 0.2)*0 = 0.1 N m about the sensor (0, 0.2)
    np.testing.assert_allclose(w, [0.0, 10.0, 0.1], atol=1e-12)
    est = estimate_contact(w, pose, g, **EXACT)
    assert est.state == ContactState.EDGE_ON_END and est.variant == "MR@end"
    np.testing.assert_allclose(est.point, [0.01, 0.0], atol=1e-12)  # x = M / F_y
    # Eq. 21, third line: the normal (world) satisfies -f_x / f_y = tan(theta) = 0
    (n,) = state_normals_world(ContactState.EDGE_ON_END, 0.05, 0.0)
    assert -n[0] / n[1] == pytest.approx(math.tan(0.05))


def test_state2_hand():
    g = hand_geom()
    tilt = -0.1
    pose = configure_state(ContactState.EDGE_ON_SIDE, g, variant="MR", tilt=tilt, param=0.6)  # 30 mm up the side
    (pair,) = detect_contacts(pose, g, tol=1e-9)
    np.testing.assert_allclose(pair.point, [0.02, 0.03], atol=1e-12)
    np.testing.assert_allclose(pair.normal, [-1.0, 0.0], atol=1e-12)
    # normal 5 N along -x_o, friction 1 N along t = (0, -1): F = (-5, -1)
    w = forward_wrench([pair.with_forces(5.0, 1.0)], g.obj)
    # M = r x F with r = (0.02, 0.03 - 0.2): 0.02*(-1) - (-0.17)*(-5) = -0.87
    np.testing.assert_allclose(w, [-5.0, -1.0, -0.87], atol=1e-12)
    est = estimate_contact(w, pose, g, **EXACT)
    assert est.state == ContactState.EDGE_ON_SIDE and est.variant == "MR@right"
    # the line of action meets x_o = 0.02 at y = 0.2 + (M - 0.02 F_y) / (-F_x) ... solved by hand: 0.03
    np.testing.assert_allclose(est.point, [0.02, 0.03], atol=1e-12)
    # Eq. 22: f_y / f_x = tan(theta) for the side-face normal in the world
    (nw,) = state_normals_world(ContactState.EDGE_ON_SIDE, tilt, 0.0, "left")
    assert nw[1] / nw[0] == pytest.approx(math.tan(tilt))


def test_state3_hand():
    g = hand_geom()
    # corner BL on the top surface 10 mm left of ML (the face starts 1 m left of ML), tilted 0.05 rad
    pose = configure_state(ContactState.CORNER_ON_SITE, g, variant="BL@top_left", tilt=0.05, param=0.99)
    (pair,) = detect_contacts(pose, g, tol=1e-9)
    np.testing.assert_allclose(pair.normal, [math.sin(0.05), math.cos(0.05)], atol=1e-12)
    assert classify_contacts([pair]) == (ContactState.CORNER_ON_SITE, "BL@top_left")
    w = forward_wrench([pair.with_forces(8.0, -2.0)], g.obj)
    s, c = math.sin(0.05), math.cos(0.05)
    F = 8.0 * np.array([s, c]) - 2.0 * np.array([-c, s])  # normal (object axes) and friction along t = (-n_y, n_x)
    M = (-0.02) * F[1] - (0.0 - 0.2) * F[0]
    np.testing.assert_allclose(w, [F[0], F[1], M], atol=1e-12)
    est = estimate_contact(w, pose, g, **EXACT)
    assert est.state == ContactState.CORNER_ON_SITE and est.variant == "BL@top_left"
    np.testing.assert_allclose(est.point, [-0.02, 0.0])
    # Eq. 23: -f_x / f_y = tan(alpha) for the top surface's normal
    (n,) = state_normals_world(ContactState.CORNER_ON_SITE, 0.0, 0.1)
    assert -n[0] / n[1] == pytest.approx(math.tan(0.1))


def test_state4_hand():
    g = hand_geom()
    tilt = math.radians(45)  # cos(45) * 0.05 = 0.0354 <= 0.04: bridging possible
    pose = configure_state(ContactState.BRIDGING, g, variant="left", tilt=tilt)
    pairs = detect_contacts(pose, g, tol=1e-9)
    assert classify_contacts(pairs)[0] == ContactState.BRIDGING
    side = next(p for p in pairs if p.object_feature == "left")
    end = next(p for p in pairs if p.object_feature == "end")
    # by hand: MR lies W cos(tilt) along the end face from BL; ML on the left side at W sin(tilt)
    np.testing.assert_allclose(end.point, [-0.02 + 0.05 * math.cos(tilt), 0.0], atol=1e-12)
    np.testing.assert_allclose(side.point, [-0.02, 0.05 * math.sin(tilt)], atol=1e-12)
    cs = [side.with_forces(4.0, 0.5), end.with_forces(6.0, -1.0)]
    w = forward_wrench(cs, g.obj)
    F = np.array([4.0, 0.0]) + 0.5 * np.array([0.0, 1.0]) + 6.0 * np.array([0.0, 1.0]) - 1.0 * np.array([-1.0, 0.0])
    np.testing.assert_allclose(w[:2], F, atol=1e-12)
    est = estimate_contact(w, pose, g, **EXACT)
    assert est.state == ContactState.BRIDGING and est.point is None
    for (a, b), c in zip(est.admissible, cs):  # the true points lie in the admissible segments
        assert location_error(_only_segment(a, b), c.point) < 0.05 * 0.2 / 24 + 1e-9
    # Eq. 24: f_y1 / f_x1 = tan(theta) (side) and -f_x2 / f_y2 = tan(theta) (end face)
    n1, n2 = state_normals_world(ContactState.BRIDGING, tilt, 0.0, "left")
    assert n1[1] / n1[0] == pytest.approx(math.tan(tilt)) and -n2[0] / n2[1] == pytest.approx(math.tan(tilt))


class _only_segment:
    def __init__(self, a, b):
        self.point, self.admissible, self.contacts = None, ((a, b),), ()


def test_state5_hand():
    g = hand_geom()
    tilt = -0.25
    pose = configure_state(ContactState.CORNER_AND_EDGE, g, variant="left", tilt=tilt)
    pairs = detect_contacts(pose, g, tol=1e-9)
    st_, var = classify_contacts(pairs)
    assert st_ == ContactState.CORNER_AND_EDGE and var == "BL@left_wall+MR@right"
    edge = next(p for p in pairs if p.kind == "vertex-face")
    # by hand: w cos t + l sin t = W  ->  l = (0.05 - 0.04 cos 0.25) / sin 0.25 up the right side
    ell = (0.05 - 0.04 * math.cos(0.25)) / math.sin(0.25)
    np.testing.assert_allclose(edge.point, [0.02, ell], atol=1e-12)
    cs = [p.with_forces(10.0, 0.0) for p in pairs]
    est = estimate_contact(forward_wrench(cs, g.obj), pose, g, **EXACT)
    assert est.state == ContactState.CORNER_AND_EDGE and est.variant == var
    assert location_error(_only_segment(*est.admissible[1]), edge.point) < 0.2 / 24 + 1e-9
    # Eq. 25: wall normal f_y1 / f_x1 = tan(alpha)
    n1, _ = state_normals_world(ContactState.CORNER_AND_EDGE, tilt, 0.07, "left")
    assert n1[1] / n1[0] == pytest.approx(math.tan(0.07))


def test_state0_and_equilibrium():
    g = hand_geom()
    pose = configure_state(ContactState.NONE, g)
    assert detect_contacts(pose, g) == []
    est = estimate_contact([0.0, 0.0, 0.0], pose, g, noise=NoiseModel(0.05))
    assert est.state == ContactState.NONE and est.confidence > 0.5
    c = Contact(np.array([0.01, 0.0]), np.array([0.0, 1.0]), 3.0, 0.4)
    w = forward_wrench([c], g.obj)
    np.testing.assert_allclose(equilibrium_residual(-w, [c], g.obj), 0.0, atol=1e-15)


# -- round trips on hypothesis-drawn geometry -------------------------------------
@st.composite
def geometries(draw):
    w = draw(st.floats(0.02, 0.08))
    L = draw(st.floats(0.15, 1.5))
    W = w + draw(st.floats(0.003, 0.02))
    D = draw(st.floats(0.04, 0.2))
    slant = draw(st.floats(-0.2, 0.2))
    mu = draw(st.floats(0.1, 0.6))
    return InsertionGeometry(ObjectGeometry(w, L, draw(st.floats(0.5, 1.0)) * L), SiteGeometry(W, D, slant), mu)


SINGLE = [(ContactState.EDGE_ON_END, "MR", (-0.15, 0.15), (0.1, 0.9)),
          (ContactState.EDGE_ON_END, "ML", (-0.15, 0.15), (0.1, 0.9)),
          (ContactState.EDGE_ON_SIDE, "MR", (-0.25, -0.03), (0.1, 0.9)),
          (ContactState.EDGE_ON_SIDE, "ML", (0.03, 0.25), (0.1, 0.9)),
          (ContactState.CORNER_ON_SITE, "BL@top_left", (-0.1, 0.1), (0.5, 0.99)),
          (ContactState.CORNER_ON_SITE, "BR@top_right", (-0.1, 0.1), (0.01, 0.5)),
          (ContactState.CORNER_ON_SITE, "BL@left_wall", (-0.25, -0.03), (0.1, 0.9)),
          (ContactState.CORNER_ON_SITE, "BR@right_wall", (0.03, 0.25), (0.1, 0.9))]


@settings(max_examples=40, deadline=None)
@given(geometries(), st.sampled_from(SINGLE), st.floats(0, 1), st.floats(0, 1), st.floats(1.0, 50.0),
       st.floats(-0.9, 0.9))
def test_round_trip_single(g, case, u_tilt, u_par, fn, ft_ratio):
    state, var, tr, pr = case
    try:
        pose = configure_state(state, g, variant=var, tilt=tr[0] + u_tilt * (tr[1] - tr[0]),
                               param=pr[0] + u_par * (pr[1] - pr[0]))
    except ContactGeometryError:
        assume(False)
    (pair,) = detect_contacts(pose, g, tol=1e-9)
    # a second feature within 1 mm (10 geometry_tol) would make a two-point reading equally likely
    assume(len(detect_contacts(pose, g, tol=1e-9, lookahead=1e-3)) == 1)
    c = pair.with_forces(fn, ft_ratio * g.mu * fn)
    est = estimate_contact(forward_wrench([c], g.obj), pose, g, **EXACT)
    assert est.state == state
    assert np.linalg.norm(est.point - c.point) < 1e-9 * max(1.0, g.obj.length)


@settings(max_examples=25, deadline=None)
@given(geometries(), st.sampled_from(["left", "right", "left-same", "right-same"]), st.floats(0, 1),
       st.floats(2.0, 30.0), st.floats(2.0, 30.0), st.floats(-0.8, 0.8), st.floats(-0.8, 0.8))
def test_round_trip_two_point(g, var, u, f1, f2, r1, r2):
    sgn = -1.0 if var.startswith("left") else 1.0
    try:
        pose = configure_state(ContactState.CORNER_AND_EDGE, g, variant=var, tilt=sgn * (0.03 + 0.3 * u),
                               param=0.2 + 0.6 * u)
    except ContactGeometryError:
        assume(False)
    pairs = detect_contacts(pose, g, tol=1e-9)
    pairs = sorted(pairs, key=lambda p: p.kind)  # corner-face first, as the estimator lists them
    cs = [pairs[0].with_forces(f1, r1 * g.mu * f1), pairs[1].with_forces(f2, r2 * g.mu * f2)]
    est = estimate_contact(forward_wrench(cs, g.obj), pose, g, **EXACT)
    assert est.state == ContactState.CORNER_AND_EDGE
    np.testing.assert_allclose(est.admissible[0][0], cs[0].point, atol=1e-12)  # the corner
    spacing = min(g.obj.length, 1.5 * (g.site.depth + g.site.width)) / 24
    assert location_error(_only_segment(*est.admissible[1]), cs[1].point) <= spacing + 1e-9


# -- several robots ----------------------------------------------------------------
def test_combine_two_robots():
    g = hand_geom()
    pose = Pose(0.015, 0.0, 0.2)
    R = np.array([[math.cos(0.2), -math.sin(0.2)], [math.sin(0.2), math.cos(0.2)]])
    contact_w = np.array([1.0, 9.0, 0.3])  # object axes, about the sensor point (0, 0.2)
    s_w = np.array([pose.x, pose.y]) + R @ np.array([0.0, 0.2])
    # robot A at the sensor point takes part of it, robot B 0.1 m down the axis the rest, plus a squeeze
    FA_o = np.array([0.4, 5.0]) + np.array([3.0, 0.0])
    FB_o = contact_w[:2] - np.array([0.4, 5.0]) - np.array([3.0, 0.0])
    pB = s_w + R @ np.array([0.0, -0.1])
    MA = 0.1
    # moments about the common sensor point must add to 0.3: M_A + M_B + (pB - s) x F_B = 0.3
    FB_w = R @ FB_o
    rB = pB - s_w
    MB = 0.3 - MA - (rB[0] * FB_w[1] - rB[1] * FB_w[0])
    readings = [WrenchReading(tuple(R @ FA_o), MA, tuple(s_w)), WrenchReading(tuple(FB_w), MB, tuple(pB))]
    np.testing.assert_allclose(combine_wrenches(readings, pose, g.obj), contact_w, atol=1e-12)
    # the weight, 20 N at mid-length, is removed
    wt = 20.0
    com = np.array([pose.x, pose.y]) + R @ np.array([0.0, 0.1])
    r = com - s_w
    readings_w = readings + [WrenchReading((0.0, -wt), 0.0, tuple(com))]
    np.testing.assert_allclose(combine_wrenches(readings_w, pose, g.obj, weight=wt), contact_w, atol=1e-12)
    del r


# -- physically impossible input ---------------------------------------------------
@pytest.mark.parametrize("make, text", [
    (lambda: ObjectGeometry(-0.04, 0.2), "object.width must be > 0"),
    (lambda: ObjectGeometry(0.04, 0.0), "object.length must be > 0"),
    (lambda: SiteGeometry(-0.05, 0.05), "site.width must be > 0"),
    (lambda: SiteGeometry(0.05, float("nan")), "site.depth must be > 0"),
    (lambda: SiteGeometry(0.05, 0.05, slant=2.0), "site.slant"),
    (lambda: InsertionGeometry(ObjectGeometry(0.04, 0.2), SiteGeometry(0.05, 0.05), -0.1), "geometry.mu"),
    (lambda: NoiseModel(-1.0), "noise.force_sigma"),
])
def test_bad_geometry(make, text):
    with pytest.raises(ContactGeometryError, match=text):
        make()
    assert issubclass(ContactGeometryError, ValueError)


def test_wrench_outside_every_cone():
    g = hand_geom()
    pose = configure_state(ContactState.EDGE_ON_END, g, variant="MR", tilt=0.05, param=0.75)
    # resting on a mouth edge, the environment cannot pull the object down along its axis
    with pytest.raises(InfeasibleWrenchError, match="outside the friction cones"):
        estimate_contact([0.0, -10.0, 0.0], pose, g, noise=NoiseModel(0.05))
    with pytest.raises(ContactError, match="finite"):
        estimate_contact([0.0, float("nan"), 0.0], pose, g)
    with pytest.raises(ContactGeometryError):
        configure_state(ContactState.BRIDGING, g, variant="left", tilt=0.05)  # cos(tilt) W > w


def test_study_seeded_and_exact_at_zero_noise():
    g = hand_geom()
    a = location_error_study(g, [0.0, 0.5], trials=12, seed=3, pose_sigma=(1e-6, 1e-6, 1e-6))
    b = location_error_study(g, [0.0, 0.5], trials=12, seed=3, pose_sigma=(1e-6, 1e-6, 1e-6))
    assert a == b and a.trials_per_level == 12
    assert a.state_accuracy[0] == 1.0 and a.rms_error_m[0] < 1e-9
    assert a.rms_error_m[1] > 1e-4
