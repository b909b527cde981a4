"""The sweep's result store: one small JSON file per variant, keyed by its content hash.

``<out>/variants/<hh>/<hash>.json`` holds ``{"hash", "index", "values", "result", "error"}``,
written to a temporary name and renamed, so a file is whole or absent: a run that is killed,
crashes or loses a worker leaves only finished variants, and the next run of the same sweep
computes the rest. The hash covers the base robot, the analyses and every swept value
(:func:`design.sweep.spec.variant_hash`), so changing any of them computes afresh. The records
are strict JSON (:mod:`linmodel.strict_json`): a number that is not finite (an infinite gain
margin: no phase crossover) is ``null`` with ``"<key>_nonfinite": "inf"`` (``"-inf"``, ``"nan"``)
beside it, and reading puts the number back, so the table shows ``inf`` as the computed record
did. JSON floats round-trip exactly (shortest ``repr``), so a table read from the store is the
computed one bit for bit. The folder is marked with :data:`SWEEP_MARKER`; a folder without it
that is not empty is never written into.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from linmodel import strict_json

from .spec import SweepSpec

__all__ = ["SweepStore", "SWEEP_MARKER", "result_table", "StoreError"]

SWEEP_MARKER = ".mobile-ddc-sweep"


class StoreError(ValueError):
    """The output folder cannot be used (not ours, not a folder)."""


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


class SweepStore:
    """The per-variant records of the sweep folder ``root``."""

    def __init__(self, root: str | Path, spec: SweepSpec | None = None):
        self.root = Path(root)
        if self.root.exists() and not self.root.is_dir():
            raise StoreError(f"--out {self.root} is a file, not a folder")
        if self.root.is_dir() and any(self.root.iterdir()) and not (self.root / SWEEP_MARKER).exists():
            raise StoreError(f"--out {self.root} is a folder that ddc sweep did not make (no {SWEEP_MARKER}); "
                             "choose a new or an earlier sweep's folder")
        self.root.mkdir(parents=True, exist_ok=True)
        if not (self.root / SWEEP_MARKER).exists():
            atomic_write(self.root / SWEEP_MARKER, json.dumps({"written_by": "ddc sweep"}).encode() + b"\n")
        self.variants = self.root / "variants"

    def path(self, hash: str) -> Path:
        return self.variants / hash[:2] / f"{hash}.json"

    def has(self, hash: str) -> bool:
        return self.path(hash).exists()

    def save(self, record: dict[str, Any]) -> None:
        """Store ``record`` as strict JSON (non-finite numbers ``null``, the reason beside them)."""
        atomic_write(self.path(record["hash"]), strict_json.dumps(record, sort_keys=True).encode())

    def load(self, hash: str) -> dict[str, Any]:
        """The stored record with its non-finite numbers restored (:func:`linmodel.strict_json.restore`;
        an earlier version's ``Infinity``/``NaN`` read as they are)."""
        return strict_json.restore(json.loads(self.path(hash).read_text(encoding="utf-8")))

    def records(self, spec: SweepSpec, known: dict[str, dict] | None = None) -> list[dict[str, Any]]:
        """The records of every variant of ``spec`` (all must be stored), in variant order;
        ``known`` (by hash) are taken as they are instead of read back (the same JSON values)."""
        known = known or {}
        return [known[v.hash] if v.hash in known else self.load(v.hash) for v in spec.variants]


def _column(values: list) -> Any:
    import pyarrow as pa
    kinds = {type(v) for v in values if v is not None}
    if kinds <= {bool}:
        return pa.array(values, type=pa.bool_())
    if kinds <= {int}:
        return pa.array(values, type=pa.int64())
    if kinds <= {int, float}:
        return pa.array([None if v is None else float(v) for v in values], type=pa.float64())
    return pa.array([None if v is None else str(v) for v in values], type=pa.string())


def result_table(spec: SweepSpec, records: Iterable[dict[str, Any]]):
    """The sweep's table (``pyarrow.Table``): a row per variant with its index, hash, parameters,
    results (the union of the analyses' columns), ``passed`` and ``error``."""
    import pyarrow as pa
    records = list(records)
    names: dict[str, None] = {}
    for r in records:
        for k in (r.get("result") or {}):
            names.setdefault(k, None)
    cols: dict[str, Any] = {"variant": pa.array([r["index"] for r in records], type=pa.int64()),
                            "hash": pa.array([r["hash"] for r in records], type=pa.string())}
    points = np.asarray([[r["values"][k] for k in spec.keys] for r in records], dtype=float).reshape(-1, len(spec.keys))
    for j, k in enumerate(spec.keys):
        cols[k] = pa.array(points[:, j], type=pa.float64())
    for k in sorted(names):          # sorted: the same columns whether records were read back or not
        cols[k] = _column([(r.get("result") or {}).get(k) for r in records])
    cols["error"] = pa.array([r.get("error") for r in records], type=pa.string())
    return pa.table(cols)
