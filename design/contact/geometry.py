"""Insertion geometry: the rectangular object, the slot (site), friction, and poses.

Conventions
-----------
* Planar; world x horizontal, world y vertical (up); angles counter-clockwise
  positive, in radians.
* **Object frame** ``o``: origin at the centre of the object's *end face* (the
  face that goes into the slot first, "bottom"), ``y_o`` along the object's long
  axis pointing away from the end face, ``x_o`` across.  The object occupies
  ``|x_o| <= width/2, 0 <= y_o <= length``.  Its corners BL = (-w/2, 0) and
  BR = (+w/2, 0); faces: ``end`` (y_o = 0), ``left`` (x_o = -w/2), ``right``
  (x_o = +w/2).
* **Pose** ``(x, y, theta)``: the object frame's origin in the world and the angle
  ``theta`` of ``y_o`` from world vertical (the paper's theta; the paper's
  "insertion angle" from horizontal is 90 deg - theta).
* **Site frame** ``s``: origin at the centre of the slot's mouth, ``y_s`` along the
  slot axis pointing out of the slot, at angle ``slant`` (the paper's alpha) from
  world vertical.  The slot is ``|x_s| <= W/2, -D <= y_s <= 0``; the site's top
  surface is ``y_s = 0`` beside the mouth (extending ``surface`` metres on each
  side); the mouth edges ML = (-W/2, 0), MR = (+W/2, 0).  The whole site is
  rotated by ``slant`` (the paper's truss stage slanted 6 deg: insertion angle
  84 deg).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from linmodel.frames import rotation

from .errors import _check

__all__ = ["ObjectGeometry", "SiteGeometry", "InsertionGeometry", "Pose", "SITE_FACES", "OBJECT_FACES",
           "paper_geometry", "relative_pose", "world_pose"]


@dataclass(frozen=True)
class ObjectGeometry:
    """The rectangular object: ``width`` w and ``length`` L (m); the wrist sensor at
    object-frame ``(0, sensor_height)`` (default: the far end face, ``L``)."""

    width: float
    length: float
    sensor_height: float | None = None

    def __post_init__(self) -> None:
        _check("object", "width", self.width, self.width > 0, "must be > 0")
        _check("object", "length", self.length, self.length > 0, "must be > 0")
        if self.sensor_height is None:
            object.__setattr__(self, "sensor_height", float(self.length))
        _check("object", "sensor_height", self.sensor_height, True, "must be finite")

    @property
    def sensor(self) -> np.ndarray:
        return np.array([0.0, float(self.sensor_height)])

    def corner(self, name: str) -> np.ndarray:
        return np.array([-0.5 * self.width if name == "BL" else 0.5 * self.width, 0.0])

    def face(self, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(start, unit direction, inward normal)`` and the face length via ``face_length``."""
        h = 0.5 * self.width
        if name == "end":
            return np.array([-h, 0.0]), np.array([1.0, 0.0]), np.array([0.0, 1.0])
        if name == "left":
            return np.array([-h, 0.0]), np.array([0.0, 1.0]), np.array([1.0, 0.0])
        if name == "right":
            return np.array([h, 0.0]), np.array([0.0, 1.0]), np.array([-1.0, 0.0])
        raise KeyError(name)

    def face_length(self, name: str) -> float:
        return float(self.width if name == "end" else self.length)


@dataclass(frozen=True)
class SiteGeometry:
    """The slot: ``width`` W, ``depth`` D (m), ``slant`` alpha (rad, its axis from
    world vertical, CCW), mouth centre ``(x, y)`` in the world, and the top surface
    extending ``surface`` m beyond each mouth edge."""

    width: float
    depth: float
    slant: float = 0.0
    x: float = 0.0
    y: float = 0.0
    surface: float = 1.0

    def __post_init__(self) -> None:
        _check("site", "width", self.width, self.width > 0, "must be > 0")
        _check("site", "depth", self.depth, self.depth > 0, "must be > 0")
        _check("site", "slant", self.slant, abs(self.slant) < math.pi / 2, "must be in (-pi/2, pi/2) rad")
        _check("site", "x", self.x, True, "must be finite")
        _check("site", "y", self.y, True, "must be finite")
        _check("site", "surface", self.surface, self.surface > 0, "must be > 0")

    def vertex(self, name: str) -> np.ndarray:
        return np.array([-0.5 * self.width if name == "ML" else 0.5 * self.width, 0.0])

    def face(self, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """``(start, unit direction, normal into free space, length)`` in the site frame."""
        h, D, E = 0.5 * self.width, self.depth, self.surface
        return {
            "top_left": (np.array([-h - E, 0.0]), np.array([1.0, 0.0]), np.array([0.0, 1.0]), E),
            "top_right": (np.array([h, 0.0]), np.array([1.0, 0.0]), np.array([0.0, 1.0]), E),
            "left_wall": (np.array([-h, -D]), np.array([0.0, 1.0]), np.array([1.0, 0.0]), D),
            "right_wall": (np.array([h, -D]), np.array([0.0, 1.0]), np.array([-1.0, 0.0]), D),
            "floor": (np.array([-h, -D]), np.array([1.0, 0.0]), np.array([0.0, 1.0]), 2 * h),
        }[name]

    def shifted(self, dx: float = 0.0, dy: float = 0.0, dslant: float = 0.0) -> "SiteGeometry":
        return dataclasses.replace(self, x=self.x + dx, y=self.y + dy, slant=self.slant + dslant)


SITE_FACES = ("top_left", "top_right", "left_wall", "right_wall", "floor")
OBJECT_FACES = ("end", "left", "right")


@dataclass(frozen=True)
class InsertionGeometry:
    """Object, site and the Coulomb friction coefficient ``mu`` (>= 0)."""

    obj: ObjectGeometry
    site: SiteGeometry
    mu: float = 0.3

    def __post_init__(self) -> None:
        _check("geometry", "mu", self.mu, 0 <= self.mu <= 10, "must be in [0, 10]")

    @property
    def clearance(self) -> float:
        """``W - w`` (m); negative: the object cannot enter."""
        return self.site.width - self.obj.width

    def with_site(self, site: SiteGeometry) -> "InsertionGeometry":
        return dataclasses.replace(self, site=site)


def paper_geometry() -> InsertionGeometry:
    """The paper's second test as far as it is given: a 2 kg, 0.21 kg m^2 truss
    segment (a slender bar: L = sqrt(12 I / m) = 1.12 m), a stage slanted 6 deg
    (insertion angle 84 deg: slant -6 deg, axis leaning to +x).  Not given, our
    choice: segment width 50 mm, slot 56 mm wide and 100 mm deep, mu = 0.3, the
    sensor at the segment's far end."""
    L = math.sqrt(12 * 0.21 / 2.0)
    return InsertionGeometry(ObjectGeometry(0.05, L), SiteGeometry(0.056, 0.10, slant=math.radians(-6.0)), 0.3)


@dataclass(frozen=True)
class Pose:
    """Object pose: end-face centre ``(x, y)`` (m) and axis angle ``theta`` from
    vertical (rad, CCW), in the world (or, from :func:`relative_pose`, in the site frame)."""

    x: float
    y: float
    theta: float

    @property
    def array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.theta], dtype=float)

    def moved(self, d: Sequence[float]) -> "Pose":
        return Pose(self.x + float(d[0]), self.y + float(d[1]), self.theta + float(d[2]))


def relative_pose(pose: Pose, site: SiteGeometry) -> Pose:
    """The object's pose in the site frame."""
    p = rotation(-site.slant) @ (np.array([pose.x, pose.y]) - np.array([site.x, site.y]))
    return Pose(float(p[0]), float(p[1]), pose.theta - site.slant)


def world_pose(rel: Pose, site: SiteGeometry) -> Pose:
    """Inverse of :func:`relative_pose`."""
    p = rotation(site.slant) @ np.array([rel.x, rel.y]) + np.array([site.x, site.y])
    return Pose(float(p[0]), float(p[1]), rel.theta + site.slant)

