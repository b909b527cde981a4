"""The report's work that needs nothing but the robot, computed beside the rest, and the
figures drawn in two processes.

The certificate and the MPC's simulations (:func:`reports.sections.mpc.run_mpc`: its Table 2
cases but the last, ZMP swing and margins) take the robot file alone, and together about half of
a full report. On Linux with two or more cores they run in one process forked from the report's
(``concurrent.futures`` with the fork context: the child inherits the imported package) while
the report computes the rest; their results come back pickled. Elsewhere, on one core, or if
that process fails, they are computed in the report's own process, one after the other: the
page is the same either way. The certificate's figure is drawn there as soon as it is computed
(:data:`DRAWN_THERE`); the report's own sections are drawn while the background finishes, part
of them in a second forked process (:class:`Beside`, :data:`DRAWN_BESIDE`).
"""

from __future__ import annotations

import functools
import multiprocessing
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from types import ModuleType
from typing import Any, Callable

import linmodel

from .sections import certify as certify_section
from .sections import contact as contact_section
from .sections import cooperative as cooperative_section
from .sections import mpc as mpc_section
from .sections import table2 as table2_section
from .sections import zmp as zmp_section

__all__ = ["SECTIONS", "DRAWN_THERE", "DRAWN_BESIDE", "available", "start", "finish", "Beside", "mpc_last_case"]

#: The sections computed in the background (the MPC's: its simulations), in the page's order.
SECTIONS: tuple[ModuleType, ...] = (certify_section, mpc_section)

#: The background sections drawn in the background process as soon as they are computed (given a
#: drawer, :func:`start`): the certificate, while the MPC's runs follow it there.
DRAWN_THERE: tuple[ModuleType, ...] = (certify_section,)

#: The sections whose figures are drawn in a forked process while the report draws the others
#: (the two groups take about the same time on the paper's robot). The report's own sections are
#: drawn while the background sections are still computed (:func:`reports.report.write_report`).
DRAWN_BESIDE: tuple[ModuleType, ...] = (cooperative_section, contact_section, zmp_section, certify_section)

_PENDING: list[Callable[[], Any]] = []


def _run_pending() -> Any:
    return _PENDING.pop()()


class Beside:
    """``fn()`` running in a process forked when this is made (it inherits everything ``fn`` reads,
    nothing is pickled but its result), or run here by :meth:`result` where :func:`available` is
    not or the process fails."""

    def __init__(self, fn: Callable[[], Any]):
        self.fn, self.pool, self.future = fn, None, None
        if not available():
            return
        _PENDING.append(fn)
        try:
            self.pool = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("fork"))
            self.future = self.pool.submit(_run_pending)   # the worker is forked here, with _PENDING set
        except OSError:
            if self.pool is not None:
                self.pool.shutdown(wait=False, cancel_futures=True)
            self.pool = self.future = None
        finally:
            _PENDING.clear()                               # the parent's copy: the child has its own

    def result(self) -> Any:
        """``fn()``'s result, from the forked process or computed here."""
        if self.future is None:
            return self.fn()
        try:
            return self.future.result()
        except Exception:  # noqa: BLE001  the process died or the result did not pickle: run here
            return self.fn()
        finally:
            self.pool.shutdown(wait=True, cancel_futures=True)


def available() -> bool:
    """Whether the background process is used: Linux (fork) and at least two cores."""
    return sys.platform == "linux" and (os.cpu_count() or 1) >= 2


def _mpc_runs(robot: linmodel.Robot, quick: bool) -> mpc_section.MpcRuns:
    """The MPC section's runs on the Table 2 section's scenario but its last Table 2 case (run in
    the report's process, :func:`mpc_last_case`: the two processes then take about the same time
    on the paper's robot), the swing gated as the ZMP section gates it (the static ZMP inside the
    footprint)."""
    dyn = linmodel.derive(robot)
    return mpc_section.run_mpc(robot, table2_section.scenario(quick), zmp_section.static_inside(robot, dyn), dyn,
                               quick, cases=slice(None, -1))


def mpc_last_case(robot: linmodel.Robot, quick: bool) -> mpc_section.MpcRuns:
    """The MPC section's last Table 2 case (:func:`_mpc_runs` runs the rest)."""
    return mpc_section.run_mpc(robot, table2_section.scenario(quick), True, None, quick, cases=slice(-1, None),
                               swing=False)


def _jobs(robot: linmodel.Robot, quick: bool) -> list[tuple[ModuleType, Callable[..., Any], tuple, dict]]:
    return [(certify_section, certify_section.compute, (robot,), {"quick": quick}),
            (mpc_section, _mpc_runs, (robot, quick), {})]


def _compute_all(robot: linmodel.Robot, quick: bool, runner_type: type,
                 drawer: Callable[[ModuleType, Any, dict], tuple[dict, dict]] | None) -> tuple[dict, dict, dict, dict]:
    runner = runner_type(None)
    results, drawn = {}, {}
    for mod, fn, args, kwargs in _jobs(robot, quick):
        results[mod.__name__] = result = runner.run(mod, fn, *args, **kwargs)
        if drawer is not None and mod in DRAWN_THERE and result is not None:
            drawn[mod.__name__] = drawer(mod, result, runner.seconds)
    return results, runner.seconds, runner.failures, drawn


def start(robot: linmodel.Robot, quick: bool, runner_type: type,
          drawer: Callable[[ModuleType, Any, dict], tuple[dict, dict]] | None = None
          ) -> Beside | None:
    """The background sections started in a forked process (None where :func:`available` is
    not). ``drawer(module, result, seconds) -> (page entry, errors)``: the sections of
    :data:`DRAWN_THERE` drawn there too, as soon as they are computed (the drawer is inherited
    by the fork, not pickled)."""
    if not available():
        return None
    return Beside(functools.partial(_compute_all, robot, quick, runner_type, drawer))


def finish(started: Beside | None, robot: linmodel.Robot, quick: bool, runner) -> dict[str, Any]:
    """The background sections' results by module name, their seconds, failures and drawn entries
    merged into ``runner`` (:class:`reports.report._Runner`); computed here, in order, where the
    background process was not used (where it did not return, :class:`Beside` computes them here)."""
    if started is None:
        return {mod.__name__: runner.run(mod, fn, *args, **kwargs) for mod, fn, args, kwargs in _jobs(robot, quick)}
    with runner.progress.stage(waiting_stage()):
        results, seconds, failures, drawn = started.result()
    for name, t in seconds.items():      # added: a section may have run a share here too
        runner.seconds[name] = runner.seconds.get(name, 0.0) + t
    runner.failures.update(failures)
    runner.drawn.update(drawn)
    return results


def waiting_stage() -> str:
    """The progress bar's label while the report waits for the background sections."""
    return ", ".join(m.TITLE for m in SECTIONS) + " (in parallel)"
