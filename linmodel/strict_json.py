"""JSON that every parser reads: no ``NaN`` or ``Infinity``.

A number that is not finite (an infinite gain margin: no phase crossover; a margin not computed)
becomes ``null``, and the object that held it gains ``"<key>_nonfinite"``: ``"inf"``, ``"-inf"`` or
``"nan"``, so a script sees the reason beside the null. In a list the entry is ``null`` and the
list's owner gains ``"<key>_nonfinite"``: the indices and values, e.g. ``{"2": "inf"}``.

Every ``--json`` output of ``ddc`` is written so, and so is a sweep's store of results
(:mod:`design.sweep.store`), which reads its records back with :func:`loads`: :func:`restore`
puts the non-finite numbers back where the reasons say, so a record round-trips exactly (finite
floats by their shortest ``repr``). A document that already holds a key ``<key>_nonfinite`` of its
own beside ``<key>`` is not restored faithfully (no result of the package is named so).
"""

from __future__ import annotations

import json
import math
from typing import Any, TextIO

import numpy as np

__all__ = ["strict", "dumps", "dump", "restore", "loads", "NONFINITE_SUFFIX"]

#: The suffix of the key that gives the reason beside a ``null``.
NONFINITE_SUFFIX = "_nonfinite"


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
            out[f"{k}{NONFINITE_SUFFIX}"] = why
    return out


def dumps(data: dict, **kwargs) -> str:
    """:func:`json.dumps` of :func:`strict` ``data``; refuses any non-finite number left."""
    return json.dumps(strict(data), allow_nan=False, **kwargs)


def dump(data: dict, fp: TextIO, **kwargs) -> None:
    """:func:`json.dump` of :func:`strict` ``data`` (as :func:`dumps`)."""
    json.dump(strict(data), fp, allow_nan=False, **kwargs)


_NUMBER = {"inf": math.inf, "-inf": -math.inf, "nan": math.nan}


def restore(data: dict) -> dict:
    """The inverse of :func:`strict` on what JSON parsing gives back: every ``null`` with a reason
    ``"<key>_nonfinite"`` beside it is the number again (``inf``, ``-inf``, ``nan``; in a list at
    the indices named), and the reason keys are dropped (recursively, in lists of objects too)."""
    out: dict = {}
    for k, v in data.items():
        if k.endswith(NONFINITE_SUFFIX) and k[:-len(NONFINITE_SUFFIX)] in data:
            continue
        why = data.get(f"{k}{NONFINITE_SUFFIX}")
        if isinstance(v, dict):
            v = restore(v)
        elif isinstance(v, list):
            v = [restore(x) if isinstance(x, dict) else x for x in v]
            if isinstance(why, dict):
                for i, word in why.items():
                    v[int(i)] = _NUMBER[word]
        elif v is None and isinstance(why, str):
            v = _NUMBER[why]
        out[k] = v
    return out


def loads(text: str | bytes) -> dict:
    """Parse strict JSON (``NaN`` and ``Infinity`` refused: ValueError) and :func:`restore` it."""
    def refuse(word: str):
        raise ValueError(f"not strict JSON: {word}")
    return restore(json.loads(text, parse_constant=refuse))
