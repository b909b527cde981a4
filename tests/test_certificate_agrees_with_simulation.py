"""A seeded scan of gain sets: the certificate's verdict on the sampled loop (prescribed base) is
the simulator's, for every set whose margin is clear of 1e-4: the slowest mode's decay rate
``sigma = -ln(max|z|) f_s`` farther than 1e-4 1/s from 0 (in ``1 - max|z|`` nearly every set
sits within 1e-4 of the boundary: Table 1's integral modes decay at about 0.003 1/s, so
``max|z| = 1 - 3e-6`` at 1 kHz).

The simulator's side is the period map of :attr:`Simulator.step_fn` (the function every
simulation integrates), linearised by CasADi about the equilibrium; a few of the sets are also
simulated for 30 s to see the error grow or decay. Gains drawn log-uniformly within a factor of
10 of Table 1 (``kp``, ``kd``, ``ki`` per joint, ``derivative_filter_s``), the sample rate from
six rates between 100 Hz and 10 kHz (one simulator build each).
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

import linmodel
from design.simulation import BaseMotion, SimulationOptions, simulator
from design.stability.grid import certification_grid, evaluate_grid
from design.stability.period_loop import LoopOptions, period_loop

ROBOT = linmodel.paper_robot()
RATES_HZ = (100.0, 250.0, 640.5, 1000.0, 2500.0, 10000.0)
SETS = 210
CLEAR = 1e-4


def _draws(rng):
    c = ROBOT.controller
    n = ROBOT.n
    def lu(x, size):
        return np.asarray(x) * 10 ** rng.uniform(-1, 1, size)
    return dict(kp=tuple(lu(c.kp, n)), kd=tuple(lu(c.kd, n)), ki=tuple(lu(c.ki, n)),
                derivative_filter_s=float(lu(c.derivative_filter_s, None)),
                sample_rate_hz=float(rng.choice(RATES_HZ)))


class _PeriodMap:
    """The simulator's period-map Jacobian at rest for one sample rate, gains as parameters."""

    def __init__(self, rate):
        robot = dataclasses.replace(ROBOT, controller=dataclasses.replace(ROBOT.controller, sample_rate_hz=rate))
        self.sim = sim = simulator(robot, "prescribed")
        self.opts = SimulationOptions(quantise=False, noise=0.0)
        Xs, Ps = ca.SX.sym("X", sim.nX), ca.SX.sym("P", sim.parameters.size)
        Xn, _ = sim.step_fn(Xs, 0.0, ca.DM.zeros(3), ca.DM.zeros(3), Ps)
        self.jac = ca.Function("J", [Xs, Ps], [ca.jacobian(Xn, Xs)])
        self.keep = np.ones(sim.nX, bool)
        for name in ("W", "absP", "E0"):
            self.keep[sim.state.slices[name]] = False

    def params(self, gains):
        P = self.sim.params(BaseMotion(), self.opts)
        sl = self.sim.parameters.slices
        for key, name in (("kp", "kp"), ("kd", "kd"), ("ki", "ki"), ("derivative_filter_s", "tauf")):
            P[sl[name]] = gains[key]
        return P

    def radius(self, gains):
        P = self.params(gains)
        X0 = self.sim.initial_state(BaseMotion(), self.opts)
        J = self.jac(X0, P).full()[np.ix_(self.keep, self.keep)]
        return float(np.abs(np.linalg.eigvals(J)).max())


def _certified_radius(gains):
    """The certificate's loop at the nominal pose (the robot with these gains: one loop build per
    sample rate, the gains are run-time parameters of it)."""
    robot = dataclasses.replace(ROBOT, controller=dataclasses.replace(ROBOT.controller, **gains))
    grid = certification_grid(robot, 1)
    loop = period_loop(robot, evaluate_grid(robot, grid), "prescribed", LoopOptions())
    return float(np.abs(np.linalg.eigvals(loop.A[0])).max())


def test_certificate_and_simulator_agree_on_every_clear_gain_set():
    rng = np.random.default_rng(20261215)
    maps = {rate: _PeriodMap(rate) for rate in RATES_HZ}
    clear, disagree, unstable = 0, [], 0
    for _ in range(SETS):
        g = _draws(rng)
        rho_c = _certified_radius(g)
        if abs(np.log(rho_c) * g["sample_rate_hz"]) <= CLEAR:
            continue
        clear += 1
        rho_s = maps[g["sample_rate_hz"]].radius(g)
        unstable += rho_c > 1
        if (rho_c < 1) != (rho_s < 1):
            disagree.append((g, rho_c, rho_s))
    assert clear >= 200 and not disagree, disagree[:3]
    assert 0 < unstable < clear       # the scan holds both verdicts: it can tell them apart


@pytest.mark.parametrize("scale, grows", [(1.0, False), (None, True)])
def test_the_verdict_is_what_a_simulation_shows(scale, grows):
    """Table 1's gains decay; the gain set that the old certificate passed grows, as simulated."""
    c = ROBOT.controller
    gains = (dict(kp=c.kp, kd=c.kd, ki=c.ki, derivative_filter_s=c.derivative_filter_s, sample_rate_hz=1000.0)
             if scale else dict(kp=tuple(1.12 * np.array(c.kp)), kd=tuple(0.54 * np.array(c.kd)),
                                ki=tuple(76 * np.array(c.ki)), derivative_filter_s=0.159e-3, sample_rate_hz=640.5))
    robot = dataclasses.replace(ROBOT, controller=dataclasses.replace(c, **gains))
    assert (_certified_radius(gains) > 1) == grows
    sim = simulator(robot, "prescribed")
    opts = SimulationOptions(quantise=False, noise=0.0)
    X0 = sim.initial_state(BaseMotion(), opts, q0=np.r_[0.0, 0.0, 0.0, robot.nominal_joints + 0.01])
    err = np.abs(sim.run(30.0, BaseMotion(), opts, X0=X0).q[:, 3:] - robot.nominal_joints).max(axis=1)
    late, early = err[-2000:].max(), err[:2000].max()
    assert (late > early) == grows, (early, late)
