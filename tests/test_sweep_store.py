"""The sweep's store is strict JSON, and the table it gives back is the computed one, bit for bit.

A result that is not finite (an infinite gain margin: no phase crossover; a check not run: NaN)
is stored as ``null`` with ``"<key>_nonfinite"`` beside it (``linmodel.strict_json``); reading it
puts the number back, so a fresh run, the same run read from the store and a run killed and
resumed give the same Arrow bytes, ``inf`` where the analysis gave ``inf``.
"""

from __future__ import annotations

import json
import math
import textwrap

import pyarrow as pa
import pytest

from design.sweep import SweepStore, load_sweep, result_table, run_sweep
from design.sweep import run as sweep_run

SPEC = """
batch = 2
[[parameters]]
key = "payload.mass"
values = [0.0, 4.0, 8.0]
[[parameters]]
key = "links[0].length"
values = [0.7, 0.9]
[analyses.linear]
frequencies_hz = [0.5, 1.0]
"""

#: Injected per variant index: (column, value). The linear analysis itself gives no non-finite
#: number on these robots, so the test puts them where an analysis would.
INJECTED = {0: ("theta1_gain_margin_db", math.inf), 3: ("theta1_gain_margin_db", -math.inf),
            4: ("min_stability_margin", math.nan), 5: ("suppression_theta_v_x_err_vehicle_0.5hz", math.inf)}


def _refuse(word):
    raise ValueError(f"not strict JSON: {word}")


def _ipc(table: pa.Table) -> bytes:
    """The table's Arrow IPC stream: equal bytes are equal values bit for bit (NaN included,
    which ``Table.equals`` never calls equal)."""
    sink = pa.BufferOutputStream()
    with pa.ipc.new_stream(sink, table.schema) as w:
        w.write_table(table)
    return sink.getvalue().to_pybytes()


def _same(a, b) -> bool:
    """Equal as stored values: NaN equals NaN, and an int is not a float."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or a == b
    return type(a) is type(b) and a == b


def test_a_record_with_non_finite_numbers_is_strict_json_and_round_trips(tmp_path):
    store = SweepStore(tmp_path / "out")
    record = {"hash": "ab12cd34", "index": 7, "values": {"payload.mass": 4.0},
              "result": {"theta1_gain_margin_db": math.inf, "theta1_phase_margin_deg": 61.25,
                         "margin_lmi": -math.inf, "min_stability_margin": math.nan, "gains": [0.1, math.inf, 3.0],
                         "theta1_unstable_poles": 0, "closed_loop_stable": True, "certify_verdict": None},
              "error": None}
    store.save(record)
    text = store.path("ab12cd34").read_text(encoding="utf-8")
    doc = json.loads(text, parse_constant=_refuse)          # Infinity or NaN would raise here
    res = doc["result"]
    assert res["theta1_gain_margin_db"] is None and res["theta1_gain_margin_db_nonfinite"] == "inf"
    assert res["margin_lmi"] is None and res["margin_lmi_nonfinite"] == "-inf"
    assert res["min_stability_margin"] is None and res["min_stability_margin_nonfinite"] == "nan"
    assert res["gains"] == [0.1, None, 3.0] and res["gains_nonfinite"] == {"1": "inf"}
    assert res["certify_verdict"] is None and "certify_verdict_nonfinite" not in res   # a null of its own
    back = store.load("ab12cd34")
    assert _same(back, record), back
    assert math.isinf(back["result"]["theta1_gain_margin_db"]) and back["result"]["theta1_gain_margin_db"] > 0


def test_a_record_of_an_earlier_version_with_infinity_is_still_read(tmp_path):
    store = SweepStore(tmp_path / "out")
    path = store.path("ef56ab78")
    path.parent.mkdir(parents=True)
    path.write_text('{"error": null, "hash": "ef56ab78", "index": 0, "result": {"g": Infinity, "m": NaN}, '
                    '"values": {}}', encoding="utf-8")
    res = store.load("ef56ab78")["result"]
    assert res["g"] == math.inf and math.isnan(res["m"])


def _injecting(real):
    def run_batch(analyses, items, keys):
        out = real(analyses, items, keys)
        for rec in out:
            if rec["index"] in INJECTED:
                column, value = INJECTED[rec["index"]]
                rec["result"][column] = value
        return out
    return run_batch


def test_non_finite_results_give_the_same_table_fresh_stored_and_resumed(tmp_path, monkeypatch):
    (tmp_path / "s.toml").write_text(textwrap.dedent(SPEC))
    spec = load_sweep(tmp_path / "s.toml")
    real = sweep_run.run_batch
    monkeypatch.setattr(sweep_run, "run_batch", _injecting(real))
    store = SweepStore(tmp_path / "whole")
    run = run_sweep(spec, store, progress=False)
    fresh = result_table(spec, store.records(spec, run.records))            # as computed
    stored = result_table(spec, store.records(spec))                        # as read back
    assert _ipc(fresh) == _ipc(stored)
    col = fresh.column("theta1_gain_margin_db").to_pylist()
    assert col[0] == math.inf and col[3] == -math.inf and math.isfinite(col[1])
    assert math.isnan(fresh.column("min_stability_margin").to_pylist()[4])
    assert fresh.column("suppression_theta_v_x_err_vehicle_0.5hz").to_pylist()[5] == math.inf
    assert not any(name.endswith("_nonfinite") for name in fresh.column_names)
    for v in spec.variants:                                                 # every record strict JSON
        json.loads(store.path(v.hash).read_text(encoding="utf-8"), parse_constant=_refuse)

    calls = []

    def dies_on_the_second(*args):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt("killed")
        return _injecting(real)(*args)

    monkeypatch.setattr(sweep_run, "run_batch", dies_on_the_second)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, SweepStore(tmp_path / "resumed"), progress=False)
    monkeypatch.setattr(sweep_run, "run_batch", _injecting(real))
    store2 = SweepStore(tmp_path / "resumed")
    run2 = run_sweep(spec, store2, progress=False)
    assert run2.stored_before == 2 and run2.computed == 4     # the batch holding variant 0 (inf) survived
    resumed = result_table(spec, store2.records(spec, run2.records))
    assert _ipc(resumed) == _ipc(fresh)
