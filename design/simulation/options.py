"""What a simulation run is given and what it returns: run-time options and the result arrays."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..blocks import ddc_mode
from .motion import BaseMotion

__all__ = ["SimulationOptions", "SimulationResult", "tip_force_samples"]


@dataclass(frozen=True)
class SimulationOptions:
    """Run-time settings of a simulation (none of these recompiles anything).

    ``ideal``: None = the robot file's ``sensors.ideal``. ``model_payload_kg``: the payload mass in
    the DDC's model (None = the robot's, an exact model). ``gravity_attitude``: ``"measured"``
    (qhat uses thv_hat and roll_hat) or ``"nominal"`` (thv_hat = 0, roll_hat = 0).
    ``attitude_prediction``: None = the robot file's ``sensors.attitude_prediction``.
    ``ddc``: True or ``"reaction"`` (the package's DDC: reaction-aware on a free vehicle), ``"naive"``
    (Eq. 16 with the measured acceleration as it is), False or ``"off"``.
    ``noise``, ``accel_noise``, ``gyro_noise``: scales of the robot file's noise densities (all, the
    accelerometer's, the gyro's; 0 = none). ``torque_limits``: apply
    ``robot.actuators.torque_limit``. ``quantise``: encoder quantisation. ``setpoint``: the joint
    set-point [rad] (None = the robot's nominal joints).
    """

    ddc: bool | str = True
    ideal: bool | None = None
    model_payload_kg: float | None = None
    gravity_attitude: str = "measured"
    attitude_prediction: bool | None = None
    noise: float = 1.0
    accel_noise: float = 1.0
    gyro_noise: float = 1.0
    bias: bool = True
    torque_limits: bool = True
    quantise: bool = True
    setpoint: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        ddc_mode(self.ddc)   # validates: True/"reaction", "naive", False/"off"
        if self.gravity_attitude not in ("measured", "nominal"):
            raise ValueError(f"gravity_attitude must be 'measured' or 'nominal' (got {self.gravity_attitude!r})")
        for name in ("noise", "accel_noise", "gyro_noise"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0 (got {getattr(self, name)})")


@dataclass
class SimulationResult:
    """Arrays of one run, sampled at the control instants ``t_k`` (the state at ``t_k``, the torque
    held over ``[t_k, t_k + T)``).

    ``q``, ``qd``: (N, nq); ``tau``: (N, n) applied (after limits); ``tip``: (N, 2) world [m];
    ``error``: (N, 2) tip relative to the vehicle in the vehicle frame minus its nominal value [m];
    ``error_world``: (N, 2) tip world position minus its nominal world position [m];
    ``saturated``: (N,) bool, any joint at its limit; ``energy_residual``: (N,) ``E - E0 - W`` [J];
    ``energy_scale``: the integral of |power| plus max |E - E0| [J] (to make the residual relative).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    tip: np.ndarray
    error: np.ndarray
    error_world: np.ndarray
    saturated: np.ndarray
    energy_residual: np.ndarray
    energy_scale: float
    final_state: np.ndarray
    dt: float
    options: SimulationOptions
    motion: BaseMotion

    @property
    def relative_energy_residual(self) -> float:
        """max |E - E0 - W| / (integral of |power| + max |E - E0|): a dimensionless integrator check."""
        return float(np.max(np.abs(self.energy_residual)) / max(self.energy_scale, 1e-300))


def tip_force_samples(tip_force, t: np.ndarray, N: int) -> np.ndarray:
    """The tip force per control step (3, N) [N, N, N m] from a constant, an array or a callable."""
    F = np.zeros((3, N))
    if tip_force is not None:
        f = tip_force(t) if callable(tip_force) else np.asarray(tip_force, dtype=float)
        f = np.atleast_2d(f)
        if f.shape[0] == 1:
            f = np.repeat(f, N, axis=0)
        if f.shape[0] != N or f.shape[1] not in (2, 3):
            raise ValueError(f"tip_force must be [F_x, F_y(, M_z)] or one row per step ({N}) (got {f.shape})")
        F[:f.shape[1]] = f.T
    return F
