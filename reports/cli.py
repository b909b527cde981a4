"""The ``ddc`` command line.

Exit status: 0 success; 1 the analysis answered "no" (not certified, task failed);
2 bad input (one line on stderr naming the key, value and rule; nothing written), including an
output path a command will not write (``reports.output``); 3 an internal error (one line;
``--debug`` shows the traceback). Nothing but results goes to stdout: progress and errors go
to stderr.
"""

from __future__ import annotations

import argparse
import atexit
import gc
import importlib
import multiprocessing
import os
import pkgutil
import sys
import threading
import warnings
from pathlib import Path
from typing import Sequence

from threadpoolctl import threadpool_limits

import linmodel

from . import commands
from .output import OutputError

__all__ = ["main", "console", "InputError", "load_robot_arg", "add_robot_argument", "add_force_argument",
           "add_quiet_argument", "INTERNAL_ERROR", "build_parser", "seed", "add_controller_argument",
           "load_controller_arg"]

#: Exit status of an internal error (a bug or a failed library call, not the user's input).
INTERNAL_ERROR = 3
#: Exit status when stdout was closed by its reader (128 + SIGPIPE, as a shell reports a piped command).
BROKEN_PIPE = 141


class InputError(ValueError):
    """Bad command-line input (exit status 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints usage too)
        command = self.prog.removeprefix("ddc").strip()
        raise InputError(f"{command}: {message}" if command else message)


def add_robot_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", metavar="FILE", type=Path, default=None,
                        help="robot TOML file (default: the paper's robot, see `ddc robot --example`)")


def add_force_argument(parser: argparse.ArgumentParser, rule: str) -> None:
    """``--force``, its help saying what it replaces (``rule``)."""
    parser.add_argument("--force", action="store_true", help=rule)


def add_quiet_argument(parser: argparse.ArgumentParser) -> None:
    """``--quiet``: no progress bar on stderr."""
    parser.add_argument("--quiet", action="store_true",
                        help="no progress on stderr (the stage running and the time left)")


def add_controller_argument(parser: argparse.ArgumentParser, what: str, mpc: str = "") -> None:
    """``--controller {casadi,c,mpc} [DIR]``: the CasADi controller (default), a compiled export,
    or (where ``mpc`` says what it adds) the MPC beside DDC."""
    kinds = "{casadi,c,mpc}" if mpc else "{casadi,c}"
    parser.add_argument("--controller", nargs="+", metavar=(kinds, "DIR"), default=["casadi"],
                        help=f"casadi (default): the CasADi controller; c DIR: the C of `ddc export --out DIR` "
                             f"(compiled with the system C compiler, called through ctypes) {what}"
                             + (f"; mpc: {mpc}" if mpc else ""))


def load_controller_arg(values: Sequence[str], mpc: bool = False):
    """None for ``casadi``, ``"mpc"`` for ``mpc`` (where allowed), the compiled controller
    (:class:`design.export.CompiledController`) for ``c DIR``; :class:`InputError` otherwise (a
    folder that is not an export included)."""
    kind, rest = values[0], list(values[1:])
    if kind == "casadi" and not rest:
        return None
    if mpc and kind == "mpc" and not rest:
        return "mpc"
    if kind != "c" or len(rest) != 1:
        allowed = "'casadi', 'mpc' or 'c DIR'" if mpc else "'casadi' or 'c DIR'"
        raise InputError(f"--controller must be {allowed} (got {' '.join(values)!r})")
    from design.export import CompiledController, ExportError

    try:
        return CompiledController(rest[0])
    except ExportError as e:
        raise InputError(f"--controller: {e}") from None


def seed(text: str) -> int:
    """An argparse type: a seed of numpy's Generator, a whole number >= 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number (got {text!r})") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0 (got {value})")
    return value


def load_robot_arg(path: Path | None) -> linmodel.Robot:
    """The robot named by ``--robot``, or the paper's."""
    return linmodel.paper_robot() if path is None else linmodel.load_robot(path)


def _command_modules():
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        yield importlib.import_module(f"{commands.__name__}.{info.name}")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="ddc", description="Design and check manipulators on compliant mobile bases "
                                             "(Sujan & Meggiolaro): dynamics, DDC, certificates, reports.")
    parser.add_argument("--version", action="version", version=f"mobile-ddc {linmodel.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for mod in _command_modules():
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.add_argument("--debug", action="store_true", help="on an internal error, show its traceback")
        p.set_defaults(_run=mod.run)
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Input warnings as one ``ddc: warning:`` line each (no source location: it is the user's file)."""
    if issubclass(category, linmodel.RobotConfigWarning):
        print(f"ddc: warning: {message}", file=sys.stderr)
    else:
        _default_showwarning(message, category, filename, lineno, file, line)


_default_showwarning = warnings.showwarning


def main(argv: Sequence[str] | None = None) -> int:
    # One BLAS thread: the commands' matrices are small (tens of rows), where OpenBLAS's threads
    # cost more than they give, and their busy waiting takes the core that the report's second
    # process and the parallel runs use (about 10 % of a report's CPU time).
    with threadpool_limits(limits=1, user_api="blas"), warnings.catch_warnings():
        warnings.showwarning = _show_warning
        warnings.simplefilter("always", linmodel.RobotConfigWarning)
        return _main(argv)


def _main(argv: Sequence[str] | None) -> int:
    args = None
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if not getattr(args, "_run", None):
            parser.print_help()
            return 2
        return int(args._run(args) or 0)
    except (linmodel.RobotConfigError, InputError, OutputError) as e:
        for line in str(e).splitlines():  # a robot file's problems, all of them, one line each
            print(f"ddc: error: {line}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:          # the reader of stdout went away (`ddc certify | head`): stop quietly
        try:                         # and keep the interpreter's final flush from failing again
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError, AttributeError):
            pass
        return BROKEN_PIPE
    except Exception as e:  # noqa: BLE001  one line, never a traceback (unless asked)
        if getattr(args, "debug", False):
            raise
        message = " ".join(str(e).split()) or "(no message)"
        print(f"ddc: internal error: {type(e).__name__}: {message} (--debug shows the traceback)", file=sys.stderr)
        return INTERNAL_ERROR


#: The collector's thresholds for a command (:func:`console`): generation 0 every 50,000 net
#: allocations, generation 1 every 50 of those, a full collection every 100 of those.
GC_THRESHOLDS = (50_000, 50, 100)


def console() -> None:
    """The ``ddc`` command (and ``python -m reports.cli``): :func:`main`, its streams flushed, the
    exit handlers run (temporary directories removed, compiled libraries released), then the
    process ends without tearing the interpreter down: freeing every object of every module took
    about 0.4 s after a report, which the operating system does at once. Where another (non-daemon)
    thread or a child process is still alive, the interpreter's normal exit joins them.

    A command is one batch run, so the cyclic garbage collector is set for one: the modules
    imported so far are frozen out of it (:func:`gc.freeze`) and it runs after 50,000 allocations
    instead of 700. A report's collections took 0.76 s of its CPU (four full ones walking every
    object of every module 0.64 s); now 0.15 s, its peak memory the same (415 MB)."""
    gc.freeze()
    gc.set_threshold(*GC_THRESHOLDS)
    rc = main()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):     # a closed pipe or stream: main has reported it
            pass
    others = [t for t in threading.enumerate() if t is not threading.main_thread() and not t.daemon]
    if others or multiprocessing.active_children():
        sys.exit(rc)
    atexit._run_exitfuncs()               # (CPython's own exit runs these the same way)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(rc)


if __name__ == "__main__":
    # Under `python -m reports.cli` this file is __main__; the commands import reports.cli,
    # whose InputError is the one they raise: run that module's console entry.
    from reports.cli import console as _console
    _console()
