"""The cooperative insertion's scenario: the scene of the paper's second test (Figs. 14-16) as a
validated TOML file.

The scene (:class:`CooperativeScenario`, a TOML file validated by ``linmodel.config.build``; the
paper's values as defaults, every choice the paper leaves open stated in its field's ``doc``):

- two robots of Table 1 (``linmodel.paper_robot()``), vehicle CGs 2.5 m apart horizontally; the
  slave (robot B, right) is *mirrored*, facing the master (robot A, left). Payload 0 kg: the segment
  is the load (the 8 kg payload belongs to the paper's first test);
- the truss segment, 2 kg and 0.21 kg m^2: a uniform bar, so ``L = sqrt(12 I / m) = 1.12 m``
  (``design.contact.paper_geometry``), 50 mm wide; the master holds its upper (far) end, the slave
  0.15 m above its lower end (the end that goes into the slot, so the gripper stays clear of the
  stage); stiff, damped grasps in force and moment (the wrist force/torque sensors); the closed chain
  is simulated, not assumed;
- the truss stage slanted 6 deg: slot axis at 84 deg from horizontal (``slant = -6 deg`` from vertical,
  leaning to +x), slot 54 mm wide (2 mm clearance, so at full depth the slot itself holds the angle
  within 1.15 deg) and 100 mm deep, mu = 0.3; its position follows from the target: with the segment home (end face on the slot floor) the master's
  endpoint is at ``target_height`` = 1.0 m (world y, vehicle CG at rest = 0), the paper's "vertical
  (Y) displacement of 1.0 m"; mouth centre at x = 1.05 m;
- a damage threshold of 100 N for any single contact force (not given: our choice).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from linmodel import RobotConfigError
from linmodel.config import build, in_range, read_toml, spec
from linmodel.discrete import MAX_SUBSTEPS

__all__ = ["SceneConfig", "SegmentConfig", "GraspConfig", "StageConfig", "EstimateConfig", "PlanConfig",
           "LimitsConfig", "RunConfig", "CooperativeScenario", "load_cooperative_scenario",
           "cooperative_scenario_from_dict"]


def _deg_range(lo: float, hi: float):
    return lambda v: None if lo <= v <= hi else f"must be in [{lo:g}, {hi:g}]"


@dataclass(frozen=True)
class SceneConfig:
    base_distance: float = spec(2.5, rule="positive", doc="vehicle CGs apart horizontally (paper)", unit="m")
    robot_payload: float = spec(0.0, rule="nonnegative", doc="payload of each robot besides the segment (ours)",
                                unit="kg")


@dataclass(frozen=True)
class SegmentConfig:
    mass: float = spec(2.0, rule="positive", doc="paper", unit="kg")
    inertia: float = spec(0.21, rule="positive", doc="about its centre of mass (paper)", unit="kg m^2")
    length: float | None = spec(None, rule="positive", doc="absent: sqrt(12 inertia / mass), a uniform bar", unit="m")
    width: float = spec(0.05, rule="positive", doc="ours", unit="m")
    slave_grasp: float = spec(0.15, rule="positive", doc="slave's grasp above the lower end face (ours)", unit="m")
    master_wrist_deg: float = spec(30.0, rule=_deg_range(-180, 180),
                                   doc="master's last-link angle at the home pose, world (ours)", unit="deg")
    slave_wrist_deg: float = spec(0.0, rule=_deg_range(-180, 180),
                                  doc="slave's last-link angle at the home pose, its own frame (ours)", unit="deg")


@dataclass(frozen=True)
class GraspConfig:
    stiffness: float = spec(1.0e5, rule="positive", doc="wrist/grasp translational stiffness (ours)", unit="N/m")
    damping: float = spec(300.0, rule="nonnegative", unit="N s/m")
    rot_stiffness: float = spec(2.0e3, rule="positive", unit="N m/rad")
    rot_damping: float = spec(5.0, rule="nonnegative", unit="N m s/rad")
    ft_bandwidth_hz: float = spec(100.0, rule="positive", doc="wrist F/T sensor low-pass (ours)", unit="Hz")


@dataclass(frozen=True)
class StageConfig:
    slant_deg: float = spec(6.0, rule=_deg_range(-45, 45),
                            doc="stage slant (paper): slot axis at 90 - slant deg from horizontal", unit="deg")
    target_height: float = spec(1.0, doc="master's endpoint height with the segment home (paper)", unit="m")
    mouth_x: float = spec(1.05, doc="slot mouth centre, world x (ours)", unit="m")
    slot_width: float = spec(0.054, rule="positive", doc="ours: 2 mm clearance", unit="m")
    slot_depth: float = spec(0.10, rule="positive", doc="ours", unit="m")
    friction: float = spec(0.3, rule="nonnegative", doc="Coulomb, segment on stage (ours)")
    contact_stiffness: float = spec(1.0e5, rule="positive", doc="penalty contact (ours)", unit="N/m")
    contact_damping: float = spec(200.0, rule="nonnegative", unit="N s/m")

    def _validate(self, path: str) -> None:
        if self.friction > 2:
            raise RobotConfigError(f"{path}.friction must be <= 2 (got {self.friction})")


@dataclass(frozen=True)
class EstimateConfig:
    vision_error_m: float = spec(0.010, doc="vision's error of the mouth position along the stage (ours)", unit="m")
    vision_error_deg: float = spec(0.5, rule=_deg_range(-10, 10), doc="vision's error of the slot angle (ours)",
                                   unit="deg")
    force_sigma: float = spec(0.05, rule="nonnegative", doc="F/T noise assumed by the estimator", unit="N")
    pose_sigma_m: float = spec(0.01, rule="positive",
                               doc="estimator's 1-sigma error of the believed pose relative to the site (vision's "
                                   "accuracy, ours)", unit="m")
    pose_sigma_deg: float = spec(1.0, rule="positive", doc="the same for the angle (ours)", unit="deg")


@dataclass(frozen=True)
class PlanConfig:
    rate_hz: float = spec(50.0, rule="positive", doc="planner rate (ours)", unit="Hz")
    start_height: float = spec(0.12, rule="positive", doc="end face above the mouth at the start, vertical", unit="m")
    standoff: float = spec(0.05, rule="positive", doc="pre-insertion standoff along the estimated axis", unit="m")
    settle_s: float = spec(0.5, rule="positive", unit="s")
    approach_s: float = spec(2.0, rule="positive", unit="s")
    hold_s: float = spec(3.0, rule="positive", doc="at the pre-insertion pose; loads measured here", unit="s")
    descent_speed: float = spec(0.03, rule="positive", unit="m/s")
    detect_force: float = spec(1.0, rule="positive", doc="contact detection threshold", unit="N")
    sense_force: float = spec(3.0, rule="positive", doc="a contact is pressed to this force before it is read",
                              unit="N")
    press_s: float = spec(0.4, rule="positive", doc="longest press before reading anyway (the press lasts at least "
                                                    "sense_s, past the landing's bounce)", unit="s")
    sense_s: float = spec(0.1, rule="positive", doc="the wrench averaged over this dwell is one contact reading",
                          unit="s")
    tilt_deg: float = spec(2.0, rule=_deg_range(-10, 10),
                           doc="approach tilt from the estimated axis (CCW: the left end corner leads), so that one "
                               "corner or edge touches first, not the whole end face (ours)", unit="deg")
    resense_s: float = spec(0.3, rule="positive", doc="a contact still (or again) felt this long after a reading "
                                                        "is read again", unit="s")
    max_senses: int = spec(8, rule="positive", doc="contact readings before inserting from where it is")
    relief: float = spec(5e-4, rule="positive",
                         doc="least resistance: separation asked of each estimated contact per planner step", unit="m")
    rot_speed_deg: float = spec(10.0, rule="positive", doc="largest alignment rate of the planner", unit="deg/s")
    accel: float = spec(0.2, rule="positive", doc="acceleration limit of the planner's motion (segment inertia "
                                                  "0.4 N, below detect_force)", unit="m/s^2")
    rot_accel_deg: float = spec(10.0, rule="positive", doc="the same for rotation", unit="deg/s^2")
    corner_search: float = spec(0.004, rule="nonnegative",
                                doc="a corner felt on the stage's top surface: belief moved this far past the mouth "
                                    "edge (design.contact.planner.update_correction)", unit="m")
    update_gain: float = spec(0.5, rule="positive",
                              doc="fraction of a reading's correction applied (PlannerParams.update_gain): readings "
                                  "of 1-3 N contacts in the moving chain locate the contact to about a centimetre",
                              )
    insert_depth: float = spec(0.005, rule="positive", doc="believed depth below the mouth that starts the insertion",
                               unit="m")
    push_force: float = spec(4.0, rule="positive", doc="axial push during insertion", unit="N")
    final_hold_s: float = spec(0.5, rule="positive", unit="s")
    pose_integral_s: float = spec(0.5, rule="positive", doc="time constant of the planner's pose correction", unit="s")
    max_s: float = spec(16.0, rule="positive", doc="give up after", unit="s")


@dataclass(frozen=True)
class LimitsConfig:
    damage_force: float = spec(100.0, rule="positive", doc="largest admissible single contact force (ours)",
                               unit="N")
    position_tol: float = spec(0.01, rule="positive", doc="success: final height within", unit="m")
    angle_tol_deg: float = spec(1.0, rule="positive", doc="success: final angle within", unit="deg")


@dataclass(frozen=True)
class RunConfig:
    substeps: int = spec(2, rule=in_range(1, MAX_SUBSTEPS, "RK4 steps per period: a bound on build time"),
                         doc="RK4 steps per control period")
    noise: bool = spec(True, doc="sensor noise (seeded)")
    seed: int = spec(0, rule="nonnegative")
    jit: bool = spec(True, doc="compile the step with the C compiler when one works")


@dataclass(frozen=True)
class CooperativeScenario:
    """The cooperative insertion scene (paper's second test); see the module docstring."""

    scene: SceneConfig = spec(SceneConfig())
    segment: SegmentConfig = spec(SegmentConfig())
    grasp: GraspConfig = spec(GraspConfig())
    stage: StageConfig = spec(StageConfig())
    estimate: EstimateConfig = spec(EstimateConfig())
    plan: PlanConfig = spec(PlanConfig())
    limits: LimitsConfig = spec(LimitsConfig())
    run: RunConfig = spec(RunConfig())

    @property
    def length(self) -> float:
        s = self.segment
        return s.length if s.length is not None else math.sqrt(12 * s.inertia / s.mass)


def cooperative_scenario_from_dict(data: dict, source: str = "") -> CooperativeScenario:
    """Validate a parsed TOML table (RobotConfigError naming key, value and rule)."""
    try:
        return build(CooperativeScenario, data)
    except RobotConfigError as e:
        raise RobotConfigError(f"{source}: {e}" if source else str(e)) from None


def load_cooperative_scenario(path: str | Path) -> CooperativeScenario:
    """Load and validate a scenario TOML file."""
    return cooperative_scenario_from_dict(read_toml(path), str(path))
