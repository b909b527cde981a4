"""Cooperative insertion: the closed chain, the master/slave control, the planner, the CLI."""

from __future__ import annotations

import math

import numpy as np
import pytest

import linmodel
from design import cooperative as co
from reports import paper
from reports.cli import main


@pytest.fixture(scope="module")
def runs():
    return co.compare_insertion(co.CooperativeScenario())


def test_scenario_defaults_are_the_papers_values():
    sc = co.CooperativeScenario()
    p = paper.INSERTION
    assert sc.scene.base_distance == p["base_distance_m"]
    assert sc.segment.mass == p["segment_mass_kg"] and sc.segment.inertia == p["segment_inertia_kgm2"]
    assert 90 - sc.stage.slant_deg == p["insertion_angle_deg"] and sc.stage.target_height == p["target_height_m"]
    # a uniform bar of that mass and inertia: I = m L^2 / 12 (hand case)
    assert sc.segment.mass * sc.length ** 2 / 12 == pytest.approx(sc.segment.inertia)


def test_ik_puts_the_tips_on_the_grasps():
    """arm_ik against the independent forward kinematics of linmodel.derive."""
    sc = co.CooperativeScenario()
    robot = linmodel.paper_robot().with_payload(0.0)
    dyn = linmodel.derive(robot)
    scene = co.Scene(sc, robot)
    for c in (scene.home, scene.end_pose_to_centre(scene.mouth + [0.01, 0.12], 0.0)):
        thA, thB = scene.joints(c)
        pa, fa, pb, fb = scene.tip_poses(c)
        qA, qB = np.r_[0, 0, 0, thA], np.r_[0, 0, 0, thB]
        assert np.allclose(dyn.tip(qA), pa, atol=1e-12) and np.allclose(dyn.tip(qB), pb, atol=1e-12)
        assert math.isclose(sum(thA), fa, abs_tol=1e-12) and math.isclose(sum(thB), fb, abs_tol=1e-12)
        assert np.allclose(scene.centre_from_master(qA, dyn), c, atol=1e-12)


def test_with_ddc_the_segment_is_inserted_as_in_figs_15_16(runs):
    r = runs.with_ddc
    assert r.seated and r.success
    assert abs(r.final_y_m - 1.0) <= 0.01
    assert abs(r.final_angle_deg - 84.0) <= 1.0
    assert abs(r.load_n["master"] - 10.0) <= 1.0 and abs(r.load_n["slave"] - 10.0) <= 1.0


def test_closed_chain_force_balance(runs):
    """Independent check of the segment's statics/dynamics from the logged grasp wrenches: in free space
    the grasp forces on the segment (minus the forces on the robots) carry its weight plus m a, with a
    from finite differences of the logged segment velocity."""
    r = runs.with_ddc
    y, sc = r.y, co.CooperativeScenario()
    m, g = sc.segment.mass, 9.81
    free = (y["fmax"][:, 0] == 0) & (r.phase <= co.PHASES.index("hold"))
    free[:5] = False
    a = np.gradient(y["segd"][:, :2], r.t, axis=0)
    grasp = -(y["wA"][:, :2] + y["wB"][:, :2])
    resid = grasp[free] - m * (a[free] + [0.0, g])
    assert np.max(np.abs(resid)) < 0.05 * m * g
    # at steady state the two robots together carry the weight
    hold = (r.phase == co.PHASES.index("hold")) & (y["fmax"][:, 0] == 0)
    assert hold.sum() > 500
    assert np.mean(grasp[hold, 1]) == pytest.approx(m * g, rel=0.02)


def test_grasps_are_stiff_and_bases_move_little(runs):
    for r in (runs.with_ddc, runs.without_ddc):
        assert r.max_base_deflection_m < 1e-3


def test_interaction_forces_below_damage_threshold(runs):
    lim = co.CooperativeScenario().limits.damage_force
    for r in (runs.with_ddc, runs.without_ddc):
        assert 0 < r.peak_contact_force_n < lim


def test_without_ddc_what_happens(runs):
    """The paper implies that without DDC the base motion spoils the task. In our model the interaction
    forces move the 200 kN/m vehicles by about 0.1 mm, so the insertion succeeds without DDC too and the
    master's tracking error during the approach differs by less than 5 mm (measured, not assumed:
    README and report give the numbers)."""
    a, b = runs.with_ddc, runs.without_ddc
    assert b.success and b.seated
    assert abs(a.approach_rms_error_m - b.approach_rms_error_m) < 5e-3
    assert abs(a.final_y_m - b.final_y_m) < 0.01


def test_bad_scenario_file_is_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "s.toml"
    bad.write_text("[segment]\nmass = -2.0\n")
    assert main(["insert", "--scenario", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "segment.mass must be > 0 (got -2.0)" in err
    bad.write_text("[stage]\nslnt_deg = 6.0\n")
    assert main(["insert", "--scenario", str(bad)]) == 2
    assert "did you mean 'stage.slant_deg'" in capsys.readouterr().err


# -- each robot's joint controller in the chain is the package's one sampled controller ----------

@pytest.fixture(scope="module")
def controllers():
    from design.simulation import Simulator
    sc = co.CooperativeScenario()
    robot = linmodel.paper_robot().with_payload(sc.scene.robot_payload)
    scene = co.Scene(sc, robot)
    model = co.build_chain(robot, scene.chain_geometry(), sc.run.substeps, jit=False)
    return model, Simulator(robot, "free", sampled=True, jit=False)


def _inputs(model, sim, rng):
    """A random controller state, readings, grasp wrench and planner parameters (no feed-forward)."""
    m = sim.measurement.split(rng.normal(size=sim.measurement.size) * 0.1)
    m["theta"] = np.array(sim.robot.nominal_joints) + rng.normal(size=3) * 0.01
    parts = model.cstate.split(rng.normal(size=model.cstate.size) * 0.1)
    joint = sim.controller_state.split(parts["joint"])
    joint["thp"] = m["theta"] + rng.normal(size=3) * 1e-4   # last angles near the current: no saturation
    cs = model.cstate.join(**{**parts, "joint": sim.controller_state.join(**joint)})
    pc = co.PARAM_LAYOUT.join(thdA=sim.robot.nominal_joints + rng.normal(size=3) * 0.01, t0=0.3)
    return cs, sim.measurement.join(**m), rng.normal(size=3), pc


def _params(sim, **options):
    from design.simulation import BaseMotion, SimulationOptions
    return sim.params(BaseMotion(), SimulationOptions(**options))


def test_chain_controller_is_the_single_robot_controller_step(controllers):
    """With no master/slave terms (no expected wrench, set point at rest), the chain's master
    controller equals PeriodMap.controller_step of the single-robot free-vehicle simulator."""
    model, sim = controllers
    rng = np.random.default_rng(4)
    assert model.joint.parts == sim.controller_state.parts
    for opts in ({}, {"ideal": True}, {"quantise": False, "attitude_prediction": False}, {"ddc": False}):
        P = _params(sim, **opts)
        cs, m, wr, pc = _inputs(model, sim, rng)
        tau, cs_next, _ = model.controllers["master"](cs, m, wr, P, pc, 0.3)
        c = model.cstate.split(cs)["joint"]
        ref = co.PARAM_LAYOUT.split(pc)["thdA"]
        c_ref, tau_ref, _ = sim.controller_step(c, m, ref, P)
        np.testing.assert_allclose(tau.full().ravel(), tau_ref.full().ravel(), rtol=1e-12, atol=1e-12)
        assert np.all(np.abs(tau_ref.full()) < np.array(sim.robot.actuators.torque_limit)[:, None])
        joint_next = model.cstate.split(cs_next.full().ravel())["joint"]
        np.testing.assert_allclose(joint_next, c_ref.full().ravel(), rtol=1e-12, atol=1e-12)


def test_chain_encoder_quantisation_can_be_switched_off(controllers):
    model, sim = controllers
    cs, m, wr, pc = _inputs(model, sim, np.random.default_rng(5))
    theta = sim.measurement.split(m)["theta"]
    thp = {}
    for q in (True, False):
        cs_next = model.controllers["master"](cs, m, wr, _params(sim, quantise=q), pc, 0.3)[1]
        thp[q] = sim.controller_state.split(model.cstate.split(cs_next.full().ravel())["joint"])["thp"]
    step = 2 * np.pi / 2 ** sim.robot.sensors.encoder_bits
    assert np.array_equal(thp[False], theta)
    assert np.allclose(thp[True] / step, np.round(thp[True] / step), atol=1e-9) and not np.allclose(thp[True], theta)


def test_chain_controller_honours_attitude_prediction(controllers):
    """A vehicle rotating (gyro rate in the delayed channel) moves the predicted attitude, so the
    gravity compensation and the master's torque change; without prediction they do not see it."""
    model, sim = controllers
    cs, m, wr, pc = _inputs(model, sim, np.random.default_rng(6))
    taus = [model.controllers["master"](cs, m, wr, _params(sim, attitude_prediction=a, ddc=False), pc, 0.3)[0]
            for a in (True, False)]
    assert np.max(np.abs(taus[0].full() - taus[1].full())) > 1e-6


def test_chain_slave_force_loop(controllers):
    """The slave has no position loop: its torque does not depend on the master's set points, and a
    wrist force error moves it through the force PI."""
    model, sim = controllers
    cs, m, wr, pc = _inputs(model, sim, np.random.default_rng(7))
    P = _params(sim, ideal=True, ddc=False)
    slave = model.controllers["slave"]
    pc2 = co.PARAM_LAYOUT.join(**{**co.PARAM_LAYOUT.split(pc), "thdA": np.zeros(3)})
    np.testing.assert_array_equal(slave(cs, m, wr, P, pc, 0.3)[0].full(), slave(cs, m, wr, P, pc2, 0.3)[0].full())
    assert np.max(np.abs(slave(cs, m, wr, P, pc, 0.3)[0].full() - slave(cs, m, wr + 1.0, P, pc, 0.3)[0].full())) > 1e-3


def test_a_planned_pose_out_of_reach_ends_the_run_as_a_failure(monkeypatch):
    """The reach check covers the start, pre-insertion and seated poses; a pose on the way (the
    planner's corrections) can still leave an arm's reach. The run then stops there and fails,
    with that reason, instead of raising."""
    from design.cooperative import planner as planner_module
    real, calls = planner_module.InsertionPlanner.setpoints, []

    def setpoints(self, c_next, reading):
        calls.append(1)
        if len(calls) == 3:
            raise co.scene.OutOfReach("pose out of reach: wrist at (9.000, 9.000) m, links 0.813 + 0.508 m")
        return real(self, c_next, reading)
    monkeypatch.setattr(planner_module.InsertionPlanner, "setpoints", setpoints)
    sc = co.CooperativeScenario()
    run = co.run_insertion(sc, True)
    assert len(calls) == 3 and not run.success and not run.seated
    assert "out of reach" in run.events[-1][1] and "out of reach" in run.failure(sc)
