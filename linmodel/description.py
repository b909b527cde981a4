"""The robot description: frozen dataclasses loaded from a TOML file.

Units are SI throughout (m, kg, kg m^2, N/m, N s/m, rad). The paper's robot
(Sujan & Meggiolaro, Table 1 and the text above it) ships as
``linmodel/data/paper_robot.toml``; ``ddc robot --example`` prints it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .config import RobotConfigError, build, read_toml, spec, to_toml

__all__ = [
    "Wheel", "Vehicle", "Link", "Payload", "World", "Controller", "Sensors",
    "Actuators", "Nominal", "Robot", "load_robot", "robot_from_dict", "paper_robot",
    "example_toml", "robot_to_toml",
]


#: The sensor delay is a register of whole control periods: at most this many (a bound on memory and time).
MAX_DELAY_SAMPLES = 1000


@dataclass(frozen=True)
class Wheel:
    """One tyre + suspension element, in series, at ``position`` from the vehicle CG.

    Axes: x forward, y up, z lateral (right-handed); per-axis values [x, y, z].
    """

    position: tuple[float, ...] = spec(length=3, doc="element position relative to the CG", unit="m")
    tyre_stiffness: tuple[float, ...] = spec(length=3, rule="positive", unit="N/m")
    suspension_stiffness: tuple[float, ...] = spec(length=3, rule="positive", unit="N/m")
    tyre_damping: tuple[float, ...] = spec([0.0, 0.0, 0.0], length=3, rule="nonnegative", unit="N s/m")
    suspension_damping: tuple[float, ...] = spec([0.0, 0.0, 0.0], length=3, rule="nonnegative", unit="N s/m")


@dataclass(frozen=True)
class Vehicle:
    """The compliant vehicle: rigid body on a linear suspension at its CG."""

    mass: float = spec(rule="positive", unit="kg")
    inertia: float = spec(rule="positive", doc="about the CG, out of plane", unit="kg m^2")
    stiffness: tuple[float, ...] | None = spec(None, length=3, rule="positive",
                                               doc="x, y [N/m], theta [N m/rad] at the CG")
    damping: tuple[float, ...] | None = spec(None, length=3, rule="nonnegative",
                                             doc="x, y [N s/m], theta [N m s/rad] at the CG")
    wheels: tuple[Wheel, ...] = spec((), doc="tyre/suspension elements (Eq. 1), instead of stiffness/damping")
    mount: tuple[float, ...] = spec([0.0, 0.0], length=2, doc="joint 1 in the vehicle frame", unit="m")
    cg_height: float = spec(0.3, rule="positive", doc="CG above the ground line", unit="m")
    # Default [-0.85, 0.85] (the paper gives none): the paper's nominal pose (45, -45, -45 deg) with its
    # 8 kg payload puts the static ZMP at x = 0.664 m at the nominal pose and up to 0.764 m over the
    # certified +-15 deg pose box, so [-0.5, 0.5] would have the robot tip over standing still in the
    # paper's own experiments; +-0.85 m keeps it inside the ZMP filter's 0.05 m margin everywhere.
    footprint: tuple[float, ...] = spec([-0.85, 0.85], length=2,
                                        doc="[x_rear, x_front] ground contact span, vehicle frame", unit="m")

    def _validate(self, path: str) -> None:
        p = f"{path}." if path else ""
        if self.wheels and (self.stiffness is not None or self.damping is not None):
            raise RobotConfigError(f"{p}wheels cannot be given together with {p}stiffness/{p}damping (got both)")
        if not self.wheels and (self.stiffness is None or self.damping is None):
            missing = "stiffness" if self.stiffness is None else "damping"
            raise RobotConfigError(f"{p}{missing} is required unless {p}wheels are given (missing)")
        if not self.footprint[0] < self.footprint[1]:
            raise RobotConfigError(f"{p}footprint must be [x_rear, x_front] with x_rear < x_front "
                                   f"(got {list(self.footprint)})")
        if self.wheels:
            # Eq. 1's K at the CG must hold x, y and theta: a singular K (one wheel, or all of them on
            # one vertical line through the CG) leaves the vehicle without a static equilibrium.
            lam = np.linalg.eigvalsh(self.planar_matrices()[0])
            if not lam[0] > 1e-9 * lam[-1]:
                raise RobotConfigError(
                    f"{p}wheels must give a positive definite planar stiffness at the CG (x, y, theta); "
                    f"these give eigenvalues {', '.join(f'{v:.3g}' for v in lam)} (a direction without "
                    f"stiffness, e.g. theta with one wheel): place wheels apart along x (got {len(self.wheels)} "
                    f"wheel{'s' if len(self.wheels) != 1 else ''})")

    def planar_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """Suspension stiffness and damping as 3x3 matrices on (x_v, y_v, theta_v)."""
        if self.wheels:
            from .suspension import planar_suspension
            return planar_suspension(self.wheels)
        return np.diag(self.stiffness), np.diag(self.damping)


@dataclass(frozen=True)
class Link:
    length: float = spec(rule="positive", unit="m")
    mass: float = spec(rule="positive", unit="kg")
    inertia: float = spec(rule="nonnegative", doc="about the link's centre of mass", unit="kg m^2")
    com: float = spec(0.5, rule="fraction", doc="centre of mass at com*length from the joint")


@dataclass(frozen=True)
class Payload:
    mass: float = spec(0.0, rule="nonnegative", doc="point mass at the tip of the last link", unit="kg")


@dataclass(frozen=True)
class World:
    gravity: float = spec(9.81, rule="positive", doc="along -y (a vehicle standing on its suspension needs it)",
                          unit="m/s^2")


@dataclass(frozen=True)
class Controller:
    """Per-joint PID and force-control gains (Table 1) and the controller's timing."""

    kp: tuple[float, ...] = spec(length="links", unit="N m/rad")
    kd: tuple[float, ...] = spec(length="links", unit="N m s/rad")
    ki: tuple[float, ...] = spec(length="links", unit="N m/(rad s)")
    kfp: tuple[float, ...] = spec(length="links", doc="force-control proportional gain")
    kfi: tuple[float, ...] = spec(length="links", doc="force-control integral gain")
    derivative_filter_s: float = spec(0.002, rule="positive",
                                      doc="time constant of the derivative's first-order roll-off", unit="s")
    sample_rate_hz: float = spec(1000.0, rule="positive", doc="control loop rate", unit="Hz")


@dataclass(frozen=True)
class Sensors:
    """Vehicle-motion sensors feeding DDC, and the joint encoders. Field-hardware defaults."""

    ideal: bool = spec(False, doc="true: perfect, instantaneous measurements")
    accel_bandwidth_hz: float = spec(200.0, rule="positive", unit="Hz")
    gyro_bandwidth_hz: float = spec(200.0, rule="positive", unit="Hz")
    accel_noise_density: float = spec(150e-6 * 9.81, rule="nonnegative",
                                      doc="150 micro-g/sqrt(Hz)", unit="m/s^2/sqrt(Hz)")
    gyro_noise_density: float = spec(0.01 * np.pi / 180, rule="nonnegative",
                                     doc="0.01 deg/s/sqrt(Hz)", unit="rad/s/sqrt(Hz)")
    accel_bias: float = spec(0.0, unit="m/s^2")
    gyro_bias: float = spec(0.0, unit="rad/s")
    delay_s: float = spec(1e-3, rule="nonnegative", doc="one control period", unit="s")
    attitude_prediction: bool = spec(True, doc="advance the measured attitude by the chain's latency "
                                               "with the gyro rate (linmodel.latency.attitude_latency_s)")
    encoder_bits: int = spec(16, rule="positive", doc="joint encoder resolution per revolution")
    thv_ddot_estimator: str = spec("tracking", rule=lambda v: None if v in ("difference", "tracking")
                                   else "must be 'difference' or 'tracking'",
                                   doc="DDC's angular acceleration: 'difference' (the gyro rate differenced "
                                       "every sample) or 'tracking' (that difference through "
                                       "design.blocks.sensors.tracking_filter: third-order low-pass with latency "
                                       "prediction)")
    estimator_bandwidth_hz: float = spec(20.0, rule="positive",
                                         doc="corner of the tracking filter's triple pole", unit="Hz")


@dataclass(frozen=True)
class Actuators:
    torque_limit: tuple[float, ...] | None = spec(None, length="links", rule="positive",
                                                  doc="per joint; absent = unlimited", unit="N m")


@dataclass(frozen=True)
class Nominal:
    """The linearisation point of the paper's experiments (joint angles, rad)."""

    joints: tuple[float, ...] | None = spec(None, length="links",
                                            doc="absent: 45 deg at joint 1, -45 deg at the others", unit="rad")


@dataclass(frozen=True)
class Robot:
    """A manipulator of n revolute links on a compliant planar vehicle."""

    vehicle: Vehicle
    links: tuple[Link, ...] = spec(rule=lambda v: None if v else "must have at least one link")
    controller: Controller = spec()
    name: str = spec("robot")
    payload: Payload = spec(Payload())
    world: World = spec(World())
    sensors: Sensors = spec(Sensors())
    actuators: Actuators = spec(Actuators())
    nominal: Nominal = spec(Nominal())

    @staticmethod
    def _context(data: dict) -> dict:
        links = data.get("links")
        return {"links": len(links)} if isinstance(links, list) else {}

    def _validate(self, path: str) -> None:
        last = self.links[-1]
        if self.payload.mass == 0 and last.inertia == 0 and last.com == 0:
            raise RobotConfigError(f"links[{self.n - 1}] has no inertia about its joint (inertia = 0, com = 0, "
                                   "no payload): the inertia matrix would be singular (got inertia 0.0)")
        samples = self.sensors.delay_s * self.controller.sample_rate_hz
        if samples > MAX_DELAY_SAMPLES:
            raise RobotConfigError(f"sensors.delay_s must be at most {MAX_DELAY_SAMPLES} control periods "
                                   f"({MAX_DELAY_SAMPLES / self.controller.sample_rate_hz:g} s at "
                                   f"{self.controller.sample_rate_hz:g} Hz; got {self.sensors.delay_s:g} s = "
                                   f"{samples:.0f} periods)")

    @property
    def n(self) -> int:
        """Number of arm links (joints)."""
        return len(self.links)

    @property
    def nominal_joints(self) -> np.ndarray:
        """Nominal joint angles [rad] (the file's, or the documented default)."""
        if self.nominal.joints is not None:
            return np.array(self.nominal.joints)
        return np.array([np.pi / 4] + [-np.pi / 4] * (self.n - 1))

    @property
    def total_mass(self) -> float:
        return self.vehicle.mass + sum(l.mass for l in self.links) + self.payload.mass

    def with_payload(self, mass: float) -> "Robot":
        """A copy with another payload mass (the description itself never changes)."""
        return replace(self, payload=replace(self.payload, mass=float(mass)))



def robot_from_dict(data: dict[str, Any], source: str = "") -> Robot:
    """Validate a parsed TOML table into a :class:`Robot` (RobotConfigError on bad input)."""
    if not isinstance(data.get("links", []), list):
        raise RobotConfigError(f"links must be an array of tables [[links]] (got {data['links']!r})")
    return build(Robot, data)


def load_robot(path: str | Path) -> Robot:
    """Load and validate a robot TOML file."""
    data = read_toml(path)
    try:
        return robot_from_dict(data)
    except RobotConfigError as e:
        raise e.with_source(path) from None


def example_toml() -> str:
    """The paper's robot file, as shipped (editable, commented)."""
    return resources.files("linmodel").joinpath("data/paper_robot.toml").read_text(encoding="utf-8")


def paper_robot() -> Robot:
    """The paper's 3-link arm on a 10 kg compliant vehicle (Table 1, 8 kg payload)."""
    import tomllib
    return robot_from_dict(tomllib.loads(example_toml()))


def robot_to_toml(robot: Robot) -> str:
    """The robot as TOML (uncommented), loadable by :func:`load_robot`."""
    return to_toml(robot)
