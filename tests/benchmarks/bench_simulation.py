"""Speed of the Table 2 sweep, and of the compiled closed loop against MuJoCo stepping the same model.

Run: ``pytest tests/benchmarks/bench_simulation.py -s`` (figures printed; README, Performance).

- The whole Table 2 sweep (5 frequencies x with/without DDC = 10 simulations, default sensors),
  warm (compiled once beforehand, compile time printed separately). Target < 5 s.
- Simulated seconds per wall second of one closed loop (0.5 Hz base oscillation, DDC, ideal
  sensors, 1 kHz control, RK4 at 0.5 ms): ours (one CasADi Function per control period, jit,
  ``mapaccum``) against MuJoCo (``mujoco`` package, RK4 at the same 0.5 ms step) with the same
  controller written in Python (PID + gravity compensation + DDC, the model terms from one CasADi
  call per control period). MuJoCo model: slide x, slide y and hinge for the vehicle (with the
  suspension springs/dampers), hinges for the links, the payload a point-like body at the tip;
  the vehicle's prescribed motion is imposed through a large armature (1e8) driven by
  ``armature * d_ddot(t)`` (exact to about H/armature), roll through the gravity vector.
  Target: ours >= 2x MuJoCo. The two runs' amplitudes are compared as a check that they are the
  same model.
"""

from __future__ import annotations

import math
import time

import casadi as ca
import numpy as np
import pytest

import linmodel
from design.simulation import BaseMotion, SimulationOptions, simulator, steady_amplitude
from design.simulation.table2 import Table2Scenario, run_table2, scenario_robot

mujoco = pytest.importorskip("mujoco")

ROBOT = scenario_robot(linmodel.paper_robot(), Table2Scenario())
ARMATURE = 1e8


def mjcf(robot: linmodel.Robot, dt: float) -> str:
    v = robot.vehicle
    K, D = v.planar_matrices()
    g = robot.world.gravity
    links = ""
    close = ""
    pos = f"{v.mount[0]} {v.mount[1]} 0"
    for i, link in enumerate(robot.links):
        ii = max(link.inertia, 1e-9)
        links += (f'<body name="link{i + 1}" pos="{pos}"><joint name="j{i + 1}" type="hinge" axis="0 0 1"/>'
                  f'<inertial pos="{link.com * link.length} 0 0" mass="{link.mass}" diaginertia="{ii} {ii} {ii}"/>')
        close += "</body>"
        pos = f"{link.length} 0 0"
    if robot.payload.mass > 0:
        links += (f'<body name="payload" pos="{pos}"><inertial pos="0 0 0" mass="{robot.payload.mass}" '
                  f'diaginertia="1e-9 1e-9 1e-9"/></body>')
    return f"""<mujoco model="ddc_bench">
  <compiler angle="radian"/>
  <option timestep="{dt}" integrator="RK4" gravity="0 {-g} 0"/>
  <worldbody>
    <body name="vehicle" pos="0 0 0">
      <joint name="xv" type="slide" axis="1 0 0" stiffness="{K[0, 0]}" damping="{D[0, 0]}" armature="{ARMATURE}"/>
      <joint name="yv" type="slide" axis="0 1 0" stiffness="{K[1, 1]}" damping="{D[1, 1]}" armature="{ARMATURE}"/>
      <joint name="thv" type="hinge" axis="0 0 1" stiffness="{K[2, 2]}" damping="{D[2, 2]}" armature="{ARMATURE}"/>
      <inertial pos="0 0 0" mass="{v.mass}" diaginertia="{v.inertia} {v.inertia} {v.inertia}"/>
      {links}{close}
    </body>
  </worldbody>
</mujoco>"""


def _model_terms(robot):
    """One CasADi call per control period: G_arm(qhat) and F_v(qhat) (the controller's model terms)."""
    dyn = linmodel.derive(robot)
    q = ca.SX.sym("q", dyn.nq)
    H = dyn.H_fn(q)
    G = dyn.G_fn(q)
    return ca.Function("ctrl_terms", [q], [G[3:], H[3:, :3]])


def run_mujoco(robot, motion: BaseMotion, duration: float, substeps: int = 2, ddc: bool = True):
    """The closed loop in MuJoCo with the controller in Python (ideal sensors, exact model)."""
    T = 1.0 / robot.controller.sample_rate_hz
    h = T / substeps
    m = mujoco.MjModel.from_xml_string(mjcf(robot, h))
    d = mujoco.MjData(m)
    terms = _model_terms(robot)
    c = robot.controller
    kp, kd, ki = (np.array(x) for x in (c.kp, c.kd, c.ki))
    tf = c.derivative_filter_s
    a_f, b_f = (2 * tf - T) / (2 * tf + T), 2.0 / (2 * tf + T)
    lim = np.array(robot.actuators.torque_limit)
    thd = robot.nominal_joints
    w, pitch, roll = 2 * np.pi * motion.frequency_hz, motion.pitch_rad, motion.roll_rad
    g = robot.world.gravity

    def vehicle(t):
        s, co = math.sin(w * t), math.cos(w * t)
        return pitch * s, pitch * w * co, -pitch * w * w * s, roll * s

    th0, thd0, _, _ = vehicle(0.0)
    d.qpos[:] = np.concatenate([[0.0, 0.0, th0], thd])
    d.qvel[:] = np.concatenate([[0.0, 0.0, thd0], np.zeros(robot.n)])
    mujoco.mj_forward(m, d)
    z = np.zeros(robot.n)
    wv = np.zeros(robot.n)
    th_prev = d.qpos[3:].copy()
    N = int(round(duration / T))
    err = np.empty((N, 2))
    tip_nom = linmodel.derive(robot).tip(np.concatenate([[0, 0, 0], thd]))
    pid = m.body("payload").id
    for k in range(N):
        t = k * T
        thv, thv_d, thv_dd, r = vehicle(t)
        theta = d.qpos[3:].copy()
        e = thd - theta
        z += T * e
        wv = a_f * wv + b_f * (theta - th_prev)
        th_prev = theta
        G, Fv = terms(np.concatenate([[0.0, 0.0, thv], theta]))
        tau = kp * e + ki * z - kd * wv + math.cos(r) * np.asarray(G).ravel() + ddc * (np.asarray(Fv) @ [0.0, 0.0, thv_dd])
        d.qfrc_applied[3:] = np.clip(tau, -lim, lim)
        # error: tip relative to the vehicle, vehicle axes, minus nominal
        p = d.xpos[pid][:2] - d.qpos[:2]
        cth, sth = math.cos(d.qpos[2]), math.sin(d.qpos[2])
        err[k] = [cth * p[0] + sth * p[1] - tip_nom[0], -sth * p[0] + cth * p[1] - tip_nom[1]]
        for i in range(substeps):
            ti = t + i * h
            _, _, add, ri = vehicle(ti)
            m.opt.gravity[1] = -g * math.cos(ri)
            d.qfrc_applied[:3] = ARMATURE * np.array([0.0, 0.0, add]) + d.qfrc_bias[:3] - d.qfrc_passive[:3]
            mujoco.mj_step(m, d)
    return np.arange(N) * T, err


@pytest.fixture(scope="module")
def warm():
    t0 = time.perf_counter()
    simulator(ROBOT, "prescribed", True, 2)
    compile_s = time.perf_counter() - t0
    run_table2(linmodel.paper_robot(), Table2Scenario(frequencies_hz=(1.0,)))   # period-map Jacobian too
    return compile_s


def test_table2_sweep(benchmark, warm):
    res = benchmark.pedantic(run_table2, args=(linmodel.paper_robot(),), rounds=3, iterations=1)
    sc = res.scenario
    sim_s = 0.0
    for f in sc.frequencies_hz:
        period = 1.0 / f
        periods = max(1, math.ceil(sc.window_s / period - 1e-9))
        sim_s += 2 * (sc.settle_s + 2 * periods * period)
    wall = benchmark.stats.stats.min
    print(f"\nTable 2 sweep (10 simulations, {sim_s:.0f} simulated s): {wall:.2f} s wall (warm; compile "
          f"{warm:.2f} s once), {sim_s / wall:.0f} simulated s per wall s")
    assert wall < 5.0


def test_against_mujoco(warm):
    motion = BaseMotion(0.5, math.radians(2.0), math.radians(11.0))
    opts = SimulationOptions(ddc=True, ideal=True)
    duration = 10.0
    sim = simulator(ROBOT, "prescribed", True, 2)
    sim.run(1.0, motion, opts)
    t0 = time.perf_counter()
    ours = sim.run(duration, motion, opts)
    ours_wall = time.perf_counter() - t0
    wo = sim.run(duration, motion, SimulationOptions(ddc=False, ideal=True))
    run_mujoco(ROBOT, motion, 0.5)
    t0 = time.perf_counter()
    t, err = run_mujoco(ROBOT, motion, duration)
    mj_wall = time.perf_counter() - t0
    _, err_wo = run_mujoco(ROBOT, motion, duration, ddc=False)
    ratio = mj_wall / ours_wall
    a_ours = max(steady_amplitude(ours.t, ours.error[:, i], 2.0, 6.0, 2)[0] for i in (0, 1))
    a_mj = max(steady_amplitude(t, err[:, i], 2.0, 6.0, 2)[0] for i in (0, 1))
    a_wo = max(steady_amplitude(wo.t, wo.error[:, i], 2.0, 6.0, 2)[0] for i in (0, 1))
    a_mj_wo = max(steady_amplitude(t, err_wo[:, i], 2.0, 6.0, 2)[0] for i in (0, 1))
    print(f"\n0.5 Hz, DDC, {duration:g} s simulated: ours {duration / ours_wall:.0f} sim-s/wall-s "
          f"({ours_wall * 1e3:.0f} ms), MuJoCo RK4 + Python controller {duration / mj_wall:.1f} sim-s/wall-s "
          f"({mj_wall * 1e3:.0f} ms): ours {ratio:.1f}x faster. Residual with DDC: ours {1e3 * a_ours:.3f} mm, "
          f"MuJoCo {1e3 * a_mj:.3f} mm; without DDC: ours {1e3 * a_wo:.2f} mm, MuJoCo {1e3 * a_mj_wo:.2f} mm")
    assert ratio >= 2.0
    assert abs(a_mj_wo - a_wo) < 0.02 * a_wo     # the same model: the same response without DDC
    assert a_mj < 0.1 * a_mj_wo                  # and MuJoCo's DDC cancels the disturbance too
