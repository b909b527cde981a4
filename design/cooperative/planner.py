"""The cooperative insertion's planner (paper Figs. 12, 14-16): one method per phase of :data:`PHASES`.

At the planner rate (50 Hz) it reads the last simulated interval (:class:`IntervalReading`) and
commands the segment's centre pose at the end of the next one, which both arms follow through
inverse kinematics (:meth:`InsertionPlanner.setpoints`):

- ``settle``: wait at the start pose;
- ``approach``: a cosine-blended move to the pre-insertion pose from a rough target estimate
  (vision: offset ``vision_error_m`` along the stage and ``vision_error_deg`` in angle, then
  occluded), tilted by ``tilt_deg`` so that one corner or edge touches first;
- ``hold``: at the pre-insertion pose (the loads are measured here);
- ``descend``: guarded descent along the estimated axis until a contact is felt;
- ``sense``: surrogate sensing with the planner of the quasi-static study
  (:mod:`design.contact.planner`): each contact is pressed to ``sense_force``, both wrist
  wrenches are combined (:func:`design.cooperative.wrist_sensing.wrist_contact_wrench`), the
  segment's inertia over the dwell added back, the contact state estimated
  (``estimate_contact``, Eqs. 21-25), and ``planner_step`` updates the belief
  (``update_correction``, with ``corner_search`` and ``update_gain``) and moves in the direction
  of least resistance; between readings ``planner_step(learn=False)`` steers by the last
  estimate's contact rows, acceleration-limited;
- ``insert``: once believed inside the slot, an admittance along the slot (lateral and
  rotational compliance to the contact wrench, axial push limited to ``push_force``, turning onto
  the believed axis) until seated;
- ``seated``: hold for ``final_hold_s``, then the run ends.

The contact planner works on end-face poses, the scene on segment-centre poses: :func:`_move_end`
adapts one to the other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

import linmodel
from linmodel.frames import cross2, rotation, unit

from .. import contact as _contact
from ..contact.planner import PlannerParams, planner_step
from .scenario import CooperativeScenario
from .scene import Scene, segment_axis
from .wrist_sensing import segment_inertia_wrench

__all__ = ["PHASES", "IntervalReading", "InsertionPlanner"]

#: The planner's phases in order; a run logs each sample's phase as its index here.
PHASES = ("settle", "approach", "hold", "descend", "sense", "insert", "seated")

_CONTACT_PHASES = ("sense", "insert", "seated")


@dataclass
class IntervalReading:
    """What the planner reads from one simulated planner interval (SI, world axes).

    ``q_master``: the master's coordinates at the interval's last sample (None before the first
    interval); ``wrench``: the combined contact wrench on the segment over the last samples,
    ``block_wrench`` over the whole interval (the grasps' ringing averages out); ``seg_vel``: the
    segment centre's velocity from the master's encoders; ``segd_mean``: the segment's mean
    velocity (x, y) over the interval.
    """

    q_master: np.ndarray | None = None
    wrench: np.ndarray = field(default_factory=lambda: np.zeros(3))
    block_wrench: np.ndarray = field(default_factory=lambda: np.zeros(3))
    seg_vel: np.ndarray = field(default_factory=lambda: np.zeros(3))
    segd_mean: np.ndarray = field(default_factory=lambda: np.zeros(2))


@dataclass
class _Sensing:
    """State of the surrogate sensing: the current dwell, the readings and the last estimate."""

    dwell: float | None = None          # start of the press (None: not pressing)
    pressed: float | None = None        # start of the reading's dwell (None: still pressing)
    t_sensed: float = -math.inf         # time of the last reading
    count: int = 0                      # readings so far
    est_last: object = None             # last contact estimate (None: none, or not explained)
    wr_hist: list = field(default_factory=list)
    v_press: np.ndarray = field(default_factory=lambda: np.zeros(3))
    v_plan: np.ndarray = field(default_factory=lambda: np.zeros(3))


class InsertionPlanner:
    """The insertion planner of one run: phase, commanded pose ``c_cmd`` (segment centre, world
    ``(x, y, theta)``), learnt belief, log of ``events`` and contact ``estimates`` (``(t, text)``).

    ``Tp``: the planner period [s]. Call :meth:`plan` once a period, then :meth:`setpoints`.
    """

    def __init__(self, sc: CooperativeScenario, scene: Scene, dyn: linmodel.Dynamics, Tp: float):
        pl, est_cfg = sc.plan, sc.estimate
        self.pl, self.scene, self.dyn, self.Tp = pl, scene, dyn, Tp
        # the rough target estimate (vision), frozen once occluded: the robot's belief of the scene;
        # ``belief`` is the planner's correction of the believed segment pose learnt from contacts
        self.site_v = scene.site.shifted(dx=est_cfg.vision_error_m * scene.xs[0],
                                         dy=est_cfg.vision_error_m * scene.xs[1],
                                         dslant=-math.radians(est_cfg.vision_error_deg))
        self.site_est = self.site_v
        self.geo_v = scene.geom.with_site(self.site_v)
        self.belief = np.zeros(3)
        self.FdB = np.array([0.0, -scene.m * scene.g / 2, 0.0])   # on the slave: it pushes up half the weight
        self.c_start = scene.end_pose_to_centre(np.array([self.site_v.x, scene.mouth[1] + pl.start_height]), 0.0)
        self.c_cmd = self.c_start.copy()
        self.c_app0 = self.c_start.copy()
        self.c_pre = self._pre_pose(self.site_v)
        self.params = PlannerParams(step=pl.descent_speed * Tp, rot_step=math.radians(pl.rot_speed_deg) * Tp,
                                    relief=pl.relief, update_gain=pl.update_gain)
        self.noise_model = _contact.NoiseModel(max(est_cfg.force_sigma, 1e-3))
        self.pose_sigma = (est_cfg.pose_sigma_m, est_cfg.pose_sigma_m, math.radians(est_cfg.pose_sigma_deg))
        self.acc_lim = np.array([pl.accel, pl.accel, math.radians(pl.rot_accel_deg)])
        self.phase, self.t_phase, self.finished = "settle", 0.0, False
        self.sensing = _Sensing()
        self.seat_timer = 0.0
        self.corr, self.in_contact = np.zeros(3), False     # task-space integral of the pose error
        self.ys_e, self.xs_e = segment_axis(self.site_est.slant), unit(self.site_est.slant)
        self.events: list[tuple[float, str]] = []
        self.estimates: list[tuple[float, str]] = []

    # ---- helpers -------------------------------------------------------------------------------
    def _pre_pose(self, site: _contact.SiteGeometry) -> np.ndarray:
        """The pre-insertion pose: ``standoff`` above the mouth along the axis, tilted by ``tilt_deg``."""
        return self.scene.end_pose_to_centre(np.array([site.x, site.y]) + self.pl.standoff * segment_axis(site.slant),
                                             site.slant + math.radians(self.pl.tilt_deg))

    def _enter(self, phase: str, t_phase: float, t0: float, msg: str) -> None:
        self.phase, self.t_phase = phase, t_phase
        self.events.append((t0, msg))

    def _believed(self, reading: IntervalReading) -> tuple[_contact.Pose, _contact.Pose]:
        """The segment's end-face pose from the master's encoders (raw) and, with the learnt
        correction, relative to vision's site (the insertion planner's frame)."""
        end = self.scene.centre_to_end(self.scene.centre_from_master(reading.q_master, self.dyn))
        raw = _contact.Pose(end[0], end[1], end[2])
        return raw, _contact.relative_pose(raw.moved(self.belief), self.site_v)

    # ---- one period ----------------------------------------------------------------------------
    def plan(self, t0: float, reading: IntervalReading) -> np.ndarray:
        """The commanded pose at ``t0 + Tp`` by the current phase's method (it may change phase)."""
        self.ys_e, self.xs_e = segment_axis(self.site_est.slant), unit(self.site_est.slant)
        return getattr(self, self.phase)(t0, reading)

    def setpoints(self, c_next: np.ndarray, reading: IntervalReading) -> dict:
        """The interval's set points (``design.cooperative.chain.PARAM_LAYOUT`` names, but for the
        run's ``t0`` and the robots' controller parameters ``PA``, ``PB``) from ``c_cmd`` to ``c_next``; the command then moves on.

        Task-space integral action (the joint PID of Table 1 is soft at the tip): the pose believed
        from the master's encoders is driven to the plan; in contact only the angle."""
        Tp = self.Tp
        thA_next, thB_next = self.scene.joints(c_next + self.corr)
        thA_now, thB_now = self.scene.joints(self.c_cmd + self.corr)
        self.in_contact = self.in_contact or self.phase in _CONTACT_PHASES
        if reading.q_master is not None:
            err = self.c_cmd - self.scene.centre_from_master(reading.q_master, self.dyn)
            gain = np.array([0.0, 0.0, 1.0]) if self.in_contact else np.ones(3)
            self.corr = self.corr + (Tp / self.pl.pose_integral_s) * gain * err
        FffA = self.scene.expected_master_wrench(self.c_cmd, self.FdB)
        self.c_cmd = c_next
        return {"thdA": thA_now, "thd_rateA": (thA_next - thA_now) / Tp, "thd_rateB": (thB_next - thB_now) / Tp,
                "FffA": FffA, "FdB": self.FdB}

    # ---- the phases (PHASES) -------------------------------------------------------------------
    def settle(self, t0: float, reading: IntervalReading) -> np.ndarray:
        """Wait ``settle_s`` at the start pose."""
        if t0 - self.t_phase >= self.pl.settle_s:
            self._enter("approach", t0, t0, "approach to the vision estimate")
            self.c_app0 = self.c_cmd.copy()
        return self.c_cmd.copy()

    def approach(self, t0: float, reading: IntervalReading) -> np.ndarray:
        """Cosine-blended move from where the approach began to the pre-insertion pose."""
        s = min(1.0, (t0 - self.t_phase + self.Tp) / self.pl.approach_s)
        b = 0.5 - 0.5 * math.cos(math.pi * s)
        c_next = self.c_app0 + b * (self.c_pre - self.c_app0)
        if s >= 1.0:
            self._enter("hold", t0 + self.Tp, t0, "hold at the pre-insertion pose (vision occluded)")
        return c_next

    def hold(self, t0: float, reading: IntervalReading) -> np.ndarray:
        """Hold ``hold_s`` at the pre-insertion pose."""
        if t0 - self.t_phase >= self.pl.hold_s:
            self._enter("descend", t0, t0, "guarded descent along the estimated axis")
        return self.c_cmd.copy()

    def descend(self, t0: float, reading: IntervalReading) -> np.ndarray:
        """Guarded descent along the estimated axis until the first contact."""
        fc = np.linalg.norm(reading.wrench[:2])
        c_next = self.c_cmd.copy()
        if fc > self.pl.detect_force:
            self._enter("sense", t0, t0, f"contact detected ({fc:.1f} N): estimate the contact state")
            self.sensing.dwell, self.sensing.wr_hist = t0, []
        else:
            c_next[:2] -= self.pl.descent_speed * self.Tp * self.ys_e
        return c_next

    def sense(self, t0: float, reading: IntervalReading) -> np.ndarray:
        """Surrogate sensing: press, read (a dwell averages both wrists' combined wrench into a
        quasi-static reading), learn and move by least resistance; insert once believed inside."""
        pl, s = self.pl, self.sensing
        fc = np.linalg.norm(reading.block_wrench[:2])
        raw, rel = self._believed(reading)
        c_next = self.c_cmd.copy()
        felt, due = fc > pl.detect_force, t0 - s.t_sensed >= pl.resense_s
        if s.dwell is not None and s.pressed is None:
            c_next = self._press(t0, fc, reading)
        elif s.dwell is not None:
            self._read_contact(t0, reading, raw)
        elif -rel.y > pl.insert_depth:
            self._enter("insert", t0, t0, f"inside the slot (believed depth {-rel.y * 1e3:.0f} mm): insert")
        elif felt and due and s.count < pl.max_senses:
            s.dwell, s.wr_hist = t0, []
        elif felt and due:
            self._enter("insert", t0, t0, f"{s.count} contact readings: insert from here")
        else:
            c_next = self._steer(fc, raw)
        self.site_est = self.site_v.shifted(dx=-self.belief[0], dy=-self.belief[1])
        return c_next

    def _press(self, t0: float, fc: float, reading: IntervalReading) -> np.ndarray:
        """Press until the contact carries ``sense_force``: the sensor sits 1.1 m from the end face,
        so the contact is located from M / F and a reading of a light touch would place it
        centimetres off."""
        pl, s = self.pl, self.sensing
        s.v_plan[:] = 0.0
        c_next = self.c_cmd.copy()
        if (fc >= pl.sense_force and t0 - s.dwell >= pl.sense_s) or t0 - s.dwell >= pl.press_s:
            s.pressed, s.wr_hist, s.v_press = t0, [], reading.seg_vel
        else:
            c_next[:2] -= 0.5 * pl.descent_speed * self.Tp * self.ys_e
        return c_next

    def _read_contact(self, t0: float, reading: IntervalReading, raw: _contact.Pose) -> None:
        """Collect the dwell; at its end estimate the contact state and update the belief."""
        pl, s = self.pl, self.sensing
        s.wr_hist.append(reading.block_wrench)
        if t0 - s.pressed < pl.sense_s:
            return
        # the wrists also carry the segment's inertia: add back its mean over the dwell, from the
        # encoder-measured velocity change
        acc = (reading.seg_vel - s.v_press) / (len(s.wr_hist) * self.Tp)
        centre = self.scene.centre_from_master(reading.q_master, self.dyn)
        wmean = np.mean(s.wr_hist, axis=0) + segment_inertia_wrench(self.scene, centre, acc)
        try:
            est = _contact.estimate_contact(wmean, raw.moved(self.belief), self.geo_v, noise=self.noise_model,
                                            pose_sigma=self.pose_sigma)
            label = f"{est.state.name} {est.variant} (confidence {est.confidence:.2f})"
        except _contact.ContactError as ex:  # no state explains the wrench: learn nothing from it
            est, label = None, f"estimator: {ex}"
        self.estimates.append((t0, label))
        old = self.belief.copy()
        stp = planner_step(est, raw, self.belief, self.geo_v, self.params, corner_search=pl.corner_search)
        self.belief = stp.correction
        s.dwell, s.pressed, s.t_sensed, s.count, s.est_last = None, None, t0, s.count + 1, est
        moved = rotation(-self.site_v.slant) @ (self.belief[:2] - old[:2])
        self.events.append((t0, f"contact state {label}: belief moved {moved[0] * 1e3:+.1f} mm across, "
                                f"{moved[1] * 1e3:+.1f} mm along the slot (least resistance)"))

    def _steer(self, fc: float, raw: _contact.Pose) -> np.ndarray:
        """Between readings: the planner's increments as a velocity, acceleration-limited so that the
        segment's own inertia stays well below the contact-detection threshold in the wrist readings."""
        s, Tp = self.sensing, self.Tp
        est = s.est_last if fc > self.pl.detect_force else None
        stp = planner_step(est, raw, self.belief, self.geo_v, self.params, learn=False)
        s.v_plan += np.clip(stp.delta / Tp - s.v_plan, -self.acc_lim * Tp, self.acc_lim * Tp)
        return _move_end(self.scene, self.c_cmd, s.v_plan * Tp)

    def insert(self, t0: float, reading: IntervalReading) -> np.ndarray:
        """Admittance in the estimated slot frame: comply laterally and in rotation, push axially,
        turn onto the believed slot axis (the approach tilt, ``tilt_deg``, is taken out here)."""
        pl, scene, Tp, ys_e, xs_e = self.pl, self.scene, self.Tp, self.ys_e, self.xs_e
        pose_c = scene.centre_from_master(reading.q_master, self.dyn)
        R = rotation(pose_c[2])
        Fw = R @ reading.wrench[:2]                       # contact force on the segment, world
        end = scene.centre_to_end(pose_c)
        # moment about the end-face centre: M_s + (s - e) x F, s the sensor (master grasp)
        s_pt = pose_c[:2] + R @ scene.rA
        M_end = reading.wrench[2] + cross2(s_pt - end[:2], Fw)
        f_ax = float(Fw @ ys_e)
        f_lat = float(Fw @ xs_e)
        v_ax = pl.descent_speed * float(np.clip((pl.push_force - f_ax) / pl.push_force, -1.0, 1.0))
        c_next = self.c_cmd.copy()
        c_next[:2] += Tp * (-v_ax * ys_e + 0.002 * f_lat * xs_e)
        c_next[2] += Tp * 0.05 * M_end
        rs = math.radians(pl.rot_speed_deg) * Tp
        c_next[2] += float(np.clip(self.site_est.slant - self.c_cmd[2], -rs, rs))
        depth = -float(ys_e @ (end[:2] - np.array([self.site_est.x, self.site_est.y])))
        # seated: at the (re-estimated) slot depth, pushing, not moving along the axis
        v_axis = float(reading.segd_mean @ ys_e)
        home = depth >= scene.site.depth - 0.005 and abs(v_axis) < 2e-3
        self.seat_timer = self.seat_timer + Tp if home else max(0.0, self.seat_timer - Tp)
        if self.seat_timer >= 0.3:
            self._enter("seated", t0, t0, f"seated: axial force {f_ax:.1f} N, depth {depth * 1e3:.0f} mm "
                                          "below the estimated mouth")
        return c_next

    def seated(self, t0: float, reading: IntervalReading) -> np.ndarray:
        """Hold ``final_hold_s`` once seated; then the run is finished."""
        if t0 - self.t_phase >= self.pl.final_hold_s:
            self.finished = True
        return self.c_cmd.copy()


def _move_end(scene: Scene, c: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Adapter from the insertion planner's pose (end-face centre, :mod:`design.contact`) to the
    scene's (segment centre): the centre pose ``c`` moved by the end-face increment ``delta``
    (world ``(dx, dy, dtheta)``, rotation about the end-face centre)."""
    end = scene.centre_to_end(c) + np.asarray(delta, dtype=float)
    return scene.end_pose_to_centre(end[:2], end[2])
