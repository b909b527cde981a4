"""Surrogate sensing of the stage contact from the two wrist force/torque readings, the
reading that the contact-state estimator (``design.contact.estimate_contact``, Eqs. 21-25) takes.

The two grasps' measured wrenches are combined into the wrench the stage exerts on the segment
(``design.contact.combine_wrenches``: object axes, moment about the master's grasp), the
segment's weight removed; what the wrists carry of its inertia is added back from its
acceleration (Newton-Euler of the segment). Forces in N, moments in N m.
"""

from __future__ import annotations

import numpy as np

import linmodel
from linmodel import N_VEHICLE
from linmodel.frames import cross2, rotation

from .. import contact as _contact
from .scene import Scene

__all__ = ["wrist_contact_wrench", "segment_inertia_wrench"]


def wrist_contact_wrench(scene: Scene, dyn: linmodel.Dynamics, Yd: dict, window: int = 5) -> np.ndarray:
    """Surrogate sensing: the contact wrench on the segment from both wrist readings combined
    (``design.contact.combine_wrenches``), object axes, moment about the master's grasp; averaged
    over the last ``window`` samples of the interval ``Yd`` (the chain's outputs by
    ``design.cooperative.chain.Y_LAYOUT`` name, one row a sample). The tips are placed by each
    robot's measured joints."""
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


def segment_inertia_wrench(scene: Scene, c: np.ndarray, acc: np.ndarray) -> np.ndarray:
    """The part of the combined wrist reading (:func:`wrist_contact_wrench`: contact wrench on the
    segment minus its inertia) due to the segment's acceleration ``acc`` (centre: world
    ``(a_x, a_y, alpha)``, m/s^2 and rad/s^2) at pose ``c``: ``(m a, I alpha + (centre - sensor) x m a)``
    in object axes about the master's grasp (Newton-Euler of the segment). Adding it to a reading
    gives the contact wrench."""
    R = rotation(c[2])
    f = scene.m * np.asarray(acc[:2], dtype=float)
    r = -(R @ scene.rA)                                           # centre relative to the sensor point
    return np.array([*(R.T @ f), scene.I * float(acc[2]) + float(cross2(r, f))])
