"""The certified sampled loops are the simulator's loops: their eigenvalues are eigenvalues of the
nonlinear simulator's period map (CasADi Jacobian of ``Simulator.step_fn``, the function every
simulation integrates) about the same equilibrium, at grid points away from the nominal pose too.

Prescribed base: the sensors and DDC filter an exogenous signal, so the period map has more
eigenvalues (the sensor chain's, stable by construction) than the certified arm loop; each
certified eigenvalue must be one of them. Free vehicle: the whole loop, eigenvalue for eigenvalue.

The certificate discretises the linearised plant exactly (zero-order hold); the simulator
integrates it by RK4 with ``substeps`` steps per period. Where the plant has fast modes (the free
vehicle's suspension, ``omega h`` about 0.1) the two differ by RK4's truncation error,
a relative 6e-5 on those modes at 2 sub-steps: the free-vehicle test checks that it shrinks more
than tenfold when the sub-steps are quadrupled (what remains is the integrator's error, not a
second model), and that the spectral radius, the certified number, agrees to 1e-9.
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

import linmodel
from design.simulation import BaseMotion, SimulationOptions, simulator
from design.stability.coupled_loop import coupled_loop
from design.stability.grid import certification_grid, evaluate_grid
from design.stability.sampled_loop import LoopOptions, prescribed_loop

ROBOT = linmodel.paper_robot()
ACCUMULATORS = ("W", "absP", "E0")   # the simulator's energy book-keeping, not dynamics


def _period_map_eigenvalues(robot, vehicle, q0, ideal, substeps=2):
    sim = simulator(robot, vehicle, substeps=substeps)
    theta = q0[3:]
    opts = SimulationOptions(quantise=False, noise=0.0, ideal=ideal, setpoint=tuple(theta))
    X0 = sim.initial_state(BaseMotion(), opts, q0=q0)
    P = sim.params(BaseMotion(), opts)
    Xs = ca.SX.sym("X", sim.nX)
    Xn, _ = sim.step_fn(Xs, 0.0, ca.DM.zeros(3), ca.DM.zeros(3), P)
    keep = np.ones(sim.nX, bool)
    for name in ACCUMULATORS:
        keep[sim.state.slices[name]] = False
    J = ca.Function("J", [Xs], [ca.jacobian(Xn, Xs)])(X0).full()
    return np.linalg.eigvals(J[np.ix_(keep, keep)])


def _match(certified, simulated):
    """Largest distance from a certified eigenvalue to the nearest simulated one."""
    return max(np.min(np.abs(simulated - lam)) / max(1.0, abs(lam)) for lam in certified)


def _points(grid, count):
    rng = np.random.default_rng(5)
    return sorted(rng.choice(grid.size, size=count, replace=False))


@pytest.mark.parametrize("ideal", [False, True])
def test_prescribed_base_certified_eigenvalues_are_the_simulators(ideal):
    robot = dataclasses.replace(ROBOT, sensors=dataclasses.replace(ROBOT.sensors, ideal=ideal))
    grid = certification_grid(robot, 3)
    data = evaluate_grid(robot, grid)
    A = prescribed_loop(robot, data, LoopOptions()).A
    for k in _points(grid, 10):
        q0 = np.r_[0.0, 0.0, 0.0, grid.joints[k]]
        ev = _period_map_eigenvalues(robot.with_payload(float(grid.masses[k])), "prescribed", q0, ideal)
        cert = np.linalg.eigvals(A[k])
        assert _match(cert, ev) < 1e-6, k


@pytest.mark.parametrize("ideal", [False, True])
def test_free_vehicle_certified_eigenvalues_are_the_simulators(ideal):
    robot = dataclasses.replace(ROBOT, sensors=dataclasses.replace(ROBOT.sensors, ideal=ideal))
    grid = certification_grid(robot, 3)
    data = evaluate_grid(robot, grid)
    A = coupled_loop(robot, data, LoopOptions()).A
    points = _points(grid, 10)
    for k in points:
        ev = _period_map_eigenvalues(robot.with_payload(float(grid.masses[k])), "free", data.q_eq[k], ideal)
        cert = np.linalg.eigvals(A[k])
        assert _match(cert, ev) < 1e-4, k
        assert np.abs(ev).max() == pytest.approx(np.abs(cert).max(), rel=1e-9, abs=1e-12), k
    k = points[0]
    fine = _period_map_eigenvalues(robot.with_payload(float(grid.masses[k])), "free", data.q_eq[k], ideal, substeps=8)
    coarse = _period_map_eigenvalues(robot.with_payload(float(grid.masses[k])), "free", data.q_eq[k], ideal)
    cert = np.linalg.eigvals(A[k])
    assert _match(cert, fine) < _match(cert, coarse) / 10
