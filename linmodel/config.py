"""Schema-driven loading of TOML tables into frozen dataclasses.

Every configuration section (robot, scenario) is a frozen dataclass whose
fields carry their validation rule in ``metadata``; :func:`build` walks the
fields, so adding a section is adding a dataclass, not another parser.

Errors are :class:`RobotConfigError` with the key path, the value and the rule,
e.g. ``links[1].mass must be > 0 (got -3.0)``; unknown keys name the closest
known key. Every field of a file is checked before the error is raised, so one
run lists all of its problems (up to :data:`MAX_ERRORS`, one per line). A value
in a radians field that looks like degrees (``|value| > 2 pi``) is accepted
with a :class:`RobotConfigWarning`.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import tomllib
import types
import typing
import warnings
from pathlib import Path
from typing import Any, Callable

__all__ = ["RobotConfigError", "RobotConfigWarning", "MAX_ERRORS", "MAX_FILE_BYTES", "spec", "in_range", "build", "read_toml", "to_toml"]

MAX_ERRORS = 20
"""At most this many problems are listed for one file; the rest are counted."""


class RobotConfigError(ValueError):
    """A robot or scenario file (or dict) breaks rules; each line names a key, its value and the rule.

    ``errors`` lists every problem found (one line each); ``str(error)`` shows the first
    :data:`MAX_ERRORS` of them, one per line.
    """

    def __init__(self, errors: "str | list[str]"):
        self.errors: list[str] = [errors] if isinstance(errors, str) else list(errors)
        shown = self.errors[:MAX_ERRORS]
        more = len(self.errors) - len(shown)
        super().__init__("\n".join(shown + ([f"... and {more} more"] if more > 0 else [])))

    def with_source(self, source: object) -> "RobotConfigError":
        """The same problems, each line prefixed with the file (or other source) they are in."""
        return RobotConfigError([f"{source}: {line}" for line in self.errors])


class RobotConfigWarning(UserWarning):
    """A value is accepted but probably not what was meant (an angle that looks like degrees)."""


Rule = Callable[[Any], "str | None"]


def spec(default: Any = dataclasses.MISSING, *, rule: str | Rule | None = None,
         length: int | str | None = None, doc: str = "", unit: str = "") -> Any:
    """A dataclass field with its validation rule.

    ``rule``: ``"positive"`` (> 0), ``"nonnegative"`` (>= 0), ``"fraction"`` (0..1),
    or a callable returning an error text (``"must be ..."``) or None.
    ``length``: the required length of a list field, an int or the name of a
    context value (``"links"``: one entry per link), checked by :func:`build`.
    """
    meta = {"rule": rule, "length": length, "doc": doc, "unit": unit}
    if isinstance(default, list):
        default = tuple(default)  # frozen descriptions hold tuples
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


_RULES: dict[str, tuple[Callable[[float], bool], str]] = {
    "positive": (lambda v: v > 0, "must be > 0"),
    "nonnegative": (lambda v: v >= 0, "must be >= 0"),
    "fraction": (lambda v: 0 <= v <= 1, "must be in [0, 1]"),
}


def in_range(lo: float, hi: float, why: str = "") -> Rule:
    """A rule: every number of the value within ``[lo, hi]`` (``why``: the reason for the bound)."""
    def rule(value: Any) -> str | None:
        items = value if isinstance(value, tuple) else (value,)
        if any(isinstance(v, (int, float)) and not lo <= v <= hi for v in items):
            return f"must be in [{lo:g}, {hi:g}]" + (f" ({why})" if why else "")
        return None
    return rule


def _fmt(value: Any) -> str:
    return repr(value) if isinstance(value, str) else str(value)


def _check_rule(path: str, value: Any, rule: str | Rule | None) -> None:
    if rule is None:
        return
    items = value if isinstance(value, tuple) else (value,)
    if isinstance(rule, str):
        test, text = _RULES[rule]
        for i, v in enumerate(items):
            if isinstance(v, (int, float)) and not test(v):
                where = f"{path}[{i}]" if isinstance(value, tuple) else path
                raise RobotConfigError(f"{where} {text} (got {_fmt(v)})")
        return
    message = rule(value)
    if message:
        raise RobotConfigError(f"{path} {message} (got {_fmt(value)})")


def _convert(path: str, value: Any, tp: Any, meta: dict, context: dict) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        non_none = [a for a in args if a is not type(None)]
        if value is None:
            return None
        return _convert(path, value, non_none[0], meta, context)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise RobotConfigError(f"{path} must be a table (got {_fmt(value)})")
        return build(tp, value, path, context)
    if origin is tuple:
        elem = args[0]
        if not isinstance(value, (list, tuple)):
            raise RobotConfigError(f"{path} must be a list (got {_fmt(value)})")
        want = meta.get("length")
        if isinstance(want, str):
            want = context.get(want)
        if want is not None and len(value) != want:
            what = f"one entry per link ({want})" if meta.get("length") == "links" else f"{want} entries"
            raise RobotConfigError(f"{path} must have {what} (got {len(value)}: {_fmt(list(value))})")
        elem_meta = {"unit": meta.get("unit", "")}
        return _convert_items(path, value, elem, elem_meta, context)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise RobotConfigError(f"{path} must be a number (got {_fmt(value)})")
        try:
            number = float(value)
        except OverflowError:
            raise RobotConfigError(f"{path} must be finite (got an integer of {len(str(value))} digits)") from None
        if not math.isfinite(number):
            raise RobotConfigError(f"{path} must be finite (got {_fmt(value)})")
        if meta.get("unit") == "rad" and abs(number) > 2 * math.pi:
            warnings.warn(f"{path} = {_fmt(value)} is in radians; {_fmt(value)} rad is "
                          f"{math.degrees(number):.0f} deg: was degrees meant?", RobotConfigWarning, stacklevel=2)
        return number
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise RobotConfigError(f"{path} must be an integer (got {_fmt(value)})")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise RobotConfigError(f"{path} must be true or false (got {_fmt(value)})")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise RobotConfigError(f"{path} must be a string (got {_fmt(value)})")
        return value
    raise TypeError(f"unsupported field type {tp!r} at {path}")  # a schema bug, not user input


def _convert_items(path: str, value: Any, elem: Any, meta: dict, context: dict) -> tuple:
    """Each item of a list converted; the errors of all items raised together."""
    out, errors = [], []
    for i, v in enumerate(value):
        try:
            out.append(_convert(f"{path}[{i}]", v, elem, meta, context))
        except RobotConfigError as e:
            errors.extend(e.errors)
    if errors:
        raise RobotConfigError(errors)
    return tuple(out)


@functools.lru_cache(maxsize=None)
def _schema(cls: type) -> tuple[dict, dict]:
    # A class's type hints and fields, resolved once: resolving them is most of the cost of a build.
    return typing.get_type_hints(cls), {f.name: f for f in dataclasses.fields(cls) if f.init}


def build(cls: type, data: dict, path: str = "", context: dict | None = None) -> Any:
    """Build dataclass ``cls`` from a TOML table, validating every field.

    ``context`` carries values other fields' lengths refer to (``{"links": 3}``);
    a class may define ``_validate(self, path)`` for rules across fields, and
    ``_context(data)`` to add context for its children.
    """
    context = dict(context or {})
    if hasattr(cls, "_context"):
        context.update(cls._context(data))
    hints, fields = _schema(cls)
    prefix = f"{path}." if path else ""
    errors: list[str] = []
    for key in data:
        if key not in fields:
            close = difflib.get_close_matches(key, list(fields), n=1, cutoff=0.5)
            hint = f"; did you mean '{prefix}{close[0]}'?" if close else f"; known keys: {', '.join(fields)}"
            errors.append(f"{prefix}{key} is not a known key{hint}")
    kwargs = {}
    for name, f in fields.items():
        key_path = f"{prefix}{name}"
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                errors.append(f"{key_path} is required (missing)")
            continue
        try:
            value = _convert(key_path, data[name], hints[name], dict(f.metadata), context)
            _check_rule(key_path, value, f.metadata.get("rule"))
        except RobotConfigError as e:
            errors.extend(e.errors)
            continue
        kwargs[name] = value
    if errors:
        raise RobotConfigError(errors)
    obj = cls(**kwargs)
    if hasattr(obj, "_validate"):
        obj._validate(path)
    return obj


MAX_FILE_BYTES = 1 << 20
"""A robot or scenario file larger than this (1 MiB) is refused before it is read whole."""


def read_toml(path: str | Path) -> dict:
    """Parse a TOML file of at most :data:`MAX_FILE_BYTES`, UTF-8; every failure (unreadable,
    too large, not UTF-8, TOML syntax) becomes a one-line RobotConfigError naming the file."""
    p = Path(path)
    try:
        with open(p, "rb") as f:  # bounded read: a device or a huge file never fills memory
            raw = f.read(MAX_FILE_BYTES + 1)
    except OSError as e:
        raise RobotConfigError(f"{p}: cannot read file ({e.strerror or e})") from e
    if len(raw) > MAX_FILE_BYTES:
        raise RobotConfigError(f"{p}: file is larger than {MAX_FILE_BYTES} bytes (the limit for a robot or scenario file)")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise RobotConfigError(f"{p}: not UTF-8 text (byte {e.start}: {raw[e.start:e.start + 1]!r})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise RobotConfigError(f"{p}: TOML syntax error: {e}") from e


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return str(v)


def to_toml(obj: Any) -> str:
    """Serialise a config dataclass back to TOML (tables and arrays of tables)."""
    lines: list[str] = []

    def emit(o: Any, name: str, array: bool) -> None:
        scalars, tables = [], []
        for f in dataclasses.fields(o):
            v = getattr(o, f.name)
            if v is None:
                continue
            if dataclasses.is_dataclass(v):
                tables.append((f.name, v, False))
            elif isinstance(v, tuple) and v and dataclasses.is_dataclass(v[0]):
                tables.extend((f.name, x, True) for x in v)
            else:
                scalars.append((f.name, v))
        if name:
            lines.append(f"\n[[{name}]]" if array else f"\n[{name}]")
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in scalars)
        for k, v, arr in tables:
            emit(v, f"{name}.{k}" if name else k, arr)

    emit(obj, "", False)
    return "\n".join(lines).lstrip() + "\n"
