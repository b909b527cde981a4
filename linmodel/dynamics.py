"""Lagrangian dynamics of an n-link planar arm on a compliant vehicle (paper Eqs. 2-7).

Coordinates: ``q = [x_v, y_v, theta_v, theta_1..theta_n]`` (Eq. 7),
the vehicle CG position and rotation (zero at rest, CG at the world origin), then
the joint angles, ``theta_1`` from the vehicle x axis and ``theta_i`` relative to
link i-1. World y is up, gravity ``-g`` along y.

    H(q) qdd + C(q, qd) qd + G(q) = Q + S(q, qd) + J(q)^T F          (Eq. 2)

- ``H = sum_j m_j J_Lj^T J_Lj + I_j J_Aj^T J_Aj``                    (Eq. 3, 6)
- ``C_ij = sum_k Gamma_ijk qd_k``, Christoffel symbols of the first kind,
  ``Gamma_ijk = 1/2 (dH_ij/dq_k + dH_ik/dq_j - dH_jk/dq_i)``; computed as
  ``C = 1/2 (Hdot + d(H qd)/dq - d(H qd)/dq^T)`` so ``Hdot - 2C`` is skew-symmetric.
  (The paper's printed Eq. 4 is not the Christoffel form, and with it ``Hdot - 2C`` is not
  skew-symmetric.)
- ``G = dV_g/dq``, ``V_g = sum_j m_j g y_j``                          (Eq. 5)
- ``S = -K q_v - D qd_v + [0, M g, 0]`` on the vehicle rows: suspension spring,
  damper, and the static preload that carries the whole weight ``M g`` at
  ``y_v = 0`` (the arm's moment still tilts the vehicle).
- ``F`` acts *on* the robot at the tip, world frame: ``[F_x, F_y]`` or
  ``[F_x, F_y, M_z]``; ``J`` is the tip's position Jacobian with the last link's
  angular row appended for the moment.

Everything is built once as CasADi SX and wrapped in ``casadi.Function`` objects;
all numeric work in the package evaluates these (no second copy of the dynamics).
"""

from __future__ import annotations

from dataclasses import dataclass
import re
from functools import cached_property, lru_cache
from typing import Sequence

import casadi as ca
import numpy as np

from .buffered import evaluate_once
from .description import Robot

__all__ = ["Body", "Dynamics", "derive", "derived", "robot_value", "tip_wrench", "suspension_terms", "velocity_term", "N_VEHICLE"]

#: Number of vehicle coordinates at the front of q.
N_VEHICLE = 3


@dataclass(frozen=True)
class Body:
    """A rigid body of the model with its symbolic kinematics (SX in q)."""

    name: str
    mass: float
    inertia: float      # about its centre of mass [kg m^2]
    com: ca.SX          # 2x1 world position of the centre of mass [m]
    angle: ca.SX        # absolute rotation [rad]


def _unit(phi: ca.SX) -> ca.SX:
    return ca.vertcat(ca.cos(phi), ca.sin(phi))


class Dynamics:
    """The derived model of one robot: CasADi functions plus NumPy wrappers.

    Attributes
    ----------
    robot : the description it was derived from (never modified).
    n, nq : number of joints, number of coordinates (n + 3).
    q, qd : the SX symbols.
    bodies : vehicle, links and payload with symbolic COM position and angle.
    H_fn, C_fn, G_fn, S_fn, tip_fn, J_fn, fd_fn, HCG_fn, energy_fn : casadi.Function
        ``H(q)``, ``C(q, qd)``, ``G(q)``, ``S(q, qd)``, ``tip(q)`` (2x1),
        ``J(q)`` (3 x nq: x, y, last-link angle), ``fd(q, qd, Q, F3) -> qdd``,
        ``HCG(q, qd) -> (H, C qd, G)``, ``energy(q, qd) -> (T, V)``.
    """

    def __init__(self, robot: Robot):
        self.robot = robot
        n = self.n = robot.n
        nq = self.nq = n + N_VEHICLE
        q = self.q = ca.SX.sym("q", nq)
        qd = self.qd = ca.SX.sym("qd", nq)
        g = robot.world.gravity
        veh = robot.vehicle

        links = [(l.length, l.mass, l.inertia, l.com) for l in robot.links]
        bodies, H, G, Vg, Hqd, C, tip, phi = lagrangian_terms(
            q, qd, (veh.mass, veh.inertia, ca.DM(veh.mount)), links, robot.payload.mass, g)
        self.bodies: tuple[Body, ...] = tuple(bodies)
        K, D = veh.planar_matrices()
        self.K_suspension, self.D_suspension = K, D
        S, J, T, V = suspension_terms(q, qd, Hqd, Vg, tip, phi, ca.DM(K), ca.DM(D), robot.total_mass * g)
        # Kept for the Functions built on first use (HCG_fn, fd_fn, energy_fn, below).
        self._expr = {"H": H, "Hqd": Hqd, "G": G, "S": S, "J": J, "T": T, "V": V}

        fn = ca.Function
        self.H_fn = fn("H", [q], [H], ["q"], ["H"])
        self.C_fn = fn("C", [q, qd], [C], ["q", "qd"], ["C"])
        self.G_fn = fn("G", [q], [G], ["q"], ["G"])
        self.S_fn = fn("S", [q, qd], [S], ["q", "qd"], ["S"])
        self.tip_fn = fn("tip", [q], [tip], ["q"], ["p"])
        self.J_fn = fn("J", [q], [J], ["q"], ["J"])

    # -- Functions built on first use (derive stays fast; same results) -----
    @cached_property
    def _Cqd(self) -> ca.SX:
        # C(q, qd) qd of the Christoffel C above body by body, without forming the nq x nq matrix.
        return velocity_term(self.q, self.qd, self.bodies)

    @cached_property
    def HCG_fn(self) -> ca.Function:
        """``HCG(q, qd) -> (H, C qd, G)`` (casadi.Function)."""
        e = self._expr
        return ca.Function("HCG", [self.q, self.qd], [e["H"], self._Cqd, e["G"]],
                           ["q", "qd"], ["H", "Cqd", "G"])

    @cached_property
    def fd_fn(self) -> ca.Function:
        """``forward_dynamics(q, qd, Q, F3) -> qdd`` (Eq. 2 solved for qdd; casadi.Function)."""
        e = self._expr
        Q = ca.SX.sym("Q", self.nq)
        F = ca.SX.sym("F", 3)
        qdd = ca.solve(e["H"], Q + e["S"] + e["J"].T @ F - self._Cqd - e["G"])
        return ca.Function("forward_dynamics", [self.q, self.qd, Q, F], [qdd],
                           ["q", "qd", "Q", "F"], ["qdd"])

    @cached_property
    def energy_fn(self) -> ca.Function:
        """``energy(q, qd) -> (T, V)`` (casadi.Function)."""
        e = self._expr
        return ca.Function("energy", [self.q, self.qd], [e["T"], e["V"]], ["q", "qd"], ["T", "V"])

    # -- NumPy wrappers -----------------------------------------------------
    def H(self, q: Sequence[float]) -> np.ndarray:
        """Augmented inertia matrix (nq x nq) at q."""
        return self.H_fn(q).full()

    def C(self, q: Sequence[float], qd: Sequence[float]) -> np.ndarray:
        """Coriolis/centrifugal matrix (Christoffel), so that C(q, qd) qd is the velocity term."""
        return self.C_fn(q, qd).full()

    def G(self, q: Sequence[float]) -> np.ndarray:
        """Generalised gravity force (nq,)."""
        return self.G_fn(q).full().ravel()

    def suspension(self, q: Sequence[float], qd: Sequence[float]) -> np.ndarray:
        """Suspension spring, damper and preload forces S(q, qd) (nq,), zero on the joints."""
        return self.S_fn(q, qd).full().ravel()

    def tip(self, q: Sequence[float]) -> np.ndarray:
        """Payload (tip) position in the world frame [m], shape (2,)."""
        return evaluate_once(self.tip_fn, q)[0]      # without DM conversions: loops call it thousands of times

    def tip_jacobian(self, q: Sequence[float]) -> np.ndarray:
        """Tip position Jacobian d tip / d q, shape (2, nq)."""
        return self.J_fn(q).full()[:2]

    def forward_dynamics(self, q: Sequence[float], qd: Sequence[float], Q: Sequence[float],
                         tip_force: Sequence[float] | None = None) -> np.ndarray:
        """Accelerations qdd from Eq. 2.

        ``Q``: generalised forces, length nq, or length n (joint torques; zero on the vehicle).
        ``tip_force``: force on the robot at the tip, world frame, ``[F_x, F_y]`` or ``[F_x, F_y, M_z]``.
        """
        Q = np.asarray(Q, dtype=float).ravel()
        if Q.size == self.n:
            Q = np.concatenate([np.zeros(N_VEHICLE), Q])
        if Q.size != self.nq:
            raise ValueError(f"Q must have {self.n} (joint) or {self.nq} entries (got {Q.size})")
        return self.fd_fn(q, qd, Q, tip_wrench(tip_force)).full().ravel()

    def energy(self, q: Sequence[float], qd: Sequence[float]) -> tuple[float, float]:
        """Kinetic and potential energy (gravity + suspension spring - preload work) [J]."""
        T, V = self.energy_fn(q, qd)
        return float(T), float(V)

    def bind(self, geometry=None) -> "Dynamics":
        """Itself: the numbers are built in (the parametric form's :meth:`linmodel.parametric.
        ParametricDynamics.bind` takes them at run time)."""
        return self

    def rest_state(self, joints: Sequence[float] | None = None) -> np.ndarray:
        """q with the vehicle at its rest position and the arm at ``joints`` (default: nominal)."""
        return rest_state(self.robot, joints)

    # -- the interface shared with linmodel.parametric_dynamics.SymbolicDynamics ----------
    #: The run-time parameters of the Functions built on this model: none, the numbers are built in.
    parameters = ca.SX(0, 1)

    def value(self, key: str) -> float:
        """The robot's number at a robot-file key path (``"vehicle.cg_height"``,
        ``"actuators.torque_limit[0]"``); the symbolic form returns its symbol."""
        return robot_value(self.robot, key)

    def function(self, name: str, inputs: list, outputs: list, names_in: list[str] | None = None,
                 names_out: list[str] | None = None) -> ca.Function:
        """``casadi.Function(name, inputs, outputs)`` of expressions built on this model (the symbolic
        form adds its parameters as a last input and binds them)."""
        if names_in is None:
            return ca.Function(name, inputs, outputs)
        return ca.Function(name, inputs, outputs, names_in, names_out)


def rest_state(robot: Robot, joints: Sequence[float] | None = None) -> np.ndarray:
    """q of ``robot`` with the vehicle at its rest position and the arm at ``joints`` [rad]
    (default: its nominal pose)."""
    joints = robot.nominal_joints if joints is None else np.asarray(joints, dtype=float)
    return np.concatenate([np.zeros(N_VEHICLE), joints])


_KEY = re.compile(r"^([A-Za-z_][\w.]*?)(?:\[(\d+)\])?$")


def robot_value(robot: Robot, key: str) -> float:
    """The number of ``robot`` at a robot-file key path: attribute names joined by dots, an optional
    index (``"vehicle.footprint[1]"``); KeyError naming the key where there is none."""
    m = _KEY.match(key)
    try:
        obj = robot
        for part in m.group(1).split("."):
            obj = getattr(obj, part)
        if m.group(2) is not None:
            obj = obj[int(m.group(2))]
        return float(obj)
    except (AttributeError, IndexError, TypeError, ValueError):
        raise KeyError(f"{key}: not a number of the robot description") from None


def lagrangian_terms(q: ca.SX, qd: ca.SX, vehicle: tuple, links: Sequence[tuple], payload_mass,
                     g) -> tuple:
    """Kinematics (Eq. 6), inertia (Eq. 3), gravity (Eq. 5) and Coriolis (Christoffel) terms.

    The one construction behind :class:`Dynamics` (numbers) and :mod:`linmodel.parametric`
    (CasADi symbols): ``vehicle = (mass [kg], inertia [kg m^2], mount (2x1) [m])``, ``links``
    of ``(length [m], mass [kg], inertia [kg m^2], com [-])``, ``payload_mass`` [kg] (a float
    0 leaves the payload body out; a symbol keeps it), ``g`` [m/s^2]; each a float or SX.
    Returns ``(bodies, H, G, V_g, H qd, C, tip, phi)``, ``phi`` the last link's absolute angle.
    """
    c, s = ca.cos(q[2]), ca.sin(q[2])
    rot = ca.vertcat(ca.horzcat(c, -s), ca.horzcat(s, c))
    origin = q[0:2]
    v_mass, v_inertia, mount = vehicle
    bodies = [Body("vehicle", v_mass, v_inertia, origin, q[2])]
    joint = origin + rot @ mount
    phi = q[2]
    for i, (length, mass, inertia, com) in enumerate(links):
        phi = phi + q[N_VEHICLE + i]
        bodies.append(Body(f"link{i + 1}", mass, inertia, joint + com * length * _unit(phi), phi))
        joint = joint + length * _unit(phi)
    tip = joint
    if not (isinstance(payload_mass, (int, float)) and payload_mass == 0):
        bodies.append(Body("payload", payload_mass, 0.0, tip, phi))
    H = ca.SX.zeros(q.numel(), q.numel())
    Vg = 0
    for b in bodies:
        JL = ca.jacobian(b.com, q)
        JA = ca.jacobian(b.angle, q)
        H += b.mass * (JL.T @ JL) + b.inertia * (JA.T @ JA)
        Vg += b.mass * g * b.com[1]
    H = 0.5 * (H + H.T)
    G = ca.gradient(Vg, q)
    Hqd = H @ qd
    dHqd = ca.jacobian(Hqd, q)                      # d(H qd)_i / dq_j
    Hdot = ca.reshape(ca.jtimes(ca.vec(H), q, qd), q.numel(), q.numel())
    C = 0.5 * (Hdot + dHqd - dHqd.T)
    return bodies, H, G, Vg, Hqd, C, tip, phi


def suspension_terms(q: ca.SX, qd: ca.SX, Hqd: ca.SX, Vg, tip: ca.SX, phi: ca.SX, K, D, weight) -> tuple:
    """The suspension's forces ``S`` (Eq. 2's spring, damper and the preload ``[0, M g, 0]`` that
    carries the weight ``weight = M g`` [N] at ``y_v = 0``), the tip Jacobian ``J`` (position rows
    and the last link's angle), the kinetic ``T`` and potential ``V`` energies [J]; ``K``, ``D``
    the planar 3x3 stiffness and damping (numbers or SX)."""
    n_arm = q.numel() - N_VEHICLE
    qv, qdv = q[:N_VEHICLE], qd[:N_VEHICLE]
    preload = ca.vertcat(0.0, weight, 0.0)
    S = ca.vertcat(-K @ qv - D @ qdv + preload, ca.SX.zeros(n_arm))
    J = ca.vertcat(ca.jacobian(tip, q), ca.jacobian(phi, q))
    T = 0.5 * ca.dot(qd, Hqd)
    V = Vg + 0.5 * ca.dot(qv, K @ qv) - preload[1] * q[1]
    return S, J, T, V


def velocity_term(q: ca.SX, qd: ca.SX, bodies: Sequence[Body]) -> ca.SX:
    """``C(q, qd) qd`` of Eq. 2, the velocity term of the Lagrangian's Christoffel ``C``, body by
    body: ``sum_b m_b JL_b^T (JLdot_b qd) + I_b JA_b^T (JAdot_b qd)``, ``JL_b``, ``JA_b`` the
    Jacobians of the body's centre of mass [m] and angle [rad] and ``JLdot_b qd`` their convective
    acceleration (the second directional derivative along ``qd``). Equal to
    ``Hdot qd - 1/2 d(qd^T H qd)/dq`` (Lagrange's equations of ``T = 1/2 sum_b m_b |JL_b qd|^2 +
    I_b (JA_b qd)^2``) in about a fifth of the operations: no derivative of ``H`` is formed."""
    term = ca.SX.zeros(q.numel())
    for b in bodies:
        for position, weight in ((b.com, b.mass), (b.angle, b.inertia)):
            if isinstance(weight, (int, float)) and weight == 0:
                continue
            convective = ca.jtimes(ca.jtimes(position, q, qd), q, qd)
            term += weight * (ca.jacobian(position, q).T @ convective)
    return term


def tip_wrench(tip_force: Sequence[float] | None) -> np.ndarray:
    """``tip_force`` (None, ``[F_x, F_y]`` or ``[F_x, F_y, M_z]``, acting on the robot) as a length-3 array."""
    F = np.zeros(3)
    if tip_force is not None:
        f = np.asarray(tip_force, dtype=float).ravel()
        if f.size not in (2, 3):
            raise ValueError(f"tip_force must be [F_x, F_y] or [F_x, F_y, M_z] (got {f.size} entries)")
        F[: f.size] = f
    return F


def derive(robot: Robot) -> Dynamics:
    """Derive the symbolic dynamics of ``robot`` and build its CasADi functions."""
    return Dynamics(robot)


@lru_cache(maxsize=32)
def derived(robot: Robot) -> Dynamics:
    """:func:`derive`, once per process for each robot: for analyses that ask for the same
    robot's dynamics several times (a certificate's payloads in its statics, grid and Lyapunov
    checks). The object is shared; nothing in it changes after it is built."""
    return Dynamics(robot)
