"""The certified sampled loops are the simulator's loops: at grid points away from the nominal pose too,
the certificate's loop (:func:`design.stability.period_loop`: the period map's Jacobian by the chain rule,
one compiled loop with the payload as a run-time parameter) equals the finite-difference Jacobian of
the nonlinear period map of the robot's *own* simulator (built for that payload, the function every
simulation integrates) about the certificate's equilibrium, which is a fixed point of that simulator.

Prescribed and free vehicle, default and ideal sensors, ten grid points each: the matrices to 1e-9 of
their largest entry (central differences), every eigenvalue to 1e-3 (near-defective ones move by the
square root of the differences' error), the spectral radius (the certified number) to 1e-6.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import linmodel
from design.simulation import BaseMotion, simulator
from design.stability.grid import certification_grid, evaluate_grid
from design.stability.period_loop import LoopOptions, period_loop

ROBOT = linmodel.paper_robot()
ACCUMULATORS = ("W", "absP", "E0")   # the simulator's energy book-keeping, not dynamics


def _own_simulator(robot, vehicle, payload):
    return simulator(robot.with_payload(float(payload)), vehicle, jit=False)


def _finite_difference(sim, X, P, nd, eps=1e-5):
    """Central differences of one period over the dynamic state (the leading ``nd`` entries)."""
    def f(x):
        return sim._step_at_rest(x[:, None], P)[:nd, 0]

    J = np.zeros((nd, nd))
    for i in range(nd):
        h = eps * max(1.0, abs(X[i]))
        e = np.zeros_like(X)
        e[i] = h
        J[:, i] = (f(X + e) - f(X - e)) / (2 * h)
    return J, f


def _match(certified, simulated):
    """Largest distance from a certified eigenvalue to the nearest simulated one."""
    return max(np.min(np.abs(simulated - lam)) / max(1.0, abs(lam)) for lam in certified)


def _points(grid, count):
    rng = np.random.default_rng(5)
    return sorted(rng.choice(grid.size, size=count, replace=False))


def _own_period_maps(robot, vehicle, n_per_axis, count):
    """``(k, A, J)`` at ``count`` grid points: the certificate's loop ``A`` and the central
    differences ``J`` of the robot's own simulator about the certificate's equilibrium, asserted
    a fixed point of it (1e-8) and equal to ``A`` (1e-9 of its largest entry)."""
    grid = certification_grid(robot, n_per_axis)
    opts = LoopOptions()
    loop = period_loop(robot, evaluate_grid(robot, grid), vehicle, opts)
    assert loop.converged.all()
    nd = loop.layout.size
    for k in _points(grid, count):
        sim = _own_simulator(robot, vehicle, grid.masses[k])
        P = sim.params(BaseMotion(), dataclasses.replace(opts.simulation_options(),
                                                         setpoint=tuple(grid.joints[k])))
        X = loop.X[:, k]
        J, f = _finite_difference(sim, X, P, nd)
        assert np.abs(f(X) - X[:nd]).max() < 1e-8, k
        A = loop.A[k]
        assert np.abs(A - J).max() <= 1e-9 * max(1.0, np.abs(A).max()), k
        yield k, A, J


@pytest.mark.parametrize("vehicle", ["prescribed", "free"])
@pytest.mark.parametrize("ideal", [False, True])
def test_certified_loop_is_the_simulators_period_map(vehicle, ideal):
    robot = dataclasses.replace(ROBOT, sensors=dataclasses.replace(ROBOT.sensors, ideal=ideal))
    for k, A, J in _own_period_maps(robot, vehicle, 3, 10):
        cert, ev = np.linalg.eigvals(A), np.linalg.eigvals(J)
        # near-defective eigenvalues (the zeros of delay lines, a double root of the sensor chain with
        # ideal sensors) move by sqrt(perturbation): the matrices above are the tight comparison
        assert _match(cert, ev) < 1e-3, k
        assert np.abs(ev).max() == pytest.approx(np.abs(cert).max(), rel=1e-6), k


def _other_robot():
    """The paper's robot with every physical number of the loop's geometry vector changed."""
    r = ROBOT
    links = tuple(dataclasses.replace(l, length=l.length * (0.8 + 0.1 * i), mass=l.mass * 1.3,
                                      inertia=l.inertia * 0.7 + 0.01, com=0.4 + 0.05 * i)
                  for i, l in enumerate(r.links))
    vehicle = dataclasses.replace(r.vehicle, mass=r.vehicle.mass * 0.8, inertia=r.vehicle.inertia * 1.2,
                                  mount=(0.05, 0.2), wheels=(), stiffness=(3e5, 2e5, 4e4),
                                  damping=(3e3, 2.5e3, 400.0))
    return dataclasses.replace(r, links=links, vehicle=vehicle,
                               world=dataclasses.replace(r.world, gravity=9.7)).with_payload(3.0)


@pytest.mark.parametrize("vehicle", ["prescribed", "free"])
def test_robots_of_one_structure_share_one_loop_and_each_is_its_own(vehicle):
    """Masses, inertias, lengths, the mount, gravity and the suspension are run-time parameters of
    the certified loop: another robot with the paper's structure uses the very same build, and its
    loop is still its own simulator's period map (the numbers are not the paper's)."""
    from design.stability.period_loop import loop_simulator
    robot = _other_robot()
    assert loop_simulator(robot, vehicle) is loop_simulator(ROBOT, vehicle)
    assert len(list(_own_period_maps(robot, vehicle, 2, 3))) == 3
