"""Running a sweep: batches of variants as tasks, on joblib's process pool or a Dask cluster.

The variants are cut into fixed batches of ``spec.batch`` (variant ``i`` is in batch
``i // batch``, whatever runs them), and a batch is one task: its robots go to
:func:`run_batch`, which evaluates every analysis for the whole batch (the ``linear`` one as one
mapped CasADi call, :mod:`design.sweep.linear`) and returns one record per variant. A batch
whose computation fails is run again one variant at a time, so a failing variant becomes an
error row and never stops the sweep. Workers build the parametric derivation once per process
(:func:`linmodel.parametric.parametric_model` is cached), never once per variant.

Local runs use ``jobs`` processes forked from this one on Linux (:func:`_forks`; elsewhere joblib's
``loky`` pool of fresh interpreters; ``jobs = 1`` runs in this process); ``scheduler`` runs the same tasks on a Dask distributed cluster (``"local:N"`` starts a
``LocalCluster`` of N single-threaded workers on 127.0.0.1, any other value is a scheduler's
address). Records are stored as each task finishes (:class:`design.sweep.store.SweepStore`): by
the pool's workers themselves on a local run of several jobs (:func:`run_and_store`), by the
calling process otherwise (a cluster's workers need not see its disk); a batch with every variant stored is skipped, one with
some missing is recomputed whole (the same batch, so the same numbers) and only the missing
variants are stored.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator, Sequence

import linmodel

from .spec import Analyses, SweepSpec, Variant
from .store import SweepStore

__all__ = ["run_batch", "run_and_store", "run_sweep", "SweepRun", "batches"]


def _finite(row: dict[str, Any]) -> str | None:
    for k, v in row.items():
        if isinstance(v, float) and math.isnan(v):
            return f"non-finite result ({k} is nan)"
    return None


def _linear(robots, cfg) -> list[dict]:
    from .linear import linear_rows
    return linear_rows(robots, cfg.frequencies_hz, cfg.inputs, cfg.outputs)


def _per_variant(name: str) -> Callable:
    def rows(robots, cfg) -> list[dict]:
        from . import analyses
        return [getattr(analyses, f"{name}_row")(r, cfg) for r in robots]
    return rows


_ANALYSES: dict[str, Callable] = {"linear": _linear, "certify": _per_variant("certify"),
                                  "table2": _per_variant("table2"), "zmp": _per_variant("zmp")}

#: The column of each analysis that says whether a variant passes it.
PASS_COLUMNS = {"linear": "closed_loop_stable", "certify": "certified", "table2": "table2_stable",
                "zmp": "zmp_inside"}


def _compute(analyses: Analyses, robots: list[linmodel.Robot]) -> tuple[list[dict], list[list[str]]]:
    """Rows and errors of ``robots`` for every analysis; a failing batch is retried one by one."""
    rows: list[dict] = [{} for _ in robots]
    errors: list[list[str]] = [[] for _ in robots]
    for name, fn in _ANALYSES.items():
        cfg = getattr(analyses, name)
        if cfg is None:
            continue
        try:
            part_rows: list = fn(robots, cfg)
        except Exception:
            part_rows = []
            for robot in robots:
                try:
                    part_rows.extend(fn([robot], cfg))
                except Exception as e:       # an error row, not a stopped sweep
                    part_rows.append(e)
        for k, part in enumerate(part_rows):
            if isinstance(part, Exception):
                errors[k].append(f"{name}: {type(part).__name__}: {str(part).splitlines()[0] if str(part) else ''}")
                continue
            bad = _finite(part)
            if bad:
                errors[k].append(f"{name}: {bad}")
                continue
            rows[k].update(part)
    return rows, errors


def run_batch(analyses: Analyses, items: Sequence[tuple[int, str, tuple[float, ...], linmodel.Robot]],
              keys: Sequence[str]) -> list[dict[str, Any]]:
    """The records of one batch (the task a worker runs): ``items`` are (index, hash, values, robot)."""
    robots = [it[3] for it in items]
    rows, errors = _compute(analyses, robots)
    out = []
    for (index, hash, values, _), row, err in zip(items, rows, errors):
        flags = [row.get(PASS_COLUMNS[n]) for n in PASS_COLUMNS if getattr(analyses, n) is not None]
        row["passed"] = None if err or any(f is None for f in flags) else all(bool(f) for f in flags)
        out.append({"index": index, "hash": hash, "values": dict(zip(keys, values)),
                    "result": row, "error": "; ".join(err) if err else None})
    return out


def batches(spec: SweepSpec) -> list[list[Variant]]:
    """The fixed partition of the variants into tasks."""
    v = spec.variants
    return [list(v[i:i + spec.batch]) for i in range(0, len(v), spec.batch)]


@dataclass(frozen=True)
class SweepRun:
    """What a run did: variants computed and found stored, tasks run, seconds; ``records`` the
    records computed by this run, by hash (the table needs not read them back)."""

    computed: int
    stored_before: int
    tasks: int
    seconds: float
    records: dict = field(default_factory=dict, repr=False)


def run_and_store(store: SweepStore, wanted: set[str], *task) -> list[dict[str, Any]]:
    """:func:`run_batch`, its ``wanted`` records saved to ``store`` by the worker itself (a local
    pool's workers share the machine's disk: the saves run in parallel, not in the calling
    process between its bookkeeping); each record returned marked ``"_stored"``."""
    records = run_batch(*task)
    for rec in records:
        if rec["hash"] in wanted:
            store.save(rec)
            rec["_stored"] = True
    return records


def _local(tasks, jobs: int, store: SweepStore) -> Iterator[list[dict]]:
    if jobs == 1:
        for t, _ in tasks:
            yield run_batch(*t)
        return
    if _forks():
        yield from _forked(tasks, jobs, store)
        return
    from joblib import Parallel, delayed
    yield from Parallel(n_jobs=jobs, backend="loky", return_as="generator_unordered")(
        delayed(run_and_store)(store, w, *t) for t, w in tasks)


def _forks() -> bool:
    """Whether the local pool forks this process (Linux): its workers then inherit the imported
    package and the derivations built so far instead of importing them again in a fresh
    interpreter (joblib's loky: 1.6-2 s a worker before its first batch, python-control most of
    it). joblib's own fork backend ("multiprocessing") returns nothing before the last task, so
    the standard library's executor is used: results as they finish."""
    return sys.platform == "linux"


def _prepare(spec: SweepSpec) -> None:
    """Build here, before the workers fork, what every variant's analyses share: Table 2's
    simulator of the variants' structure (:func:`design.simulation.shared_simulator`, compiled)
    the certified loops (:func:`design.stability.prepare_loops`; compiled where the sweep says
    so) and the ZMP's plant and filters (:func:`design.sweep.analyses.prepare_zmp`), once instead
    of once per worker."""
    robot = spec.robot(spec.variants[0])
    cfg = spec.analyses.certify
    for wanted, build in ((spec.analyses.table2 is not None, _prepare_table2),
                          (cfg is not None, lambda r: _prepare_certify(r, cfg)),
                          (spec.analyses.zmp is not None, lambda r: _prepare_zmp(r, spec.analyses.zmp))):
        if wanted:
            try:
                build(robot)
            except Exception:  # noqa: BLE001  that variant's row says what; the workers build what they need
                pass


def _prepare_zmp(robot, cfg) -> None:
    from .analyses import prepare_zmp
    prepare_zmp(robot, cfg)


def _prepare_table2(robot) -> None:
    from ..simulation.shared import shared_simulator
    from ..simulation.table2 import Table2Scenario, scenario_robot
    sc = Table2Scenario(payload_kg=robot.payload.mass)
    shared_simulator(scenario_robot(robot, sc), "prescribed", True, sc.substeps)


def _prepare_certify(robot, cfg) -> None:
    from ..stability.period_loop import check_loop_step, prepare_loops
    check_loop_step(robot, True)
    prepare_loops(robot, bool(cfg.compiled))


def _forked(tasks, jobs: int, store: SweepStore) -> Iterator[list[dict]]:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("fork"))
    try:
        futures = [pool.submit(run_and_store, store, w, *t) for t, w in tasks]
        for fut in as_completed(futures):
            yield fut.result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)     # a stopped sweep starts no more batches


def _dask(tasks, scheduler) -> Iterator[list[dict]]:
    from dask.distributed import Client, LocalCluster, as_completed
    cluster = None
    if isinstance(scheduler, Client):
        client, own = scheduler, False
    elif scheduler.startswith("local:"):
        cluster = LocalCluster(n_workers=int(scheduler.split(":", 1)[1]), threads_per_worker=1,
                               host="127.0.0.1", dashboard_address=None, processes=True)
        client, own = Client(cluster), True
    else:
        client, own = Client(scheduler), True
    try:
        futures = [client.submit(run_batch, *t, pure=False) for t in tasks]
        for fut in as_completed(futures):
            yield fut.result()
            fut.release()
    finally:
        if own:
            client.close()
        if cluster is not None:
            cluster.close()


def run_sweep(spec: SweepSpec, store: SweepStore, *, jobs: int = 1, scheduler: Any = None,
              progress: bool = True, recompute: bool = False) -> SweepRun:
    """Compute every variant of ``spec`` missing from ``store`` (module docstring).

    ``scheduler``: None (joblib, ``jobs`` processes), ``"local:N"``, a scheduler address, or a
    ``dask.distributed.Client`` of the caller's (used, not closed). ``recompute``: compute and
    store every variant again, whatever is stored.
    """
    t0 = time.perf_counter()
    todo, stored = [], 0
    for batch in batches(spec):
        missing = [v for v in batch if recompute or not store.has(v.hash)]
        stored += len(batch) - len(missing)
        if missing:
            items = [(v.index, v.hash, v.values, spec.robot(v)) for v in batch]
            todo.append(((spec.analyses, items, spec.keys), {v.hash for v in missing}))
    from tqdm import tqdm
    bar = tqdm(total=len(spec.variants), initial=stored, unit="variant", file=sys.stderr,
               disable=not progress, desc="ddc sweep", smoothing=0.1, dynamic_ncols=True)
    wanted = set().union(*(w for _, w in todo)) if todo else set()
    computed, kept = 0, {}
    if todo and scheduler is None and jobs > 1 and _forks():
        _prepare(spec)
    source = _dask([t for t, _ in todo], scheduler) if scheduler is not None else _local(todo, jobs, store)
    try:
        for records in source:
            for rec in records:
                saved = rec.pop("_stored", False)          # saved by the worker already
                if rec["hash"] not in wanted:
                    continue
                if not saved:
                    if not recompute and store.has(rec["hash"]):
                        continue
                    store.save(rec)
                kept[rec["hash"]] = rec
                wanted.discard(rec["hash"])
                computed += 1
                bar.update(1)
    finally:
        bar.close()
    return SweepRun(computed=computed, stored_before=stored, tasks=len(todo),
                    seconds=time.perf_counter() - t0, records=kept)
