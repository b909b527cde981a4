"""The cooperative insertion run (paper Figs. 14-16): the closed chain stepped interval by interval
under the planner, with and without DDC.

Control (Fig. 12), per robot at 1 kHz, is the package's sampled controller on a free vehicle
(:mod:`design.cooperative.chain`):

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
- the planner (50 Hz, :class:`design.cooperative.planner.InsertionPlanner`) between intervals.

With and without DDC (``ddc=False``: the same run without the feed-forward of the vehicle motion).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

import linmodel
from linmodel import N_VEHICLE

from ..blocks import ddc_mode
from ..blocks.sensors import filter_steady_state
from ..simulation.motion import BaseMotion
from ..simulation.options import SimulationOptions
from ..simulation.parameters import parameter_vector
from ..export.software_in_loop import CompiledController
from ..mpc import MpcSettings
from .chain import PARAM_LAYOUT, Y_LAYOUT, ChainModel, build_chain
from .chain_loop import ChainLoop
from .mpc_master import MpcMaster, SampledJoint
from .planner import PHASES, InsertionPlanner, IntervalReading
from .scenario import CooperativeScenario
from .scene import OutOfReach, Scene
from .wrist_sensing import wrist_contact_wrench

__all__ = ["CooperativeRun", "InsertionComparison", "run_insertion", "compare_insertion", "chain_model", "software_loop",
           "insertion_not_applicable", "mpc_loop"]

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


@dataclass
class CooperativeRun:
    """One simulated insertion. Arrays sampled at the control instants (1 kHz).

    ``y``: dict of the step's outputs (``design.cooperative.chain.Y_LAYOUT``: q, qd of both robots,
    segment pose/velocity/acceleration, torques, grasp wrenches on the robots (true ``wA``/``wB`` and
    measured ``wmA``/``wmB``, world), contact wrench on the segment, largest contact force) and the
    commanded segment pose ``cmd``; ``phase``: planner phase per sample (index in
    ``design.cooperative.planner.PHASES``); ``events``: (t, text) of the planner; summary numbers SI.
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
    mpc: dict | None = None    # the master MPC's summary (design.cooperative.mpc_master), None without

    def failure(self, sc: CooperativeScenario) -> str:
        """Why the run did not succeed, one sentence ("" when it did): the success criteria of
        :func:`run_insertion` that failed, the planner's last event."""
        if self.success:
            return ""
        lim, why = sc.limits, []
        if not self.seated:
            why.append(f"not seated (last planner event at {self.events[-1][0]:.2f} s: {self.events[-1][1]})"
                       if self.events else "not seated")
        if abs(self.final_y_m - self.target_y_m) > lim.position_tol:
            why.append(f"final height {self.final_y_m:.4f} m, {abs(self.final_y_m - self.target_y_m) * 1e3:.1f} mm "
                       f"from the target (tolerance {lim.position_tol * 1e3:g} mm)")
        if abs(self.final_angle_deg - self.target_angle_deg) > lim.angle_tol_deg:
            why.append(f"final angle {self.final_angle_deg:.2f} deg, {abs(self.final_angle_deg - self.target_angle_deg):.2f}"
                       f" deg from the target (tolerance {lim.angle_tol_deg:g} deg)")
        if self.peak_contact_force_n >= lim.damage_force:
            why.append(f"peak contact force {self.peak_contact_force_n:.1f} N at or above the damage limit "
                       f"{lim.damage_force:g} N")
        return "; ".join(why)

    def summary(self) -> dict:
        """The ``ddc insert --json`` entry: success, final height [m] and angle [deg], the loads each
        robot carried while holding [N], the peak contact force [N], the largest base deflection [m]."""
        return {"success": bool(self.success), "final_y_m": float(self.final_y_m),
                "final_angle_deg": float(self.final_angle_deg),
                "load_n": {"master": float(self.load_n["master"]), "slave": float(self.load_n["slave"])},
                "peak_contact_force_n": float(self.peak_contact_force_n),
                "max_base_deflection_m": float(self.max_base_deflection_m),
                **({} if self.mpc is None else {"mpc": self.mpc})}


@dataclass
class InsertionComparison:
    """The same insertion with and without DDC."""

    with_ddc: CooperativeRun
    without_ddc: CooperativeRun

    def summary(self) -> dict:
        return {"with_ddc": self.with_ddc.summary(), "without_ddc": self.without_ddc.summary()}


def _initial_state(scene: Scene, model: ChainModel, dyn: linmodel.Dynamics, c0: np.ndarray,
                   FffA: np.ndarray, FdB: np.ndarray) -> np.ndarray:
    """The chain at rest holding the segment at ``c0`` (``model.state``): each controller's filters
    and delay lines at the expected wrench (``FffA`` on the master, ``FdB`` on the slave, world) and
    the torque that holds it; the other parts zero."""
    thA, thB = scene.joints(c0)
    qA = np.concatenate([np.zeros(3), thA])
    qB = np.concatenate([np.zeros(3), thB])
    ctrl = {}
    D = model.controller.delay
    for name, q, wr, mirrored in (("ctrlA", qA, FffA, False), ("ctrlB", qB, FdB, True)):
        own = np.array([-wr[0], wr[1], -wr[2]]) if mirrored else wr
        Jt = dyn.J_fn(q).full()[:, N_VEHICLE:].T
        tau = dyn.G(q)[N_VEHICLE:] - Jt @ own
        Bt = np.linalg.solve(dyn.H(q), np.eye(dyn.nq)[:, N_VEHICLE:])[:N_VEHICLE] @ tau
        # the reaction prediction at rest: B tau in every slot, the external acceleration -B tau
        joint = {"thp": q[N_VEHICLE:], "taup": tau, "tly": Bt, "tlu": Bt, "tbuf": np.tile(Bt, D), "aep": -Bt}
        if model.est_filter is not None:   # the tracking filter at rest on the external acceleration
            joint["est"] = filter_steady_state(model.est_filter, -Bt[2])
        # F/T filter states at the expected wrench
        ctrl[name] = model.cstate.join(joint=model.joint.join(**joint), fty=own, ftu=own, ftbuf=np.tile(own, D))
    return model.state.join(plant=model.plant.join(qA=qA, qB=qB, seg=c0), **ctrl)


class _ChainSimulation:
    """The compiled chain run one planner interval at a time (``mapaccum`` over ``Np`` steps)."""

    def __init__(self, sc: CooperativeScenario, scene: Scene, model: ChainModel, dyn: linmodel.Dynamics,
                 options: SimulationOptions, loop: ChainLoop | None = None):
        self.scene, self.model, self.dyn, self.loop = scene, model, dyn, loop
        ideal = scene.robot.sensors.ideal if options.ideal is None else options.ideal
        self.dt = dt = model.dt
        self.Np = max(1, int(round(1.0 / (sc.plan.rate_hz * dt))))
        self.Tp = self.Np * dt
        self.N_max = int(round(sc.plan.max_s / dt))
        self.rng = np.random.default_rng(sc.run.seed)
        sens = scene.robot.sensors
        ns = (np.array([sens.accel_noise_density * options.accel_noise] * 2
                       + [sens.gyro_noise_density * options.gyro_noise]) * options.noise * math.sqrt(0.5 / dt))
        self.ns = np.tile(ns, 2) * (1.0 if (sc.run.noise and not ideal) else 0.0)
        self.fmap = model.mapaccum(self.Np) if model.stepper is None else None   # the VM's path only
        # each robot's controller parameters (the same robot file, the same options)
        self.P_robot = parameter_vector(scene.robot, "free", True, dt, BaseMotion(), options)
        if loop is not None:
            loop.load(self.P_robot)
        self.k, self.X = 0, None

    def interval(self, setpoints: dict) -> dict:
        """Run ``Np`` steps from sample ``k`` under the planner's set points; the outputs by name."""
        k, Np, dt = self.k, self.Np, self.dt
        vals = dict(setpoints, t0=[k * dt], PA=self.P_robot, PB=self.P_robot)
        P = PARAM_LAYOUT.join(**vals)
        tk = (k + np.arange(Np)) * dt
        noise = self.rng.standard_normal((6, Np)) * self.ns[:, None]
        if self.loop is None and self.model.stepper is not None:   # the compiled loop: the same numbers
            self.X, (Yt,) = self.model.stepper(self.X, [tk[None, :], noise, P], Np)
            Y = np.ascontiguousarray(Yt.T)        # laid out as mapaccum's, so reductions add alike
        elif self.loop is None:
            Xall, Y = self.fmap(self.X, tk[None, :], noise, P)
            self.X, Y = Xall[:, -1].full().ravel(), Y.full()
        else:   # the compiled export as each robot's joint controller, sample by sample
            self.X, Y = self.loop.run(self.X, tk, noise, P)
        self.k += Np
        return {name: v.T for name, v in Y_LAYOUT.split(Y).items()}

    def reading(self, Yd: dict) -> IntervalReading:
        """What the planner reads of the interval: the wrist-sensed contact wrench (last samples and
        whole interval) and the segment's velocity from the master's encoders."""
        scene, dyn = self.scene, self.dyn
        nv = min(5, self.Np - 1)
        seg_vel = (scene.centre_from_master(Yd["qA"][-1], dyn)
                   - scene.centre_from_master(Yd["qA"][-1 - nv], dyn)) / (nv * self.dt)
        return IntervalReading(q_master=Yd["qA"][-1], wrench=wrist_contact_wrench(scene, dyn, Yd),
                               block_wrench=wrist_contact_wrench(scene, dyn, Yd, self.Np), seg_vel=seg_vel,
                               segd_mean=np.mean(Yd["segd"][:, :2], axis=0))


def run_insertion(sc: CooperativeScenario | None = None, ddc: bool = True, *, ideal: bool = False,
                  robot: linmodel.Robot | None = None, options: SimulationOptions | None = None,
                  controller: CompiledController | None = None, mpc: MpcSettings | None = None) -> CooperativeRun:
    """Simulate the whole cooperative insertion (Figs. 14-16) with or without DDC.

    The closed chain (both vehicles free on their suspensions, both arms, the segment, the stage
    contact) is stepped by the compiled step of :mod:`design.cooperative.chain`, ``mapaccum`` over
    each planner interval; the planner (:class:`design.cooperative.planner.InsertionPlanner`) runs
    between intervals in Python. ``ideal``: noiseless, undelayed sensors. ``options``: the joint
    controllers' settings (``design.simulation.SimulationOptions``: DDC mode, ideal sensors,
    quantisation, attitude prediction, ...; default: ``ddc`` and ``ideal`` as given, the robot
    file's options otherwise), both robots alike. ``controller``: a compiled export
    (``ddc export --vehicle free`` of this robot) run as both robots' joint controller, sample by
    sample (:class:`design.cooperative.chain_loop.ChainLoop`); None: the CasADi controller inlined
    in the compiled step. ``mpc``: the MPC's settings, the MPC as the master's joint controller
    (:mod:`design.cooperative.mpc_master`; its preview off), the package's controller the slave's
    (with or without DDC), sample by sample; its summary in :attr:`CooperativeRun.mpc`.
    """
    if options is None:
        options = SimulationOptions(ddc=ddc, ideal=ideal)
    sc = sc or CooperativeScenario()
    t_wall = time.perf_counter()
    scene, model = chain_model(sc, robot)
    dyn = linmodel.derive(scene.robot)
    loop = None if controller is None else software_loop(model, controller)
    master = None
    if mpc is not None:
        # no preview on the free vehicle: what the master measures there is mostly the reaction to
        # its own torques, and feeding it forward closes a loop the prediction model has not (with
        # the hold preview the torques reach their limits within 0.6 s)
        loop, master = mpc_loop(model, dataclasses.replace(mpc, preview="none"), sc.run.substeps)
    sim = _ChainSimulation(sc, scene, model, dyn, options, loop)
    planner = InsertionPlanner(sc, scene, dyn, sim.Tp)
    FffA = scene.expected_master_wrench(planner.c_start, planner.FdB)
    sim.X = _initial_state(scene, model, dyn, planner.c_start, FffA, planner.FdB)
    reading = IntervalReading()
    Ys, phases, cmds = [], [], []
    while sim.k < sim.N_max:
        c_next = planner.plan(sim.k * sim.dt, reading)
        if planner.finished:
            break
        c_cmd = planner.c_cmd
        try:
            setpoints = planner.setpoints(c_next, reading)
        except OutOfReach as e:     # the planned pose (with its corrections) left an arm's reach
            if not Ys:
                raise
            why = (f"the planned segment pose is out of reach ({e})" if np.all(np.isfinite(c_next + planner.corr))
                   else "the simulation diverged (the planned segment pose is not finite)")
            planner.events.append((sim.k * sim.dt, f"stopped: {why}"))
            break
        Yd = sim.interval(setpoints)
        Ys.append(Yd)
        phases.extend([PHASES.index(planner.phase)] * sim.Np)
        cmds.append(np.repeat(c_cmd[None, :], sim.Np, axis=0))
        reading = sim.reading(Yd)
    y = {name: np.concatenate([b[name] for b in Ys]) for name in Ys[0]}
    y["cmd"] = np.concatenate(cmds)
    run = _summarise(sc, scene, ddc_mode(options.ddc) != "off", y, np.array(phases), planner,
                     time.perf_counter() - t_wall)
    if master is not None:
        lim = scene.robot.actuators.torque_limit
        run.mpc = master.stats().summary(None if lim is None else np.asarray(lim, dtype=float))
        run.mpc["failure"] = run.failure(sc)
    return run


def _summarise(sc: CooperativeScenario, scene: Scene, ddc: bool, y: dict, phase: np.ndarray,
               planner: InsertionPlanner, wall: float) -> CooperativeRun:
    """The run's result: loads over the second half of the hold, final pose, peaks, approach tracking."""
    t = y["t"][:, 0]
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
    seated = planner.phase == "seated"
    ok = (seated and abs(tip_final[1] - sc.stage.target_height) <= lim.position_tol
          and abs(final_angle - target_angle) <= lim.angle_tol_deg and peak < lim.damage_force)
    return CooperativeRun(ddc=ddc, t=t, y=y, phase=phase, events=planner.events, success=bool(ok), seated=seated,
                          final_y_m=float(tip_final[1]), final_angle_deg=final_angle, load_n=load,
                          peak_contact_force_n=peak, max_base_deflection_m=defl,
                          target_y_m=sc.stage.target_height, target_angle_deg=target_angle, wall_s=wall,
                          estimates=planner.estimates, approach_rms_error_m=track)


def software_loop(model: ChainModel, controller: CompiledController) -> ChainLoop:
    """The software-in-the-loop chain of ``model`` with ``controller``'s export in both robots
    (built once per model and export folder; a second instance holds the slave's state)."""
    key = (id(model), str(controller.folder))
    hit = _LOOPS.get(key)
    if hit is None or hit[0] is not model:
        hit = _LOOPS[key] = (model, ChainLoop(model, (controller, CompiledController(controller.folder))))
    return hit[1]


_LOOPS: dict[tuple, tuple] = {}


def mpc_loop(model: ChainModel, settings: MpcSettings, substeps: int = 2) -> tuple[ChainLoop, MpcMaster]:
    """The chain loop of ``model`` with a fresh MPC master and sampled slave (the loop's compiled
    sensing and plant built once per model)."""
    master = MpcMaster(model, settings, substeps=substeps)
    joints = (master, SampledJoint(model))
    key = (id(model), "mpc")
    hit = _LOOPS.get(key)
    if hit is None or hit[0] is not model:
        hit = _LOOPS[key] = (model, ChainLoop(model, joints))
    hit[1].use(joints)
    return hit[1], master


def compare_insertion(sc: CooperativeScenario | None = None, controller: CompiledController | None = None,
                      robot: linmodel.Robot | None = None, mpc: MpcSettings | None = None) -> InsertionComparison:
    """The insertion with and without DDC (same scenario, same noise seed); ``controller`` and
    ``mpc`` as :func:`run_insertion`'s; ``robot``: each of the two robots (None: the paper's, with
    the scenario's payload)."""
    sc = sc or CooperativeScenario()
    return InsertionComparison(run_insertion(sc, True, controller=controller, robot=robot, mpc=mpc),
                               run_insertion(sc, False, controller=controller, robot=robot, mpc=mpc))


def insertion_not_applicable(sc: CooperativeScenario, robot: linmodel.Robot) -> tuple[str, str]:
    """Why two copies of ``robot`` cannot do the scenario's insertion, as ``(kind, reason)``; ``("", "")``
    when they can be set up.

    ``kind`` is ``"structure"`` (the closed chain is modelled for 3-link arms: the grip fixes the
    tip's x, y and angle, so a 3-link arm has one inverse-kinematics solution per segment pose) or
    ``"reach"`` (a 3-link arm that cannot put its tip at the start, pre-insertion or seated pose of
    the segment, for the master or the mirrored slave). A run can still fail later, on its way.
    """
    if robot.n != 3:
        return "structure", (f"the cooperative insertion's closed chain and inverse kinematics are modelled for "
                             f"3-link arms (the grip fixes the tip's x, y and angle); this robot has {robot.n} "
                             f"link{'s' if robot.n != 1 else ''}")
    scene = Scene(sc, robot)
    planner = InsertionPlanner(sc, scene, linmodel.derive(robot), 1.0 / sc.plan.rate_hz)
    for label, c in (("start", planner.c_start), ("pre-insertion", planner.c_pre), ("seated", scene.home)):
        try:
            scene.joints(c)
        except OutOfReach as e:
            return "reach", (f"the insertion stage is out of this arm's reach: at the segment's {label} pose "
                             f"(centre x = {c[0]:.3f} m, y = {c[1]:.3f} m) {e}")
    return "", ""
