"""The pose x payload set a stability certificate covers, and the model data on it.

A certificate (:mod:`design.stability`) holds on a *box*: every joint angle within
``pose_halfwidth`` of the nominal pose (``robot.nominal_joints``), the payload mass in
``[payload_min, payload_max]``. :func:`certification_grid` samples the box with
``n_per_axis`` points on each joint axis and on the payload axis (linspace, end points
included; one point = the centre, for the payload the upper end), so the grid has
``n_per_axis ** n_joints * n_payloads`` points; its corners are the box's vertices
(used by the robust LMI of :mod:`design.stability.lmi`).

:func:`evaluate_grid` evaluates, at every grid point and in batches
(``casadi.Function.map`` over the poses, one derivation of the robot per payload value:
``linmodel.derive`` takes 20 ms), the pieces every linearisation below needs:

- ``H`` (nq x nq, Eq. 3) and ``dG/dq`` (nq x nq, the Jacobian of Eq. 5's G) with the
  vehicle at rest (``q = [0, 0, 0, theta]``): the prescribed-motion loop;
- the same at the *equilibrium* of the free vehicle on its suspension (the arm's weight
  tilts it): ``r(q_v) = K q_v - [0, M g, 0] + G_v(q_v, theta) = 0`` solved by Newton's method
  (Jacobian ``K + dG_v/dq_v``) from the undeflected vehicle, for the coupled loop. Each
  point's residual is kept; a point whose residual stays above :data:`EQUILIBRIUM_TOL`
  (relative to the weight ``M g``) after :data:`NEWTON_ITERATIONS` has no equilibrium that
  the certificate can stand on (a soft suspension the arm's weight tips over).

Everything is evaluated from the CasADi functions of :func:`linmodel.derive`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Sequence

import casadi as ca
import numpy as np

import linmodel
from linmodel.dynamics import N_VEHICLE
from linmodel.parametric_dynamics import parameter_inputs, shared_parts

from ..zmp.shared import dynamics_of

__all__ = ["CertificationGrid", "certification_grid", "GridData", "evaluate_grid", "grid_points",
           "default_points_per_axis", "DEFAULT_GRID", "DEFAULT_MAX_POINTS", "MAX_GRID_POINTS", "DEFAULT_POSE_HALFWIDTH", "EQUILIBRIUM_TOL", "NEWTON_ITERATIONS"]

#: Newton's method stops when max |r| <= EQUILIBRIUM_TOL * M g (r in N and N m).
EQUILIBRIUM_TOL = 1e-10
NEWTON_ITERATIONS = 30

#: Points per axis of the default grid: 6 ** 3 poses x 6 payloads = 1,296 points (3 links).
DEFAULT_GRID = 6
#: The default grid for more links is coarser, so that it holds at most this many points.
DEFAULT_MAX_POINTS = 5_000
#: No grid larger than this is built: its loops would need gigabytes (memory grows with
#: points x states^2, and the states with the links).
MAX_GRID_POINTS = 20_000


def grid_points(n_links: int, n_per_axis: int) -> int:
    """Points of a grid with ``n_per_axis`` points on each joint axis and on the payload axis."""
    return int(n_per_axis) ** (int(n_links) + 1)


def default_points_per_axis(n_links: int) -> int:
    """:data:`DEFAULT_GRID`, or fewer points per axis (at least 2) for a robot with many links,
    so that the default grid holds at most :data:`DEFAULT_MAX_POINTS` points."""
    g = DEFAULT_GRID
    while g > 2 and grid_points(n_links, g) > DEFAULT_MAX_POINTS:
        g -= 1
    return g
#: Default half-width of the pose box about the nominal pose [rad] (15 deg).
DEFAULT_POSE_HALFWIDTH = np.deg2rad(15.0)


@dataclass(frozen=True, eq=False)
class CertificationGrid:
    """A grid over the pose x payload box.

    Attributes
    ----------
    nominal : (n,) centre of the pose box [rad].
    pose_halfwidth : half-width of the box on every joint [rad].
    payload_range : (min, max) payload mass [kg].
    n_per_axis : points per axis.
    poses : (P, n) joint angles [rad]; payloads : (M,) [kg].
    joints : (N, n) and masses : (N,) the points, N = P * M (payload-major order:
        all poses at payloads[0], then at payloads[1], ...).
    """

    nominal: np.ndarray
    pose_halfwidth: float
    payload_range: tuple[float, float]
    n_per_axis: int
    poses: np.ndarray
    payloads: np.ndarray
    joints: np.ndarray = field(repr=False)
    masses: np.ndarray = field(repr=False)

    @property
    def size(self) -> int:
        return int(self.masses.size)

    def vertex_mask(self) -> np.ndarray:
        """Boolean (N,) mask of the grid points that are vertices of the box."""
        lo, hi = self.nominal - self.pose_halfwidth, self.nominal + self.pose_halfwidth
        at_corner = np.all(np.isclose(self.joints, lo) | np.isclose(self.joints, hi), axis=1)
        pm = self.payload_range
        at_mass = np.isclose(self.masses, pm[0]) | np.isclose(self.masses, pm[1])
        if self.pose_halfwidth == 0:
            at_corner = np.ones_like(at_corner)
        return at_corner & at_mass

    def nominal_mask(self) -> np.ndarray:
        """(N,) mask of the points nearest to the nominal pose (one per payload value)."""
        d = np.abs(self.joints - self.nominal).max(axis=1)
        return np.isclose(d, d.min())

    def describe(self) -> dict:
        """A JSON-ready description (degrees at this edge, SI otherwise)."""
        return {"points": self.size, "points_per_axis": self.n_per_axis,
                "poses": int(self.poses.shape[0]), "payloads_kg": self.payloads.tolist(),
                "nominal_joints_deg": np.rad2deg(self.nominal).tolist(),
                "pose_halfwidth_deg": float(np.rad2deg(self.pose_halfwidth)),
                "payload_range_kg": list(self.payload_range)}


def certification_grid(robot: linmodel.Robot, n_per_axis: int = DEFAULT_GRID,
                       payload_range: Sequence[float] | None = None,
                       pose_halfwidth: float = DEFAULT_POSE_HALFWIDTH) -> CertificationGrid:
    """The grid over ``nominal +- pose_halfwidth`` (every joint) x ``payload_range``.

    Parameters
    ----------
    robot : the robot (its ``nominal_joints`` are the box centre).
    n_per_axis : points per axis (>= 1).
    payload_range : (min, max) [kg]; default ``(0, robot.payload.mass)``.
    pose_halfwidth : [rad], >= 0.
    """
    n_per_axis = int(n_per_axis)
    if n_per_axis < 1:
        raise ValueError(f"n_per_axis must be >= 1 (got {n_per_axis})")
    if grid_points(robot.n, n_per_axis) > MAX_GRID_POINTS:
        raise ValueError(f"a grid of {n_per_axis} points per axis on {robot.n} joints and the payload has "
                         f"{grid_points(robot.n, n_per_axis):,} points, more than {MAX_GRID_POINTS:,}")
    lo, hi = (0.0, robot.payload.mass) if payload_range is None else map(float, payload_range)
    if not (0 <= lo <= hi):
        raise ValueError(f"payload_range must satisfy 0 <= min <= max (got [{lo}, {hi}])")
    if pose_halfwidth < 0:
        raise ValueError(f"pose_halfwidth must be >= 0 (got {pose_halfwidth})")
    nom = robot.nominal_joints
    n = robot.n
    axis = (np.array([0.0]) if n_per_axis == 1 or pose_halfwidth == 0
            else np.linspace(-pose_halfwidth, pose_halfwidth, n_per_axis))
    mesh = np.meshgrid(*([axis] * n), indexing="ij")
    poses = nom + np.stack([m.ravel() for m in mesh], axis=1)
    payloads = (np.array([hi]) if n_per_axis == 1 or hi == lo
                else np.linspace(lo, hi, n_per_axis))
    joints = np.tile(poses, (payloads.size, 1))
    masses = np.repeat(payloads, poses.shape[0])
    return CertificationGrid(nom, float(pose_halfwidth), (lo, hi), n_per_axis, poses, payloads,
                             joints, masses)


@lru_cache(maxsize=64)
def _batch_functions(model, N: int) -> ca.Function:
    q = ca.SX.sym("q", model.nq)
    H = model.H_fn(q)
    G = model.G_fn(q)
    f = ca.Function("lin_pieces", [q] + parameter_inputs(model),
                    [ca.densify(H), ca.densify(ca.jacobian(G, q)), ca.densify(G)])
    return f.map(N)


def _pieces(dyn, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """H, dG/dq, G at the rows of q (N x nq), batched. ``dyn``: a :class:`linmodel.Dynamics`, or a
    robot's view of a shared model (the batch Function is then the model's)."""
    N, nq = q.shape
    model, values = shared_parts(dyn)
    H, dG, G = _batch_functions(model, N)(q.T, *values)
    H = np.asarray(H.full()).reshape(nq, N, nq).transpose(1, 0, 2)      # [k, i, j]
    dG = np.asarray(dG.full()).reshape(nq, N, nq).transpose(1, 0, 2)
    return H, dG, np.asarray(G.full()).T


@dataclass(frozen=True, eq=False)
class GridData:
    """Model data at every grid point (arrays with a leading axis of N points).

    Attributes
    ----------
    grid : the grid.
    H_rest, dG_rest : (N, nq, nq) at ``q = [0, 0, 0, theta]``.
    q_eq : (N, nq) equilibrium of the free vehicle with the arm held at ``theta``.
    H_eq, dG_eq : (N, nq, nq) at ``q_eq``; G_eq : (N, nq) gravity there (``G_eq[:, 3:]`` the
        torques that hold the arm) [N, N m].
    eq_residual : max |K q_v - [0, M g, 0] + G_v(q_eq)| over the grid [N, N m].
    eq_residuals : (N,) that residual per point, relative to the weight ``M g``.
    eq_iterations : Newton iterations taken (the most over the grid).
    G_rest : (N, nq) gravity at ``q = [0, 0, 0, theta]`` [N, N m].
    K, D : suspension stiffness and damping on the vehicle coordinates (3 x 3).
    shared : evaluated on the robot's view of its structure's symbolic model
        (:func:`design.zmp.dynamics_of`); the checks built on these data do the same.
    """

    grid: CertificationGrid
    H_rest: np.ndarray
    dG_rest: np.ndarray
    q_eq: np.ndarray
    H_eq: np.ndarray
    dG_eq: np.ndarray
    eq_residual: float
    K: np.ndarray
    D: np.ndarray
    G_eq: np.ndarray
    eq_residuals: np.ndarray
    eq_iterations: int
    G_rest: np.ndarray
    shared: bool = False

    def dynamics(self, robot: linmodel.Robot, payload: float):
        """``robot``'s dynamics with ``payload`` [kg], the way these data were evaluated."""
        return dynamics_of(robot.with_payload(float(payload)), self.shared)

    @property
    def eq_converged(self) -> np.ndarray:
        """(N,) True where Newton's method found the equilibrium to :data:`EQUILIBRIUM_TOL`."""
        return self.eq_residuals <= EQUILIBRIUM_TOL


def evaluate_grid(robot: linmodel.Robot, grid: CertificationGrid, shared: bool = False) -> GridData:
    """Evaluate H and dG/dq at rest and at the free vehicle's equilibrium on every grid point.
    ``shared``: through the robot's view of its structure's symbolic model (:func:`design.zmp.
    dynamics_of`: no derivation of its own, for a sweep's many robots).

    One :func:`linmodel.derive` per payload value of the grid; the poses are evaluated in
    one batched call (``Function.map``) per payload and Newton iteration.
    """
    n, nv = robot.n, N_VEHICLE
    nq = n + nv
    N = grid.size
    H_rest, dG_rest = np.zeros((N, nq, nq)), np.zeros((N, nq, nq))
    H_eq, dG_eq, q_eq, G_eq = np.zeros((N, nq, nq)), np.zeros((N, nq, nq)), np.zeros((N, nq)), np.zeros((N, nq))
    G_rest = np.zeros((N, nq))
    rel = np.zeros(N)
    K, D = (np.asarray(m, float) for m in robot.vehicle.planar_matrices())
    P = grid.poses.shape[0]
    iterations = 0
    for j, m in enumerate(grid.payloads):
        sl = slice(j * P, (j + 1) * P)
        dyn = dynamics_of(robot.with_payload(float(m)), shared)
        q = np.zeros((P, nq))
        q[:, nv:] = grid.poses
        rest = _pieces(dyn, q)
        H_rest[sl], dG_rest[sl], G_rest[sl] = rest
        weight = dyn.robot.total_mass * robot.world.gravity
        q, pieces, rel[sl], its = _vehicle_equilibrium(dyn, q, K, weight, rest)   # from the undeflected vehicle
        H_eq[sl], dG_eq[sl], G_eq[sl] = pieces
        q_eq[sl] = q
        iterations = max(iterations, its)
    residual = float(np.max(rel * robot.total_mass * robot.world.gravity)) if N else 0.0
    return GridData(grid, H_rest, dG_rest, q_eq, H_eq, dG_eq, residual, K, D, G_eq, rel, iterations, G_rest,
                    shared)


def _vehicle_equilibrium(dyn: linmodel.Dynamics, q: np.ndarray, K: np.ndarray, weight: float, pieces):
    """Damped Newton's method on ``r(q_v) = K q_v - [0, W, 0] + G_v(q)`` for every row of ``q``
    (the arm's joints held): each step is halved until ``max|r|`` decreases (at most
    :data:`_HALVINGS` times), so a soft suspension cannot throw the iterate around the circle.
    Returns ``q``, the pieces (H, dG/dq, G) there, ``max|r| / W`` per row and the iterations taken."""
    nv = N_VEHICLE
    preload = np.array([0.0, weight, 0.0])

    def residual(qq, GG):
        return qq[:, :nv] @ K.T - preload + GG[:, :nv]

    H, dG, G = pieces
    r = residual(q, G)
    rel = np.abs(r).max(axis=1) / weight
    for it in range(NEWTON_ITERATIONS):
        todo = np.flatnonzero(rel > EQUILIBRIUM_TOL)
        if todo.size == 0:
            return q, (H, dG, G), rel, it
        with np.errstate(all="ignore"):
            step = np.linalg.solve(K + dG[todo, :nv, :nv], r[todo][..., None])[..., 0]
        step[~np.isfinite(step)] = 0.0
        scale = np.ones(todo.size)
        for _ in range(_HALVINGS):
            trial = q[todo].copy()
            trial[:, :nv] -= scale[:, None] * step
            Ht, dGt, Gt = _pieces(dyn, trial)
            rt = residual(trial, Gt)
            better = np.abs(rt).max(axis=1) / weight < rel[todo]
            if better.all():
                break
            scale[~better] *= 0.5
        q = q.copy()
        q[todo[better]] = trial[better]
        H, dG, G = H.copy(), dG.copy(), G.copy()
        H[todo[better]], dG[todo[better]], G[todo[better]] = Ht[better], dGt[better], Gt[better]
        r[todo[better]] = rt[better]
        rel[todo[better]] = np.abs(rt[better]).max(axis=1) / weight
        if not better.any():
            return q, (H, dG, G), rel, it + 1
    return q, (H, dG, G), rel, NEWTON_ITERATIONS


_HALVINGS = 30
