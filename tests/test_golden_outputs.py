"""Every ``ddc ... --json`` output on the paper's robot against a stored copy.

The copies in ``tests/golden/`` were made by the command line before the package's
layout changed; a refactoring must leave them unchanged. Floats are compared to 1e-12
relative (a reassociated sum may move the last bits), everything else exactly; wall-clock
fields (``seconds``) are not results and are skipped. A deliberate change of a result
regenerates the copy (``python tests/test_golden_outputs.py``) and says why in its commit.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest

from reports.cli import main

from conftest import cli_output

GOLDEN = Path(__file__).parent / "golden"
COMMANDS = {
    "bode.json": ["bode", "--json"],
    "table2.json": ["table2", "--json"],
    "zmp.json": ["zmp", "--json"],
    "insert.json": ["insert", "--json"],
    "certify.json": ["certify", "--json"],
    "contact.json": ["contact", "--json"],
}
WALL_CLOCK_KEYS = {"seconds"}


def _differences(a, b, path="$"):
    if isinstance(a, dict) and isinstance(b, dict):
        if a.keys() != b.keys():
            yield f"{path}: keys {sorted(a.keys() ^ b.keys())} differ"
        for k in a.keys() & b.keys():
            if k not in WALL_CLOCK_KEYS:
                yield from _differences(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            yield f"{path}: length {len(a)} != {len(b)}"
        for i, (x, y) in enumerate(zip(a, b)):
            yield from _differences(x, y, f"{path}[{i}]")
    elif isinstance(a, float) or isinstance(b, float):
        if not (isinstance(a, (int, float)) and isinstance(b, (int, float))
                and math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-300)):
            yield f"{path}: {a!r} != {b!r}"
    elif a != b:
        yield f"{path}: {a!r} != {b!r}"


def _run(argv, capsys) -> str:
    rc, out = cli_output(argv)
    assert rc in (0, 1)
    return out


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_json_output_matches_stored_copy(name, capsys):
    got = json.loads(_run(COMMANDS[name], capsys))
    want = json.loads((GOLDEN / name).read_text())
    diffs = list(_differences(got, want))
    assert not diffs, "\n".join(diffs[:20])


def test_robot_example_matches_stored_copy(capsys):
    assert _run(["robot", "--example"], capsys) == (GOLDEN / "robot_example.toml").read_text()


if __name__ == "__main__":  # regenerate the stored copies
    import contextlib
    import io
    for name, argv in {**COMMANDS, "robot_example.toml": ["robot", "--example"]}.items():
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            main(argv)
        (GOLDEN / name).write_text(buf.getvalue())
        print(f"wrote {GOLDEN / name}", file=sys.stderr)
