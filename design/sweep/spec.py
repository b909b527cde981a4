"""The sweep file: a base robot, the swept parameters by robot-file key path, the analyses.

A sweep file is TOML (key paths are the robot file's: ``payload.mass``,
``vehicle.stiffness[1]``, ``links[0].length``, ``controller.kp[0]``,
``controller.sample_rate_hz``)::

    robot = "paper"                      # or a robot file, relative to the sweep file
    batch = 100                          # variants per task

    [sampling]
    method = "grid"                      # "grid" (every combination), "latin_hypercube", "random"
    count = 1000                         # points for latin_hypercube / random
    seed = 0                             # their draws (stored: a rerun is bit-identical)

    [[parameters]]
    key = "payload.mass"
    values = [0.0, 4.0, 8.0]             # a list, or a grid:
    [[parameters]]
    key = "vehicle.stiffness[1]"
    scale = "log"                        # "linear" (default) or "log"
    min = 2e4
    max = 2e6
    count = 10                           # grid points (method = "grid")

    [analyses.linear]                    # Bode gains with and without DDC, continuous margins
    frequencies_hz = [0.1, 0.5, 1.0, 2.0, 5.0]

With ``latin_hypercube`` (``scipy.stats.qmc.LatinHypercube``) or ``random`` the parameters'
``[min, max]`` boxes are sampled (uniformly in ``log`` for ``scale = "log"``; a ``values``
list is sampled by index). Every problem is a :class:`linmodel.RobotConfigError` naming the
key, the value and the rule, and every variant is validated as a robot file
(:func:`linmodel.robot_from_dict`) before any work starts.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

import linmodel
from linmodel.config import RobotConfigError, build, in_range, read_toml, spec
from linmodel.linearise import ERRORS

__all__ = ["SweepSpec", "Parameter", "Sampling", "Analyses", "LinearAnalysis", "CertifyAnalysis",
           "Table2Analysis", "ZmpAnalysis", "Variant", "load_sweep", "sweep_from_dict", "set_key",
           "variant_robot", "example_sweep_toml"]


def _scale(v: str) -> str | None:
    return None if v in ("linear", "log") else "must be 'linear' or 'log'"


def _method(v: str) -> str | None:
    return None if v in ("grid", "latin_hypercube", "random") else "must be 'grid', 'latin_hypercube' or 'random'"


def _key_rule(v: str) -> str | None:
    return None if _KEY.fullmatch(v) else "must be a robot-file key path such as 'links[0].length'"


_KEY = re.compile(r"[a-z_]+(\[\d+\])?(\.[a-z_]+(\[\d+\])?)*")


@dataclass(frozen=True)
class Parameter:
    """One swept robot-file key: a ``values`` list, or ``[min, max]`` with ``count`` grid points."""

    key: str = spec(rule=_key_rule, doc="robot-file key path")
    values: tuple[float, ...] | None = spec(None, doc="the values, as given")
    min: float | None = spec(None)
    max: float | None = spec(None)
    count: int | None = spec(None, rule="positive", doc="grid points (method grid)")
    scale: str = spec("linear", rule=_scale)

    def _validate(self, path: str) -> None:
        if self.values is not None:
            if self.min is not None or self.max is not None or self.count is not None:
                raise RobotConfigError(f"{path}.values cannot be given with min/max/count (got both)")
            if not self.values:
                raise RobotConfigError(f"{path}.values must not be empty (got [])")
            return
        if self.min is None or self.max is None:
            raise RobotConfigError(f"{path} needs values, or min and max (missing {'min' if self.min is None else 'max'})")
        if not self.min <= self.max:
            raise RobotConfigError(f"{path}.max must be >= min (got min {self.min:g}, max {self.max:g})")
        if self.scale == "log" and self.min <= 0:
            raise RobotConfigError(f"{path}.min must be > 0 with scale = 'log' (got {self.min:g})")

    def grid(self) -> np.ndarray:
        """The values of a grid sweep."""
        if self.values is not None:
            return np.asarray(self.values, dtype=float)
        count = self.count or 1
        if self.scale == "log":
            return np.geomspace(self.min, self.max, count)
        return np.linspace(self.min, self.max, count)

    def from_unit(self, u: np.ndarray) -> np.ndarray:
        """Samples in [0, 1) mapped onto the box (or onto the values, by index)."""
        if self.values is not None:
            vals = np.asarray(self.values, dtype=float)
            return vals[np.minimum((u * len(vals)).astype(int), len(vals) - 1)]
        if self.scale == "log":
            return np.exp(np.log(self.min) + u * (np.log(self.max) - np.log(self.min)))
        return self.min + u * (self.max - self.min)


@dataclass(frozen=True)
class Sampling:
    method: str = spec("grid", rule=_method)
    count: int | None = spec(None, rule="positive", doc="points for latin_hypercube / random")
    seed: int = spec(0, rule="nonnegative")


@dataclass(frozen=True)
class LinearAnalysis:
    """Bode gains with and without DDC (``design.loops``) and the continuous joint margins."""

    frequencies_hz: tuple[float, ...] = spec([0.1, 0.5, 1.0, 2.0, 5.0], rule="positive", unit="Hz")
    inputs: tuple[str, ...] = spec(["theta_v"], rule=lambda v: None if set(v) <= {"x_v", "y_v", "theta_v"}
                                   else "must be among 'x_v', 'y_v', 'theta_v'")
    outputs: tuple[str, ...] = spec(["x_err_vehicle", "y_err_vehicle"],
                                    rule=lambda v: None if set(v) <= set(ERRORS)
                                    else f"must be among {list(ERRORS)}")


@dataclass(frozen=True)
class CertifyAnalysis:
    """``design.stability.certify`` on an ``n_per_axis`` grid: verdict, failing check, margins."""

    n_per_axis: int = spec(3, rule=in_range(2, 12, "grid points per axis"))
    simulations: int = spec(1, rule=in_range(1, 100, "nonlinear Lyapunov simulations"))
    robust: bool = spec(False, doc="also the common-Lyapunov LMI (information; most of the time)")
    compiled: bool | None = spec(None, doc="evaluate the loops through C, one build for every variant; default: "
                                           "where the variants' grid points together reach 1,000 and the loop "
                                           "compiles in seconds")


@dataclass(frozen=True)
class Table2Analysis:
    """Table 2's rows (base oscillation with and without DDC) by the sampled simulation."""

    frequencies_hz: tuple[float, ...] = spec([0.5, 1.0], rule="positive", unit="Hz")
    settle_s: float = spec(2.0, rule="nonnegative", unit="s")
    window_s: float = spec(1.0, rule="positive", unit="s")


@dataclass(frozen=True)
class ZmpAnalysis:
    """The zero-moment point's extremes over the fast swing (without, optionally with, the filter)."""

    move_s: float = spec(0.6, rule="positive", unit="s")
    hold_s: float = spec(0.6, rule="nonnegative", unit="s")
    filter: bool = spec(False, doc="also run the swing through the tip-over filter")


@dataclass(frozen=True)
class Analyses:
    linear: LinearAnalysis | None = spec(None)
    certify: CertifyAnalysis | None = spec(None)
    table2: Table2Analysis | None = spec(None)
    zmp: ZmpAnalysis | None = spec(None)

    def _validate(self, path: str) -> None:
        if all(getattr(self, f.name) is None for f in dataclasses.fields(self)):
            raise RobotConfigError("analyses must name at least one of linear, certify, table2, zmp (got none)")


@dataclass(frozen=True)
class _SweepFile:
    parameters: tuple[Parameter, ...] = spec(rule=lambda v: None if v else "must list at least one parameter")
    analyses: Analyses = spec()
    robot: str = spec("paper", doc="'paper' or a robot file relative to the sweep file")
    name: str = spec("sweep")
    batch: int = spec(100, rule=in_range(1, 100000, "variants per task"))
    sampling: Sampling = spec(Sampling())
    max_variants: int = spec(2_000_000, rule="positive")

    def _validate(self, path: str) -> None:
        keys = [p.key for p in self.parameters]
        dup = sorted({k for k in keys if keys.count(k) > 1})
        if dup:
            raise RobotConfigError(f"parameters key {dup[0]!r} is swept twice (got {keys.count(dup[0])} entries)")
        if self.sampling.method != "grid" and self.sampling.count is None:
            raise RobotConfigError(f"sampling.count is required with method = {self.sampling.method!r} (missing)")


@dataclass(frozen=True)
class Variant:
    """One robot of the sweep: its index, content hash and parameter values (by key)."""

    index: int
    hash: str
    values: tuple[float, ...]


@dataclass(frozen=True, eq=False)
class SweepSpec:
    """A validated sweep: the base robot (as its TOML table), the parameters, the analyses."""

    source: str
    name: str
    base: dict
    base_name: str
    parameters: tuple[Parameter, ...]
    analyses: Analyses
    sampling: Sampling
    batch: int
    points: np.ndarray          # (variants, parameters)
    variants: tuple[Variant, ...]
    robots: tuple[linmodel.Robot, ...]

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(p.key for p in self.parameters)

    def robot(self, variant: Variant) -> linmodel.Robot:
        """The variant's robot (validated when the sweep was loaded)."""
        return self.robots[variant.index]

    def robot_dict(self, variant: Variant) -> dict:
        data = _copy(self.base)
        for k, v in zip(self.keys, variant.values):
            set_key(data, k, v)
        return data

    def analyses_json(self) -> dict:
        return _plain(self.analyses)


def _plain(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj):
        return {f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple):
        return [_plain(x) for x in obj]
    return obj


_TOKEN = re.compile(r"([a-z_]+)(?:\[(\d+)\])?")


def set_key(data: dict, key: str, value: float) -> None:
    """Set robot-file key path ``key`` (``links[0].length``) in a parsed robot table, in place.

    Tables on the way are created; a list index must exist in the base robot.
    """
    parts = key.split(".")
    node: Any = data
    for depth, part in enumerate(parts):
        name, index = _TOKEN.fullmatch(part).groups()
        last = depth == len(parts) - 1
        where = ".".join(parts[:depth + 1])
        if index is None:
            if last:
                node[name] = value
                return
            node = node.setdefault(name, {})
            if not isinstance(node, dict):
                raise RobotConfigError(f"parameters key {key!r}: {where} is not a table in the base robot")
            continue
        seq = node.get(name)
        if not isinstance(seq, list) or int(index) >= len(seq):
            size = len(seq) if isinstance(seq, list) else 0
            raise RobotConfigError(f"parameters key {key!r}: the base robot's {name} has {size} entries "
                                   f"(index {index} does not exist)")
        if last:
            seq[int(index)] = value
            return
        node = seq[int(index)]


def _copy(x: Any) -> Any:
    # A parsed TOML table holds only dicts, lists and immutable scalars (faster than deepcopy).
    if isinstance(x, dict):
        return {k: _copy(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_copy(v) for v in x]
    return x


def variant_robot(base: dict, keys: tuple[str, ...], values: tuple[float, ...]) -> linmodel.Robot:
    data = _copy(base)
    for k, v in zip(keys, values):
        set_key(data, k, v)
    return linmodel.robot_from_dict(data)


def _points(sp: _SweepFile) -> np.ndarray:
    params = sp.parameters
    s = sp.sampling
    if s.method == "grid":
        grids = [p.grid() for p in params]
        total = math.prod(len(g) for g in grids)
        if total > sp.max_variants:
            raise RobotConfigError(f"parameters make {total} variants, more than max_variants ({sp.max_variants})")
        mesh = np.meshgrid(*grids, indexing="ij")
        return np.stack([m.ravel() for m in mesh], axis=1)
    if s.count > sp.max_variants:
        raise RobotConfigError(f"sampling.count must be at most max_variants ({sp.max_variants}) (got {s.count})")
    if s.method == "latin_hypercube":
        from scipy.stats import qmc
        u = qmc.LatinHypercube(d=len(params), rng=np.random.default_rng(s.seed)).random(s.count)
    else:
        u = np.random.default_rng(s.seed).random((s.count, len(params)))
    return np.stack([p.from_unit(u[:, k]) for k, p in enumerate(params)], axis=1)


def _digest(base: dict, analyses: dict) -> hashlib._Hash:
    h = hashlib.sha256()
    h.update(json.dumps({"robot": base, "analyses": analyses, "version": linmodel.__version__},
                        sort_keys=True, default=repr).encode())
    return h


def variant_hash(prefix: hashlib._Hash, keys: tuple[str, ...], values: tuple[float, ...]) -> str:
    """The content hash of a variant: base robot, analyses, and each key = value (exact, float.hex)."""
    h = prefix.copy()
    h.update(";".join(f"{k}={float(v).hex()}" for k, v in sorted(zip(keys, values))).encode())
    return h.hexdigest()[:20]


def sweep_from_dict(data: dict, source: str = "", folder: Path | None = None) -> SweepSpec:
    """Validate a parsed sweep table (RobotConfigError on bad input, every variant included)."""
    sp = build(_SweepFile, data)
    base, base_name = _base_robot(sp.robot, folder)
    points = _points(sp)
    keys = tuple(p.key for p in sp.parameters)
    analyses = _plain(sp.analyses)
    prefix = _digest(base, analyses)
    variants, robots = [], []
    for i, row in enumerate(points):
        values = tuple(float(v) for v in row)
        try:
            robots.append(variant_robot(base, keys, values))
        except RobotConfigError as e:
            shown = ", ".join(f"{k} = {v:g}" for k, v in zip(keys, values))
            raise RobotConfigError([f"variant {i} ({shown}): {line}" for line in e.errors]) from None
        variants.append(Variant(i, variant_hash(prefix, keys, values), values))
    resolved = sp.analyses
    if sp.analyses.certify is not None and robots:
        _check_certify_cost(robots[0], sp.analyses.certify.n_per_axis)
        resolved = replace(resolved, certify=_certify_compiled(sp.analyses.certify, robots[0], len(robots)))
    return SweepSpec(source=source, name=sp.name, base=base, base_name=base_name, parameters=sp.parameters,
                     analyses=resolved, sampling=sp.sampling, batch=sp.batch, points=points,
                     variants=tuple(variants), robots=tuple(robots))


def _certify_compiled(cfg: CertifyAnalysis, robot: linmodel.Robot, count: int) -> CertifyAnalysis:
    """``cfg`` with ``compiled`` decided (:func:`design.stability.cost.compile_worth_it` on the grid
    points of all ``count`` variants: they share one build of the loops), from the spec alone, so
    every run and resumption of a sweep computes the same way."""
    if cfg.compiled is not None:
        return cfg
    from ..stability.cost import compile_worth_it
    from ..stability.grid import grid_points
    return replace(cfg, compiled=compile_worth_it(robot, count * grid_points(robot.n, cfg.n_per_axis)))


def _check_certify_cost(robot: linmodel.Robot, n: int) -> None:
    """A variant's certificate within one process's limits (:mod:`design.stability.cost`: the
    variants share the base robot's links, so its estimate is theirs), refused before any work."""
    from ..stability.cost import DEFAULT_MAX_SECONDS, certify_cost, finest_grid, memory_limit_bytes
    limits = (DEFAULT_MAX_SECONDS, memory_limit_bytes())
    if finest_grid(robot, n, *limits, lowest=n, information=False) == n:
        return
    cost = certify_cost(robot, n, information=False)
    fits = finest_grid(robot, n - 1, *limits, lowest=2, information=False)
    hint = f"use n_per_axis = {fits} or less" if fits else "no grid of 2 or more points per axis fits"
    raise RobotConfigError(f"analyses.certify.n_per_axis = {n}: {cost.points:,} grid points per variant of this "
                           f"{robot.n}-link robot, estimated {cost.bytes / 2 ** 30:.1f} GB and {cost.seconds:,.0f} s "
                           f"a variant, more than {memory_limit_bytes() / 2 ** 30:.1f} GB or {DEFAULT_MAX_SECONDS:g} s; "
                           f"{hint}")


def _base_robot(robot: str, folder: Path | None) -> tuple[dict, str]:
    if robot == "paper":
        return tomllib.loads(linmodel.example_toml()), "paper"
    path = Path(robot)
    if not path.is_absolute() and folder is not None:
        path = folder / path
    data = read_toml(path)
    try:
        linmodel.robot_from_dict(data)
    except RobotConfigError as e:
        raise e.with_source(path) from None
    return data, str(path)


def load_sweep(path: str | Path) -> SweepSpec:
    """Load and validate a sweep file (:class:`linmodel.RobotConfigError`, prefixed with the file)."""
    path = Path(path)
    data = read_toml(path)
    try:
        return sweep_from_dict(data, str(path), path.parent)
    except RobotConfigError as e:
        if e.errors and e.errors[0].startswith(str(path)):
            raise
        raise e.with_source(path) from None


def example_sweep_toml() -> str:
    """The shipped example sweep file (payload x suspension stiffness x mount height, 1,000 variants)."""
    from importlib import resources
    return resources.files("design.sweep").joinpath("data/example_sweep.toml").read_text(encoding="utf-8")
