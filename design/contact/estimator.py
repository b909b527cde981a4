"""Planar contact-state estimation for insertion (paper Eqs. 21-25, Figs. 5-10).

A rectangular object (a peg, the paper's truss segment) is inserted into a
rectangular slot (the insertion site).  From the wrench the wrist force/torque
sensor measures and the object's pose as the robot believes it, the estimator
returns the most likely of six contact states, the contact point (single-point
states) or the admissible contact locations (two-point states), and a confidence.
Statics and geometry only; no dynamics.

Geometry and sign conventions
-----------------------------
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
* **The wrench** ``w = (F_x, F_y, M)`` is the resultant of the contact forces
  *acting on the object, exerted by the environment*, in **object-frame axes**
  (a wrist sensor is fixed to the gripper, so its axes turn with the object), the
  moment ``M`` (N m, CCW positive) taken **about the sensor point** ``(0,
  sensor_height)`` of the object frame.  Quasi-statically and with the object's
  weight compensated, this is what the sensor reads as the force the object puts
  on the wrist, i.e. the package's ``tip_force`` (DESIGN.md: the force acting on
  the robot), expressed in the object frame.  The paper's Eqs. 21-25 write the
  sensor wrench as the one the gripper applies to the object, ``F + sum f = 0``:
  the same physics with the opposite sign (:func:`equilibrium_residual`).
  :func:`wrench_to_object` turns a world-axis reading into this frame and
  :func:`combine_wrenches` sums the readings of several robots holding the object.
* A contact's **normal** is the unit direction of its normal force on the object;
  friction acts along the tangent ``t = (-n_y, n_x)``; Coulomb: ``|f_t| <= mu f_n``,
  ``f_n >= 0``.

The six states (our definitions; the paper's Figs. 5-10 are not in the text)
--------------------------------------------------------------------------------
The third line of each of Eqs. 21-25 fixes the direction of each contact normal
by an angle: theta (the normal belongs to an object face) or alpha (a site face).
With the conventions above the object's side-face normal is ``(cos th, sin th)``
(``f_y/f_x = tan th``), its end-face normal ``(-sin th, cos th)``
(``-f_x/f_y = tan th``); the site's wall normal ``(cos a, sin a)``
(``f_y/f_x = tan a``), its top-surface normal ``(-sin a, cos a)``
(``-f_x/f_y = tan a``).  That reads the printed relations as:

0. ``NONE``: no contact (the wrench is zero within the sensor noise).
1. ``EDGE_ON_END`` (Eq. 21, ``-f_x/f_y = tan th``): a mouth edge of the site
   touches the object's end face (the object misses the mouth by more than the
   clearance and less than its width).  Single point; the wrench locates it.
2. ``EDGE_ON_SIDE`` (Eq. 22, ``f_y/f_x = tan th``): a mouth edge touches a side
   face of the object (object partly inside, tilted, leaning on the edge).
   Single point.
3. ``CORNER_ON_SITE`` (Eq. 23, ``-f_x/f_y = tan a``): a corner of the object's end
   touches a face of the site: the top surface beside the mouth (the printed
   relation), a wall or the slot floor (the same state with the wall's or the
   floor's normal).  Single point: the corner.
4. ``BRIDGING`` (Eq. 24, both normals from theta): one mouth edge on a side face
   and the other mouth edge on the end face; the object is tilted across the
   mouth (possible when ``cos th <= w/W``).  Two points.
5. ``CORNER_AND_EDGE`` (Eq. 25, alpha then theta): an end corner on a wall and a
   mouth edge on a side face: on the opposite side the classic two-point
   (wedging/jamming) contact; on the same side, the side face lying flush along
   the wall.  Two points.  The printed second relation of Eq. 25 is the end-face
   form, which cannot hold together with a corner on a wall for an object
   narrower than the slot (the end face is then inside the slot, below the mouth
   edges); we take the side-face form, the one relation of Eq. 22, as the
   likeliest slip in the extracted equation text.

Contacts of two-point states cannot be located from one wrench (3 equations,
6 unknowns: the paper's remark), so the estimator returns, per contact, the
interval of its face on which it may lie.

Errors: bad geometry raises :class:`ContactGeometryError`, a wrench that no
contact state and no friction cone can produce raises
:class:`InfeasibleWrenchError`; both are :class:`ContactError`, a ``ValueError``.
"""

from __future__ import annotations

import collections
import dataclasses
import enum
import functools
import math
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np
from scipy.optimize import nnls

try:  # the routine behind scipy.optimize.nnls (scipy >= 1.15), called without the wrapper
    from scipy.optimize._slsqplib import nnls as _nnls_core
except ImportError:  # pragma: no cover
    _nnls_core = None

__all__ = [
    "ContactError", "ContactGeometryError", "InfeasibleWrenchError",
    "ObjectGeometry", "SiteGeometry", "InsertionGeometry", "Pose", "ContactState",
    "Contact", "GeometricContact", "NoiseModel", "ContactEstimate", "WrenchReading",
    "paper_geometry", "relative_pose", "world_pose", "overlaps", "detect_contacts", "classify_contacts",
    "forward_wrench", "equilibrium_residual", "state_normals_world", "configure_state",
    "estimate_contact", "wrench_to_object", "combine_wrenches", "STATE_LABELS",
]


# -- errors ------------------------------------------------------------------
class ContactError(ValueError):
    """Physically impossible contact input (base class)."""


class ContactGeometryError(ContactError):
    """A geometry value breaks a rule: the message names the field, value and rule."""


class InfeasibleWrenchError(ContactError):
    """No contact state, within its friction cones, produces the measured wrench."""


def _check(owner: str, name: str, value: float, ok: bool, rule: str) -> None:
    if not (isinstance(value, (int, float, np.floating)) and math.isfinite(value) and ok):
        raise ContactGeometryError(f"{owner}.{name} {rule} (got {value!r})")


# -- geometry ----------------------------------------------------------------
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

    @staticmethod
    def of(a: Sequence[float]) -> "Pose":
        return Pose(float(a[0]), float(a[1]), float(a[2]))

    def moved(self, d: Sequence[float]) -> "Pose":
        return Pose(self.x + float(d[0]), self.y + float(d[1]), self.theta + float(d[2]))


def _rot(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s], [s, c]])


def _cross(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def relative_pose(pose: Pose, site: SiteGeometry) -> Pose:
    """The object's pose in the site frame."""
    p = _rot(-site.slant) @ (np.array([pose.x, pose.y]) - np.array([site.x, site.y]))
    return Pose(float(p[0]), float(p[1]), pose.theta - site.slant)


def world_pose(rel: Pose, site: SiteGeometry) -> Pose:
    """Inverse of :func:`relative_pose`."""
    p = _rot(site.slant) @ np.array([rel.x, rel.y]) + np.array([site.x, site.y])
    return Pose(float(p[0]), float(p[1]), rel.theta + site.slant)


class ContactState(enum.IntEnum):
    """The six environment contact states of Fig. 5 (definitions in the module docstring)."""

    NONE = 0
    EDGE_ON_END = 1       # Eq. 21
    EDGE_ON_SIDE = 2      # Eq. 22
    CORNER_ON_SITE = 3    # Eq. 23
    BRIDGING = 4          # Eq. 24
    CORNER_AND_EDGE = 5   # Eq. 25

    @property
    def points(self) -> int:
        return _STATE_POINTS[int(self)]


_STATE_POINTS = (0, 1, 1, 1, 2, 2)  # contact points of each state


STATE_LABELS = {
    ContactState.NONE: "no contact",
    ContactState.EDGE_ON_END: "mouth edge on the end face (Eq. 21)",
    ContactState.EDGE_ON_SIDE: "mouth edge on a side face (Eq. 22)",
    ContactState.CORNER_ON_SITE: "object corner on a site face (Eq. 23)",
    ContactState.BRIDGING: "edges on a side and the end face (Eq. 24)",
    ContactState.CORNER_AND_EDGE: "corner on a wall + edge on a side (Eq. 25)",
}


# -- contacts and the forward model -------------------------------------------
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


@dataclass(frozen=True)
class GeometricContact:
    """A touching pair found by :func:`detect_contacts`: ``kind`` ``"corner-face"``
    (an object corner on a site face) or ``"vertex-face"`` (a site vertex on an
    object face); ``point``/``normal`` in the object frame; ``gap`` (m, < 0
    penetration); ``param`` the position along the face (m from its start)."""

    kind: str
    object_feature: str
    site_feature: str
    point: np.ndarray
    normal: np.ndarray
    gap: float
    param: float

    def with_forces(self, fn: float, ft: float) -> Contact:
        return Contact(self.point, self.normal, fn, ft, self.object_feature, self.site_feature)


def forward_wrench(contacts: Iterable[Contact], obj: ObjectGeometry) -> np.ndarray:
    """Wrench ``(F_x, F_y, M)`` of the contact forces on the object, object-frame axes,
    moment about the sensor point (the forward model of Eqs. 21-25: ``F = sum f``,
    ``M = sum (r - s) x f``)."""
    w = np.zeros(3)
    s = obj.sensor
    for c in contacts:
        f = c.force
        w[:2] += f
        w[2] += _cross(np.asarray(c.point) - s, f)
    return w


def equilibrium_residual(applied: np.ndarray, contacts: Iterable[Contact], obj: ObjectGeometry) -> np.ndarray:
    """Eqs. 21-25, first two lines: ``sum F = F + f_n + f_fr`` and
    ``sum M = M + r x f_n + r x f_fr`` with ``applied = (F_x, F_y, M)`` the paper's
    sensor wrench (the gripper's wrench *on* the object, about the sensor point,
    object axes; minus our measured wrench).  Zero at static equilibrium."""
    return np.asarray(applied, dtype=float) + forward_wrench(contacts, obj)


def state_normals_world(state: ContactState, theta: float, alpha: float,
                        variant: str = "") -> list[np.ndarray]:
    """Eqs. 21-25, third line: the world-frame unit normals (force direction on the
    object) of each contact of ``state`` at object angle ``theta`` and site slant
    ``alpha``.  ``variant`` picks the side (``"left"``: the contact face or wall on
    the object's/site's left; default ``"left"``) and, for state 3, the site face.
    E.g. state 2: ``(cos th, sin th)``, so ``f_y/f_x = tan th`` (Eq. 22)."""
    side = (cos_t := math.cos(theta), math.sin(theta))
    end = (-math.sin(theta), cos_t)
    wall = (math.cos(alpha), math.sin(alpha))
    top = (-math.sin(alpha), math.cos(alpha))
    sgn = -1.0 if variant.startswith("right") else 1.0
    v = lambda a, k=1.0: np.array(a) * k  # noqa: E731
    if state == ContactState.EDGE_ON_END:
        return [v(end)]
    if state == ContactState.EDGE_ON_SIDE:
        return [v(side, sgn)]
    if state == ContactState.CORNER_ON_SITE:
        return [v(top)] if "wall" not in variant else [v(wall, sgn)]
    if state == ContactState.BRIDGING:
        return [v(side, sgn), v(end)]
    if state == ContactState.CORNER_AND_EDGE:
        same = "same" in variant
        return [v(wall, sgn), v(side, sgn if same else -sgn)]
    return []


def detect_contacts(pose: Pose, geom: InsertionGeometry, tol: float = 1e-7,
                    lookahead: float = 0.0, max_penetration: float | None = None) -> list[GeometricContact]:
    """Touching (``|gap| <= tol``) or nearly touching (``gap <= lookahead``) pairs at
    the world ``pose``: each object end corner against each site face, each mouth
    edge against each object face, both within the face's extent (+ ``tol``).
    Pairs penetrating by more than ``max_penetration`` (default ``tol``) are not
    contacts (a vertex behind a face's line beyond its end)."""
    max_penetration = tol if max_penetration is None else max_penetration
    rel = relative_pose(pose, geom.site)
    R, p = _rot(rel.theta), np.array([rel.x, rel.y])
    out: list[GeometricContact] = []
    lim = max(tol, lookahead)
    for cn in ("BL", "BR"):
        c_o = geom.obj.corner(cn)
        c_s = R @ c_o + p
        for fn in SITE_FACES:
            a, d, n, ln = geom.site.face(fn)
            gap = float(n @ (c_s - a))
            u = float(d @ (c_s - a))
            if -max_penetration <= gap <= lim and -tol <= u <= ln + tol:
                out.append(GeometricContact("corner-face", cn, fn, c_o, R.T @ n, gap, u))
    for vn in ("ML", "MR"):
        v_o = R.T @ (geom.site.vertex(vn) - p)
        for fn in OBJECT_FACES:
            a, d, n = geom.obj.face(fn)
            gap = float(n @ (a - v_o))  # site vertex's depth outside the object along its inward normal
            u = float(d @ (v_o - a))
            if -max_penetration <= gap <= lim and -tol <= u <= geom.obj.face_length(fn) + tol:
                out.append(GeometricContact("vertex-face", fn, vn, v_o, n.copy(), gap, u))
    return _dedupe(out, tol)


def overlaps(pose: Pose, geom: InsertionGeometry, tol: float = 1e-9, samples: int = 400) -> bool:
    """Whether the object at ``pose`` (world) penetrates the site's material by more
    than ``tol`` (boundary points of the object sampled; mouth edges inside the object)."""
    rel = relative_pose(pose, geom.site)
    R, p = _rot(rel.theta), np.array([rel.x, rel.y])
    o, s = geom.obj, geom.site
    h, L = 0.5 * o.width, o.length
    u = np.linspace(0.0, 1.0, samples)
    pts = np.concatenate([np.c_[-h + 2 * h * u, 0 * u], np.c_[-h + 0 * u, L * u], np.c_[h + 0 * u, L * u]])
    q = pts @ R.T + p
    inside = (q[:, 1] < -tol) & (np.abs(q[:, 0]) <= 0.5 * s.width + s.surface) & (
        (np.abs(q[:, 0]) > 0.5 * s.width + tol) | (q[:, 1] < -s.depth - tol))
    if inside.any():
        return True
    for vn in ("ML", "MR"):
        v = R.T @ (s.vertex(vn) - p)
        if -h + tol < v[0] < h - tol and tol < v[1] < L - tol:
            return True
    return False


def _dedupe(pairs: list[GeometricContact], tol: float) -> list[GeometricContact]:
    """A corner sitting exactly on a mouth edge appears as both pair kinds: keep one per point."""
    keep: list[GeometricContact] = []
    for c in pairs:
        if any(np.linalg.norm(c.point - k.point) <= 10 * tol and abs(c.gap - k.gap) <= 10 * tol for k in keep):
            continue
        keep.append(c)
    return keep


def classify_contacts(pairs: Sequence[GeometricContact]) -> tuple[ContactState | None, str]:
    """The state (and variant name) of a set of touching pairs; ``None`` for
    combinations outside the six states (a face flat on a face, three or more
    contacts)."""
    if not pairs:
        return ContactState.NONE, ""
    if len(pairs) == 1:
        c = pairs[0]
        if c.kind == "vertex-face":
            st = ContactState.EDGE_ON_END if c.object_feature == "end" else ContactState.EDGE_ON_SIDE
            return st, f"{c.site_feature}@{c.object_feature}"
        return ContactState.CORNER_ON_SITE, f"{c.object_feature}@{c.site_feature}"
    if len(pairs) == 2:
        kinds = sorted((c.kind, c.object_feature, c.site_feature) for c in pairs)
        vf = [c for c in pairs if c.kind == "vertex-face"]
        cf = [c for c in pairs if c.kind == "corner-face"]
        if len(vf) == 2 and {c.object_feature for c in vf} in ({"end", "left"}, {"end", "right"}):
            sidec = next(c for c in vf if c.object_feature != "end")
            endc = next(c for c in vf if c.object_feature == "end")
            if sidec.site_feature != endc.site_feature:
                return ContactState.BRIDGING, f"{sidec.site_feature}@{sidec.object_feature}+{endc.site_feature}@end"
        if len(vf) == 1 and len(cf) == 1 and cf[0].site_feature.endswith("wall") and vf[0].object_feature != "end":
            return ContactState.CORNER_AND_EDGE, (f"{cf[0].object_feature}@{cf[0].site_feature}+"
                                                  f"{vf[0].site_feature}@{vf[0].object_feature}")
        del kinds
    return None, "+".join(f"{c.object_feature}/{c.site_feature}" for c in pairs)


def configure_state(state: ContactState, geom: InsertionGeometry, *, variant: str = "",
                    tilt: float = 0.0, param: float = 0.5) -> Pose:
    """A world pose at which ``state`` holds (for tests, studies and figures).

    ``tilt``: the object's angle relative to the slot axis (rad); ``param`` in
    (0, 1): where along the contacted face the contact sits.  ``variant``:
    states 1-2 ``"ML"``/``"MR"`` (which mouth edge); state 3 ``"BL@top_left"``-style;
    state 4 ``"left"``/``"right"`` (the side face touched); state 5 ``"left"``/
    ``"right"`` (the wall) + ``"-same"`` for the flush variant.  Raises
    :class:`ContactGeometryError` if the requested configuration is impossible.
    """
    o, s = geom.obj, geom.site
    w, W, h = o.width, s.width, 0.5 * o.width
    R = _rot(tilt)

    def place(point_o: np.ndarray, target_s: np.ndarray) -> Pose:
        p = target_s - R @ point_o
        return world_pose(Pose(float(p[0]), float(p[1]), tilt), s)

    if state == ContactState.NONE:
        return place(np.zeros(2), np.array([0.0, 0.05 + o.width]))
    if state in (ContactState.EDGE_ON_END, ContactState.EDGE_ON_SIDE):
        vn = variant or "MR"
        v = s.vertex(vn)
        if state == ContactState.EDGE_ON_END:
            pt = np.array([-h + param * w, 0.0])
        else:
            side = "left" if vn == "ML" else "right"
            pt = np.array([-h if side == "left" else h, param * min(o.length, s.depth)])
        pose = place(pt, v)
    elif state == ContactState.CORNER_ON_SITE:
        cn, fn = (variant or "BL@top_left").split("@")
        a, d, n, ln = s.face(fn)
        pose = place(o.corner(cn), a + d * (param * ln))
    elif state == ContactState.BRIDGING:
        side = variant or "left"
        # side face through one mouth edge, end face through the other: s = W cos(tilt) along the end face.
        if side == "left":
            if tilt <= 0 or W * math.cos(tilt) > w:
                raise ContactGeometryError(f"bridging on the left needs tilt > 0 with W cos(tilt) <= w (tilt={tilt!r})")
            pt = np.array([-h + W * math.cos(tilt), 0.0])
            pose = place(pt, s.vertex("MR"))
        else:
            if tilt >= 0 or W * math.cos(tilt) > w:
                raise ContactGeometryError(f"bridging on the right needs tilt < 0 with W cos(tilt) <= w (tilt={tilt!r})")
            pt = np.array([h - W * math.cos(tilt), 0.0])
            pose = place(pt, s.vertex("ML"))
    elif state == ContactState.CORNER_AND_EDGE:
        wall = (variant or "left").split("-")[0]
        same = variant.endswith("same")
        cn = "BL" if wall == "left" else "BR"
        sg = 1.0 if wall == "left" else -1.0
        if same:
            tilt = 0.0
            R = _rot(0.0)
            depth = param * min(o.length, s.depth)
            pose = place(o.corner(cn), np.array([-sg * 0.5 * W, -depth]))
        else:
            # corner on one wall, the opposite side face through the opposite mouth edge:
            # w cos|t| + ell sin|t| = W across the slot, the object leaning away from the wall.
            if -sg * tilt <= 0:
                raise ContactGeometryError(
                    f"corner-and-edge on the {wall} wall needs a tilt of sign {'-' if sg > 0 else '+'} (got {tilt!r})")
            t = abs(tilt)
            ell = (W - w * math.cos(t)) / math.sin(t)  # along the opposite side from its end corner
            depth = ell * math.cos(t) - w * math.sin(t)  # of the wall corner below the mouth
            if not (0.0 < ell <= o.length and 0.0 < depth <= s.depth):
                raise ContactGeometryError(
                    f"corner-and-edge: tilt {tilt!r} rad puts the contacts off the faces (edge {ell:.4g} m up the "
                    f"side, corner {depth:.4g} m deep; side length {o.length:g}, slot depth {s.depth:g})")
            pose = place(np.array([sg * h, ell]), s.vertex("MR" if wall == "left" else "ML"))
    else:  # pragma: no cover
        raise ContactGeometryError(f"unknown state {state!r}")
    st, _ = classify_contacts(detect_contacts(pose, geom, tol=1e-9))
    if st != state or overlaps(pose, geom):
        raise ContactGeometryError(
            f"configure_state: {state.name} variant {variant!r} tilt {tilt!r} param {param!r} "
            f"is not realisable in this geometry (the pose gives {st.name if st is not None else 'another contact'})")
    return pose


# -- wrenches from sensors ------------------------------------------------------
@dataclass(frozen=True)
class WrenchReading:
    """One robot's wrist reading in **world** axes: ``force`` (N) the object exerts on
    the wrist, ``moment`` (N m) about ``point`` (its sensor point, world, m)."""

    force: tuple[float, float]
    moment: float
    point: tuple[float, float]


def wrench_to_object(force_world: Sequence[float], moment: float, theta: float) -> np.ndarray:
    """A world-axis reading (force, moment about the sensor point) in object axes."""
    f = _rot(-theta) @ np.asarray(force_world, dtype=float)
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
    R = _rot(pose.theta)
    s_w = np.array([pose.x, pose.y]) + R @ obj.sensor
    F = np.zeros(2)
    M = 0.0
    for r in readings:
        f = np.asarray(r.force, dtype=float)
        F += f
        M += float(r.moment) + _cross(np.asarray(r.point, dtype=float) - s_w, f)
    if weight:
        if weight < 0:
            raise ContactError(f"combine_wrenches: weight must be >= 0 (got {weight!r})")
        # the sensors feel the weight pulling down (force on wrist from the object = -m g y, at the COM)
        h = 0.5 * obj.length if com_height is None else com_height
        g_pt = np.array([pose.x, pose.y]) + R @ np.array([0.0, h])
        fw = np.array([0.0, -weight])
        F -= fw
        M -= _cross(g_pt - s_w, fw)
    return wrench_to_object(F, M, pose.theta)


# -- the estimator ------------------------------------------------------------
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


@dataclass(frozen=True)
class ContactEstimate:
    """Result of :func:`estimate_contact`.

    ``state``, its posterior probability ``confidence`` and all states'
    ``probabilities``; ``variant`` names the features (``"MR@end"``: mouth edge MR
    on the end face; ``"BL@left_wall+MR@right"``); ``point``: the contact point in
    the object frame (single-point states) and ``point_world`` through the pose
    estimate; ``contacts``: per contact, ``(point, normal)`` in the object frame
    (two-point states: the predicted points); ``admissible``: per contact of a
    two-point state, the object-frame segment ``(start, end)`` on which it may lie
    given the wrench; ``residual``: the wrench's chi-square misfit for the state."""

    state: ContactState
    confidence: float
    probabilities: dict
    variant: str
    point: np.ndarray | None
    point_world: np.ndarray | None
    contacts: tuple
    admissible: tuple
    residual: float


@dataclass
class _Hyp:
    state: ContactState
    variant: str
    cost: float = math.inf
    resid: float = math.inf
    point: np.ndarray | None = None
    contacts: tuple = ()
    admissible: tuple = ()
    geo: float = 0.0


def _edges(n: np.ndarray, half: float) -> list[np.ndarray]:
    return [_rot(half) @ n, _rot(-half) @ n]


def _edge_pair(n: np.ndarray, rots: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_edges` with the two rotations ``(_rot(half), _rot(-half))`` made once by the caller."""
    return rots[0] @ n, rots[1] @ n


def _nnls_rnorm(A: np.ndarray, b: np.ndarray) -> float:
    """``scipy.optimize.nnls(A, b)[1]`` without the wrapper's per-call checks (inputs are
    finite float64 built here); the same Lawson-Hanson routine, so the same bits."""
    if _nnls_core is None:  # pragma: no cover - scipy without the private routine
        return float(nnls(A, b)[1])
    x, rnorm, info = _nnls_core(A, b, 3 * A.shape[1])
    if info == 3:  # pragma: no cover
        raise RuntimeError("Maximum number of iterations reached.")
    return float(rnorm)


def _fit_cone(w: np.ndarray, sig: np.ndarray, cols: list[tuple[np.ndarray, np.ndarray]], s: np.ndarray) -> float:
    """Chi-square misfit of ``w`` by nonnegative combinations of unit forces ``e`` at points ``p``."""
    A = np.array([[e[0], e[1], _cross(p - s, e)] for p, e in cols]).T / sig[:, None]
    r = _nnls_rnorm(np.ascontiguousarray(A), w / sig)
    return float(r * r)


def _fit_cone_arms(wn: np.ndarray, sig_col: np.ndarray, arms: Sequence[np.ndarray],
                   edges: Sequence[tuple[np.ndarray, np.ndarray]]) -> float:
    """:func:`_fit_cone` given ``wn = w / sig``, ``sig_col = sig[:, None]``, the moment arms
    ``p - s`` of the contacts and each contact's cone edges (the same arithmetic)."""
    k = 2 * len(arms)
    A = np.empty((3, k))
    j = 0
    for r, (e1, e2) in zip(arms, edges):
        for e in (e1, e2):
            A[0, j] = e[0]
            A[1, j] = e[1]
            A[2, j] = float(r[0] * e[1] - r[1] * e[0])
            j += 1
    r = _nnls_rnorm(A / sig_col, wn)
    return float(r * r)


def _fit_cones(wn: np.ndarray, sig_col: np.ndarray, arms: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """:func:`_fit_cone_arms` for many hypotheses at once: ``arms`` (N, c, 2) the moment
    arms of each hypothesis' c contacts, ``edges`` (N, c, 2, 2) (or broadcastable) their
    two cone edges; the matrices built elementwise at once (the same arithmetic), one
    NNLS each."""
    m, nc = arms.shape[0], arms.shape[1]
    edges = np.broadcast_to(edges, (m, nc, 2, 2))
    A = np.empty((m, 3, 2 * nc))
    for i in range(nc):
        r = arms[:, i]
        for k in range(2):
            e = edges[:, i, k]
            j = 2 * i + k
            A[:, 0, j] = e[:, 0]
            A[:, 1, j] = e[:, 1]
            A[:, 2, j] = r[:, 0] * e[:, 1] - r[:, 1] * e[:, 0]
    A /= sig_col
    out = np.empty(m)
    if _nnls_core is None:  # pragma: no cover
        for k in range(m):
            rn = _nnls_rnorm(A[k], wn)
            out[k] = rn * rn
        return out
    core, maxiter = _nnls_core, 3 * A.shape[2]
    for k in range(m):
        _, rn, info = core(A[k], wn, maxiter)
        if info == 3:  # pragma: no cover
            raise RuntimeError("Maximum number of iterations reached.")
        out[k] = rn * rn
    return out


def _fit_cones_arms(wn: np.ndarray, sig_col: np.ndarray, arms1: np.ndarray, arms2: np.ndarray,
                    edges: Sequence[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """:func:`_fit_cones` for two contacts with fixed cone edges at many pairs of moment
    arms (``arms1``, ``arms2``: (N, 2))."""
    return _fit_cones(wn, sig_col, np.stack([arms1, arms2], axis=1), np.array(edges, dtype=float)[None])


@functools.lru_cache(maxsize=64)
def _scan_layout(len1: float | None, len2: float | None, scan: int):
    """Grids along two contacts' faces (``None``: a corner, one point), their coarse
    subsets and the grid pairs the scan of :func:`estimate_contact` fits: each point of
    one face against the coarse set of the other, and vice versa."""
    grids = [np.array([0.0]) if ln is None else np.linspace(0.0, ln, scan) for ln in (len1, len2)]
    sub = [np.unique(np.linspace(0, len(g) - 1, min(len(g), 5)).round().astype(int)) for g in grids]
    need = np.zeros((len(grids[0]), len(grids[1])), dtype=bool)
    need[:, sub[1]] = True
    need[sub[0], :] = True
    ii, jj = np.nonzero(need)
    for a in (*grids, *sub, ii, jj):
        a.setflags(write=False)
    return grids, sub, ii, jj


def _gauss_cost(e: np.ndarray, C: np.ndarray, extent_rows: Sequence[int] = (), tol2: float = 1e-8) -> float:
    """Mahalanobis cost ``e^T C^-1 e`` of a geometric mismatch ``e`` with covariance ``C``.

    Extent rows (a contact point beyond the end of its face) that are exactly zero
    are inactive constraints and dropped; no log-determinant term, so hypotheses of
    different dimension compare by chi-square, which slightly favours fewer contacts.
    """
    keep = np.ones(len(e), dtype=bool)
    for k in extent_rows:
        keep[k] = e[k] != 0.0
    e, C = e[keep], C[np.ix_(keep, keep)]
    C = C + tol2 * np.eye(len(e))
    return float(e @ np.linalg.solve(C, e))


def _gauss_costs(items: Sequence[tuple[np.ndarray, np.ndarray, Sequence[int]]], tol2: float) -> list[float]:
    """:func:`_gauss_cost` of each ``(e, C, extent_rows)``, the solves stacked by size
    (one LAPACK ``gesv`` per matrix, as in the single call)."""
    out = [0.0] * len(items)
    groups: dict[int, list] = {}
    for idx, (e, C, extent_rows) in enumerate(items):
        if extent_rows:
            keep = [k for k in range(len(e)) if k not in extent_rows or e[k] != 0.0]
            if len(keep) < len(e):
                e, C = e[keep], C[keep][:, keep]
        groups.setdefault(len(e), []).append((idx, e, C))
    for n, grp in groups.items():
        if n == 0:  # pragma: no cover - every hypothesis keeps its non-extent rows
            continue
        Cs = np.array([C for _, _, C in grp]) + tol2 * np.eye(n)
        X = np.linalg.solve(Cs, np.array([e for _, e, _ in grp])[..., None])[..., 0]
        for (idx, e, _), x in zip(grp, X):
            out[idx] = float(e @ x)
    return out


def _num_jac(fun, n: int = 3, h: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    e0 = np.asarray(fun(np.zeros(n)), dtype=float)
    J = np.empty((e0.size, n))
    for k in range(n):
        d = np.zeros(n)
        d[k] = h
        J[:, k] = (np.asarray(fun(d)) - np.asarray(fun(-d))) / (2 * h)
    return e0, J


_S = np.array([[0.0, -1.0], [1.0, 0.0]])
_I2 = np.eye(2)


@dataclass(frozen=True)
class _Constants:
    """Per-geometry constants of :func:`estimate_contact` (faces, corners, object cones)."""

    sensor: np.ndarray
    phi: float
    reach: float
    corner: dict
    vertex: dict
    oface: dict
    oface_reach: dict
    oedges: dict
    douter: dict
    sface: dict


@functools.lru_cache(maxsize=64)
def _constants(geom: InsertionGeometry) -> _Constants:
    o, site = geom.obj, geom.site
    phi = math.atan(geom.mu)
    reach = min(o.length, 1.5 * (site.depth + site.width))
    oface = {fn: o.face(fn) for fn in OBJECT_FACES}
    rots = (_rot(phi), _rot(-phi))
    for d in (oface,):
        for v in d.values():
            for a in v:
                a.setflags(write=False)
    K = _Constants(
        sensor=o.sensor, phi=phi, reach=reach,
        corner={cn: o.corner(cn) for cn in ("BL", "BR")},
        vertex={vn: site.vertex(vn) for vn in ("ML", "MR")},
        oface=oface,
        oface_reach={fn: min(o.face_length(fn), reach) for fn in OBJECT_FACES},
        oedges={fn: _edge_pair(oface[fn][2], rots) for fn in OBJECT_FACES},
        douter={fn: np.outer(oface[fn][1], oface[fn][1]) for fn in OBJECT_FACES},
        sface={fn: site.face(fn) for fn in SITE_FACES},
    )
    for d in (K.corner, K.vertex, K.oedges, K.douter):
        for v in d.values():
            for a in (v if isinstance(v, tuple) else (v,)):
                a.setflags(write=False)
    for v in K.sface.values():
        for a in v[:3]:
            a.setflags(write=False)
    K.sensor.setflags(write=False)
    return K


def estimate_contact(wrench: Sequence[float], pose: Pose, geom: InsertionGeometry, *,
                     noise: NoiseModel | None = None,
                     pose_sigma: Sequence[float] = (2e-3, 2e-3, math.radians(1.0)),
                     gate: float = 30.0, scan: int = 25, geometry_tol: float = 1e-4) -> ContactEstimate:
    """The most likely contact state, its contact point(s) and a confidence (Eqs. 21-25).

    Parameters
    ----------
    wrench : (F_x, F_y, M), N and N m: the contact wrench on the object, object axes,
        moment about the sensor point (module docstring; :func:`combine_wrenches`
        for several robots).
    pose : the object's world pose as the robot believes it.
    geom : object, nominal site and friction coefficient.
    noise : sensor noise model (default :class:`NoiseModel`).
    pose_sigma : standard deviations of the believed pose's error relative to the
        site (x, y in m along the site axes; theta in rad).
    gate : a wrench whose smallest chi-square misfit over every state and feature
        pairing plausible at the believed pose (geometric chi-square <= ``gate``;
        "no contact" always is) exceeds ``gate`` raises :class:`InfeasibleWrenchError`
        (30: p ~ 1e-6 for 3 dof).  Not every pose is restrictive: a wedged object's
        two friction cones on opposite sides produce almost any wrench.
    scan : grid points along a face for two-point states' admissible sets.
    geometry_tol : standard deviation (m) of the geometric model itself (edges,
        widths), added to every geometric mismatch's variance.

    Method
    ------
    For each hypothesis (state and feature pairing) the cost is the wrench's
    chi-square misfit, with the forces confined to the friction cones (NNLS over
    cone-edge wrenches), plus the Gaussian cost of the geometric mismatch between
    the hypothesis and the believed pose (linearised in the pose error, covariance
    ``diag(pose_sigma^2)``); posterior ∝ exp(-cost/2), uniform over the six states.
    Single contacts on an object face are located exactly where the force's line of
    action meets the face (so at zero noise the point is exact whatever the pose
    error); a corner contact is at the corner.  Cones of site faces, whose
    orientation in the object frame comes from the believed pose, are widened by
    ``2 sigma_theta``.
    """
    w = np.asarray(wrench, dtype=float).reshape(3)
    if not np.all(np.isfinite(w)):
        raise ContactError(f"wrench must be finite (got {w.tolist()})")
    noise = noise or NoiseModel()
    sig = noise.sigmas
    ps = np.asarray(pose_sigma, dtype=float)
    if ps.shape != (3,) or np.any(ps < 0) or not np.all(np.isfinite(ps)):
        raise ContactError(f"pose_sigma must be three finite values >= 0 (got {list(pose_sigma)})")
    sd = np.maximum(ps, 1e-9) ** 2  # diag(Sigma): J @ diag(sd) == J * sd exactly (one nonzero term per sum)
    if not (math.isfinite(geometry_tol) and geometry_tol > 0):
        raise ContactError(f"geometry_tol must be > 0 (got {geometry_tol!r})")
    tol2 = geometry_tol ** 2
    o, site, mu = geom.obj, geom.site, geom.mu
    K = _constants(geom)
    s = K.sensor
    rel = relative_pose(pose, site)
    phi = K.phi
    phi_site = min(phi + 2 * ps[2], 0.5 * math.pi - 1e-6)
    rot_site = (_rot(phi_site), _rot(-phi_site))
    reach = K.reach  # how far up a side face a mouth edge can touch
    wn, sig_col = w / sig, sig[:, None]

    R0, p0 = _rot(rel.theta), np.array([rel.x, rel.y])
    R0T = R0.T
    S = _S

    def vertex_o(vn: str) -> tuple[np.ndarray, np.ndarray]:
        """A mouth edge in the object frame and its Jacobian w.r.t. the relative-pose error."""
        q = R0T @ (K.vertex[vn] - p0)
        J = np.empty((2, 3))
        J[:, :2] = -R0T
        J[:, 2] = -S @ q
        return q, J

    def corner_s(cn: str) -> tuple[np.ndarray, np.ndarray]:
        """An object corner in the site frame and its Jacobian."""
        c_o = K.corner[cn]
        J = np.empty((2, 3))
        J[:, :2] = _I2
        J[:, 2] = R0 @ S @ c_o
        return R0 @ c_o + p0, J

    def ext(u: float, ln: float) -> float:
        return min(u, 0.0) + max(u - ln, 0.0)

    F = w[:2]
    fnorm = float(np.hypot(F[0], F[1]))
    hyps: list[_Hyp] = []
    geo: list[tuple[_Hyp, np.ndarray, np.ndarray, Sequence[int]]] = []  # geometric mismatches, solved together

    # state 0
    h0 = _Hyp(ContactState.NONE, "")
    h0.resid = float(np.sum((w / sig) ** 2))
    h0.cost = h0.resid
    hyps.append(h0)

    # states 1, 2: a mouth edge on an object face, located on the line of action
    verts = {vn: vertex_o(vn) for vn in ("ML", "MR")}
    for fn in OBJECT_FACES:
        a, dvec, n = K.oface[fn]
        ln = K.oface_reach[fn]
        st = ContactState.EDGE_ON_END if fn == "end" else ContactState.EDGE_ON_SIDE
        den = _cross(dvec, F)
        if abs(den) > 1e-9 * max(fnorm, 1e-300) and fnorm > 0:
            t = (w[2] - _cross(a - s, F)) / den
            # sensitivity of t to (F_x, F_y, M), for the located point's variance
            r0 = a + dvec * t - s  # moment arm of the located point
            g = np.array([r0[1], -r0[0], 1.0]) / den  # dt/dF, dt/dM from M = (a + t d - s) x F
            var_t = min(float(np.sum((g * sig) ** 2)), ln ** 2)
        else:
            t, var_t = 0.5 * ln, ln ** 2
        tc = min(max(t, 0.0), ln)
        p = a + dvec * tc
        resid = _fit_cone_arms(wn, sig_col, (p - s,), (K.oedges[fn],))
        dd = K.douter[fn]
        for vn in ("ML", "MR"):
            q, J = verts[vn]
            C = (J * sd) @ J.T + var_t * dd
            hyp = _Hyp(st, f"{vn}@{fn}", resid=resid, point=p, contacts=((p, n.copy()),))
            geo.append((hyp, q - p, C, ()))  # hyp.cost = resid + _gauss_cost(...), below
            hyps.append(hyp)

    # state 3: an object corner on a site face
    corners = {cn: corner_s(cn) for cn in ("BL", "BR")}
    n_os = {fn: R0T @ K.sface[fn][2] for fn in SITE_FACES}
    edges_site = {fn: _edge_pair(n_os[fn], rot_site) for fn in SITE_FACES}
    e_site = np.array([edges_site[fn] for fn in SITE_FACES])  # (faces, 2 edges, 2)
    resid3 = _fit_cones(wn, sig_col, np.repeat(np.array([K.corner[cn] - s for cn in ("BL", "BR")]),
                                                len(SITE_FACES), axis=0)[:, None],
                        np.concatenate([e_site, e_site])[:, None])
    for ic, cn in enumerate(("BL", "BR")):
        c_o = K.corner[cn]
        c, Jc = corners[cn]
        for jf, fn in enumerate(SITE_FACES):
            a, dvec, n_s, ln = K.sface[fn]
            n_o = n_os[fn]
            resid = float(resid3[ic * len(SITE_FACES) + jf])
            e0 = np.array([float(n_s @ (c - a)), ext(float(dvec @ (c - a)), ln)])
            J = np.array([n_s @ Jc, dvec @ Jc])
            hyp = _Hyp(ContactState.CORNER_ON_SITE, f"{cn}@{fn}", resid=resid, point=c_o.copy(),
                       contacts=((c_o.copy(), n_o),))
            geo.append((hyp, e0, (J * sd) @ J.T, (1,)))
            hyps.append(hyp)

    two: list[tuple[_Hyp, tuple, tuple]] = []  # two-point hypotheses, scanned lazily below

    def two_point(st: ContactState, variant: str, e0: np.ndarray, J: np.ndarray, c1: tuple, c2: tuple,
                  extent_rows) -> None:
        """``c = (start, direction or None for a corner, face length, normal, predicted param, cone edges)``."""
        hyp = _Hyp(st, variant)
        geo.append((hyp, e0, (J * sd) @ J.T, extent_rows))  # geometric part; the wrench misfit is added below
        pts = tuple(c[0] + (c[1] * min(max(c[4], 0.0), c[2]) if c[1] is not None else 0.0) for c in (c1, c2))
        hyp.resid = _fit_cone_arms(wn, sig_col, (pts[0] - s, pts[1] - s), (c1[5], c2[5]))
        hyp.contacts = ((pts[0], c1[3].copy()), (pts[1], c2[3].copy()))
        hyps.append(hyp)
        two.append((hyp, c1, c2))

    def scan_two(hyp: _Hyp, c1: tuple, c2: tuple) -> None:
        """Admissible positions of each contact along its face: those for which, with the
        other contact anywhere on its own face, the wrench fits within the gate."""
        grids, sub, ii, jj = _scan_layout(*(None if c[1] is None else min(c[2], reach) for c in (c1, c2)), scan)
        # moment arms p - s of every grid point (elementwise: the same arithmetic as point by point)
        arms = [(c[0] + (c[1] * g[:, None] if c[1] is not None else 0.0)) - s for c, g in zip((c1, c2), grids)]
        arms = [np.broadcast_to(a, (len(g), 2)) for a, g in zip(arms, grids)]
        edges = (c1[5], c2[5])
        r = np.full((len(grids[0]), len(grids[1])), np.inf)
        r[ii, jj] = _fit_cones_arms(wn, sig_col, arms[0][ii], arms[1][jj], edges)
        best = float(np.min(r))
        hyp.resid = min(hyp.resid, best)
        lim = max(best + 1e-9, min(gate, best + 9.0))
        adm = []
        for k, c in enumerate((c1, c2)):
            ok = np.where(np.min(r, axis=1 - k) <= lim)[0]
            g = grids[k]
            if c[1] is None:
                adm.append((c[0].copy(), c[0].copy()))
            else:
                adm.append((c[0] + c[1] * g[ok.min()], c[0] + c[1] * g[ok.max()]))
        hyp.admissible = tuple(adm)

    # state 4: bridging (side face on one mouth edge, end face on the other)
    for side, v_side, v_end in (("left", "ML", "MR"), ("right", "MR", "ML")):
        a1, d1, n1 = K.oface[side]
        a2, d2, n2 = K.oface["end"]
        (q1, J1), (q2, J2) = verts[v_side], verts[v_end]
        u1, u2 = float(d1 @ (q1 - a1)), float(d2 @ (q2 - a2))
        e0 = np.array([float(n1 @ (a1 - q1)), float(n2 @ (a2 - q2)), ext(u1, o.length), ext(u2, o.width)])
        J = np.array([-n1 @ J1, -n2 @ J2, d1 @ J1, d2 @ J2])
        two_point(ContactState.BRIDGING, f"{v_side}@{side}+{v_end}@end", e0, J,
                  (a1, d1, o.length, n1, u1, K.oedges[side]), (a2, d2, o.width, n2, u2, K.oedges["end"]), (2, 3))

    # state 5: corner on a wall and a mouth edge on a side face (opposite: wedged; same: flush)
    for wall, cn, vn, side in (("left_wall", "BL", "MR", "right"), ("right_wall", "BR", "ML", "left"),
                               ("left_wall", "BL", "ML", "left"), ("right_wall", "BR", "MR", "right")):
        aw, dw, nw_s, lw = K.sface[wall]
        nw_o = n_os[wall]
        a2, d2, n2 = K.oface[side]
        (c, Jc), (q, Jq) = corners[cn], verts[vn]
        u, u2 = float(dw @ (c - aw)), float(d2 @ (q - a2))
        e0 = np.array([float(nw_s @ (c - aw)), ext(u, lw), float(n2 @ (a2 - q)), ext(u2, o.length)])
        J = np.array([nw_s @ Jc, dw @ Jc, -n2 @ Jq, d2 @ Jq])
        two_point(ContactState.CORNER_AND_EDGE, f"{cn}@{wall}+{vn}@{side}", e0, J,
                  (K.corner[cn], None, 0.0, nw_o, 0.0, edges_site[wall]),
                  (a2, d2, o.length, n2, u2, K.oedges[side]), (1, 3))


    for (hyp, *_), gc in zip(geo, _gauss_costs([g[1:] for g in geo], tol2)):
        hyp.cost = hyp.resid + gc if hyp.state.points < 2 else gc

    # Scan two-point hypotheses where it can matter: plausible ones, or when nothing fits yet.
    single_best = min(h.cost for h in hyps if h.state.points < 2)
    for h in hyps:
        h.geo = h.cost - (h.resid if h.state.points < 2 else 0.0)
    plausible = [h for h in hyps if h.geo <= gate]
    nothing_fits = min(h.resid for h in plausible) > gate
    for hyp, c1, c2 in two:
        if (nothing_fits and hyp.geo <= gate) or hyp.cost < single_best + 40.0:
            scan_two(hyp, c1, c2)
        hyp.cost += hyp.resid

    best_fit = min(h.resid for h in plausible)
    if best_fit > gate:
        raise InfeasibleWrenchError(
            f"wrench (F_x, F_y, M) = ({w[0]:.4g} N, {w[1]:.4g} N, {w[2]:.4g} N m) lies outside the friction cones "
            f"(mu = {mu:g}) of every contact state plausible at the believed pose ({pose.x:.4g} m, {pose.y:.4g} m, "
            f"{pose.theta:.4g} rad): smallest chi-square misfit {best_fit:.3g} > gate {gate:g}; check the sensor's "
            "sign convention (force on the object by the environment), weight compensation and the pose")
    costs = np.array([h.cost for h in hyps])
    post = np.exp(-0.5 * (costs - costs.min()))
    post /= post.sum()
    # uniform prior over the six states: weight each hypothesis by 1 / (variants of its state)
    counts = collections.Counter(h.state for h in hyps)
    post = post / np.array([counts[h.state] for h in hyps])
    post /= post.sum()
    probs = {st: 0.0 for st in ContactState}
    for h, p in zip(hyps, post):
        probs[h.state] += float(p)
    best_state = max(probs, key=probs.get)
    idx = max((i for i, h in enumerate(hyps) if h.state == best_state), key=lambda i: post[i])
    hb = hyps[idx]
    pw = None
    if hb.point is not None:
        R = _rot(pose.theta)
        pw = np.array([pose.x, pose.y]) + R @ hb.point
    return ContactEstimate(best_state, probs[best_state], probs, hb.variant,
                           None if hb.point is None else hb.point.copy(), pw, hb.contacts, hb.admissible, hb.resid)
