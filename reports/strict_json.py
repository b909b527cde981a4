"""JSON that every parser reads: no ``NaN`` or ``Infinity``.

A number that is not finite (an infinite gain margin: no phase crossover; a margin not computed)
becomes ``null``, and the object that held it gains ``"<key>_nonfinite"``: ``"inf"``, ``"-inf"`` or
``"nan"``, so a script sees the reason beside the null. In a list the entry is ``null`` and the
list's owner gains ``"<key>_nonfinite"``: the indices and values, e.g. ``{"2": "inf"}``.
"""

from __future__ import annotations

import json
import math
from typing import Any, TextIO

import numpy as np

__all__ = ["strict", "dumps", "dump"]


def _word(v: float) -> str:
    return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")


def _value(x: Any) -> tuple[Any, Any]:
    """``(strict value, reason)``: the reason is a word for a non-finite number, a dict of index ->
    word for a list that held some, else None."""
    if isinstance(x, dict):
        return strict(x), None
    if isinstance(x, np.ndarray):
        x = x.tolist()
    if isinstance(x, (list, tuple)):
        out, why = [], {}
        for i, v in enumerate(x):
            s, r = _value(v)
            out.append(s)
            if isinstance(r, str):
                why[str(i)] = r
        return out, (why or None)
    if isinstance(x, (bool, np.bool_)):
        return bool(x), None
    if isinstance(x, (np.integer,)):
        return int(x), None
    if isinstance(x, (float, np.floating)):
        v = float(x)
        return (v, None) if math.isfinite(v) else (None, _word(v))
    return x, None


def strict(data: dict) -> dict:
    """``data`` with every non-finite number replaced as the module says (recursively)."""
    out: dict = {}
    for k, v in data.items():
        s, why = _value(v)
        out[str(k)] = s
        if why is not None:
            out[f"{k}_nonfinite"] = why
    return out


def dumps(data: dict, **kwargs) -> str:
    """:func:`json.dumps` of :func:`strict` ``data``; refuses any non-finite number left."""
    return json.dumps(strict(data), allow_nan=False, **kwargs)


def dump(data: dict, fp: TextIO, **kwargs) -> None:
    """:func:`json.dump` of :func:`strict` ``data`` (as :func:`dumps`)."""
    json.dump(strict(data), fp, allow_nan=False, **kwargs)
