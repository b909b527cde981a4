"""Geometric contact detection: which object corners touch which site faces and which
mouth edges touch which object faces, at a pose (conventions: :mod:`design.contact.geometry`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from linmodel.frames import rotation

from .geometry import OBJECT_FACES, SITE_FACES, InsertionGeometry, Pose, relative_pose
from .wrench import Contact

__all__ = ["GeometricContact", "detect_contacts", "overlaps"]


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


def detect_contacts(pose: Pose, geom: InsertionGeometry, tol: float = 1e-7,
                    lookahead: float = 0.0, max_penetration: float | None = None) -> list[GeometricContact]:
    """Touching (``|gap| <= tol``) or nearly touching (``gap <= lookahead``) pairs at
    the world ``pose``: each object end corner against each site face, each mouth
    edge against each object face, both within the face's extent (+ ``tol``).
    Pairs penetrating by more than ``max_penetration`` (default ``tol``) are not
    contacts (a vertex behind a face's line beyond its end)."""
    max_penetration = tol if max_penetration is None else max_penetration
    rel = relative_pose(pose, geom.site)
    R, p = rotation(rel.theta), np.array([rel.x, rel.y])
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
    R, p = rotation(rel.theta), np.array([rel.x, rel.y])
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

