"""Motion in the direction of least resistance, and quasi-static insertion (paper,
"Cooperative Task Execution": contact-state estimation lets the controller "feel"
its way to the target; motions are planned in the direction of least resistance).

Conventions are those of :mod:`design.contact.geometry`: planar, world y up, the object
pose is its end-face centre and axis angle from vertical; increments
``(dx, dy, dtheta)`` are of that pose, in the world, rotation about the end-face
centre.

The planner (:func:`planner_step`, one call per control step, usable inside any
simulation loop) does three things with a :class:`design.contact.ContactEstimate`:

1. **Surrogate sensing**: a located contact tells where the site is relative to
   the object; the robot's correction of its believed pose is updated so that the
   contacted site feature sits where the wrench says (:func:`update_correction`).
2. **Goal direction**: from the believed pose, a bounded increment that centres
   and aligns the object on the slot axis and advances along it
   (:func:`goal_increment`).
3. **Least resistance**: the goal increment projected onto the motions that do
   not push into any estimated contact, ``N_i delta >= relief`` with ``N_i =
   [n, r x n]`` the contact's normal row (the same row as its wrench), in the
   metric ``diag(1, 1, length^2)`` (:func:`least_resistance_direction`): the
   motion that does no work against the contact normals, relieves them by
   ``relief`` and otherwise goes where the goal says.

The same planner runs inside the cooperative insertion's dynamic loop
(:mod:`design.cooperative`): there the estimate comes from a wrench averaged over
a short dwell, so :func:`planner_step` takes ``est=None`` (no contact measured)
and ``learn=False`` (steer by an earlier estimate's contact rows without
re-learning the correction from it at a pose it was not taken at), and
:func:`update_correction` takes ``corner_search`` (a corner on the top surface
bounds the site laterally on one side only). All three default to the
quasi-static study's behaviour.

The quasi-static world (:func:`quasi_static_step`) holds the object through a
compliance ``K = diag(k, k, k_theta)`` about its end-face centre (a remote-centre
compliance); the new pose minimises the spring energy subject to rigid,
Coulomb-frictional contact, solved by enumerating each contact's mode (off,
stick, slide either way) and keeping the consistent one with the fewest active
contacts (stick before slide).
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from linmodel.frames import cross2, rotation

from .detection import detect_contacts
from .errors import ContactError, InfeasibleWrenchError
from .estimator import ContactEstimate, estimate_contact
from .geometry import SITE_FACES, InsertionGeometry, Pose, relative_pose, world_pose
from .states import ContactState, classify_contacts
from .wrench import Contact, NoiseModel, forward_wrench

__all__ = ["PlannerParams", "PlanStep", "QuasiStaticRun", "InsertionStudy", "least_resistance_direction",
           "goal_increment", "update_correction", "planner_step", "quasi_static_step", "simulate_insertion",
           "insertion_study"]


@dataclass(frozen=True)
class PlannerParams:
    """Planner and quasi-static world settings (SI).

    ``step`` (m) and ``rot_step`` (rad): largest increment per step; ``relief`` (m):
    separation asked of each estimated contact per step; ``length`` (m): the length
    that makes rotation comparable with translation in the projection metric;
    ``stiffness`` ``(k, k_theta)`` (N/m, N m/rad) of the compliance about the end
    face; ``force_limit`` (N): a run whose contact force exceeds it fails;
    ``max_steps``; ``depth_tol`` (m): success when the end face is this close to the
    slot floor; ``min_confidence``: estimates below it do not update the belief.
    """

    step: float = 1e-3
    rot_step: float = math.radians(0.5)
    relief: float = 1e-4
    length: float = 0.05
    stiffness: tuple[float, float] = (2000.0, 200.0)
    force_limit: float = 50.0
    max_steps: int = 400
    depth_tol: float = 1e-3
    min_confidence: float = 0.6
    update_gain: float = 1.0

    def __post_init__(self) -> None:
        for name in ("step", "rot_step", "length", "force_limit", "depth_tol"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ContactError(f"planner.{name} must be > 0 (got {v!r})")
        if not (self.relief >= 0 and all(k > 0 for k in self.stiffness) and self.max_steps >= 1):
            raise ContactError(f"planner: relief >= 0, stiffness > 0, max_steps >= 1 required (got "
                               f"{self.relief!r}, {self.stiffness!r}, {self.max_steps!r})")


@dataclass(frozen=True)
class PlanStep:
    """One planner output: world ``delta`` ``(dx, dy, dtheta)``, the updated pose
    ``correction`` (added to the robot's raw pose estimate), the goal increment
    before projection and the constraint rows used."""

    delta: np.ndarray
    correction: np.ndarray
    goal: np.ndarray
    rows: np.ndarray
    done: bool = False


def _rows_world(est: ContactEstimate, theta: float) -> np.ndarray:
    R = rotation(theta)
    rows = []
    for p, n in est.contacts:
        nw, rw = R @ np.asarray(n), R @ np.asarray(p)
        rows.append([nw[0], nw[1], cross2(rw, nw)])
    return np.array(rows).reshape(-1, 3)


def least_resistance_direction(goal: np.ndarray, rows: np.ndarray, relief: float = 0.0,
                               length: float = 0.05) -> np.ndarray:
    """The increment nearest ``goal`` (metric ``diag(1, 1, length^2)``) with
    ``rows @ delta >= relief`` for each contact row ``[n_x, n_y, r x n]``: the
    motion of least resistance (no work against any contact normal).  Exact, by
    enumerating active sets (at most three rows are used, the most violated)."""
    g = np.asarray(goal, dtype=float)
    A = np.asarray(rows, dtype=float).reshape(-1, 3)
    if A.shape[0] == 0:
        return g.copy()
    Mi = np.diag([1.0, 1.0, 1.0 / length ** 2])  # inverse metric
    best, best_cost = None, math.inf
    m = A.shape[0]
    for k in range(0, min(m, 3) + 1):
        for act in itertools.combinations(range(m), k):
            d = g.copy()
            if act:
                Aa = A[list(act)]
                b = relief - Aa @ g
                G = Aa @ Mi @ Aa.T
                lam = np.linalg.lstsq(G, b, rcond=None)[0]
                if np.any(lam < -1e-12):
                    continue
                d = g + Mi @ Aa.T @ lam
            if np.all(A @ d >= relief - 1e-9):
                e = d - g
                cost = float(e[0] ** 2 + e[1] ** 2 + (length * e[2]) ** 2)
                if cost < best_cost - 1e-15:
                    best, best_cost = d, cost
        if best is not None:
            break
    if best is None:  # contradictory rows (e.g. a wedge): back out along the rows' mean
        best = Mi @ A.T @ np.linalg.lstsq(A @ Mi @ A.T, np.full(m, relief), rcond=None)[0]
    return best


def goal_increment(rel: Pose, geom: InsertionGeometry, params: PlannerParams) -> np.ndarray:
    """Bounded site-frame increment from the believed relative pose ``rel``: centre
    and align on the slot axis, and advance along it once inside the capture
    region (lateral error within a third of the clearance, tilt within
    clearance/length) or below the mouth."""
    c = max(geom.clearance, 1e-6)
    dx, dth = -rel.x, -rel.theta
    aligned = abs(rel.x) < c / 3 and abs(rel.theta) < max(c / (3 * geom.obj.width), params.rot_step)
    down = -params.step if (aligned or rel.y < 0) else -0.2 * params.step
    target = -geom.site.depth
    down = max(down, target - rel.y)
    dx = float(np.clip(dx, -params.step, params.step))
    dth = float(np.clip(dth, -params.rot_step, params.rot_step))
    return np.array([dx, down, dth])


def update_correction(est: ContactEstimate, pose_est: Pose, correction: np.ndarray,
                      geom: InsertionGeometry, params: PlannerParams, *,
                      corner_search: float = 0.0) -> np.ndarray:
    """Surrogate sensing: the correction (world ``(dx, dy, dtheta)`` added to the raw
    pose estimate) after a located contact.  A mouth edge located on an object face
    (states 1, 2) pins the site's position relative to the object; a corner on a
    site face (state 3, and the corner of state 5) pins the distance along that
    face's normal.

    ``corner_search`` (m, >= 0; default 0, the normal distance only): a corner on
    a *top surface* beside the mouth (state 3 on ``top_left``/``top_right``) also
    says that the whole mouth lies on the other side of that corner. With
    ``corner_search > 0`` a belief that contradicts this (the corner believed less
    than ``corner_search`` outside the mouth edge) is moved across until the
    corner sits ``corner_search`` outside the edge: the smallest consistent
    correction plus a search step, so that repeated landings on the top surface
    walk the object towards the mouth instead of pressing on the same spot."""
    if not (math.isfinite(corner_search) and corner_search >= 0):
        raise ContactError(f"corner_search must be >= 0 (got {corner_search!r})")
    if est.confidence < params.min_confidence or est.state == ContactState.NONE:
        return correction
    site = geom.site
    rel = relative_pose(pose_est, site)
    R, p = rotation(rel.theta), np.array([rel.x, rel.y])
    shift = np.zeros(2)  # site-frame shift of the believed object position
    if est.state in (ContactState.EDGE_ON_END, ContactState.EDGE_ON_SIDE) and est.point is not None:
        vn = est.variant.split("@")[0]
        u = site.vertex(vn)
        shift = u - (R @ est.point + p)  # the object must be where the edge lands on the located point
    elif est.state in (ContactState.CORNER_ON_SITE, ContactState.CORNER_AND_EDGE):
        part = est.variant.split("+")[0]
        cn, fn = part.split("@")
        if fn in SITE_FACES:
            a, _, n, _ = site.face(fn)
            c = R @ geom.obj.corner(cn) + p
            shift = -float(n @ (c - a)) * n
            if corner_search > 0 and fn in ("top_left", "top_right"):
                side = 1.0 if fn == "top_right" else -1.0  # the mouth lies on the other side of the corner
                lack = 0.5 * site.width + corner_search - side * float(c[0])
                if lack > 0:
                    shift = shift + np.array([side * lack, 0.0])
    shift_w = rotation(site.slant) @ shift * params.update_gain
    return np.asarray(correction, dtype=float) + np.array([shift_w[0], shift_w[1], 0.0])


def planner_step(est: ContactEstimate | None, pose_raw: Pose, correction: np.ndarray, geom: InsertionGeometry,
                 params: PlannerParams | None = None, *, learn: bool = True,
                 corner_search: float = 0.0) -> PlanStep:
    """One step of the insertion planner (for a simulation or control loop).

    Parameters
    ----------
    est : the contact estimate at this step (:func:`design.contact.estimate_contact`
        on the robot's corrected pose ``pose_raw + correction``); ``None``: no
        contact measured (the same as an estimate in state ``NONE``).
    pose_raw : the robot's raw belief of the object's world pose.
    correction : world ``(dx, dy, dtheta)`` learnt so far from contacts (start with zeros).
    learn : update the correction from ``est`` (:func:`update_correction`); ``False``
        uses ``est`` only for its contact rows (least resistance), e.g. an estimate
        taken a few steps earlier while the loop moves off that contact.
    corner_search : passed to :func:`update_correction` (default 0).

    Returns
    -------
    PlanStep: the world increment to command, the new correction and the goal
    increment before the least-resistance projection; ``done`` when the believed
    end face is within ``depth_tol`` of the slot floor and no contact blocks.
    """
    params = params or PlannerParams()
    corr = np.asarray(correction, dtype=float)
    contact = est is not None and est.state != ContactState.NONE
    if contact and learn:
        corr = update_correction(est, pose_raw.moved(corr), corr, geom, params, corner_search=corner_search)
    believed = pose_raw.moved(corr)
    rel = relative_pose(believed, geom.site)
    g_site = goal_increment(rel, geom, params)
    gw = rotation(geom.site.slant) @ g_site[:2]
    goal = np.array([gw[0], gw[1], g_site[2]])
    rows = _rows_world(est, believed.theta) if contact else np.zeros((0, 3))
    delta = least_resistance_direction(goal, rows, params.relief, params.length)
    done = rel.y <= -geom.site.depth + params.depth_tol
    return PlanStep(delta, corr, goal, rows, bool(done))


# -- the quasi-static world -------------------------------------------------------
def _contact_rows(pairs, theta: float):
    R = rotation(theta)
    out = []
    for c in pairs:
        n, r = R @ c.normal, R @ c.point
        t = np.array([-n[1], n[0]])
        out.append((np.array([n[0], n[1], cross2(r, n)]), np.array([t[0], t[1], cross2(r, t)]), c))
    return out


def quasi_static_step(pose: Pose, command: Pose, geom: InsertionGeometry,
                      stiffness: tuple[float, float] = (2000.0, 200.0)) -> tuple[Pose, list[Contact], np.ndarray]:
    """The object's equilibrium pose when the compliance's rest pose moves to
    ``command`` (world), with rigid Coulomb contact; returns ``(pose, contacts,
    wrench)``, the wrench in object axes about the sensor point (what the wrist
    sensor reads, :mod:`design.contact.wrench`)."""
    K = np.diag([stiffness[0], stiffness[0], stiffness[1]])
    X = pose.array
    d0 = command.array - X
    reach = float(np.hypot(d0[0], d0[1]) + geom.obj.length * abs(d0[2]) + 1e-4)
    pairs = detect_contacts(pose, geom, tol=1e-7, lookahead=reach, max_penetration=2e-5)
    pairs = sorted(pairs, key=lambda c: c.gap)[:3]
    rows = _contact_rows(pairs, pose.theta)
    mu = geom.mu
    best = None
    for modes in _modes_in_preference(len(rows)):
        nunk = 3 + sum(2 if m == 1 else 1 for m in modes if m)
        A = np.zeros((nunk, nunk))
        b = np.zeros(nunk)
        A[:3, :3] = K
        b[:3] = K @ d0
        col, r_i = 3, 3
        layout = []
        for (N, T, c), m in zip(rows, modes):
            if not m:
                layout.append(None)
                continue
            if m == 1:
                A[:3, col] = -N
                A[:3, col + 1] = -T
                A[r_i, :3] = N
                b[r_i] = -c.gap
                A[r_i + 1, :3] = T
                layout.append((m, col))
                col += 2
                r_i += 2
            else:
                sgn = 1.0 if m == 2 else -1.0
                A[:3, col] = -(N - sgn * mu * T)
                A[r_i, :3] = N
                b[r_i] = -c.gap
                layout.append((m, col))
                col += 1
                r_i += 1
        sol = np.linalg.lstsq(A, b, rcond=None)[0]
        if np.linalg.norm(A @ sol - b) > 1e-9 * (1 + np.linalg.norm(b)):
            continue
        dX = sol[:3]
        ok = True
        forces = []
        for (N, T, c), lay in zip(rows, layout):
            if lay is None:
                ok &= bool(c.gap + N @ dX >= -1e-9)
                continue
            m, k = lay
            fn = sol[k]
            ft = sol[k + 1] if m == 1 else (-mu * fn if m == 2 else mu * fn)
            v = float(T @ dX)
            ok &= bool(fn >= -1e-9)
            if m == 1:
                ok &= bool(abs(ft) <= mu * fn + 1e-9)
            else:
                ok &= bool((v >= -1e-12) if m == 2 else (v <= 1e-12))
            forces.append(c.with_forces(max(fn, 0.0), ft))
        if not ok:
            continue
        best = (dX, forces)
        break
    if best is None:
        raise ContactError("quasi-static step: no consistent contact mode (wedged beyond the friction model)")
    new = pose.moved(best[0])
    return new, best[1], forward_wrench(best[1], geom.obj)


@functools.lru_cache(maxsize=8)
def _modes_in_preference(n: int) -> tuple[tuple[int, ...], ...]:
    """Every mode of ``n`` contacts (per contact 0 off, 1 stick, 2 slide +, 3 slide -) in the
    order of preference: fewest active contacts, then fewest sliding, then enumeration order (the
    first consistent one is the step's mode)."""
    modes = list(itertools.product(range(4), repeat=n))
    return tuple(sorted(modes, key=lambda m: (sum(1 for x in m if x), sum(1 for x in m if x >= 2))))


# -- insertion runs ---------------------------------------------------------------
@dataclass(frozen=True)
class QuasiStaticRun:
    """One quasi-static insertion: ``success``, ``steps``, ``peak_force`` (N, largest
    resultant contact force), final depth of the end face below the mouth (m),
    the estimated states' counts and how often the estimate matched the truth."""

    success: bool
    steps: int
    peak_force: float
    depth: float
    states: dict
    state_agreement: float
    reason: str = ""


def simulate_insertion(geom: InsertionGeometry, offset: float, tilt: float, *,
                       pose_error: Sequence[float] = (0.0, 0.0, 0.0), noise: NoiseModel | None = None,
                       rng: np.random.Generator | None = None, params: PlannerParams | None = None,
                       planner: str = "least_resistance", start_height: float = 3e-3,
                       pose_sigma: Sequence[float] = (2e-3, 2e-3, math.radians(1.0))) -> QuasiStaticRun:
    """Quasi-static insertion from first approach to full depth.

    The object starts ``start_height`` above the mouth, ``offset`` (m) across the slot
    axis and tilted by ``tilt`` (rad) from it.  The robot believes its pose with a
    constant error ``pose_error`` (world dx, dy, dtheta: the site's location known
    only roughly).  Each step: the sensor wrench (+ noise) -> estimate ->
    :func:`planner_step` -> the compliance's rest pose is moved by the increment
    from the current pose -> :func:`quasi_static_step`.  ``planner="blind"`` is the
    baseline: the goal increment with no estimation, accumulated into the command.
    """
    params = params or PlannerParams()
    noise = noise or NoiseModel(0.0)
    rng = rng or np.random.default_rng(0)
    if geom.clearance <= 0:
        raise ContactError(f"object width {geom.obj.width:g} m >= slot width {geom.site.width:g} m: "
                           "it cannot be inserted")
    if planner not in ("least_resistance", "blind"):
        raise ContactError(f"planner must be 'least_resistance' or 'blind' (got {planner!r})")
    pe = np.asarray(pose_error, dtype=float)
    X = world_pose(Pose(offset, start_height, tilt), geom.site)
    cmd = X
    corr = np.zeros(3)
    counts: dict[str, int] = {}
    agree = n_est = 0
    peak = 0.0
    wrench = np.zeros(3)
    contacts: list[Contact] = []
    reason = "step budget exhausted"
    sig = noise.sigmas if noise.force_sigma > 0 else np.zeros(3)
    for k in range(params.max_steps):
        rel_true = relative_pose(X, geom.site)
        if rel_true.y <= -geom.site.depth + params.depth_tol:
            return QuasiStaticRun(True, k, peak, -rel_true.y, counts, agree / max(n_est, 1), "full depth")
        raw = X.moved(pe)
        if planner == "blind":
            rel = relative_pose(raw, geom.site)
            g = goal_increment(rel, geom, params)
            gw = rotation(geom.site.slant) @ g[:2]
            cmd = cmd.moved([gw[0], gw[1], g[2]])
        else:
            w_meas = wrench + rng.normal(0.0, 1.0, 3) * sig
            try:
                est = estimate_contact(w_meas, raw.moved(corr), geom, noise=noise, pose_sigma=pose_sigma)
            except InfeasibleWrenchError:
                est = None
            if est is not None:
                truth, _ = classify_contacts(detect_contacts(X, geom, tol=1e-6)) if contacts else (ContactState.NONE, "")
                counts[est.state.name] = counts.get(est.state.name, 0) + 1
                n_est += 1
                agree += int(truth == est.state)
                step = planner_step(est, raw, corr, geom, params)
                corr = step.correction
                delta = step.delta
            else:
                delta = np.array([0.0, 0.0, 0.0])
            cmd = X.moved(delta)
        try:
            X, contacts, wrench = quasi_static_step(X, cmd, geom, params.stiffness)
        except ContactError as e:
            reason = str(e)
            break
        f = float(np.hypot(*sum((c.force for c in contacts), np.zeros(2))))
        peak = max(peak, f)
        if f > params.force_limit:
            reason = f"contact force {f:.3g} N above the limit {params.force_limit:g} N"
            break
    rel_true = relative_pose(X, geom.site)
    ok = rel_true.y <= -geom.site.depth + params.depth_tol
    return QuasiStaticRun(bool(ok), k + 1, peak, -rel_true.y, counts, agree / max(n_est, 1),
                        "full depth" if ok else reason)


@dataclass(frozen=True)
class InsertionStudy:
    """Many insertions: ``success_rate``, ``peak_force`` statistics (N) over the runs,
    steps, and the grid of initial offsets (m) and tilts (rad)."""

    success_rate: float
    runs: int
    peak_force_max: float
    peak_force_median: float
    mean_steps: float
    state_agreement: float
    offsets: list[float]
    tilts: list[float]
    successes: list[bool] = field(default_factory=list)
    peaks: list[float] = field(default_factory=list)
    planner: str = "least_resistance"


def insertion_study(geom: InsertionGeometry, *, runs: int = 50, max_offset: float | None = None,
                    max_tilt: float = math.radians(3.0), pose_sigma_true: Sequence[float] = (2e-3, 2e-3, 0.0),
                    noise: NoiseModel | None = None, seed: int = 5, params: PlannerParams | None = None,
                    planner: str = "least_resistance") -> InsertionStudy:
    """Insertions from ``runs`` seeded random initial offsets (uniform within
    ``±max_offset``, default the object's width) and tilts (``±max_tilt``), with a
    random constant pose error (Gaussian, ``pose_sigma_true``) per run."""
    rng = np.random.default_rng(seed)
    max_offset = geom.obj.width if max_offset is None else max_offset
    offs = rng.uniform(-max_offset, max_offset, runs)
    tilts = rng.uniform(-max_tilt, max_tilt, runs)
    errs = rng.normal(0.0, 1.0, (runs, 3)) * np.asarray(pose_sigma_true)
    succ, peaks, steps, agr = [], [], [], []
    for i in range(runs):
        r = simulate_insertion(geom, float(offs[i]), float(tilts[i]), pose_error=errs[i], noise=noise,
                               rng=np.random.default_rng(seed + 1000 + i), params=params, planner=planner)
        succ.append(r.success)
        peaks.append(r.peak_force)
        steps.append(r.steps)
        agr.append(r.state_agreement)
    return InsertionStudy(float(np.mean(succ)), runs, float(np.max(peaks)), float(np.median(peaks)),
                          float(np.mean(steps)), float(np.mean(agr)), offs.tolist(), tilts.tolist(),
                          succ, peaks, planner)
