"""Named layouts of stacked state vectors: split, join and zero-fill by name, never by position.

>>> lay = Layout([("q", 4), ("qd", 4), ("buf", 0)])
>>> lay.size
8
>>> parts = lay.split(np.arange(8.0)); parts["qd"]
array([4., 5., 6., 7.])
>>> lay.join(q=np.ones(4)).tolist()          # missing parts are zero-filled
[1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0]
"""

from __future__ import annotations

from typing import Iterable

import casadi as ca
import numpy as np

__all__ = ["Layout"]


class Layout:
    """An ordered list of ``(name, size)`` parts of a flat vector (NumPy or CasADi)."""

    def __init__(self, parts: Iterable[tuple[str, int]]):
        self.parts: tuple[tuple[str, int], ...] = tuple((str(n), int(s)) for n, s in parts)
        names = [n for n, _ in self.parts]
        if len(set(names)) != len(names):
            raise ValueError(f"layout names must be unique (got {names})")
        self.slices: dict[str, slice] = {}
        i = 0
        for name, size in self.parts:
            if size < 0:
                raise ValueError(f"layout part {name!r} has negative size {size}")
            self.slices[name] = slice(i, i + size)
            i += size
        self.size = i

    def __repr__(self) -> str:
        return f"Layout({list(self.parts)!r})"

    def __contains__(self, name: str) -> bool:
        return name in self.slices

    def sizes(self) -> dict[str, int]:
        return dict(self.parts)

    def split(self, v) -> dict:
        """``{name: v[slice]}`` for a vector (or the leading axis of a NumPy array) of this layout."""
        if v.shape[0] != self.size:
            raise ValueError(f"vector of length {v.shape[0]} does not fit layout of size {self.size}")
        return {name: v[sl] for name, sl in self.slices.items()}

    def join(self, symbolic: bool = False, **values):
        """The stacked vector; parts not given are zeros. CasADi if any value is symbolic."""
        unknown = set(values) - set(self.slices)
        if unknown:
            raise KeyError(f"not in layout: {sorted(unknown)}")
        if symbolic or any(isinstance(v, (ca.SX, ca.MX, ca.DM)) for v in values.values()):
            pieces = [ca.reshape(values[n], s, 1) if n in values else ca.DM.zeros(s, 1)
                      for n, s in self.parts if s > 0]
            return ca.vertcat(*pieces) if pieces else ca.DM.zeros(0, 1)
        out = np.zeros(self.size)
        for name, value in values.items():
            out[self.slices[name]] = np.asarray(value, dtype=float).reshape(-1)
        return out

    def index(self, name: str, i: int = 0) -> int:
        """Position of element ``i`` of part ``name`` in the flat vector."""
        sl = self.slices[name]
        if not 0 <= i < sl.stop - sl.start:
            raise IndexError(f"{name}[{i}] outside its size {sl.stop - sl.start}")
        return sl.start + i
