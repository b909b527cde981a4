"""One build of the simulator for every robot of a structure: the physical numbers at run time.

:func:`shared_simulator` returns the simulator of ``robot`` as a view of the one built for its
structure (:func:`structure_of`: the robot with the numbers the loop takes at run time set to
fixed values) with the robot's masses, inertias, lengths, mount, gravity and suspension in the
parameter vector (``geometry_parameter``, :mod:`linmodel.parametric_dynamics`). Its Functions
(and their compiled code) are the structure's, shared by every view; its parameters, rest pose,
tip and RK4 step check are the robot's own, evaluated on the one symbolic model of its number of
links (:func:`linmodel.parametric_dynamics.symbolic_dynamics`: no derivation per robot). A
sweep's variants that differ in those numbers so build once per process instead of once per
variant; the results agree with the robot's own simulator to rounding (a different expression
graph of the same equations).
"""

from __future__ import annotations

import copy
from dataclasses import replace

import linmodel
from linmodel.parametric_dynamics import symbolic_dynamics
from linmodel.step_limit import check_rk4_step

from .simulator import Simulator, simulator

__all__ = ["structure_of", "shared_simulator"]


def structure_of(robot: linmodel.Robot) -> linmodel.Robot:
    """``robot`` with what a geometry-parameter simulator takes at run time (payload mass, PID
    gains, the derivative filter, the physical numbers of :func:`linmodel.parametric_dynamics.
    geometry_names`) and what it does not use (the vehicle's CG height and footprint) set to fixed
    values: the key of one build."""
    n = robot.n
    c = replace(robot.controller, kp=(1.0,) * n, kd=(1.0,) * n, ki=(1.0,) * n, derivative_filter_s=1e-3)
    v = replace(robot.vehicle, mass=1.0, inertia=1.0, mount=(0.0, 0.0), stiffness=(1.0,) * 3,
                damping=(1.0,) * 3, wheels=(), cg_height=1.0, footprint=(-1.0, 1.0))
    links = tuple(replace(link, length=1.0, mass=1.0, inertia=1.0, com=0.5) for link in robot.links)
    world = replace(robot.world, gravity=1.0)
    return replace(robot.with_payload(1.0), controller=c, vehicle=v, links=links, world=world)


def shared_simulator(robot: linmodel.Robot, vehicle: str = "prescribed", sampled: bool = True, substeps: int = 2,
                     jit: bool | None = None) -> Simulator:
    """The simulator of ``robot`` (as :func:`design.simulation.simulator` builds it) through the one
    build of its structure (module docstring). On a free vehicle ``robot``'s own suspension is
    checked against the RK4 step (:func:`linmodel.check_rk4_step`)."""
    own = symbolic_dynamics(robot.n).at(robot)    # the robot's numbers on one model: no derivation of its own
    if vehicle == "free":
        check_rk4_step(own, substeps)
    base = simulator(structure_of(robot), vehicle, sampled, substeps, jit=jit, geometry_parameter=True)
    base._period_jacobian()                 # built on the base, so that every view shares it
    view = copy.copy(base)
    view.robot, view.dyn, view.runs = robot, own, True
    return view
