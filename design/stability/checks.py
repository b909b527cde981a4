"""What a certificate is made of: named checks with their numbers, and the verdict.

A :class:`Certificate` says "certified" only when every check in :data:`REQUIRED_CHECKS`
was run and passed (and every other required check that was run passed too). A check that
a narrowed scope left out is named in the verdict: ``"not certified: sampled_eigenvalues not
run"``, never a silent pass.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

import linmodel

from .grid import CertificationGrid

__all__ = ["Check", "Certificate", "REQUIRED_CHECKS"]

#: The checks a design needs to stand, by part: without all of them, no certificate.
REQUIRED_CHECKS = {
    "operating_point_covered": "set", "equilibrium": "statics", "static_tip_over": "statics",
    "holding_torque": "statics",
    "sampled_equilibrium": "sampled", "sampled_eigenvalues": "sampled", "sampled_lyapunov_matrix": "sampled",
    "joint_margins": "sampled",
    "coupled_equilibrium": "coupled", "coupled_eigenvalues": "coupled", "coupled_lyapunov_matrix": "coupled",
}


@dataclass
class Check:
    """One check: ``margin > 0`` passed by that much (units in ``numbers['margin_unit']``)."""

    name: str
    part: str
    where: str
    verdict: str
    margin: float
    numbers: dict[str, Any] = field(default_factory=dict)
    required: bool = True
    note: str = ""

    @property
    def passed(self) -> bool:
        return self.verdict == "pass"


def _check(name, part, where, ok, margin, numbers, required=True, note="") -> Check:
    return Check(name, part, where, "pass" if ok else "fail", float(margin), numbers, required, note)


@dataclass
class Certificate:
    """The outcome of :func:`certify`."""

    robot: linmodel.Robot
    grid: CertificationGrid
    scope: tuple[str, ...]
    options: dict
    checks: list[Check]
    seconds: float
    extras: dict = field(default_factory=dict, repr=False)

    @property
    def passed(self) -> bool:
        """True when every check of :data:`REQUIRED_CHECKS` ran and every required check passed."""
        return not self.not_run() and all(c.passed for c in self.checks if c.required)

    def failed(self) -> list[Check]:
        return [c for c in self.checks if c.required and c.verdict == "fail"]

    def not_run(self) -> list[str]:
        """The required checks that this certificate's scope (or its settings) did not run."""
        ran = {c.name for c in self.checks if c.verdict != "not run"}
        skipped = [c.name for c in self.checks if c.required and c.verdict == "not run" and c.name not in REQUIRED_CHECKS]
        return [name for name in REQUIRED_CHECKS if name not in ran] + skipped

    @property
    def verdict(self) -> str:
        """``"certified"``, or ``"not certified: <why>"`` (the failed checks, then those not run)."""
        if self.passed:
            return "certified"
        why = [c.name for c in self.failed()] + [f"{name} not run" for name in self.not_run()]
        return "not certified: " + ", ".join(why)

    def to_dict(self) -> dict:
        """JSON-ready, self-contained (robot TOML, grid, options, version)."""
        return {
            "certificate": "mobile-ddc stability", "version": linmodel.__version__,
            "verdict": self.verdict,
            "passed": self.passed, "scope": list(self.scope),
            "failed_checks": [c.name for c in self.failed()], "not_run_checks": self.not_run(),
            "robot": {"name": self.robot.name, "toml": linmodel.robot_to_toml(self.robot)},
            "grid": self.grid.describe(), "options": self.options, "seconds": round(self.seconds, 3),
            "checks": [_jsonable(asdict(c)) for c in self.checks],
        }


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x)   # non-finite numbers stay floats: the JSON writer says which (linmodel.strict_json)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def _point(grid: CertificationGrid, k: int) -> dict:
    return {"index": int(k), "joints_deg": np.round(np.rad2deg(grid.joints[k]), 4).tolist(),
            "payload_kg": float(grid.masses[k])}


