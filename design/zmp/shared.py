"""One build of the ZMP's Functions for every robot of a structure (the numbers at run time).

:func:`shared_zmp_dynamics` gives a robot's view of the symbolic model of its structure (the
number of links, and whether the actuators have torque limits): every physical number of Eq. 2,
the payload's mass, the ground line (``vehicle.cg_height``), the footprint and the torque limits
are that model's parameters (:class:`linmodel.parametric_dynamics.SymbolicDynamics`).
:func:`design.zmp.simulate_zmp` and :func:`design.zmp.zmp_filter` take the view as they take a
:class:`linmodel.Dynamics`; their plant step and the filter's data Function are then built, and
compiled to C, once per process for the structure, and each robot's run passes its numbers. A
sweep's variants so share one derivation; the results agree with the robot's own
:func:`linmodel.derive` to rounding (a different expression graph of the same equations).
"""

from __future__ import annotations

import linmodel
from linmodel.parametric_dynamics import VariantDynamics, symbolic_dynamics

__all__ = ["shared_zmp_dynamics", "zmp_keys", "dynamics_of"]


def zmp_keys(robot: linmodel.Robot) -> tuple[str, ...]:
    """The robot-file keys the ZMP uses beyond the dynamics: ground line, footprint, torque limits."""
    keys = ("vehicle.cg_height", "vehicle.footprint[0]", "vehicle.footprint[1]")
    if robot.actuators.torque_limit is not None:
        keys += tuple(f"actuators.torque_limit[{i}]" for i in range(robot.n))
    return keys


def shared_zmp_dynamics(robot: linmodel.Robot) -> VariantDynamics:
    """``robot`` through the symbolic model of its structure (module docstring)."""
    return symbolic_dynamics(robot.n, zmp_keys(robot)).at(robot)


def dynamics_of(robot: linmodel.Robot, shared: bool = False):
    """The dynamics an analysis of ``robot`` evaluates: its own (:func:`linmodel.derived`, the numbers
    built in, once per process and robot) or, ``shared``, its view of its structure's symbolic model
    (:func:`shared_zmp_dynamics`: no derivation of its own; for many robots of one structure)."""
    return shared_zmp_dynamics(robot) if shared else linmodel.derived(robot)
