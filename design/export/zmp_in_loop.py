"""Software in the loop for the exported tip-over filter: its C (``ddc_zmp.c``, CasADi's QP
data, OSQP's generated solvers) compiled and called through :mod:`ctypes`.

:class:`CompiledZmpFilter` has the step interface of :class:`design.zmp.ZmpFilter` (``step``,
``evaluate``, ``weights``), so :func:`design.zmp.simulate_zmp` runs the swing of Eq. 20 with it in
place of the Python filter. OSQP's generated workspaces are global variables of the library:
every :class:`CompiledZmpFilter` of one export shares them (the library is loaded once per
process); :meth:`CompiledZmpFilter.reset` sets them back to the rest state.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import tempfile
from pathlib import Path
from typing import Sequence

import numpy as np

import linmodel
from linmodel.compile import cache_dir, find_compiler
from linmodel.dynamics import tip_wrench

from ..zmp.filter import FilterResult, ZmpFilterSettings, zmp_filter
from .parameters import ExportMismatch, robot_fingerprint
from .software_in_loop import ExportError, _metadata
from .zmp_export import OSQP_FLAGS, ZMP_STATUS, osqp_sources

__all__ = ["CompiledZmpFilter", "compile_zmp_filter", "ZMP_FLAGS"]

#: Flags of the filter's own files (``ddc_zmp.c``, ``ddc_zmp_casadi.c``): the export's strict set
#: (the tests add ``-Werror``); OSQP's sources get :data:`design.export.zmp_export.OSQP_FLAGS`.
ZMP_FLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic")
_OWN = ("ddc_zmp.c", "ddc_zmp_casadi.c")


def _includes(folder: Path) -> list[str]:
    return [f"-I{folder}", f"-I{folder / 'osqp'}", f"-I{folder / 'osqp' / 'inc' / 'public'}",
            f"-I{folder / 'osqp' / 'inc' / 'private'}"]


def compile_zmp_filter(folder: str | Path, flags: tuple[str, ...] = ZMP_FLAGS, compiler: str | None = None) -> Path:
    """The shared library of the export's ZMP filter (its own files under ``flags``, OSQP's under
    ``OSQP_FLAGS``), built once per source and flags into the package's cache and returned;
    :class:`ExportError` when there is no filter, no compiler or it fails (its first error line)."""
    folder = Path(folder)
    sources = [folder / s for s in _OWN] + osqp_sources(folder)
    if not all(s.is_file() for s in sources[:2]) or len(sources) <= 2:
        raise ExportError(f"{folder}: the export has no ZMP filter (export again with --zmp-filter)")
    cc = find_compiler(compiler)
    if cc is None:
        raise ExportError("no C compiler found (gcc or cc on PATH, or $CC) to build the exported ZMP filter")
    headers = sorted(folder.glob("*.h")) + sorted((folder / "osqp").rglob("*.h"))
    texts = [p.read_bytes() for p in sources + headers]
    key = hashlib.sha256(b"\0".join([*texts, " ".join(flags + OSQP_FLAGS).encode(), cc.encode()])).hexdigest()[:24]
    out_dir = cache_dir()
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / f"ddc-zmp-{key}.so"
    if target.exists():
        return target
    with tempfile.TemporaryDirectory(prefix=f".ddc-zmp-{key}-", dir=out_dir) as tmp:
        objects = []
        for k, src in enumerate(sources):
            obj = Path(tmp) / f"{k}.o"
            # -Werror only where the caller asks: another compiler's new warning must not stop a run
            use = flags if k < len(_OWN) else tuple(f for f in OSQP_FLAGS if f != "-Werror" or "-Werror" in flags)
            run = subprocess.run([cc, *use, "-fPIC", *_includes(folder), "-c", str(src), "-o", str(obj)],
                                 capture_output=True, text=True)
            if run.returncode != 0:
                raise ExportError(f"{cc} failed on {src}: {(run.stderr.strip().splitlines() or ['?'])[0]}")
            objects.append(str(obj))
        so = Path(tmp) / "lib.so"
        run = subprocess.run([cc, "-shared", "-o", str(so), *objects, "-lm"], capture_output=True, text=True)
        if run.returncode != 0:
            raise ExportError(f"{cc} failed linking {folder}'s ZMP filter: {(run.stderr.strip().splitlines() or ['?'])[0]}")
        os.replace(so, target)
    return target


class CompiledZmpFilter:
    """The compiled ZMP filter of an export folder (``ddc export --zmp-filter``), called through ctypes.

    ``step`` and ``step_torque`` return :class:`design.zmp.FilterResult` (status ``"pass"``,
    ``"solved"``, ``"infeasible"`` or ``"error: ..."``, from the C status); ``evaluate`` and
    ``weights`` are the Python filter's of the same settings (the swing calls ``evaluate`` only for
    an error step's torque).
    """

    def __init__(self, folder: str | Path, dynamics: linmodel.Dynamics | None = None, compiler: str | None = None):
        self.folder = Path(folder)
        meta = _metadata(self.folder)
        if not meta.get("zmp_filter"):
            raise ExportError(f"{self.folder}: the export has no ZMP filter (export again with --zmp-filter)")
        self.meta = meta["zmp"]
        self.fingerprint = meta["robot_fingerprint"]
        self.n, self.nq = int(self.meta["n"]), int(self.meta["nq"])
        self.library = compile_zmp_filter(self.folder, compiler=compiler)
        self._dll = ctypes.CDLL(str(self.library))
        n, nq = self.n, self.nq
        self._Res = type("ddc_zmp_result", (ctypes.Structure,), {"_fields_": [
            ("a", ctypes.c_double * n), ("tau", ctypes.c_double * n), ("zmp", ctypes.c_double),
            ("violation", ctypes.c_double), ("active", ctypes.c_int), ("feasible", ctypes.c_int)]})
        self._res = self._Res()
        self._q, self._qd = np.zeros(nq), np.zeros(nq)
        self._F, self._av, self._a = np.zeros(3), np.zeros(3), np.zeros(n)
        dp = ctypes.POINTER(ctypes.c_double)
        self._ptr = {k: getattr(self, k).ctypes.data_as(dp) for k in ("_q", "_qd", "_F", "_av", "_a")}
        try:
            for name, args in (("ddc_zmp_filter_step", [dp] * 5), ("ddc_zmp_filter_step_torque", [dp] * 4)):
                fn = getattr(self._dll, name)
                fn.argtypes = [*args, ctypes.POINTER(self._Res)]
                fn.restype = ctypes.c_int
            self._dll.ddc_zmp_filter_reset.argtypes, self._dll.ddc_zmp_filter_reset.restype = [], None
        except AttributeError as e:
            raise ExportError(f"{self.folder}: {e}; export again") from None
        settings = self.meta["settings"]
        self.settings = ZmpFilterSettings(**{k: tuple(v) if isinstance(v, list) else v for k, v in settings.items()})
        self._python = zmp_filter(dynamics, self.settings) if dynamics is not None else None
        if dynamics is not None:
            self.check(dynamics)
        self.reset()

    def check(self, dynamics: linmodel.Dynamics) -> None:
        """:class:`ExportMismatch` unless the export was made for ``dynamics``' robot."""
        if self.fingerprint != robot_fingerprint(dynamics.robot):
            raise ExportMismatch(f"{self.folder}: exported for another robot file (robot.toml there differs from "
                                 f"this run's robot, nominal pose aside); export again with this robot")

    @property
    def weights(self) -> np.ndarray:
        return self._python.weights

    def evaluate(self, *args, **kwargs):
        """The Python filter's :meth:`design.zmp.ZmpFilter.evaluate` (same robot and settings)."""
        return self._python.evaluate(*args, **kwargs)

    def reset(self) -> None:
        """``ddc_zmp_filter_reset``: OSQP's problems at the rest state's data, cold."""
        self._dll.ddc_zmp_filter_reset()

    def _load(self, q, qd, tip_force, vehicle_accel) -> None:
        self._q[:], self._qd[:] = np.ravel(q), np.ravel(qd)
        self._F[:] = 0.0 if tip_force is None else tip_wrench(tip_force)
        self._av[:] = 0.0 if vehicle_accel is None else np.ravel(vehicle_accel)

    def _result(self, status: int) -> FilterResult:
        r = self._res
        word = ZMP_STATUS.get(status, f"error: status {status}")
        return FilterResult(np.array(r.a), np.array(r.tau), float(r.zmp), bool(r.active), bool(r.feasible),
                            float(r.violation), word)

    def step(self, q: Sequence[float], qd: Sequence[float], a_cmd: Sequence[float],
             tip_force: Sequence[float] | None = None, vehicle_accel: Sequence[float] | None = None) -> FilterResult:
        """``ddc_zmp_filter_step`` (see :meth:`design.zmp.ZmpFilter.step`); inputs of the wrong size raise."""
        self._load(q, qd, tip_force, vehicle_accel)
        self._a[:] = np.ravel(a_cmd)
        p = self._ptr
        status = self._dll.ddc_zmp_filter_step(p["_q"], p["_qd"], p["_F"], p["_av"], p["_a"], ctypes.byref(self._res))
        return self._result(status)

    def step_raw(self) -> int:
        """The C step on the loaded buffers (for the benchmark: no conversion); its status."""
        p = self._ptr
        return self._dll.ddc_zmp_filter_step(p["_q"], p["_qd"], p["_F"], p["_av"], p["_a"], ctypes.byref(self._res))

    def step_torque(self, q: Sequence[float], qd: Sequence[float], tau_cmd: Sequence[float],
                    tip_force: Sequence[float] | None = None) -> FilterResult:
        """``ddc_zmp_filter_step_torque`` (see :meth:`design.zmp.ZmpFilter.step_torque`)."""
        self._load(q, qd, tip_force, None)
        self._a[:] = np.ravel(tau_cmd)
        p = self._ptr
        status = self._dll.ddc_zmp_filter_step_torque(p["_q"], p["_qd"], p["_F"], p["_a"], ctypes.byref(self._res))
        return self._result(status)
