"""The certified loops: the exact linearisation of the simulator's sampled period map.

A certificate's loop at a grid point (joint angles ``theta``, payload ``m``) is the Jacobian
``A = dF/dd`` of one control period ``F`` of the simulator's sampled closed loop (paper Eqs. 2, 16:
``measure``, ``controller_step`` and ``plant_step`` of :mod:`design.simulation.period_map`, the
Functions every simulation runs) about its equilibrium there, over the dynamic state ``d = (x, c)``
(plant and controller). Nothing of the loop is written a second time: the sensor chain, the delay
line, the attitude predictor, the angular-acceleration estimator, the PID, the gravity
compensation, the DDC and the torque limits are the simulator's own, and so is its integration
(RK4 sub-steps of the held torque).

- ``prescribed``: the vehicle at rest, prescribed (Table 2's experiment with zero amplitude); the
  equilibrium is the arm at rest at ``theta`` with the set-point ``theta``.
- ``free``: the compliant vehicle on its suspension; the equilibrium (the vehicle sags and tilts
  under the arm's weight, the integral holds what the gravity compensation misses) is found by
  Newton's method on ``d = F(d)`` (:meth:`design.simulation.Simulator.equilibrium`) from the
  static equilibrium of :func:`design.stability.grid.evaluate_grid`; its residual is a check.

One loop per structure and vehicle mode serves every payload of the grid and every robot of that
structure: the plant takes the payload mass as a run-time parameter (``H``, ``C``, ``G`` are affine
in the tip's point mass), and the robot's physical numbers (masses, inertias, lengths, mount,
gravity, suspension) as another (:mod:`linmodel.parametric_dynamics`), so that a sweep's variants
share one derivation. The
encoder's quantiser is off (``floor`` has derivative zero); inside the torque limits the torque
passes through.

:func:`broken_loop` opens the loop at the plant input (the joint torques the plant receives) for
gain and phase margins.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Literal, Sequence

import numpy as np
from scipy.sparse.csgraph import connected_components

import linmodel
from linmodel import N_VEHICLE, Layout

from ..simulation import BaseMotion, SimulationOptions, simulator
from ..simulation.parameters import parameter_vector
from ..simulation.shared import structure_of
from ..simulation.simulator import Simulator
from ..zmp.shared import dynamics_of
from .grid import GridData

__all__ = ["LoopOptions", "PeriodLoop", "period_loop", "broken_loop", "holding_beyond_limits", "loop_simulator",
           "check_loop_step", "prepare_loops", "SUBSTEPS",
           "EQUILIBRIUM_STEP_TOL", "coupled_blocks",
           "ddc_loop_gain"]

#: RK4 sub-steps per control period of the certified loop (the simulator's default).
SUBSTEPS = 2
#: The closed loop's equilibrium: Newton stops when ``max |F(d) - d|`` and its step are below this
#: (the state's units: rad, m, N m, ...).
EQUILIBRIUM_STEP_TOL = 1e-9


@dataclass(frozen=True)
class LoopOptions:
    """What the linearised loop runs (the simulator's run-time options).

    Attributes
    ----------
    ddc : True or ``"reaction"`` (the package's DDC: reaction-aware on a free vehicle),
        ``"naive"`` (Eq. 16 with the measured acceleration as it is), False or ``"off"``.
    model_payload : payload mass [kg] of the DDC's internal model; None = the true payload at
        each grid point (exact model). Gravity compensation uses the robot's own model (the true
        payload), as in the simulator.
    gravity : ``"measured"`` (Eq. 16's G at the measured attitude) or ``"nominal"``.
    ideal_sensors : None = ``robot.sensors.ideal``.
    kp, kd, ki : gain overrides (per joint); None = ``robot.controller``.
    derivative_filter_s : override of ``robot.controller.derivative_filter_s`` [s].
    bias : the sensors' biases (``robot.sensors``) shift the equilibrium the loop is linearised
        about, as in the simulator; False: without them.
    """

    ddc: bool | str = True
    model_payload: float | None = None
    gravity: Literal["measured", "nominal"] = "measured"
    ideal_sensors: bool | None = None
    kp: tuple[float, ...] | None = None
    kd: tuple[float, ...] | None = None
    ki: tuple[float, ...] | None = None
    derivative_filter_s: float | None = None
    bias: bool = True

    def simulation_options(self) -> SimulationOptions:
        """The simulator's options of this loop: quantiser off, no noise."""
        return SimulationOptions(ddc=self.ddc, ideal=self.ideal_sensors, gravity_attitude=self.gravity,
                                 noise=0.0, quantise=False, bias=self.bias)


@dataclass(frozen=True, eq=False)
class PeriodLoop:
    """The period map's Jacobian at every grid point and the pieces to open it.

    ``A`` (K, nd, nd) the closed loop (``d = (x, c)`` laid out as ``layout``); ``measure``,
    ``controller``, ``plant`` the three Functions' Jacobians (K, rows, cols): ``d m / d (x,
    tau_prev)``, ``d c_next / d (c, m)``, ``d x_next / d (x, tau)``; ``X`` (nX, K) the equilibria,
    ``residual`` (K,) their ``max |F(d) - d|``, ``converged`` (K,); ``Ts`` [s]; ``kind``
    ("prescribed" or "free"); ``n`` joints; ``taup`` the slice of the torque in ``c``;
    ``beyond_limits`` (K,) the points where gravity asks more of a joint than its torque limit
    (:func:`holding_beyond_limits`: no equilibrium, Newton not run, linearised at rest).
    """

    A: np.ndarray
    measure: np.ndarray
    controller: np.ndarray
    plant: np.ndarray
    layout: Layout
    X: np.ndarray
    residual: np.ndarray
    converged: np.ndarray
    Ts: float
    kind: str
    n: int
    taup: slice
    beyond_limits: np.ndarray | None = None

    @property
    def states(self) -> tuple[str, ...]:
        """The name of every state of ``d``: ``part[i]``."""
        return tuple(f"{name}[{i}]" for name, size in self.layout.parts for i in range(size))


def loop_simulator(robot: linmodel.Robot, vehicle: str, shared: bool = False) -> Simulator:
    """The simulator whose period map a certificate linearises: payload, gains and the robot's
    physical numbers as run-time parameters, so that robots differing only in those share one
    build (:func:`design.simulation.shared.structure_of`); no JIT for the step (its Jacobian Functions are compiled where a
    grid is large). On a free vehicle ``robot``'s own RK4 step is checked
    (:func:`linmodel.check_rk4_step`, without payload: the fastest modes; ``shared``: on the
    robot's view of the structure's symbolic model)."""
    if vehicle == "free":
        check_loop_step(robot, shared)
    return _loop_simulator(structure_of(robot), vehicle)


def prepare_loops(robot: linmodel.Robot, compiled: bool = False) -> None:
    """Build now the certified loops' Functions of ``robot``'s structure (both vehicle modes: the
    plain Jacobian, or with ``compiled`` the C code of the Jacobian and of the step): a process
    that forks workers builds them once for all of them."""
    for vehicle in ("prescribed", "free"):
        sim = loop_simulator(robot, vehicle)
        period = sim._period_map()
        if compiled:
            period._batch(1, True)
            sim._batch_of("step_c", 1)
        else:
            period._jacobian_parts(store=False)


def check_loop_step(robot: linmodel.Robot, shared: bool = False) -> None:
    """:class:`linmodel.RobotConfigError` where the certified loop's :data:`SUBSTEPS` RK4 steps a
    period cannot resolve ``robot``'s suspension on a free vehicle (without payload: the fastest
    modes; :func:`linmodel.check_rk4_step`). ``shared``: on the robot's view of its structure's
    symbolic model (:func:`design.zmp.dynamics_of`)."""
    _check_step(robot.with_payload(0.0), shared)


@lru_cache(maxsize=64)
def _check_step(robot: linmodel.Robot, shared: bool) -> None:
    linmodel.check_rk4_step(dynamics_of(robot, shared), SUBSTEPS, "the certificate's RK4 substeps", True)


@lru_cache(maxsize=16)
def _loop_simulator(robot: linmodel.Robot, vehicle: str) -> Simulator:
    return simulator(robot, vehicle, True, SUBSTEPS, jit=False, geometry_parameter=True)


def _parameters(sim: Simulator, robot: linmodel.Robot, data: GridData, opts: LoopOptions) -> np.ndarray:
    """The run-time parameters (nP, K) of ``robot``'s loop at every grid point: set-point = the
    pose, the plant's (and the exact model's) payload = the point's, gain overrides."""
    grid = data.grid
    P0 = parameter_vector(robot, sim.vehicle, True, sim.dt, BaseMotion(), opts.simulation_options(), geometric=True)
    P = np.repeat(P0[:, None], grid.size, axis=1)
    sl = sim.parameters.slices
    P[sl["thd"]] = grid.joints.T
    P[sl["payload"]] = grid.masses
    P[sl["m_model"]] = grid.masses if opts.model_payload is None else float(opts.model_payload)
    for name in ("kp", "kd", "ki"):
        value = getattr(opts, name)
        if value is not None:
            P[sl[name]] = np.asarray(value, float)[:, None]
    if opts.derivative_filter_s is not None:
        P[sl["tauf"]] = float(opts.derivative_filter_s)
    return P


def period_loop(robot: linmodel.Robot, data: GridData, vehicle: str = "prescribed",
                opts: LoopOptions = LoopOptions(), compiled: bool | None = None) -> PeriodLoop:
    """The simulator's sampled loop of ``robot`` on a ``vehicle`` ("prescribed" or "free"),
    linearised exactly about its equilibrium at every point of ``data.grid`` (module docstring):
    the Jacobian of Newton's last step at each point, evaluated at most
    :data:`EQUILIBRIUM_STEP_TOL` from the equilibrium it returns (as close as that equilibrium is
    known).
    ``compiled``: evaluate the Jacobians through C (None: where
    :func:`design.stability.cost.compile_worth_it`, a large grid of a robot whose Jacobian
    compiles in seconds)."""
    sim = loop_simulator(robot, vehicle, data.shared)
    if compiled is None:
        from .cost import compile_worth_it
        compiled = compile_worth_it(robot, data.grid.size)
    P = _parameters(sim, robot, data, opts)
    q = np.zeros((sim.nq, data.grid.size))
    q[3:] = data.grid.joints.T
    if vehicle == "free":
        q = data.q_eq.T.copy()
    beyond = holding_beyond_limits(robot, data, vehicle)
    eq = sim.equilibrium(q, P, tol=EQUILIBRIUM_STEP_TOL, compiled=compiled, no_fixed_point=beyond)
    st = sim.state.split(eq.X)
    period = sim._period_map()
    parts = eq.jacobian
    if parts is None:
        parts = period.jacobian_parts(st["x"], st["c"], P, 0.0, compiled)
    A = period.compose(parts)
    return PeriodLoop(A=A, measure=parts.measure, controller=parts.controller, plant=parts.plant,
                      layout=period.dynamic, X=eq.X, residual=eq.residual, converged=eq.converged,
                      Ts=sim.dt, kind=vehicle, n=robot.n, taup=sim.controller_state.slices["taup"],
                      beyond_limits=beyond)


def holding_beyond_limits(robot: linmodel.Robot, data: GridData, vehicle: str) -> np.ndarray:
    """(K,) the grid points where the torque that holds the arm still, ``|G_arm|`` (Eq. 5) with
    the vehicle at rest (``prescribed``) or at its static equilibrium (``free``), exceeds a
    joint's ``actuators.torque_limit``: the saturated loop has no fixed point there (the arm
    sags and the integral winds up), so Newton's method would only grind."""
    lim = robot.actuators.torque_limit
    G = data.G_eq if vehicle == "free" else data.G_rest
    if lim is None:
        return np.zeros(data.grid.size, dtype=bool)
    return (np.abs(G[:, N_VEHICLE:]) > np.asarray(lim, float)).any(axis=1)


def broken_loop(loop: PeriodLoop, k: int, joints: Sequence[int] | None = None) -> tuple[np.ndarray, ...]:
    """The loop at grid point ``k`` opened at the plant input of ``joints`` (default all), the
    others closed: ``(A, B, C, D)`` of ``L = -y / v`` (negative-feedback convention of
    ``control.stability_margins``; ``v`` the torque the plant receives on those joints, ``y`` the
    torque the controller commands there).

    States ``(x, c, u_prev)``: ``u_prev`` the torque the plant received over the last period, which
    the accelerometer of a free vehicle reads (the controller's own ``c["taup"]`` is what it
    commanded). Closing ``v = y`` gives the loop :attr:`PeriodLoop.A` (plus ``n`` copies of the
    held torque, eigenvalues 0).
    """
    n, nx, nc = loop.n, loop.plant.shape[1], loop.controller.shape[1]
    Mx, Mt = loop.measure[k][:, :nx], loop.measure[k][:, nx:]
    Cc, Cm = loop.controller[k][:, :nc], loop.controller[k][:, nc:]
    Px, Pu = loop.plant[k][:, :nx], loop.plant[k][:, nx:]
    tp = loop.taup
    Kx, Kc, Ku = (Cm @ Mx)[tp], Cc[tp], (Cm @ Mt)[tp]           # tau_cmd = Kx x + Kc c + Ku u_prev
    js = list(range(n)) if joints is None else [int(j) for j in joints]
    E = np.zeros((n, len(js)))
    E[js, range(len(js))] = 1.0
    S = np.eye(n) - E @ E.T                                     # u = S tau_cmd + E v
    K = np.hstack([Kx, Kc, Ku])
    A = np.vstack([np.hstack([Px, np.zeros((nx, nc + n))]) + Pu @ S @ K,
                   np.hstack([Cm @ Mx, Cc, Cm @ Mt]),
                   S @ K])
    B = np.vstack([Pu @ E, np.zeros((nc, len(js))), E])
    C = -E.T @ K
    return _reduced(A, B, C, np.zeros((len(js), len(js))))


def _reduced(A, B, C, D) -> tuple[np.ndarray, ...]:
    """The states both reachable from ``B`` and seen by ``C`` through ``A``'s structure (the others
    do not change the transfer function: the sensor chain of a prescribed vehicle's motion)."""
    pattern = np.abs(A) > 0
    fwd = _closure(pattern, np.abs(B).sum(axis=1) > 0)
    back = _closure(pattern.T, np.abs(C).sum(axis=0) > 0)
    keep = fwd & back
    return A[np.ix_(keep, keep)], B[keep], C[:, keep], D


def _closure(pattern: np.ndarray, start: np.ndarray) -> np.ndarray:
    """The states reachable from ``start`` along ``pattern[i, j]`` (j feeds i)."""
    seen = start.copy()
    frontier = start.copy()
    while frontier.any():
        new = pattern[:, frontier].any(axis=1) & ~seen
        seen |= new
        frontier = new
    return seen


def coupled_blocks(A: np.ndarray, tol: float = 0.0) -> list[np.ndarray]:
    """The strongly connected blocks of the loops' structure (union over the stack ``A`` (K, n,
    n)) whose entries vary over the stack by more than ``tol``: the parts of the loop that change
    with the pose and payload (the arm's); ordered with the largest first. The eigenvalues of a
    block-triangular ``A`` are those of its diagonal blocks."""
    pattern = (np.abs(A) > 0).any(axis=0)
    count, label = connected_components(pattern, directed=True, connection="strong")
    spread = np.ptp(A, axis=0)
    blocks = []
    for b in range(count):
        idx = np.flatnonzero(label == b)
        if spread[np.ix_(idx, idx)].max() > tol:
            blocks.append(idx)
    return sorted(blocks, key=len, reverse=True)



def ddc_loop_gain(data: GridData, model_H: np.ndarray | None = None) -> np.ndarray:
    """Spectral radius of the per-sample DDC self-loop ``-F_v^model (H^-1)_va`` at every grid point
    (a closed form, the reason the package's DDC on a free vehicle is reaction-aware).

    The naive law feeds ``F_v dd_meas`` into the torque, and the torque's reaction accelerates the
    vehicle by ``(H^-1)_va tau``: per sample the measured acceleration maps to itself through
    ``-F_v (H^-1)_va``. ``H`` is the true inertia at the free vehicle's equilibrium
    (``data.H_eq``), ``F_v^model = model_H[:, 3:, :3]`` (default the true model). With an exact
    model the eigenvalues are ``lambda / (1 - lambda)``, ``lambda = eig(H_vv^-1 F_v^T H_M^-1
    F_v)`` (in [0, 1) since H > 0). Above 1 the loop amplifies itself every sample, and a delayed
    (causal) measurement of the acceleration makes the coupled loop diverge.
    """
    nv = N_VEHICLE
    H = data.H_eq
    Hm = H if model_H is None else model_H
    Hinv = np.linalg.inv(H)
    G = -Hm[:, nv:, :nv] @ Hinv[:, :nv, nv:]
    return np.abs(np.linalg.eigvals(G)).max(axis=1)
