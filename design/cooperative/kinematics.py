"""Where a robot's bodies are, for drawing a scene: the vehicle's CG, the joints and the tip (Eq. 6).

Read from the bodies of ``linmodel.Dynamics`` (the dynamics' own kinematics, joint 1 at
``vehicle.mount``), not a second forward-kinematics formula.
"""

from __future__ import annotations

import weakref

import casadi as ca
import numpy as np

import linmodel

__all__ = ["link_points_function", "link_points"]

_FUNCTIONS: "weakref.WeakKeyDictionary[linmodel.Dynamics, ca.Function]" = weakref.WeakKeyDictionary()


def link_points_function(dynamics: linmodel.Dynamics) -> ca.Function:
    """``q -> P`` (2 x (n + 2)) [m, world]: vehicle CG, joints 1..n, tip; built once per dynamics.

    Joint ``i`` is link ``i``'s centre of mass moved back along the link by ``com * length``.
    """
    fn = _FUNCTIONS.get(dynamics)
    if fn is None:
        links = dynamics.robot.links
        vehicle, bodies = dynamics.bodies[0], dynamics.bodies[1:1 + len(links)]
        joints = [b.com - lk.com * lk.length * ca.vertcat(ca.cos(b.angle), ca.sin(b.angle))
                  for b, lk in zip(bodies, links)]
        tip = dynamics.tip_fn(dynamics.q)
        fn = ca.Function("link_points", [dynamics.q], [ca.horzcat(vehicle.com, *joints, tip)], ["q"], ["P"])
        _FUNCTIONS[dynamics] = fn
    return fn


def link_points(dynamics: linmodel.Dynamics, q: np.ndarray) -> np.ndarray:
    """Vehicle CG, joints and tip at ``q`` [m, world], shape (n + 2, 2)."""
    return link_points_function(dynamics)(q).full().T
