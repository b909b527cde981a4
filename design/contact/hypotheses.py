"""The hypotheses of :func:`design.contact.estimate_contact`: one per contact state and
feature pairing (Eqs. 21-25), each with its wrench misfit inside the friction cones
and its geometric mismatch with the believed pose.

Every hypothesis carries the chi-square misfit ``resid`` of the measured wrench by
its contacts' cone-edge forces (:mod:`design.contact.cone_fit`) and adds to the
list of geometric mismatches a row ``(hyp, e, C, extent_rows)``: the mismatch ``e``
(m) between the hypothesis and the believed pose, its covariance ``C`` (the
relative-pose error linearised: ``J diag(pose_sigma^2) J^T``) and the rows that
measure a contact point beyond the end of its face (dropped when exactly zero).
The estimator solves those together and scores the hypotheses.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from linmodel.frames import cross2, rotation

from .cone_fit import _edge_pair, _fit_cone_arms, _fit_cones, _fit_cones_arms
from .geometry import OBJECT_FACES, SITE_FACES, InsertionGeometry, ObjectGeometry, Pose, relative_pose
from .states import ContactState

__all__: list[str] = []  # the estimator's internals

_S = np.array([[0.0, -1.0], [1.0, 0.0]])  # d rotation(a) / da = rotation(a) @ _S
_I2 = np.eye(2)


@dataclass
class _Hyp:
    """One hypothesis: its ``cost`` (chi-square), wrench misfit ``resid``, geometric
    cost ``geo``, located ``point`` (single-point states), ``contacts`` ``(point,
    normal)`` and, two-point states, the ``admissible`` segments (object frame)."""

    state: ContactState
    variant: str
    cost: float = math.inf
    resid: float = math.inf
    point: np.ndarray | None = None
    contacts: tuple = ()
    admissible: tuple = ()
    geo: float = 0.0


@dataclass(frozen=True)
class _Constants:
    """Per-geometry constants of :func:`design.contact.estimate_contact` (faces, corners,
    object cones), read-only arrays cached by geometry."""

    sensor: np.ndarray
    phi: float
    reach: float  # how far up a side face a mouth edge can touch (m)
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
    rots = (rotation(phi), rotation(-phi))
    for v in oface.values():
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


@dataclass(frozen=True)
class _Frame:
    """What every hypothesis of one estimate needs: the wrench ``w`` (N, N m), its standard
    deviations ``sig``, ``wn = w / sig``, ``sig_col = sig[:, None]``, the variances ``sd``
    of the relative-pose error, the geometry's constants, each mouth edge in the object
    frame and each object corner in the site frame (point, Jacobian w.r.t. the
    relative-pose error), and each site face's normal and widened cone edges in the
    object frame."""

    w: np.ndarray
    sig: np.ndarray
    wn: np.ndarray
    sig_col: np.ndarray
    sd: np.ndarray
    K: _Constants
    verts: dict
    corners: dict
    n_os: dict
    edges_site: dict


@dataclass
class _Hypotheses:
    """The hypotheses in order, their geometric mismatch rows ``(hyp, e, C, extent_rows)``
    and the two-point ones with their two :class:`_PointContact` (scanned later)."""

    hyps: list = field(default_factory=list)
    geo: list = field(default_factory=list)
    two: list = field(default_factory=list)


class _PointContact(NamedTuple):
    """A contact of a two-point hypothesis: its face from ``start`` along ``direction``
    (``None``: a corner, the point itself) of ``length`` (m), the ``normal``, the
    predicted position ``param`` along the face (m) and the two cone ``edges``."""

    start: np.ndarray
    direction: np.ndarray | None
    length: float
    normal: np.ndarray
    param: float
    edges: tuple


def _vertex_o(v: np.ndarray, R0T: np.ndarray, p0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A mouth edge (site frame) in the object frame and its Jacobian w.r.t. the relative-pose error."""
    q = R0T @ (v - p0)
    J = np.empty((2, 3))
    J[:, :2] = -R0T
    J[:, 2] = -_S @ q
    return q, J


def _corner_s(c_o: np.ndarray, R0: np.ndarray, p0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An object corner in the site frame and its Jacobian."""
    J = np.empty((2, 3))
    J[:, :2] = _I2
    J[:, 2] = R0 @ _S @ c_o
    return R0 @ c_o + p0, J


def _beyond(u: float, ln: float) -> float:
    """How far (m) the position ``u`` along a face of length ``ln`` lies beyond its ends."""
    return min(u, 0.0) + max(u - ln, 0.0)


def _frame(w: np.ndarray, sig: np.ndarray, ps: np.ndarray, pose: Pose, geom: InsertionGeometry) -> _Frame:
    """The per-estimate frame; site cones widened by ``2 sigma_theta`` (``ps[2]``)."""
    sd = np.maximum(ps, 1e-9) ** 2  # diag(Sigma): J @ diag(sd) == J * sd exactly (one nonzero term per sum)
    K = _constants(geom)
    rel = relative_pose(pose, geom.site)
    phi_site = min(K.phi + 2 * ps[2], 0.5 * math.pi - 1e-6)
    rot_site = (rotation(phi_site), rotation(-phi_site))
    R0, p0 = rotation(rel.theta), np.array([rel.x, rel.y])
    R0T = R0.T
    verts = {vn: _vertex_o(K.vertex[vn], R0T, p0) for vn in ("ML", "MR")}
    corners = {cn: _corner_s(K.corner[cn], R0, p0) for cn in ("BL", "BR")}
    n_os = {fn: R0T @ K.sface[fn][2] for fn in SITE_FACES}
    edges_site = {fn: _edge_pair(n_os[fn], rot_site) for fn in SITE_FACES}
    return _Frame(w, sig, w / sig, sig[:, None], sd, K, verts, corners, n_os, edges_site)


def _no_contact(fr: _Frame, acc: _Hypotheses) -> None:
    """State 0: the whole wrench is noise."""
    h0 = _Hyp(ContactState.NONE, "")
    h0.resid = float(np.sum((fr.w / fr.sig) ** 2))
    h0.cost = h0.resid
    acc.hyps.append(h0)


def _edge_hypotheses(fr: _Frame, acc: _Hypotheses) -> None:
    """States 1, 2 (Eqs. 21, 22): a mouth edge on an object face, located where the
    force's line of action meets the face."""
    K, w, s = fr.K, fr.w, fr.K.sensor
    F = w[:2]
    fnorm = float(np.hypot(F[0], F[1]))
    for fn in OBJECT_FACES:
        a, dvec, n = K.oface[fn]
        ln = K.oface_reach[fn]
        st = ContactState.EDGE_ON_END if fn == "end" else ContactState.EDGE_ON_SIDE
        den = cross2(dvec, F)
        if abs(den) > 1e-9 * max(fnorm, 1e-300) and fnorm > 0:
            t = (w[2] - cross2(a - s, F)) / den
            # sensitivity of t to (F_x, F_y, M), for the located point's variance
            r0 = a + dvec * t - s  # moment arm of the located point
            g = np.array([r0[1], -r0[0], 1.0]) / den  # dt/dF, dt/dM from M = (a + t d - s) x F
            var_t = min(float(np.sum((g * fr.sig) ** 2)), ln ** 2)
        else:
            t, var_t = 0.5 * ln, ln ** 2
        tc = min(max(t, 0.0), ln)
        p = a + dvec * tc
        resid = _fit_cone_arms(fr.wn, fr.sig_col, (p - s,), (K.oedges[fn],))
        dd = K.douter[fn]
        for vn in ("ML", "MR"):
            q, J = fr.verts[vn]
            C = (J * fr.sd) @ J.T + var_t * dd
            hyp = _Hyp(st, f"{vn}@{fn}", resid=resid, point=p, contacts=((p, n.copy()),))
            acc.geo.append((hyp, q - p, C, ()))  # hyp.cost = resid + its Gaussian cost, in the scoring
            acc.hyps.append(hyp)


def _corner_hypotheses(fr: _Frame, acc: _Hypotheses) -> None:
    """State 3 (Eq. 23): an object corner on a site face; the point is the corner."""
    K, s = fr.K, fr.K.sensor
    e_site = np.array([fr.edges_site[fn] for fn in SITE_FACES])  # (faces, 2 edges, 2)
    resid3 = _fit_cones(fr.wn, fr.sig_col, np.repeat(np.array([K.corner[cn] - s for cn in ("BL", "BR")]),
                                                      len(SITE_FACES), axis=0)[:, None],
                        np.concatenate([e_site, e_site])[:, None])
    for ic, cn in enumerate(("BL", "BR")):
        c_o = K.corner[cn]
        c, Jc = fr.corners[cn]
        for jf, fn in enumerate(SITE_FACES):
            a, dvec, n_s, ln = K.sface[fn]
            n_o = fr.n_os[fn]
            resid = float(resid3[ic * len(SITE_FACES) + jf])
            e0 = np.array([float(n_s @ (c - a)), _beyond(float(dvec @ (c - a)), ln)])
            J = np.array([n_s @ Jc, dvec @ Jc])
            hyp = _Hyp(ContactState.CORNER_ON_SITE, f"{cn}@{fn}", resid=resid, point=c_o.copy(),
                       contacts=((c_o.copy(), n_o),))
            acc.geo.append((hyp, e0, (J * fr.sd) @ J.T, (1,)))
            acc.hyps.append(hyp)


def _add_two_point(fr: _Frame, acc: _Hypotheses, st: ContactState, variant: str, e0: np.ndarray,
                   J: np.ndarray, c1: _PointContact, c2: _PointContact, extent_rows: tuple) -> None:
    """A two-point hypothesis, its wrench misfit at the predicted points (the scan may lower it)."""
    hyp = _Hyp(st, variant)
    acc.geo.append((hyp, e0, (J * fr.sd) @ J.T, extent_rows))  # geometric part; the wrench misfit is added later
    s = fr.K.sensor
    pts = tuple(c.start + (c.direction * min(max(c.param, 0.0), c.length) if c.direction is not None else 0.0)
                for c in (c1, c2))
    hyp.resid = _fit_cone_arms(fr.wn, fr.sig_col, (pts[0] - s, pts[1] - s), (c1.edges, c2.edges))
    hyp.contacts = ((pts[0], c1.normal.copy()), (pts[1], c2.normal.copy()))
    acc.hyps.append(hyp)
    acc.two.append((hyp, c1, c2))


def _bridging_hypotheses(fr: _Frame, acc: _Hypotheses, o: ObjectGeometry) -> None:
    """State 4 (Eq. 24): a side face on one mouth edge, the end face on the other."""
    K = fr.K
    for side, v_side, v_end in (("left", "ML", "MR"), ("right", "MR", "ML")):
        a1, d1, n1 = K.oface[side]
        a2, d2, n2 = K.oface["end"]
        (q1, J1), (q2, J2) = fr.verts[v_side], fr.verts[v_end]
        u1, u2 = float(d1 @ (q1 - a1)), float(d2 @ (q2 - a2))
        e0 = np.array([float(n1 @ (a1 - q1)), float(n2 @ (a2 - q2)), _beyond(u1, o.length), _beyond(u2, o.width)])
        J = np.array([-n1 @ J1, -n2 @ J2, d1 @ J1, d2 @ J2])
        _add_two_point(fr, acc, ContactState.BRIDGING, f"{v_side}@{side}+{v_end}@end", e0, J,
                       _PointContact(a1, d1, o.length, n1, u1, K.oedges[side]),
                       _PointContact(a2, d2, o.width, n2, u2, K.oedges["end"]), (2, 3))


def _wedge_hypotheses(fr: _Frame, acc: _Hypotheses, o: ObjectGeometry) -> None:
    """State 5 (Eq. 25): a corner on a wall and a mouth edge on a side face (opposite
    sides: wedged; the same side: the side flush on the wall)."""
    K = fr.K
    for wall, cn, vn, side in (("left_wall", "BL", "MR", "right"), ("right_wall", "BR", "ML", "left"),
                               ("left_wall", "BL", "ML", "left"), ("right_wall", "BR", "MR", "right")):
        aw, dw, nw_s, lw = K.sface[wall]
        nw_o = fr.n_os[wall]
        a2, d2, n2 = K.oface[side]
        (c, Jc), (q, Jq) = fr.corners[cn], fr.verts[vn]
        u, u2 = float(dw @ (c - aw)), float(d2 @ (q - a2))
        e0 = np.array([float(nw_s @ (c - aw)), _beyond(u, lw), float(n2 @ (a2 - q)), _beyond(u2, o.length)])
        J = np.array([nw_s @ Jc, dw @ Jc, -n2 @ Jq, d2 @ Jq])
        _add_two_point(fr, acc, ContactState.CORNER_AND_EDGE, f"{cn}@{wall}+{vn}@{side}", e0, J,
                       _PointContact(K.corner[cn], None, 0.0, nw_o, 0.0, fr.edges_site[wall]),
                       _PointContact(a2, d2, o.length, n2, u2, K.oedges[side]), (1, 3))


def _hypotheses(fr: _Frame, o: ObjectGeometry) -> _Hypotheses:
    """Every hypothesis, in the order the posterior sums them: states 0, 1-2, 3, 4, 5."""
    acc = _Hypotheses()
    _no_contact(fr, acc)
    _edge_hypotheses(fr, acc)
    _corner_hypotheses(fr, acc)
    _bridging_hypotheses(fr, acc, o)
    _wedge_hypotheses(fr, acc, o)
    return acc


@functools.lru_cache(maxsize=64)
def _scan_layout(len1: float | None, len2: float | None, scan: int):
    """Grids along two contacts' faces (``None``: a corner, one point), their coarse
    subsets and the grid pairs the scan of :func:`_scan_two` fits: each point of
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


def _scan_two(fr: _Frame, hyp: _Hyp, c1: _PointContact, c2: _PointContact, gate: float, scan: int) -> None:
    """Admissible positions of each contact along its face: those for which, with the
    other contact anywhere on its own face, the wrench fits within the gate."""
    s = fr.K.sensor
    grids, _, ii, jj = _scan_layout(*(None if c.direction is None else min(c.length, fr.K.reach) for c in (c1, c2)),
                                    scan)
    # moment arms p - s of every grid point (elementwise: the same arithmetic as point by point)
    arms = [(c.start + (c.direction * g[:, None] if c.direction is not None else 0.0)) - s
            for c, g in zip((c1, c2), grids)]
    arms = [np.broadcast_to(a, (len(g), 2)) for a, g in zip(arms, grids)]
    r = np.full((len(grids[0]), len(grids[1])), np.inf)
    r[ii, jj] = _fit_cones_arms(fr.wn, fr.sig_col, arms[0][ii], arms[1][jj], (c1.edges, c2.edges))
    best = float(np.min(r))
    hyp.resid = min(hyp.resid, best)
    lim = max(best + 1e-9, min(gate, best + 9.0))
    adm = []
    for k, c in enumerate((c1, c2)):
        ok = np.where(np.min(r, axis=1 - k) <= lim)[0]
        g = grids[k]
        if c.direction is None:
            adm.append((c.start.copy(), c.start.copy()))
        else:
            adm.append((c.start + c.direction * g[ok.min()], c.start + c.direction * g[ok.max()]))
    hyp.admissible = tuple(adm)
