"""The forward wrench model of Eqs. 21-25, sensor readings and their noise.

* **The wrench** ``w = (F_x, F_y, M)`` is the resultant of the contact forces
  *acting on the object, exerted by the environment*, in **object-frame axes**
  (a wrist sensor is fixed to the gripper, so its axes turn with the object), the
  moment ``M`` (N m, CCW positive) taken **about the sensor point** ``(0,
  sensor_height)`` of the object frame (:mod:`design.contact.geometry`).
  Quasi-statically and with the object's weight compensated, this is what the
  sensor reads as the force the object puts on the wrist, i.e. the package's
  ``tip_force`` (the package's convention: the force acting on the robot),
  expressed in the object frame.  The paper's Eqs. 21-25 write the sensor wrench
  as the one the gripper applies to the object, ``F + sum f = 0``: the same
  physics with the opposite sign (:func:`equilibrium_residual`).
  :func:`wrench_to_object` turns a world-axis reading into this frame and
  :func:`combine_wrenches` sums the readings of several robots holding the object.
* A contact's **normal** is the unit direction of its normal force on the object;
  friction acts along the tangent ``t = (-n_y, n_x)``; Coulomb: ``|f_t| <= mu f_n``,
  ``f_n >= 0``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

from linmodel.frames import cross2, rotation

from .errors import ContactError, _check
from .geometry import ObjectGeometry, Pose

__all__ = ["Contact", "WrenchReading", "NoiseModel", "forward_wrench", "equilibrium_residual",
           "wrench_to_object", "combine_wrenches"]


@dataclass(frozen=True)
class Contact:
    """One contact with its forces: ``point`` and unit ``normal`` in the object frame
    (the normal is the direction of the normal force on the object), ``normal_force``
    f_n >= 0 and ``friction_force`` f_fr along ``t = (-n_y, n_x)`` (N)."""

    point: np.ndarray
    normal: np.ndarray
    normal_force: float = 0.0
    friction_force: float = 0.0
    object_feature: str = ""
    site_feature: str = ""

    @property
    def tangent(self) -> np.ndarray:
        return np.array([-self.normal[1], self.normal[0]])

    @property
    def force(self) -> np.ndarray:
        return self.normal_force * np.asarray(self.normal) + self.friction_force * self.tangent


def forward_wrench(contacts: Iterable[Contact], obj: ObjectGeometry) -> np.ndarray:
    """Wrench ``(F_x, F_y, M)`` of the contact forces on the object, object-frame axes,
    moment about the sensor point (the forward model of Eqs. 21-25: ``F = sum f``,
    ``M = sum (r - s) x f``)."""
    w = np.zeros(3)
    s = obj.sensor
    for c in contacts:
        f = c.force
        w[:2] += f
        w[2] += cross2(np.asarray(c.point) - s, f)
    return w


def equilibrium_residual(applied: np.ndarray, contacts: Iterable[Contact], obj: ObjectGeometry) -> np.ndarray:
    """Eqs. 21-25, first two lines: ``sum F = F + f_n + f_fr`` and
    ``sum M = M + r x f_n + r x f_fr`` with ``applied = (F_x, F_y, M)`` the paper's
    sensor wrench (the gripper's wrench *on* the object, about the sensor point,
    object axes; minus our measured wrench).  Zero at static equilibrium."""
    return np.asarray(applied, dtype=float) + forward_wrench(contacts, obj)


@dataclass(frozen=True)
class WrenchReading:
    """One robot's wrist reading in **world** axes: ``force`` (N) the object exerts on
    the wrist, ``moment`` (N m) about ``point`` (its sensor point, world, m)."""

    force: tuple[float, float]
    moment: float
    point: tuple[float, float]


def wrench_to_object(force_world: Sequence[float], moment: float, theta: float) -> np.ndarray:
    """A world-axis reading (force, moment about the sensor point) in object axes."""
    f = rotation(-theta) @ np.asarray(force_world, dtype=float)
    return np.array([f[0], f[1], float(moment)])


def combine_wrenches(readings: Sequence[WrenchReading], pose: Pose, obj: ObjectGeometry,
                     weight: float = 0.0, com_height: float | None = None) -> np.ndarray:
    """The contact wrench from the readings of all cooperating robots (paper, after
    Eq. 25): each reading moved to the object's sensor point and summed (the
    robots' squeeze forces cancel), minus the object's ``weight`` (N, acting at the
    object-frame point ``(0, com_height)``, default mid-length); object axes.
    ``pose`` (world) places the sensor point and turns the axes."""
    if not readings:
        raise ContactError("combine_wrenches needs at least one reading")
    R = rotation(pose.theta)
    s_w = np.array([pose.x, pose.y]) + R @ obj.sensor
    F = np.zeros(2)
    M = 0.0
    for r in readings:
        f = np.asarray(r.force, dtype=float)
        F += f
        M += float(r.moment) + cross2(np.asarray(r.point, dtype=float) - s_w, f)
    if weight:
        if weight < 0:
            raise ContactError(f"combine_wrenches: weight must be >= 0 (got {weight!r})")
        # the sensors feel the weight pulling down (force on wrist from the object = -m g y, at the COM)
        h = 0.5 * obj.length if com_height is None else com_height
        g_pt = np.array([pose.x, pose.y]) + R @ np.array([0.0, h])
        fw = np.array([0.0, -weight])
        F -= fw
        M -= cross2(g_pt - s_w, fw)
    return wrench_to_object(F, M, pose.theta)


# -- sensor noise ---------------------------------------------------------------
@dataclass(frozen=True)
class NoiseModel:
    """Sensor noise: force standard deviation ``force_sigma`` (N, each axis) and the
    moment's ``force_sigma * moment_length`` (N m); a floor keeps the zero-noise
    case well posed.  ``moment_length`` 0.1 m is a typical torque/force resolution
    ratio of wrist F/T sensors."""

    force_sigma: float = 0.05
    moment_length: float = 0.1
    floor: float = 1e-7

    def __post_init__(self) -> None:
        _check("noise", "force_sigma", self.force_sigma, self.force_sigma >= 0, "must be >= 0")
        _check("noise", "moment_length", self.moment_length, self.moment_length > 0, "must be > 0")

    @property
    def sigmas(self) -> np.ndarray:
        s = max(self.force_sigma, self.floor)
        return np.array([s, s, s * self.moment_length])

