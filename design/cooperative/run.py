"""Two robots insert a truss segment together: master/slave hybrid position/force control with DDC and
surrogate sensing (paper Figs. 12, 14-16).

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
  leaning to +x), slot 54 mm wide (2 mm clearance, so at full depth the slot itself holds the angle within 1.15 deg) and 100 mm deep, mu = 0.3; its position
  follows from the target: with the segment home (end face on the slot floor) the master's
  endpoint is at ``target_height`` = 1.0 m (world y, vehicle CG at rest = 0), the paper's "vertical
  (Y) displacement of 1.0 m"; mouth centre at x = 1.05 m;
- a damage threshold of 100 N for any single contact force (not given: our choice).

Control (Fig. 12), per robot at 1 kHz (``notes/controller_spec.md``):

- master (A), position: joint PID of Table 1 on joint set points from the inverse kinematics of the
  planned segment pose (the task-space set point mapped through the arm's kinematics; IK at the
  vehicle's rest pose), derivative on the measurement minus the set point's rate, gravity
  compensation at the measured attitude, DDC of its own vehicle's measured motion, and the
  *model-based* feed-forward of the wrench it expects to carry: the segment's weight minus what the
  slave is told to carry (the exchanged information), ``-J^T F_expected``;
- slave (B), force: ``tau = -J^T F_d - Kfp (J^T (F_d - F_meas)) - Kfi int(J^T (F_d - F_meas))
  - Kd (w - thetadot_plan) + G + DDC`` with Table 1's kfp, kfi per joint, ``F_d`` = half the
  segment's weight upward (9.81 N), zero lateral force and moment; the damping reference
  ``thetadot_plan`` is the master's planned motion mapped to the slave's joints (exchanged);
- the planner (50 Hz): a rough target estimate (vision, offset ``vision_error_m`` along the stage
  and ``vision_error_deg`` in angle, then occluded), approach (tilted by ``tilt_deg`` so that one
  corner or edge touches first), hold (the loads are measured here), guarded descent; then surrogate
  sensing with :mod:`design.insertion_planner`, the same planner as the quasi-static study: each
  contact is pressed to ``sense_force``, both wrist wrenches are combined
  (``design.contact.combine_wrenches``), the segment's inertia over the dwell added back
  (:func:`_inertia_wrench`), the contact state estimated (``estimate_contact``, Eqs. 21-25), and
  ``planner_step`` updates the belief (``update_correction``, with ``corner_search`` and
  ``update_gain``) and moves in the direction of least resistance (``least_resistance_direction``);
  between readings ``planner_step(learn=False)`` steers by the last estimate's contact rows,
  acceleration-limited. Once believed inside the slot: an admittance along the slot (lateral and
  rotational compliance to the contact wrench, axial push limited to ``push_force``, turning onto
  the believed axis). :func:`_move_end` adapts the planner's end-face poses to the scene's
  segment-centre poses.

With and without DDC (``ddc=False``: the same run without the feed-forward of the vehicle motion).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

import linmodel
from linmodel import N_VEHICLE, RobotConfigError
from linmodel.config import build, read_toml, spec

from .. import contact as _contact
from ..contact.planner import PlannerParams, planner_step
from .chain import PARAM_LAYOUT, Y_LAYOUT, ChainModel, build_chain

__all__ = ["SceneConfig", "SegmentConfig", "GraspConfig", "StageConfig", "EstimateConfig", "PlanConfig",
           "LimitsConfig", "RunConfig", "CooperativeScenario", "load_cooperative_scenario", "cooperative_scenario_from_dict",
           "CooperativeRun", "InsertionComparison", "run_insertion", "compare_insertion", "chain_model",
           "arm_ik", "Scene"]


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
                                    "edge (insertion_planner.update_correction)", unit="m")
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
    substeps: int = spec(2, rule="positive", doc="RK4 steps per control period")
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


# ---------------------------------------------------------------------------------------------
def arm_ik(robot: linmodel.Robot, p: np.ndarray, phi: float, elbow: float = -1.0) -> np.ndarray:
    """Joint angles of a 3-link arm (vehicle at rest) putting its tip at ``p`` (own frame, m) with the
    last link at absolute angle ``phi`` (rad); ``elbow = -1``: theta_2 < 0 (elbow up, as the nominal)."""
    l1, l2, l3 = (lk.length for lk in robot.links)
    mx, my = robot.vehicle.mount
    wx, wy = p[0] - l3 * math.cos(phi) - mx, p[1] - l3 * math.sin(phi) - my
    c2 = (wx * wx + wy * wy - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    if not -1.0 <= c2 <= 1.0:
        raise ValueError(f"pose out of reach: wrist at ({wx:.3f}, {wy:.3f}) m, links {l1:g} + {l2:g} m")
    t2 = elbow * math.acos(c2)
    t1 = math.atan2(wy, wx) - math.atan2(l2 * math.sin(t2), l1 + l2 * math.cos(t2))
    return np.array([t1, t2, phi - t1 - t2])


def _R(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s], [s, c]])


class Scene:
    """Geometry of one scenario: frames, grasps, slot, segment poses <-> arm joints."""

    def __init__(self, sc: CooperativeScenario, robot: linmodel.Robot):
        self.sc, self.robot = sc, robot
        seg, st = sc.segment, sc.stage
        self.L, self.w, self.m, self.I = sc.length, seg.width, seg.mass, seg.inertia
        self.d = sc.scene.base_distance
        self.g = robot.world.gravity
        self.alpha = -math.radians(st.slant_deg)                     # slot axis from vertical (contact.py)
        self.ys = np.array([-math.sin(self.alpha), math.cos(self.alpha)])
        self.xs = np.array([math.cos(self.alpha), math.sin(self.alpha)])
        self.rA = np.array([0.0, self.L / 2])                        # grasps, segment frame from the centre
        self.rB = np.array([0.0, -self.L / 2 + seg.slave_grasp])
        # home: end face centre on the slot floor
        mouth_y = st.target_height - (self.L - st.slot_depth) * self.ys[1] - 0.0
        self.mouth = np.array([st.mouth_x, mouth_y])
        self.home = self.end_pose_to_centre(self.mouth - st.slot_depth * self.ys, self.alpha)
        psi = self.alpha + math.pi / 2
        self.offA = psi - math.radians(seg.master_wrist_deg)
        self.offB = psi - (math.pi - math.radians(seg.slave_wrist_deg))
        self.site = _contact.SiteGeometry(st.slot_width, st.slot_depth, self.alpha, *self.mouth)
        self.geom = _contact.InsertionGeometry(_contact.ObjectGeometry(self.w, self.L, self.L), self.site,
                                               st.friction)

    def end_pose_to_centre(self, end: np.ndarray, theta: float) -> np.ndarray:
        return np.array([*(np.asarray(end) + (self.L / 2) * np.array([-math.sin(theta), math.cos(theta)])), theta])

    def centre_to_end(self, c: np.ndarray) -> np.ndarray:
        th = c[2]
        return np.array([*(c[:2] - (self.L / 2) * np.array([-math.sin(th), math.cos(th)])), th])

    def tip_poses(self, c: np.ndarray) -> tuple[np.ndarray, float, np.ndarray, float]:
        """Master's tip (world) and slave's tip (its own frame) for segment centre pose ``c``."""
        R = _R(c[2])
        pa = c[:2] + R @ self.rA
        pb = c[:2] + R @ self.rB
        psi = c[2] + math.pi / 2
        return pa, psi - self.offA, np.array([self.d - pb[0], pb[1]]), math.pi - (psi - self.offB)

    def joints(self, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pa, fa, pb, fb = self.tip_poses(c)
        return arm_ik(self.robot, pa, fa), arm_ik(self.robot, pb, fb)

    def centre_from_master(self, q: np.ndarray, dyn: linmodel.Dynamics) -> np.ndarray:
        """The segment's centre pose believed from the master's joints (forward kinematics at q)."""
        tip = dyn.tip(q)
        phi = q[2] + float(np.sum(q[N_VEHICLE:]))
        th = phi + self.offA - math.pi / 2
        return np.array([*(tip - _R(th) @ self.rA), th])

    def chain_geometry(self) -> dict:
        sc = self.sc
        return {"base_distance": self.d, "mass": self.m, "inertia": self.I, "length": self.L, "width": self.w,
                "grasp_A": list(self.rA), "grasp_B": list(self.rB), "offset_A": self.offA, "offset_B": self.offB,
                "grasp_k": sc.grasp.stiffness, "grasp_d": sc.grasp.damping, "grasp_kr": sc.grasp.rot_stiffness,
                "grasp_dr": sc.grasp.rot_damping, "site_x": float(self.mouth[0]), "site_y": float(self.mouth[1]),
                "slant": self.alpha, "slot_width": sc.stage.slot_width, "slot_depth": sc.stage.slot_depth,
                "contact_k": sc.stage.contact_stiffness, "contact_d": sc.stage.contact_damping,
                "friction": sc.stage.friction, "ft_bandwidth_hz": sc.grasp.ft_bandwidth_hz}

    def expected_master_wrench(self, c: np.ndarray, FdB: np.ndarray) -> np.ndarray:
        """Wrench on the master (world) that balances the segment's weight given the slave's set point
        ``FdB`` (wrench on the slave, world): segment statics."""
        R = _R(c[2])
        rA, rB = R @ self.rA, R @ self.rB
        FB_seg = -FdB[:2]
        MB_seg = -FdB[2]
        FA_seg = np.array([0.0, self.m * self.g]) - FB_seg
        cr = lambda a, b: a[0] * b[1] - a[1] * b[0]  # noqa: E731
        MA_seg = -(cr(rA, FA_seg) + cr(rB, FB_seg) + MB_seg)
        return -np.array([*FA_seg, MA_seg])


_MODELS: dict[tuple, ChainModel] = {}


def chain_model(sc: CooperativeScenario, robot: linmodel.Robot | None = None) -> tuple[Scene, ChainModel]:
    """The scene and its compiled closed-chain step (built once per process per scenario)."""
    robot = robot or linmodel.paper_robot().with_payload(sc.scene.robot_payload)
    scene = Scene(sc, robot)
    key = (robot, tuple(sorted(scene.chain_geometry().items(), key=lambda kv: kv[0]).__repr__()),
           sc.run.substeps, sc.run.jit)
    if key not in _MODELS:
        _MODELS[key] = build_chain(robot, scene.chain_geometry(), sc.run.substeps, None if sc.run.jit else False)
    return scene, _MODELS[key]


# ---------------------------------------------------------------------------------------------
@dataclass
class CooperativeRun:
    """One simulated insertion. Arrays sampled at the control instants (1 kHz).

    ``y``: dict of the step's outputs (``cooperative_sim.Y_LAYOUT``: q, qd of both robots, segment
    pose/velocity/acceleration, torques, grasp wrenches on the robots (true ``wA``/``wB`` and
    measured ``wmA``/``wmB``, world), contact wrench on the segment, largest contact force);
    ``phase``: planner phase per sample; ``events``: (t, text) of the planner; summary numbers SI.
    """

    ddc: bool
    t: np.ndarray
    y: dict
    phase: np.ndarray
    events: list
    success: bool
    seated: bool
    final_y_m: float
    final_angle_deg: float
    load_n: dict
    peak_contact_force_n: float
    max_base_deflection_m: float
    target_y_m: float
    target_angle_deg: float
    wall_s: float
    estimates: list = field(default_factory=list)
    approach_rms_error_m: float = 0.0

    def summary(self) -> dict:
        """The ``ddc insert --json`` entry (issue 8's structure)."""
        return {"success": bool(self.success), "final_y_m": float(self.final_y_m),
                "final_angle_deg": float(self.final_angle_deg),
                "load_n": {"master": float(self.load_n["master"]), "slave": float(self.load_n["slave"])},
                "peak_contact_force_n": float(self.peak_contact_force_n),
                "max_base_deflection_m": float(self.max_base_deflection_m)}


PHASES = ("settle", "approach", "hold", "descend", "sense", "insert", "seated")


def _initial_state(scene: Scene, model: ChainModel, dyn: linmodel.Dynamics, c0: np.ndarray,
                   FffA: np.ndarray, FdB: np.ndarray) -> np.ndarray:
    thA, thB = scene.joints(c0)
    qA = np.concatenate([np.zeros(3), thA])
    qB = np.concatenate([np.zeros(3), thB])
    nq = dyn.nq
    x = np.concatenate([qA, np.zeros(nq), qB, np.zeros(nq), c0, np.zeros(3)])
    parts = []
    for q, wr, mirrored, role in ((qA, FffA, False, "m"), (qB, FdB, True, "s")):
        own = np.array([-wr[0], wr[1], -wr[2]]) if mirrored else wr
        Jt = dyn.J_fn(q).full()[:, N_VEHICLE:].T
        tau = dyn.G(q)[N_VEHICLE:] - Jt @ own
        vals = {"z": np.zeros(3), "w": np.zeros(3), "thp": q[N_VEHICLE:], "gyp": [0.0], "vel": np.zeros(2),
                "taup": tau, "zf": np.zeros(3)}
        for name, size in model.cstate:
            if name in vals:
                parts.append(np.asarray(vals[name], float))
            elif name in ("lpy", "lpu", "buf"):
                parts.append(np.zeros(size))
            elif name == "est":   # the tracking filter at rest on the external acceleration -B tau
                from ..blocks.sensors import filter_steady_state
                Hq = dyn.H(q)
                B = np.linalg.solve(Hq, np.eye(dyn.nq)[:, N_VEHICLE:])[:N_VEHICLE]
                parts.append(filter_steady_state(model.est_filter, -(B @ tau)[2]))
            elif name in ("tly", "tlu", "tbuf"):
                Hq = dyn.H(q)
                B = np.linalg.solve(Hq, np.eye(dyn.nq)[:, N_VEHICLE:])[:N_VEHICLE]
                parts.append(np.tile(B @ tau, size // 3))
            else:  # F/T filter states at the expected wrench
                parts.append(np.tile(own, size // 3))
    return np.concatenate([x] + parts)


def run_insertion(sc: CooperativeScenario | None = None, ddc: bool = True, *, ideal: bool = False,
                  robot: linmodel.Robot | None = None) -> CooperativeRun:
    """Simulate the whole cooperative insertion (Figs. 14-16) with or without DDC.

    The closed chain (both vehicles free on their suspensions, both arms, the segment, the stage
    contact) is stepped by the compiled step of :mod:`design.cooperative_sim`, ``mapaccum`` over
    each planner interval; the planner (module docstring) runs between intervals in Python.
    """
    sc = sc or CooperativeScenario()
    t_wall = time.perf_counter()
    scene, model = chain_model(sc, robot)
    robot = scene.robot
    dyn = linmodel.derive(robot)
    pl, est_cfg = sc.plan, sc.estimate
    dt = model.dt
    Np = max(1, int(round(1.0 / (pl.rate_hz * dt))))
    Tp = Np * dt
    N_max = int(round(pl.max_s / dt))
    rng = np.random.default_rng(sc.run.seed)
    ns = np.array([robot.sensors.accel_noise_density] * 2 + [robot.sensors.gyro_noise_density]) * math.sqrt(0.5 / dt)
    ns = np.tile(ns, 2) * (1.0 if (sc.run.noise and not ideal) else 0.0)

    # the rough target estimate (vision), frozen once occluded
    err_a = -math.radians(est_cfg.vision_error_deg)
    site_est = scene.site.shifted(dx=est_cfg.vision_error_m * scene.xs[0], dy=est_cfg.vision_error_m * scene.xs[1],
                                  dslant=err_a)
    mouth_est = np.array([site_est.x, site_est.y])

    def est_axis(site):
        return np.array([-math.sin(site.slant), math.cos(site.slant)]), np.array([math.cos(site.slant),
                                                                                 math.sin(site.slant)])

    FdB = np.array([0.0, -scene.m * scene.g / 2, 0.0])           # on the slave: it pushes up half the weight
    start_end = np.array([mouth_est[0], scene.mouth[1] + pl.start_height])
    c_start = scene.end_pose_to_centre(start_end, 0.0)

    def pre_pose(site):
        ys, _ = est_axis(site)
        return scene.end_pose_to_centre(np.array([site.x, site.y]) + pl.standoff * ys,
                                        site.slant + math.radians(pl.tilt_deg))

    c_cmd = c_start.copy()
    FffA = scene.expected_master_wrench(c_cmd, FdB)
    X0 = _initial_state(scene, model, dyn, c_start, FffA, FdB)
    X = X0
    Ys, phases, events, estimates, cmds = [], [], [], [], []
    phase, t_phase, k = "settle", 0.0, 0
    c_app0, c_pre = c_start.copy(), pre_pose(site_est)
    seat_timer, last_wrench, block_wrench = 0.0, np.zeros(3), np.zeros(3)
    seg_vel = v_press = np.zeros(3)                 # segment centre velocity from the master's encoders
    FffA = scene.expected_master_wrench(c_cmd, FdB)
    in_contact, corr = False, np.zeros(3)
    fmap = model.mapaccum(Np)
    # surrogate sensing (design.insertion_planner): the robot's belief of the scene is vision's site;
    # ``belief`` is the planner's correction of the believed segment pose learnt from contacts
    site_v = site_est
    geo_v = scene.geom.with_site(site_v)
    belief = np.zeros(3)
    lr = PlannerParams(step=pl.descent_speed * Tp, rot_step=math.radians(pl.rot_speed_deg) * Tp, relief=pl.relief,
                       update_gain=pl.update_gain)
    noise_model = _contact.NoiseModel(max(est_cfg.force_sigma, 1e-3))
    pose_sigma = (est_cfg.pose_sigma_m, est_cfg.pose_sigma_m, math.radians(est_cfg.pose_sigma_deg))
    dwell, pressed, t_sensed, sense_count, est_last = None, None, -math.inf, 0, None
    v_plan = np.zeros(3)
    acc_lim = np.array([pl.accel, pl.accel, math.radians(pl.rot_accel_deg)])
    wr_hist: list[np.ndarray] = []

    def raw_centre() -> np.ndarray:
        return scene.centre_from_master(Ys[-1]["qA"][-1], dyn)

    def believed() -> tuple[_contact.Pose, _contact.Pose]:
        """The segment's end-face pose from the master's encoders (raw) and, with the learnt
        correction, relative to vision's site (the insertion planner's frame)."""
        end = scene.centre_to_end(scene.centre_from_master(Ys[-1]["qA"][-1], dyn))
        raw = _contact.Pose(end[0], end[1], end[2])
        return raw, _contact.relative_pose(raw.moved(belief), site_v)

    def log(msg):
        events.append((k * dt, msg))

    while k < N_max:
        t0 = k * dt
        # ---- planner: next commanded pose c_next at t0 + Tp --------------------------------------
        ys_e, xs_e = est_axis(site_est)
        tau_ph = t0 - t_phase
        c_next = c_cmd.copy()
        if phase == "settle":
            if tau_ph >= pl.settle_s:
                phase, t_phase, c_app0 = "approach", t0, c_cmd.copy()
                log("approach to the vision estimate")
        elif phase == "approach":
            s = min(1.0, (tau_ph + Tp) / pl.approach_s)
            b = 0.5 - 0.5 * math.cos(math.pi * s)
            c_next = c_app0 + b * (c_pre - c_app0)
            if s >= 1.0:
                phase, t_phase = "hold", t0 + Tp
                log("hold at the pre-insertion pose (vision occluded)")
        elif phase == "hold":
            if tau_ph >= pl.hold_s:
                phase, t_phase = "descend", t0
                log("guarded descent along the estimated axis")
        elif phase == "descend":
            # guarded descent along the estimated axis until the first contact
            fc = np.linalg.norm(last_wrench[:2])
            raw, rel = believed()
            if fc > pl.detect_force:
                phase, t_phase, dwell, wr_hist = "sense", t0, t0, []
                log(f"contact detected ({fc:.1f} N): estimate the contact state")
            else:
                c_next = c_cmd.copy()
                c_next[:2] -= pl.descent_speed * Tp * ys_e
        elif phase == "sense":
            # surrogate sensing with design.insertion_planner: a dwell averages both wrists' combined
            # wrench into a quasi-static reading, the estimator (Eqs. 21-25) gives the contact state,
            # planner_step updates the belief (update_correction) and moves in the direction of least
            # resistance; between readings planner_step steers by the last estimate's contact rows
            fc = np.linalg.norm(block_wrench[:2])
            raw, rel = believed()
            if dwell is not None and pressed is None:
                # press until the contact carries sense_force: the sensor sits 1.1 m from the end face, so the
                # contact is located from M / F and a reading of a light touch would place it centimetres off
                v_plan[:] = 0.0
                if (fc >= pl.sense_force and t0 - dwell >= pl.sense_s) or t0 - dwell >= pl.press_s:
                    pressed, wr_hist, v_press = t0, [], seg_vel
                else:
                    c_next = c_cmd.copy()
                    c_next[:2] -= 0.5 * pl.descent_speed * Tp * ys_e
            elif dwell is not None:
                wr_hist.append(block_wrench)
                if t0 - pressed >= pl.sense_s:
                    # the wrists also carry the segment's inertia: add back its mean over the dwell,
                    # from the encoder-measured velocity change (design.cooperative._inertia_wrench)
                    acc = (seg_vel - v_press) / (len(wr_hist) * Tp)
                    wmean = np.mean(wr_hist, axis=0) + _inertia_wrench(scene, raw_centre(), acc)
                    try:
                        est_last = _contact.estimate_contact(wmean, raw.moved(belief), geo_v, noise=noise_model,
                                                             pose_sigma=pose_sigma)
                        label = f"{est_last.state.name} {est_last.variant} (confidence {est_last.confidence:.2f})"
                    except _contact.ContactError as ex:  # no state explains the wrench: learn nothing from it
                        est_last, label = None, f"estimator: {ex}"
                    estimates.append((t0, label))
                    old = belief.copy()
                    stp = planner_step(est_last, raw, belief, geo_v, lr, corner_search=pl.corner_search)
                    belief = stp.correction
                    dwell, pressed, t_sensed, sense_count = None, None, t0, sense_count + 1
                    moved = _R(-site_v.slant) @ (belief[:2] - old[:2])
                    log(f"contact state {label}: belief moved {moved[0] * 1e3:+.1f} mm across, "
                        f"{moved[1] * 1e3:+.1f} mm along the slot (least resistance)")
            elif -rel.y > pl.insert_depth:
                phase, t_phase = "insert", t0
                log(f"inside the slot (believed depth {-rel.y * 1e3:.0f} mm): insert")
            elif fc > pl.detect_force and t0 - t_sensed >= pl.resense_s and sense_count < pl.max_senses:
                dwell, wr_hist = t0, []
            elif fc > pl.detect_force and t0 - t_sensed >= pl.resense_s:
                phase, t_phase = "insert", t0
                log(f"{sense_count} contact readings: insert from here")
            else:
                stp = planner_step(est_last if fc > pl.detect_force else None, raw, belief, geo_v, lr, learn=False)
                # the planner's increments as a velocity, acceleration-limited so that the segment's own
                # inertia stays well below the contact-detection threshold in the wrist readings
                v_plan += np.clip(stp.delta / Tp - v_plan, -acc_lim * Tp, acc_lim * Tp)
                c_next = _move_end(scene, c_cmd, v_plan * Tp)
            site_est = site_v.shifted(dx=-belief[0], dy=-belief[1])
        elif phase == "insert":
            # admittance in the estimated slot frame: comply laterally and in rotation, push axially
            pose_c = scene.centre_from_master(Ys[-1]["qA"][-1], dyn)
            R = _R(pose_c[2])
            Fw = R @ last_wrench[:2]                          # contact force on the segment, world
            end = scene.centre_to_end(pose_c)
            M_end = last_wrench[2] + (0.0 - 0.0)             # about the sensor (master grasp)
            # moment about the end-face centre: M_s + (s - e) x F
            s_pt = pose_c[:2] + R @ scene.rA
            M_end = last_wrench[2] + ((s_pt - end[:2])[0] * Fw[1] - (s_pt - end[:2])[1] * Fw[0])
            f_ax = float(Fw @ ys_e)
            f_lat = float(Fw @ xs_e)
            v_ax = pl.descent_speed * float(np.clip((pl.push_force - f_ax) / pl.push_force, -1.0, 1.0))
            c_next = c_cmd.copy()
            c_next[:2] += Tp * (-v_ax * ys_e + 0.002 * f_lat * xs_e)
            c_next[2] += Tp * 0.05 * M_end
            # and turn onto the believed slot axis (the approach tilt, plan.tilt_deg, is taken out here)
            rs = math.radians(pl.rot_speed_deg) * Tp
            c_next[2] += float(np.clip(site_est.slant - c_cmd[2], -rs, rs))
            depth = -float(ys_e @ (end[:2] - np.array([site_est.x, site_est.y])))
            # seated: at the (re-estimated) slot depth, pushing, not moving along the axis
            v_axis = float(np.mean(Ys[-1]["segd"][:, :2], axis=0) @ ys_e)
            home = depth >= scene.site.depth - 0.005 and abs(v_axis) < 2e-3
            seat_timer = seat_timer + Tp if home else max(0.0, seat_timer - Tp)
            if seat_timer >= 0.3:
                phase, t_phase = "seated", t0
                log(f"seated: axial force {f_ax:.1f} N, depth {depth * 1e3:.0f} mm below the estimated mouth")
        elif phase == "seated":
            if tau_ph >= pl.final_hold_s:
                break
        # ---- run the interval ---------------------------------------------------------------
        thA_next, thB_next = scene.joints(c_next + corr)
        thA_now, thB_now = scene.joints(c_cmd + corr)
        # task-space integral action of the planner (the joint PID of Table 1 is soft at the tip): the
        # pose believed from the master's encoders is driven to the plan; in contact only the angle
        in_contact = in_contact or phase in ("sense", "insert", "seated")
        if Ys:
            err = c_cmd - scene.centre_from_master(Ys[-1]["qA"][-1], dyn)
            gain = np.array([0.0, 0.0, 1.0]) if in_contact else np.ones(3)
            corr = corr + (Tp / pl.pose_integral_s) * gain * err
        FffA = scene.expected_master_wrench(c_cmd, FdB)
        vals = {"thdA": thA_now, "thd_rateA": (thA_next - thA_now) / Tp, "thd_rateB": (thB_next - thB_now) / Tp,
                "FffA": FffA, "FdB": FdB, "t0": [t0], "ddc": [1.0 if ddc else 0.0], "ideal": [1.0 if ideal else 0.0]}
        P = np.concatenate([np.asarray(vals[n], float).ravel() for n, _ in PARAM_LAYOUT])
        tk = (k + np.arange(Np)) * dt
        noise = rng.standard_normal((6, Np)) * ns[:, None]
        Xall, Y = fmap(X, tk[None, :], noise, P)
        X = Xall[:, -1].full().ravel()
        Yd = _split_y(Y.full())
        Ys.append(Yd)
        phases.extend([PHASES.index(phase)] * Np)
        cmds.append(np.repeat(c_cmd[None, :], Np, axis=0))
        last_wrench = _contact_wrench(scene, dyn, Yd)
        block_wrench = _contact_wrench(scene, dyn, Yd, Np)   # the whole interval: the grasps' ringing averages out
        nv = min(5, Np - 1)
        seg_vel = (scene.centre_from_master(Yd["qA"][-1], dyn) - scene.centre_from_master(Yd["qA"][-1 - nv], dyn)) / (nv * dt)
        c_cmd = c_next
        k += Np

    y = {name: np.concatenate([b[name] for b in Ys]) for name in Ys[0]}
    y["cmd"] = np.concatenate(cmds)
    t = y["t"][:, 0]
    return _summarise(sc, scene, dyn, ddc, t, y, np.array(phases), events, estimates, phase == "seated",
                      time.perf_counter() - t_wall)


def _move_end(scene: Scene, c: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Adapter from the insertion planner's pose (end-face centre, :mod:`design.contact`) to the
    scene's (segment centre): the centre pose ``c`` moved by the end-face increment ``delta``
    (world ``(dx, dy, dtheta)``, rotation about the end-face centre)."""
    end = scene.centre_to_end(c) + np.asarray(delta, dtype=float)
    return scene.end_pose_to_centre(end[:2], end[2])


def _inertia_wrench(scene: Scene, c: np.ndarray, acc: np.ndarray) -> np.ndarray:
    """The part of the combined wrist reading (:func:`_contact_wrench`: contact wrench on the segment minus
    its inertia) due to the segment's acceleration ``acc`` (centre: world ``(a_x, a_y, alpha)``) at pose
    ``c``: ``(m a, I alpha + (centre - sensor) x m a)`` in object axes about the master's grasp (Newton-Euler
    of the segment). Adding it to a reading gives the contact wrench."""
    R = _R(c[2])
    f = scene.m * np.asarray(acc[:2], dtype=float)
    r = -(R @ scene.rA)                                           # centre relative to the sensor point
    return np.array([*(R.T @ f), scene.I * float(acc[2]) + float(r[0] * f[1] - r[1] * f[0])])


def _split_y(Y: np.ndarray) -> dict:
    out, i = {}, 0
    for name, size in Y_LAYOUT:
        out[name] = Y[i:i + size].T
        i += size
    return out


def _contact_wrench(scene: Scene, dyn: linmodel.Dynamics, Yd: dict, window: int = 5) -> np.ndarray:
    """Surrogate sensing: the contact wrench on the segment from both wrist readings combined
    (``design.contact.combine_wrenches``), object axes, moment about the master's grasp; averaged
    over the last ``window`` samples of the interval. The tips are placed by each robot's measured joints."""
    qA = Yd["qA"][-1]
    qB = Yd["qB"][-1]
    pose_c = scene.centre_from_master(qA, dyn)
    end = scene.centre_to_end(pose_c)
    pose = _contact.Pose(end[0], end[1], end[2])
    tipA = dyn.tip(np.concatenate([np.zeros(3), qA[N_VEHICLE:]]))
    tb = dyn.tip(np.concatenate([np.zeros(3), qB[N_VEHICLE:]]))
    tipB = np.array([scene.d - tb[0], tb[1]])
    wa = Yd["wmA"][-window:].mean(axis=0)
    wb = Yd["wmB"][-window:].mean(axis=0)
    readings = [_contact.WrenchReading((wa[0], wa[1]), wa[2], tuple(tipA)),
                _contact.WrenchReading((wb[0], wb[1]), wb[2], tuple(tipB))]
    return _contact.combine_wrenches(readings, pose, scene.geom.obj, weight=scene.m * scene.g)


def _summarise(sc, scene, dyn, ddc, t, y, phase, events, estimates, seated, wall) -> CooperativeRun:
    hold = np.flatnonzero(phase == PHASES.index("hold"))
    if hold.size:
        win = hold[hold.size // 2:]
    else:
        win = np.arange(max(0, len(t) - 200), len(t))
    load = {"master": float(-np.mean(y["wA"][win, 1])), "slave": float(-np.mean(y["wB"][win, 1]))}
    tip_final = y["tipA"][-1]
    final_angle = math.degrees(y["seg"][-1, 2]) + 90.0
    target_angle = 90.0 - sc.stage.slant_deg
    peak = float(np.max(y["fmax"]))
    defl = max(float(np.max(np.hypot(y["qA"][:, 0], y["qA"][:, 1]))),
               float(np.max(np.hypot(y["qB"][:, 0], y["qB"][:, 1]))))
    lim = sc.limits
    app = np.flatnonzero((phase == PHASES.index("approach")) | (phase == PHASES.index("hold")))
    plan_tip = np.array([scene.tip_poses(c)[0] for c in y["cmd"][app]]) if app.size else np.zeros((0, 2))
    track = float(np.sqrt(np.mean(np.sum((y["tipA"][app, :2] - plan_tip) ** 2, axis=1)))) if app.size else 0.0
    ok = (seated and abs(tip_final[1] - sc.stage.target_height) <= lim.position_tol
          and abs(final_angle - target_angle) <= lim.angle_tol_deg and peak < lim.damage_force)
    return CooperativeRun(ddc=ddc, t=t, y=y, phase=phase, events=events, success=bool(ok), seated=seated,
                        final_y_m=float(tip_final[1]), final_angle_deg=final_angle, load_n=load,
                        peak_contact_force_n=peak, max_base_deflection_m=defl,
                        target_y_m=sc.stage.target_height, target_angle_deg=target_angle, wall_s=wall,
                        estimates=estimates, approach_rms_error_m=track)


@dataclass
class InsertionComparison:
    with_ddc: CooperativeRun
    without_ddc: CooperativeRun

    def summary(self) -> dict:
        return {"with_ddc": self.with_ddc.summary(), "without_ddc": self.without_ddc.summary()}


def compare_insertion(sc: CooperativeScenario | None = None) -> InsertionComparison:
    """The insertion with and without DDC (same scenario, same noise seed)."""
    sc = sc or CooperativeScenario()
    return InsertionComparison(run_insertion(sc, True), run_insertion(sc, False))
