"""The suspension's modes against classical RK4's stability region: the largest step that resolves them.

Every simulator of the package integrates Eq. 2 on a free vehicle with fixed RK4 steps of
``h = 1 / (controller.sample_rate_hz * substeps)`` under the torque held over the control period.
Linearised about rest, the vehicle's part of Eq. 2 with the joints free under that held torque is

    M_v qdd_v + D qd_v + K q_v = 0,     M_v = H_vv - H_va H_aa^-1 H_av,

``H`` the augmented inertia of Eq. 3 at the nominal pose, ``K``, ``D`` the planar suspension
(:meth:`linmodel.Vehicle.planar_matrices`, Eq. 1). ``M_v`` is the vehicle's inertia with the arm
free to turn about its joints (the Schur complement): it is what a held torque leaves, and its
modes are the fast eigenvalues of the plant's exact Jacobian (to 4 digits on the paper's robot:
-723.6 and -276.4 1/s, the vehicle's own rotation, where the arm *held* rigid would give
-58.8 +- 141.6j 1/s, five times too slow). The modes are the eigenvalues ``lambda`` of
``[[0, I], [-M_v^-1 K, -M_v^-1 D]]`` [1/s].

RK4 applied to ``xdot = lambda x`` multiplies ``x`` by ``R(lambda h)`` a step,
``R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24``; the step resolves the mode where ``|R(lambda t)| <= 1``
for every ``t`` up to it: :func:`rk4_stable_step` (``|z| <= 2.785`` on the negative real axis,
``2 sqrt(2) = 2.828`` on the imaginary one). Beyond it the simulation grows by ``|R|`` every step
and prints numbers of 1e18 and NaN (a 1e9 N/m or 1e7 N s/m suspension at 1 kHz).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import RobotConfigError
from .discrete import MAX_SUBSTEPS

__all__ = ["RK4_SAFETY", "StepLimit", "rk4_amplification", "rk4_stable_step", "suspension_modes",
           "rk4_step_limit", "check_rk4_step"]

#: The step used must be at most the stable step of the fastest mode at the nominal pose divided by
#: this. The limit itself is sharp (3 % past it the plant's RK4 diverges, 3 % inside it decays), but
#: near it the mode is barely damped: in ``ddc zmp``'s swing the ZMP's extremes were off by 115 %,
#: 6.8 % and 0.9 % at 0.97, 0.9 and 0.8 of the stable step (a real mode, against 16 sub-steps).
#: It also covers part of what the linearisation at one pose leaves out: where joint 1 is off the CG
#: the vehicle's inertia with the arm free changes with the pose and the payload (over the swing, the
#: certificate's +-15 deg box and payloads 0-8 kg the stable step fell by 0 % with the mount at the
#: CG, up to 5.5 % with it 0.36 m from the CG; 18-27 % at 0.64 m above and behind it, not covered).
RK4_SAFETY = 1.25

#: ``|R|`` above 1 by less than this counts as 1 (rounding on the imaginary axis).
_TOL = 1e-9


def rk4_amplification(z: complex | np.ndarray) -> complex | np.ndarray:
    """RK4's stability function ``R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24``: one step's factor on
    ``xdot = lambda x`` at ``z = lambda h``."""
    return 1 + z * (1 + z * (1 / 2 + z * (1 / 6 + z / 24)))


def rk4_stable_step(lam: complex) -> float:
    """The largest step ``h`` [s] such that ``|R(lambda t)| <= 1`` for every ``0 < t <= h``, for one
    mode ``lambda`` [1/s] (its real part taken as at most 0: a suspension with ``K > 0``, ``D >= 0``
    has no growing mode, and rounding gives undamped ones a real part of 1e-13 |lambda|).
    ``inf`` for ``lambda = 0``. Found on a grid of ``|z|`` in (0, 4] (RK4's region lies within
    ``|z| < 3``), refined by bisection; ``|R|`` up to ``1 + 1e-9`` counts as 1 (the step is
    exact to about 1e-9 relative)."""
    lam = complex(min(lam.real, 0.0), lam.imag)
    r = abs(lam)
    if r == 0.0:
        return math.inf
    u = lam / r
    s = np.linspace(0.0, 4.0, 4001)[1:]
    bad = np.abs(rk4_amplification(s * u)) > 1 + _TOL
    i = int(np.argmax(bad))
    lo, hi = (s[i - 1] if i else 0.0), s[i]
    while hi - lo > 1e-12 * hi:
        mid = 0.5 * (lo + hi)
        if abs(rk4_amplification(mid * u)) > 1 + _TOL:
            hi = mid
        else:
            lo = mid
    return lo / r


def suspension_modes(H: np.ndarray, K: np.ndarray, D: np.ndarray) -> np.ndarray:
    """The suspension's modes ``lambda`` [1/s] (6,) with the joints free under a held torque: the
    eigenvalues of ``[[0, I], [-M_v^-1 K, -M_v^-1 D]]``, ``M_v = H_vv - H_va H_aa^-1 H_av`` [kg,
    kg m^2], from the augmented inertia ``H`` (nq, nq) of Eq. 3 and the planar suspension ``K``
    [N/m, N m/rad], ``D`` [N s/m, N m s/rad] (3, 3) on ``(x_v, y_v, theta_v)``."""
    H = np.asarray(H, float)
    Hvv, Hva, Haa = H[:3, :3], H[:3, 3:], H[3:, 3:]
    Mv = Hvv - Hva @ np.linalg.solve(Haa, Hva.T) if H.shape[0] > 3 else Hvv
    MK, MD = np.linalg.solve(Mv, np.asarray(K, float)), np.linalg.solve(Mv, np.asarray(D, float))
    A = np.block([[np.zeros((3, 3)), np.eye(3)], [-MK, -MD]])
    return np.linalg.eigvals(A)


@dataclass(frozen=True)
class StepLimit:
    """The fastest suspension mode against the step an integrator uses.

    ``mode`` the limiting mode ``lambda`` [1/s] (the one with the smallest stable step);
    ``stable_step_s`` its largest stable RK4 step [s]; ``needed_step_s`` that divided by
    :data:`RK4_SAFETY`; ``step_s`` the step used [s]; ``ok``: ``step_s <= needed_step_s``.
    """

    mode: complex
    stable_step_s: float
    needed_step_s: float
    step_s: float

    @property
    def ok(self) -> bool:
        return self.step_s <= self.needed_step_s

    @property
    def frequency_hz(self) -> float:
        """``|lambda| / (2 pi)`` [Hz] (the undamped natural frequency of an oscillatory mode)."""
        return abs(self.mode) / (2 * math.pi)

    @property
    def damping_ratio(self) -> float:
        """``-Re(lambda) / |lambda|`` (1: a real mode, overdamped)."""
        return -self.mode.real / abs(self.mode) if self.mode != 0 else 1.0


def rk4_step_limit(dyn, step_s: float, joints: np.ndarray | None = None) -> StepLimit:
    """The suspension's modes of ``dyn`` (a :class:`linmodel.Dynamics`) at ``joints`` (default the
    robot's nominal pose) [rad], vehicle at rest, against an RK4 step of ``step_s`` [s]."""
    robot = dyn.robot
    q = dyn.rest_state(robot.nominal_joints if joints is None else joints)
    K, D = robot.vehicle.planar_matrices()
    modes = suspension_modes(np.asarray(dyn.H_fn(q), float), K, D)
    steps = [rk4_stable_step(lam) for lam in modes]
    i = int(np.argmin(steps))
    return StepLimit(mode=complex(modes[i]), stable_step_s=steps[i], needed_step_s=steps[i] / RK4_SAFETY,
                     step_s=float(step_s))


def check_rk4_step(dyn, substeps: int, substeps_key: str = "substeps", fixed: bool = False) -> StepLimit:
    """:func:`rk4_step_limit` for the step ``1 / (controller.sample_rate_hz * substeps)`` of an
    integrator of ``dyn``'s robot on a free vehicle; :class:`linmodel.RobotConfigError` (one line:
    the keys, the fastest mode, the step it needs and the step used, what to change) where the step
    is too long. ``substeps_key`` names where ``substeps`` comes from (``"[run] substeps"``);
    ``fixed``: the caller's sub-steps cannot be changed (then only the rate and the suspension are
    offered)."""
    robot = dyn.robot
    rate = float(robot.controller.sample_rate_hz)
    lim = rk4_step_limit(dyn, 1.0 / (rate * substeps))
    if lim.ok:
        return lim
    keys = "vehicle.wheels" if robot.vehicle.wheels else "vehicle.stiffness / vehicle.damping"
    lam = lim.mode
    mode = (f"{lam.real:.4g} 1/s (real: damping)" if abs(lam.imag) <= 1e-12 * abs(lam)
            else f"{lam.real:.4g} +- {abs(lam.imag):.4g}j 1/s ({lim.frequency_hz:.4g} Hz, damping ratio "
                 f"{lim.damping_ratio:.2g})")
    need = math.ceil(1.0 / (rate * lim.needed_step_s) - 1e-9)
    rate_needed = 1.0 / (substeps * lim.needed_step_s)
    fixes = []
    if not fixed and need <= MAX_SUBSTEPS:
        fixes.append(f"raise {substeps_key} to {need}")
    fixes.append(f"raise controller.sample_rate_hz to {math.ceil(rate_needed):,} Hz")
    fixes.append(f"soften {keys}")
    src = f"{substeps_key} = {substeps}" + (", fixed" if fixed else "")
    amp = abs(rk4_amplification(lam * lim.step_s))
    why = (f"it would diverge (|R(lambda h)| = {amp:.3g} a step)" if lim.step_s > lim.stable_step_s
           else "too close to the limit: the mode would be neither damped nor resolved")
    more = "" if fixed or need <= MAX_SUBSTEPS else f" ({need} substeps would be needed, more than {MAX_SUBSTEPS})"
    raise RobotConfigError(
        f"{keys}: the suspension's fastest mode, {mode}, needs an RK4 step of at most "
        f"{lim.needed_step_s * 1e3:.3g} ms (stable up to {lim.stable_step_s * 1e3:.3g} ms, safety factor "
        f"{RK4_SAFETY:g}); the simulation steps {lim.step_s * 1e3:.3g} ms (1 / (controller.sample_rate_hz = "
        f"{rate:g} x {src})): {why}; {', or '.join(fixes)}{more}")
