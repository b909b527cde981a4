"""Benchmark: design sweeps (``ddc sweep``): the linear analysis over 10,000 variants, jobs 1 vs 2,
Dask's overhead per task, certify per variant.

Run: pytest tests/benchmarks/bench_sweep.py -s   (the figures are printed; README, Performance)
The peer in the same process is the per-robot path (``design.loops.bode_data`` + its margins).
"""

from __future__ import annotations

import os
import textwrap
import time

import numpy as np

import linmodel
from design.loops.frequency import bode_data
from design.sweep import SweepStore, load_sweep, result_table, run_sweep
from design.sweep.analyses import certify_row
from design.sweep.spec import CertifyAnalysis

LINEAR = """
name = "linear"
batch = 250
[[parameters]]
key = "payload.mass"
min = 0.0
max = 12.0
count = {a}
[[parameters]]
key = "vehicle.mount[1]"
min = 0.0
max = 0.3
count = 20
[[parameters]]
key = "links[0].length"
min = 0.6
max = 1.0
count = 20
[analyses.linear]
frequencies_hz = [0.1, 0.5, 1.0, 2.0, 5.0]
"""


def _spec(tmp_path, a: int):
    path = tmp_path / f"linear{a}.toml"
    path.write_text(textwrap.dedent(LINEAR.format(a=a)))
    return load_sweep(path)


def _run(spec, out, **kw) -> float:
    t0 = time.perf_counter()
    store = SweepStore(out)
    run = run_sweep(spec, store, progress=False, **kw)
    table = result_table(spec, store.records(spec, run.records))
    assert run.computed == len(spec.variants) and table.column("error").null_count == table.num_rows
    return time.perf_counter() - t0


def _peer_per_variant(count: int = 10) -> float:
    robot = linmodel.paper_robot()
    bode_data(robot, [0.1, 0.5, 1.0, 2.0, 5.0], dense=0)
    t0 = time.perf_counter()
    for k in range(count):
        bode_data(robot.with_payload(12.0 * k / count), [0.1, 0.5, 1.0, 2.0, 5.0], dense=0)
    return (time.perf_counter() - t0) / count


def test_linear_10000_variants_two_jobs(tmp_path, benchmark):
    t0 = time.perf_counter()
    spec = _spec(tmp_path, 25)                  # 25 x 20 x 20 = 10,000 variants, validated
    load = time.perf_counter() - t0
    assert len(spec.variants) == 10_000
    wall = benchmark.pedantic(_run, args=(spec, tmp_path / "out"), kwargs={"jobs": 2}, rounds=1, iterations=1)
    peer = _peer_per_variant()
    print(f"\nlinear, 10,000 variants, --jobs 2: {wall:.1f} s (+ {load:.1f} s loading and validating); "
          f"{1e3 * wall / 1e4:.2f} ms per variant; per-robot path {1e3 * peer:.1f} ms per variant "
          f"({peer * 1e4 / wall:.0f}x); load {os.getloadavg()}")
    assert wall + load <= 60.0


def test_two_jobs_against_one(tmp_path):
    spec = _spec(tmp_path, 25)                  # 10,000 variants (the pool's start-up, ~2 s, included)
    one = _run(spec, tmp_path / "j1", jobs=1)
    two = _run(spec, tmp_path / "j2", jobs=2)
    print(f"\nlinear, 10,000 variants: --jobs 1 {one:.1f} s, --jobs 2 {two:.1f} s: {one / two:.2f}x; "
          f"load {os.getloadavg()}")
    assert one / two >= 1.7


def _noop(x):
    return x


def test_dask_overhead_per_task():
    from dask.distributed import Client, LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None,
                      processes=True) as cluster, Client(cluster) as client:
        client.gather(client.map(_noop, range(20), pure=False))          # warm
        count = 1000
        t0 = time.perf_counter()
        client.gather(client.map(_noop, range(count), pure=False))
        per_task = (time.perf_counter() - t0) / count
    print(f"\nDask LocalCluster (2 processes): {1e3 * per_task:.2f} ms per no-op task (wall / tasks); "
          f"load {os.getloadavg()}")
    assert per_task <= 5e-3


def test_linear_through_dask_against_joblib(tmp_path):
    spec = _spec(tmp_path, 5)                   # 2,000 variants, 8 tasks
    joblib = _run(spec, tmp_path / "joblib", jobs=2)
    dask = _run(spec, tmp_path / "dask", scheduler="local:2")
    print(f"\nlinear, 2,000 variants: joblib 2 jobs {joblib:.1f} s, Dask local:2 {dask:.1f} s "
          f"(cluster start-up included); load {os.getloadavg()}")


def test_certify_per_variant():
    """Variants that differ in payload, mount and link length (one build of the loops serves
    them all: the geometry is a run-time parameter), evaluated through C as a 1,000-variant
    sweep resolves it (``compiled``: 81,000 points together); the first call builds (or loads the
    machine's compiled copy)."""
    from dataclasses import replace
    robot = linmodel.paper_robot()
    cfg = CertifyAnalysis(n_per_axis=3, compiled=True)
    t0 = time.perf_counter()
    certify_row(robot, cfg)
    first = time.perf_counter() - t0
    times = []
    for m, h, length in ((0.0, 0.1, 0.75), (4.0, 0.25, 0.8), (8.0, 0.4, 0.85), (2.0, 0.05, 0.9)):
        v = replace(robot.vehicle, mount=(robot.vehicle.mount[0], h))
        links = (replace(robot.links[0], length=length),) + robot.links[1:]
        t0 = time.perf_counter()
        row = certify_row(replace(robot, vehicle=v, links=links).with_payload(m), cfg)
        times.append(time.perf_counter() - t0)
        assert "certified" in row
    per = float(np.median(times))
    print(f"\ncertify, 3 per axis (27 poses x 3 payloads), no LMI, 1 simulation, compiled: first {first:.1f} s, "
          f"then {per:.2f} s per variant (payload, mount, link length varied); 1,000 variants on 2 processes: "
          f"{per * 1000 / 2 / 60:.1f} min; load {os.getloadavg()}")
    assert per * 1000 / 2 <= 600.0
