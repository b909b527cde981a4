"""Every ``--json`` output is strict JSON: no NaN or Infinity, a null with its reason beside it."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, strategies as st

from linmodel import strict_json

_FLOATS = st.floats(allow_nan=True, allow_infinity=True)
_JSON = st.recursive(st.one_of(st.none(), st.booleans(), st.integers(), _FLOATS, st.text(max_size=5)),
                     lambda inner: st.one_of(st.lists(inner, max_size=4),
                                             st.dictionaries(st.text(max_size=5), inner, max_size=4)),
                     max_leaves=20)


def _strict_parse(text: str):
    def refuse(word):
        raise ValueError(f"non-standard JSON constant {word}")
    return json.loads(text, parse_constant=refuse)


@given(st.dictionaries(st.text(max_size=5), _JSON, max_size=5))
def test_any_document_becomes_strict_json(doc):
    _strict_parse(strict_json.dumps(doc))


def test_nonfinite_numbers_become_null_with_their_reason():
    out = _strict_parse(strict_json.dumps({"gm": math.inf, "pm": 3.0, "x": [1.0, -math.inf, math.nan],
                                           "inner": {"y": np.float64("nan")}}))
    assert out["gm"] is None and out["gm_nonfinite"] == "inf" and out["pm"] == 3.0
    assert out["x"] == [1.0, None, None] and out["x_nonfinite"] == {"1": "-inf", "2": "nan"}
    assert out["inner"] == {"y": None, "y_nonfinite": "nan"}


_KEYS = st.text(max_size=5).filter(lambda k: not k.endswith(strict_json.NONFINITE_SUFFIX))
_FLAT = st.one_of(st.none(), st.booleans(), st.integers(), _FLOATS, st.text(max_size=5), st.lists(_FLOATS, max_size=4))
_RECORD = st.recursive(st.dictionaries(_KEYS, _FLAT, max_size=5),
                       lambda inner: st.dictionaries(_KEYS, st.one_of(_FLAT, inner), max_size=4), max_leaves=20)


def _canonical(x):
    """NaN made comparable; int and float kept apart."""
    if isinstance(x, dict):
        return {k: _canonical(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_canonical(v) for v in x]
    if isinstance(x, float):
        return ("float", "nan" if math.isnan(x) else x)
    return (type(x).__name__, x)


@given(_RECORD)
def test_strict_json_round_trips_through_loads(doc):
    """What the sweep store writes and reads: the document back, non-finite numbers included
    (objects of numbers, lists of numbers, nested objects; no key of its own ending in _nonfinite)."""
    text = strict_json.dumps(doc, sort_keys=True)
    assert _canonical(strict_json.loads(text)) == _canonical(doc)


def test_loads_refuses_what_is_not_strict():
    with pytest.raises(ValueError, match="not strict JSON: Infinity"):
        strict_json.loads('{"a": Infinity}')


@pytest.mark.parametrize("argv", [["bode", "--json", "--freq", "0.5"],
                                  ["certify", "--json", "--grid", "1", "--scope", "sampled", "--quiet"]])
def test_commands_write_strict_json(argv, capsys):
    from reports.cli import main
    assert main(argv) in (0, 1)
    _strict_parse(capsys.readouterr().out)
