import sys
from pathlib import Path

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
