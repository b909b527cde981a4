"""One build of the ZMP's plant and filter for every robot of a structure: the symbolic model
against Pinocchio, the shared runs against each robot's own derivation, one build per sweep."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import linmodel
import pinocchio_model
from design.sweep import analyses
from design.zmp import shared_zmp_dynamics, simulate_zmp, zero_moment_point, zmp_filter
from design.zmp.filter import ZmpFilterSettings
from design.zmp.point import zmp_functions
from design.zmp.scenario import _PLANTS, ZmpScenario
from linmodel.dynamics import robot_value
from linmodel.parametric_dynamics import symbolic_dynamics
from strategies import robots, states


@settings(max_examples=20, deadline=None)
@given(robot=robots(max_links=4), seed=st.integers(0, 2**31))
def test_symbolic_model_at_a_robot_equals_pinocchio(robot, seed):
    """H, C qd and G of the one symbolic model of n links, evaluated at a robot's numbers, are
    Pinocchio's for that robot (the payload's mass a run-time number, zero included)."""
    view = symbolic_dynamics(robot.n).at(robot)
    q, qd = states(view.nq, seed)
    model, data = pinocchio_model.build(robot)
    H, Cqd, G = pinocchio_model.hcg(model, data, q, qd)
    ours = [np.asarray(m, float).ravel() for m in view.HCG_fn(q, qd)]
    for got, ref in zip(ours, (H, Cqd, G)):
        np.testing.assert_allclose(got, ref.ravel(), rtol=1e-9, atol=1e-9 * max(1.0, np.abs(ref).max()))


def _variant(robot: linmodel.Robot, payload: float, ky: float, mount_y: float, cg: float,
             footprint: tuple[float, float]) -> linmodel.Robot:
    v = robot.vehicle
    vehicle = dataclasses.replace(v, stiffness=(v.stiffness[0], ky, v.stiffness[2]), mount=(v.mount[0], mount_y),
                                  cg_height=cg, footprint=footprint)
    return dataclasses.replace(robot.with_payload(payload), vehicle=vehicle)


def _two_link() -> linmodel.Robot:
    """A two-link arm without torque limits (another structure than the paper's)."""
    base = linmodel.paper_robot()
    links = base.links[:2]
    c = base.controller
    controller = dataclasses.replace(c, **{k: getattr(c, k)[:2] for k in ("kp", "kd", "ki", "kfp", "kfi")})
    return dataclasses.replace(base, links=links, controller=controller, actuators=linmodel.Actuators(),
                               nominal=linmodel.Nominal(base.nominal_joints[:2].tolist()))


SCENARIO = ZmpScenario(move_s=0.6, hold_s=0.05, filter=ZmpFilterSettings(backend="auto"))


@pytest.mark.parametrize("robot", [
    _variant(linmodel.paper_robot(), 5.0, 4e5, 0.1, 0.35, (-0.8, 0.9)),
    _variant(_two_link(), 0.0, 1e5, 0.2, 0.25, (-0.5, 0.5)),
], ids=["paper-variant", "two-links-unlimited"])
def test_shared_runs_equal_the_robots_own(robot):
    """The swing without and with the filter through the structure's shared model gives the
    robot's own derivation's ZMP, torques and filter decisions (to rounding)."""
    own, shared = linmodel.derive(robot), shared_zmp_dynamics(robot)
    for filtered in (False, True):
        a = simulate_zmp(own, SCENARIO, zmp_filter(own, SCENARIO.filter) if filtered else None)
        b = simulate_zmp(shared, SCENARIO, zmp_filter(shared, SCENARIO.filter) if filtered else None)
        assert np.isfinite(a.zmp).all() and not a.infeasible.any()   # grounded, the filter's QP solved
        assert a.active.any() == filtered                           # ... and it acted
        np.testing.assert_allclose(b.zmp, a.zmp, rtol=0, atol=1e-9)
        np.testing.assert_allclose(b.tau, a.tau, rtol=1e-9, atol=1e-7)
        np.testing.assert_array_equal(b.active, a.active)
        np.testing.assert_array_equal(b.infeasible, a.infeasible)
    # and the shared model's ZMP is Eq. 20 of the robot itself
    q, qd = states(own.nq, 3)
    qdd = np.linspace(-2, 2, own.nq)
    x, _, den = zmp_functions(shared.symbolic).zmp_fn.fn(q, qd, qdd, np.zeros(3), shared.values)
    assert float(den) > 0
    assert float(x) == pytest.approx(zero_moment_point(own, q, qd, qdd), abs=1e-12)


def test_zmp_sweep_variants_derive_nothing_of_their_own(monkeypatch):
    """Payload, suspension, mount, ground line and footprint differ between the variants: their
    rows build one plant and one data Function per filter setting for the structure, never a
    Dynamics of their own, and each row is the one of the variant's own derivation."""
    base = linmodel.paper_robot()
    variants = [_variant(base, p, k, m, cg, fp) for p, k, m, cg, fp in
                [(0.0, 2e5, 0.0, 0.3, (-0.85, 0.85)), (6.0, 8e5, 0.15, 0.4, (-0.7, 0.9)),
                 (11.0, 5e4, 0.3, 0.2, (-0.9, 0.6))]]
    cfg = type("Cfg", (), {"move_s": 0.6, "hold_s": 0.05, "filter": True})()
    model = shared_zmp_dynamics(variants[0]).symbolic
    analyses.prepare_zmp(variants[0], cfg)
    plants, data = dict(_PLANTS[model]), dict(model.__dict__["_zmp_filter_data"])
    built = []
    real_init = linmodel.Dynamics.__init__
    monkeypatch.setattr(linmodel.Dynamics, "__init__", lambda self, r: (built.append(r), real_init(self, r))[1])
    rows = [analyses.zmp_row(r, cfg) for r in variants]
    assert built == []
    assert _PLANTS[model] == plants and model.__dict__["_zmp_filter_data"] == data    # nothing built since
    assert len(data) >= 2                       # the filter at the margin and the torque map at 0
    monkeypatch.setattr(linmodel.Dynamics, "__init__", real_init)
    for r, row in zip(variants, rows):
        own = linmodel.derive(r)
        z = simulate_zmp(own, SCENARIO, None).zmp
        zf = simulate_zmp(own, SCENARIO, zmp_filter(own, SCENARIO.filter)).zmp
        assert row["zmp_min"] == pytest.approx(z.min(), abs=1e-9)
        assert row["zmp_max"] == pytest.approx(z.max(), abs=1e-9)
        assert row["zmp_filtered_max"] == pytest.approx(zf.max(), abs=1e-9)
        lo, hi = r.vehicle.footprint
        assert row["zmp_margin"] == pytest.approx(min(z.min() - lo, hi - z.max()), abs=1e-9)
    assert len({round(row["zmp_max"], 6) for row in rows}) == 3     # the numbers did reach the runs


def test_a_shared_run_checks_each_robots_suspension():
    """The RK4 step check is the variant's own: a stiff variant of a built structure is refused."""
    base = linmodel.paper_robot()
    shared_zmp_dynamics(base)
    simulate_zmp(shared_zmp_dynamics(base), SCENARIO, None)
    stiff = _variant(base, 8.0, 5e9, 0.0, 0.3, (-0.85, 0.85))
    with pytest.raises(linmodel.RobotConfigError, match="ZmpScenario.substeps"):
        simulate_zmp(shared_zmp_dynamics(stiff), SCENARIO, None)


def test_robot_values_by_key_path():
    r = linmodel.paper_robot()
    assert robot_value(r, "vehicle.footprint[1]") == r.vehicle.footprint[1]
    assert robot_value(r, "actuators.torque_limit[2]") == r.actuators.torque_limit[2]
    with pytest.raises(KeyError, match="vehicle.nothing"):
        robot_value(r, "vehicle.nothing")
    with pytest.raises(KeyError, match="vehicle.cg_height"):
        symbolic_dynamics(r.n).value("vehicle.cg_height")
