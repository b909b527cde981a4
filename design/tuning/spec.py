"""The tuning specification: what ``ddc tune`` minimises and the constraints it must meet.

A TOML file with one ``[tune]`` table of the keys of :class:`TuningSpec` (validated by
:func:`linmodel.config.build`: unknown keys, wrong types and out-of-range values are one-line
:class:`linmodel.RobotConfigError` messages naming the key, the value and the rule). Every key
has a default a control engineer would accept; an empty file (or no file) is the default spec.

Disk margin. A balanced disk (skew 0) of size ``alpha`` guarantees the gain factors
``[(1 - alpha/2) / (1 + alpha/2), (1 + alpha/2) / (1 - alpha/2)]`` and the phase
``+-2 atan(alpha/2)`` on every joint at once (:func:`design.loops.disk_margins.disk_gain_phase`).
:func:`required_disk_margin` returns the smallest ``alpha`` that gives *both* ``gain_margin_db``
and ``phase_margin_deg``: ``alpha_g = 2 (g - 1) / (g + 1)`` with ``g = 10^(dB/20)`` and
``alpha_p = 2 tan(phase/2)``, the larger of the two. For 6 dB / 30 deg: ``alpha_g = 0.6646``,
``alpha_p = 0.5359``: the gain margin binds, ``alpha >= 0.6646`` (a disk that also gives
+-36.8 deg).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from linmodel.config import RobotConfigError, build, in_range, read_toml, spec

__all__ = ["TuningSpec", "tuning_spec_from_dict", "load_tuning_spec", "required_disk_margin"]


def _band(v: Any) -> str | None:
    if isinstance(v, tuple) and len(v) == 2 and v[0] >= v[1]:
        return "must be [low, high] with low < high"
    return None


def _range(v: Any) -> str | None:
    if isinstance(v, tuple) and len(v) == 2 and not (0 < v[0] <= 1 <= v[1]):
        return "must be [down, up] with 0 < down <= 1 <= up (factors on the starting value)"
    return None


@dataclass(frozen=True)
class TuningSpec:
    """What ``ddc tune`` minimises, subject to what (one ``[tune]`` table of a TOML file)."""

    band_hz: tuple[float, ...] = spec([0.06, 1.0], length=2, rule=_band,
                                      doc="frequency band of the objective (base oscillation)", unit="Hz")
    band_points: int = spec(24, rule=in_range(2, 400, "frequencies in the band: a bound on run time"),
                            doc="log-spaced frequencies of the band (Table 2's in the band are added)")
    noise_sigmas: float = spec(1.0, rule=in_range(0.0, 10.0),
                               doc="objective = forced amplitude + noise_sigmas x noise RMS (tip, x and y)")
    gain_margin_db: float = spec(6.0, rule=in_range(0.0, 40.0),
                                 doc="multi-loop disk margin: at least this gain margin", unit="dB")
    phase_margin_deg: float = spec(30.0, rule=in_range(0.0, 89.0),
                                   doc="multi-loop disk margin: at least this phase margin", unit="deg")
    min_damping: float = spec(0.3, rule=in_range(0.0, 1.0), doc="damping ratio of every closed-loop mode")
    torque_noise_fraction: float = spec(0.2, rule=in_range(0.0, 1.0),
                                        doc="3-sigma joint torque from sensor noise (DDC on) <= this x the limit")
    no_worse: bool = spec(True, doc="the linear forced response at Table 2's frequencies in the band, with and "
                                    "without DDC, and to a change of gravity, no worse than with the starting gains; "
                                    "then the forced response on the nonlinear sampled loop at those frequencies")
    no_worse_margin: float = spec(0.005, rule=in_range(0.0, 0.5),
                                  doc="no_worse with this relative margin (the nonlinear simulation differs a little)")
    certify: bool = spec(True, doc="the certificate (ddc certify, default box) must pass on the result")
    gain_range: tuple[float, ...] = spec([0.1, 10.0], length=2, rule=_range,
                                         doc="search range of kp, kd, ki, derivative filter (factors on the start)")
    bandwidth_range_hz: tuple[float, ...] = spec([2.0, 100.0], length=2, rule=_band,
                                                 doc="search range of the angular-acceleration estimator's bandwidth",
                                                 unit="Hz")
    max_evaluations: int = spec(1000, rule=in_range(10, 1_000_000, "a bound on run time"),
                                doc="evaluations of the linear model in the search (its result is reproducible)")
    time_limit_s: float = spec(180.0, rule=in_range(1.0, 3600.0, "the search's wall time"),
                               doc="wall time of the search at most (a safety; the evaluation budget normally "
                                   "ends it first)", unit="s")
    seed: int = spec(0, rule="nonnegative", doc="seed of the global search")

    @property
    def min_disk_margin(self) -> float:
        """The multi-loop disk margin ``alpha`` required (:func:`required_disk_margin`)."""
        return required_disk_margin(self.gain_margin_db, self.phase_margin_deg)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d = {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}
        d["min_disk_margin"] = self.min_disk_margin
        return d


def required_disk_margin(gain_margin_db: float, phase_margin_deg: float) -> float:
    """The smallest balanced disk margin ``alpha`` giving both margins (module docstring)."""
    g = 10 ** (gain_margin_db / 20)
    return max(2 * (g - 1) / (g + 1), 2 * math.tan(math.radians(phase_margin_deg) / 2))


def tuning_spec_from_dict(data: dict[str, Any], source: str = "") -> TuningSpec:
    """Validate a parsed specification (``{"tune": {...}}``)."""
    prefix = f"{source}: " if source else ""
    try:
        for key in data:
            if key != "tune":
                raise RobotConfigError(f"{key} is not a known section; did you mean 'tune'?")
        table = data.get("tune", {})
        if not isinstance(table, dict):
            raise RobotConfigError(f"tune must be a table (got {table!r})")
        return build(TuningSpec, table, "tune", {})
    except RobotConfigError as e:
        raise RobotConfigError(f"{prefix}{e}") from None


def load_tuning_spec(path: str | Path) -> TuningSpec:
    """Load and validate a tuning specification TOML file (RobotConfigError on bad content)."""
    return tuning_spec_from_dict(read_toml(path), str(path))
