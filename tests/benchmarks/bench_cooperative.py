"""Wall time of the whole cooperative insertion (target: under a minute).

Run: ``pytest tests/benchmarks/bench_cooperative.py``. The peer in the same process is the same
insertion with the compiled step replaced by the SX virtual machine (no C compiler).
"""

from __future__ import annotations

import dataclasses

import pytest

from design import cooperative as co


@pytest.mark.parametrize("jit", [True, False], ids=["jit", "sx-vm"])
def test_bench_insertion(benchmark, jit):
    sc = co.CooperativeScenario()
    sc = dataclasses.replace(sc, run=dataclasses.replace(sc.run, jit=jit))
    co.chain_model(sc)                                   # compile once, outside the timing
    r = benchmark.pedantic(co.run_insertion, args=(sc, True), rounds=1, iterations=1)
    assert r.success
