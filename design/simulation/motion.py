"""The prescribed vehicle motion of Table 2: sinusoidal pitch, roll and translations.

``theta_v(t) = pitch sin(w t + phase)`` about a centre fixed in the world, translations
``[x, y] sin(w t + phase)``, and a roll ``roll sin(w t + phase)`` that tilts the arm's plane and so
scales the in-plane gravity by ``cos(roll)`` (the reading of the paper's "roll 11 deg, pitch 2 deg"
chosen for Table 2). The motion is a run-time parameter vector (:data:`MOTION`) of the compiled
closed loop; :func:`motion_function` gives its CasADi expressions in time, derivatives by AD.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from linmodel import Layout
from linmodel.frames import rotation

__all__ = ["BaseMotion"]

#: The motion's parameter vector: angular frequency [rad/s], pitch and roll amplitudes [rad],
#: translation amplitudes [m], rotation centre in the vehicle frame [m], phase [rad].
MOTION = Layout([("omega", 1), ("pitch", 1), ("roll", 1), ("x", 1), ("y", 1), ("centre", 2), ("phase", 1)])


@dataclass(frozen=True)
class BaseMotion:
    """Prescribed sinusoidal vehicle motion (Table 2).

    ``theta_v = pitch sin(w t + phase)`` about ``centre`` (vehicle frame, from the CG, fixed in the
    world), plus translations ``x, y sin(w t + phase)``; ``roll = roll sin(w t + phase)`` scales the
    in-plane gravity by ``cos(roll)``. Angles in rad, lengths in m, frequency in Hz.
    """

    frequency_hz: float = 0.0
    pitch_rad: float = 0.0
    roll_rad: float = 0.0
    x_m: float = 0.0
    y_m: float = 0.0
    centre_m: tuple[float, float] = (0.0, 0.0)
    phase_rad: float = 0.0

    def vector(self) -> np.ndarray:
        """The motion's run-time parameters laid out as :data:`MOTION`."""
        return MOTION.join(omega=2 * np.pi * self.frequency_hz, pitch=self.pitch_rad, roll=self.roll_rad,
                           x=self.x_m, y=self.y_m, centre=self.centre_m, phase=self.phase_rad)

    @property
    def period_s(self) -> float:
        return 1.0 / self.frequency_hz if self.frequency_hz > 0 else math.inf


def motion_signals(t: ca.SX, pm: ca.SX) -> tuple[ca.SX, ...]:
    """``q_v, qd_v, qdd_v, roll, d roll/dt`` of the motion ``pm`` (:data:`MOTION`) as SX in ``t``.

    ``q_v = [c - R(theta_v) c + [x, y] sin(w t + phase); theta_v]`` with ``c`` the rotation centre
    [m, rad]; its derivatives [m/s, rad/s; m/s^2, rad/s^2] by AD in ``t``.
    """
    m = MOTION.split(pm)
    sn = ca.sin(m["omega"] * t + m["phase"])
    th = m["pitch"] * sn
    c = m["centre"]
    pos = c - rotation(th) @ c + ca.vertcat(m["x"], m["y"]) * sn
    qv = ca.vertcat(pos, th)
    r = m["roll"] * sn
    qdv = ca.jacobian(qv, t)
    qddv = ca.jacobian(qdv, t)
    return qv, qdv, qddv, r, ca.jacobian(r, t)


@functools.lru_cache(maxsize=1)
def motion_function() -> ca.Function:
    """:func:`motion_signals` as one CasADi Function ``(t, pm) -> (q_v, qd_v, qdd_v, roll, roll_dot)``."""
    ts = ca.SX.sym("t")
    pm = ca.SX.sym("pm", MOTION.size)
    return ca.Function("motion", [ts, pm], list(motion_signals(ts, pm)))
