"""Planar contact-state estimation for insertion (paper Eqs. 21-25, Figs. 5-10).

A rectangular object (a peg, the paper's truss segment) is inserted into a
rectangular slot (the insertion site).  From the wrench the wrist force/torque
sensor measures and the object's pose as the robot believes it, the estimator
returns the most likely of six contact states (:mod:`design.contact.states`), the
contact point (single-point states) or the admissible contact locations (two-point
states), and a confidence.  Statics and geometry only; no dynamics.  Conventions:
:mod:`design.contact.geometry` (frames, poses) and :mod:`design.contact.wrench`
(the measured wrench).

Contacts of two-point states cannot be located from one wrench (3 equations,
6 unknowns: the paper's remark), so the estimator returns, per contact, the
interval of its face on which it may lie.
"""

from __future__ import annotations

import collections
import functools
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .cone_fit import _edge_pair, _fit_cone_arms, _fit_cones, _fit_cones_arms
from .errors import ContactError, InfeasibleWrenchError
from .geometry import OBJECT_FACES, SITE_FACES, InsertionGeometry, Pose, _cross, _rot, relative_pose
from .states import ContactState
from .wrench import NoiseModel

__all__ = ["ContactEstimate", "estimate_contact"]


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


def _gauss_costs(items: Sequence[tuple[np.ndarray, np.ndarray, Sequence[int]]], tol2: float) -> list[float]:
    """Mahalanobis cost ``e^T (C + tol2 I)^-1 e`` of each geometric mismatch ``e`` with
    covariance ``C``, the solves stacked by size (one LAPACK ``gesv`` per matrix).

    Extent rows (a contact point beyond the end of its face) that are exactly zero
    are inactive constraints and dropped; no log-determinant term, so hypotheses of
    different dimension compare by chi-square, which slightly favours fewer contacts.
    """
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
            geo.append((hyp, q - p, C, ()))  # hyp.cost = resid + its Gaussian cost, below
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
