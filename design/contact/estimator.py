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
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from linmodel.frames import rotation

from .errors import ContactError, InfeasibleWrenchError
from .geometry import InsertionGeometry, Pose
from .hypotheses import _Frame, _Hyp, _Hypotheses, _frame, _hypotheses, _scan_two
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


def _validated(wrench: Sequence[float], noise: NoiseModel | None, pose_sigma: Sequence[float],
               geometry_tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The wrench, its standard deviations, the pose sigmas and ``geometry_tol^2``, checked."""
    w = np.asarray(wrench, dtype=float).reshape(3)
    if not np.all(np.isfinite(w)):
        raise ContactError(f"wrench must be finite (got {w.tolist()})")
    noise = noise or NoiseModel()
    sig = noise.sigmas
    ps = np.asarray(pose_sigma, dtype=float)
    if ps.shape != (3,) or np.any(ps < 0) or not np.all(np.isfinite(ps)):
        raise ContactError(f"pose_sigma must be three finite values >= 0 (got {list(pose_sigma)})")
    if not (math.isfinite(geometry_tol) and geometry_tol > 0):
        raise ContactError(f"geometry_tol must be > 0 (got {geometry_tol!r})")
    return w, sig, ps, geometry_tol ** 2


def _score(fr: _Frame, acc: _Hypotheses, tol2: float, gate: float, scan: int) -> float:
    """Each hypothesis' cost (wrench misfit + geometric cost); two-point hypotheses scanned
    where it can matter (plausible ones, or when nothing fits yet).  Returns the smallest
    wrench misfit of the plausible hypotheses (geometric cost <= ``gate``)."""
    hyps = acc.hyps
    for (hyp, *_), gc in zip(acc.geo, _gauss_costs([g[1:] for g in acc.geo], tol2)):
        hyp.cost = hyp.resid + gc if hyp.state.points < 2 else gc
    single_best = min(h.cost for h in hyps if h.state.points < 2)
    for h in hyps:
        h.geo = h.cost - (h.resid if h.state.points < 2 else 0.0)
    plausible = [h for h in hyps if h.geo <= gate]
    nothing_fits = min(h.resid for h in plausible) > gate
    for hyp, c1, c2 in acc.two:
        if (nothing_fits and hyp.geo <= gate) or hyp.cost < single_best + 40.0:
            _scan_two(fr, hyp, c1, c2, gate, scan)
        hyp.cost += hyp.resid
    return min(h.resid for h in plausible)


def _select(hyps: list[_Hyp], pose: Pose) -> ContactEstimate:
    """Posterior ∝ exp(-cost/2) with a uniform prior over the six states; the likeliest
    state and, within it, its likeliest hypothesis."""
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
        R = rotation(pose.theta)
        pw = np.array([pose.x, pose.y]) + R @ hb.point
    return ContactEstimate(best_state, probs[best_state], probs, hb.variant,
                           None if hb.point is None else hb.point.copy(), pw, hb.contacts, hb.admissible, hb.resid)


def estimate_contact(wrench: Sequence[float], pose: Pose, geom: InsertionGeometry, *,
                     noise: NoiseModel | None = None,
                     pose_sigma: Sequence[float] = (2e-3, 2e-3, math.radians(1.0)),
                     gate: float = 30.0, scan: int = 25, geometry_tol: float = 1e-4) -> ContactEstimate:
    """The most likely contact state, its contact point(s) and a confidence (Eqs. 21-25).

    Parameters
    ----------
    wrench : (F_x, F_y, M), N and N m: the contact wrench on the object, object axes,
        moment about the sensor point (:mod:`design.contact.wrench`;
        :func:`design.contact.combine_wrenches` for several robots).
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
    w, sig, ps, tol2 = _validated(wrench, noise, pose_sigma, geometry_tol)
    fr = _frame(w, sig, ps, pose, geom)
    acc = _hypotheses(fr, geom.obj)
    best_fit = _score(fr, acc, tol2, gate, scan)
    if best_fit > gate:
        raise InfeasibleWrenchError(
            f"wrench (F_x, F_y, M) = ({w[0]:.4g} N, {w[1]:.4g} N, {w[2]:.4g} N m) lies outside the friction cones "
            f"(mu = {geom.mu:g}) of every contact state plausible at the believed pose ({pose.x:.4g} m, "
            f"{pose.y:.4g} m, {pose.theta:.4g} rad): smallest chi-square misfit {best_fit:.3g} > gate {gate:g}; "
            "check the sensor's sign convention (force on the object by the environment), weight compensation "
            "and the pose")
    return _select(acc.hyps, pose)
