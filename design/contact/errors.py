"""Errors of contact-state estimation: every one is a :class:`ContactError`, a ``ValueError``.

Bad geometry raises :class:`ContactGeometryError`; a wrench that no contact state and
no friction cone can produce raises :class:`InfeasibleWrenchError`.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["ContactError", "ContactGeometryError", "InfeasibleWrenchError"]


class ContactError(ValueError):
    """Physically impossible contact input (base class)."""


class ContactGeometryError(ContactError):
    """A geometry value breaks a rule: the message names the field, value and rule."""


class InfeasibleWrenchError(ContactError):
    """No contact state, within its friction cones, produces the measured wrench."""


def _check(owner: str, name: str, value: float, ok: bool, rule: str) -> None:
    if not (isinstance(value, (int, float, np.floating)) and math.isfinite(value) and ok):
        raise ContactGeometryError(f"{owner}.{name} {rule} (got {value!r})")

