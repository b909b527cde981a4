"""The six environment contact states of insertion (Eqs. 21-25, Figs. 5-10): their
normals, their classification from touching pairs, and poses realising them.

The states (our definitions; the paper's Figs. 5-10 are not in its text)
--------------------------------------------------------------------------
The third line of each of Eqs. 21-25 fixes the direction of each contact normal
by an angle: theta (the normal belongs to an object face) or alpha (a site face).
With the conventions of :mod:`design.contact.geometry` the object's side-face
normal is ``(cos th, sin th)`` (``f_y/f_x = tan th``), its end-face normal
``(-sin th, cos th)`` (``-f_x/f_y = tan th``); the site's wall normal
``(cos a, sin a)`` (``f_y/f_x = tan a``), its top-surface normal
``(-sin a, cos a)`` (``-f_x/f_y = tan a``).  That reads the printed relations as:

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
"""

from __future__ import annotations

import enum
import math
from typing import Sequence

import numpy as np

from linmodel.frames import rotation, unit

from .detection import GeometricContact, detect_contacts, overlaps
from .errors import ContactGeometryError
from .geometry import InsertionGeometry, Pose, world_pose

__all__ = ["ContactState", "STATE_LABELS", "state_normals_world", "classify_contacts", "configure_state"]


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


def state_normals_world(state: ContactState, theta: float, alpha: float,
                        variant: str = "") -> list[np.ndarray]:
    """Eqs. 21-25, third line: the world-frame unit normals (force direction on the
    object) of each contact of ``state`` at object angle ``theta`` and site slant
    ``alpha``.  ``variant`` picks the side (``"left"``: the contact face or wall on
    the object's/site's left; default ``"left"``) and, for state 3, the site face.
    E.g. state 2: ``(cos th, sin th)``, so ``f_y/f_x = tan th`` (Eq. 22)."""
    side, wall = unit(theta), unit(alpha)  # (cos th, sin th), (cos a, sin a)
    end = np.array([-side[1], side[0]])  # (-sin th, cos th)
    top = np.array([-wall[1], wall[0]])  # (-sin a, cos a)
    sgn = -1.0 if variant.startswith("right") else 1.0
    if state == ContactState.EDGE_ON_END:
        return [end]
    if state == ContactState.EDGE_ON_SIDE:
        return [side * sgn]
    if state == ContactState.CORNER_ON_SITE:
        return [top] if "wall" not in variant else [wall * sgn]
    if state == ContactState.BRIDGING:
        return [side * sgn, end]
    if state == ContactState.CORNER_AND_EDGE:
        same = "same" in variant
        return [wall * sgn, side * (sgn if same else -sgn)]
    return []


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
    R = rotation(tilt)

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
            R = rotation(0.0)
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

