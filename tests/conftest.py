import sys
from pathlib import Path

import pytest

# tests/ helpers (pinocchio_model) import as top-level modules.
sys.path.insert(0, str(Path(__file__).parent))


_CLI_OUTPUT: dict[tuple[str, ...], tuple[int, str]] = {}


def cli_output(argv) -> tuple[int, str]:
    """``(exit status, stdout)`` of ``ddc ARGV``, run once per test session (the expensive
    commands, e.g. ``table2 --json``, are read by several test files)."""
    import contextlib
    import io

    from reports.cli import main

    key = tuple(argv)
    if key not in _CLI_OUTPUT:
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            rc = main(list(argv))
        _CLI_OUTPUT[key] = (rc, buf.getvalue())
    return _CLI_OUTPUT[key]


@pytest.fixture(scope="session")
def paper_report(tmp_path_factory):
    """``(exit status, folder)`` of ``ddc report`` on the paper's robot, written once per session
    (the browser test and the CLI test read the same page; the page itself never changes)."""
    from reports.cli import main

    out = tmp_path_factory.mktemp("paper-report") / "rep"
    return main(["report", "--out", str(out), "--quiet"]), out
