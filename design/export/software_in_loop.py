"""Software in the loop: an exported controller, compiled, in place of the CasADi one.

:class:`CompiledController` builds the C of a ``ddc export`` folder into a shared library (the
system C compiler, cached like :mod:`linmodel.compile`'s libraries) and calls its ``ddc_step``
through :mod:`ctypes` on structs laid out from the folder's ``export.json``.
:func:`run_in_loop` is :meth:`design.simulation.Simulator.run` with that controller: per sample
the simulator's own ``measure`` Function, the C ``ddc_step``, then the simulator's ``plant_step``
(with its energy balance and outputs), so that only the controller is replaced (paper Eqs. 2, 16).
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from linmodel.buffered import BufferedFunction
from linmodel.compile import NativeCall, build_library, cache_dir, find_compiler

from ..simulation.motion import BaseMotion
from ..simulation.options import SimulationOptions, SimulationResult
from ..simulation.plant import plant_parameters, work_integrals
from ..simulation.simulator import Simulator
from .c_export import EXPORT_FORMAT
from .parameters import ExportMismatch, robot_fingerprint

__all__ = ["CompiledController", "ExportError", "compile_export", "run_in_loop", "STRICT_FLAGS"]

#: The flags the export is checked with (and built with here, ``-Werror`` aside).
STRICT_FLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic")
_SOURCES = ("ddc.c", "ddc_casadi.c")


class ExportError(ValueError):
    """A folder that is not a loadable export (its message names the folder and what is wrong)."""


def _metadata(folder: Path) -> dict:
    try:
        meta = json.loads((folder / "export.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise ExportError(f"{folder}: not a ddc export (export.json unreadable: {e})") from None
    if not isinstance(meta, dict) or meta.get("format") != EXPORT_FORMAT:
        raise ExportError(f"{folder}: export.json has format {meta.get('format') if isinstance(meta, dict) else '?'}, "
                          f"this package reads format {EXPORT_FORMAT}; export again")
    return meta


def compile_export(folder: str | Path, flags: tuple[str, ...] = ("-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic"),
                   compiler: str | None = None) -> Path:
    """The shared library of the export in ``folder`` (``ddc.c``, ``ddc_casadi.c``), built once per
    source and flags into the package's cache (atomic rename) and returned. :class:`ExportError`
    when there is no compiler or it fails (its first error line)."""
    folder = Path(folder)
    try:
        texts = [(folder / name).read_bytes() for name in (*_SOURCES, "ddc.h")]
    except OSError as e:
        raise ExportError(f"{folder}: not a ddc export ({e})") from None
    cc = find_compiler(compiler)
    if cc is None:
        raise ExportError("no C compiler found (gcc or cc on PATH, or $CC) to build the exported controller")
    key = hashlib.sha256(b"\0".join([*texts, " ".join(flags).encode(), cc.encode()])).hexdigest()[:24]
    out_dir = cache_dir()
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / f"ddc-export-{key}.so"
    if target.exists():
        return target
    fd, tmp = tempfile.mkstemp(suffix=".so", prefix=f".ddc-export-{key}-", dir=out_dir)
    os.close(fd)
    try:
        run = subprocess.run([cc, *flags, "-fPIC", "-shared", f"-I{folder}", "-o", tmp,
                              *[str(folder / s) for s in _SOURCES], "-lm"], capture_output=True, text=True)
        if run.returncode != 0:
            raise ExportError(f"{cc} failed on {folder}: {(run.stderr.strip().splitlines() or ['?'])[0]}")
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target


def _struct(name: str, fields: list[tuple[str, object]]) -> type:
    return type(name, (ctypes.Structure,), {"_fields_": fields})


def _double_fields(layout: list[dict]) -> list[tuple[str, object]]:
    """ctypes fields of a struct of doubles (an array of one is laid out as a double)."""
    return [(f["name"], ctypes.c_double * f["size"]) for f in layout]


class CompiledController:
    """The compiled controller of an export folder, called through ctypes.

    ``state`` (:attr:`x`, NumPy view of ``ddc_state.x``) and ``parameters`` (:attr:`p`, view of
    ``ddc_state.parameters``) are the C struct's own memory; :meth:`step` reads :attr:`m`,
    :attr:`ref` and :attr:`tau_ff` (views of ``ddc_measurement`` and ``ddc_reference``) and writes
    :attr:`tau`.
    """

    def __init__(self, folder: str | Path, compiler: str | None = None):
        self.folder = Path(folder)
        self.meta = meta = _metadata(self.folder)
        self.n, nx = int(meta["n"]), sum(f["size"] for f in meta["state"])
        self.library = compile_export(self.folder, compiler=compiler)
        self._dll = ctypes.CDLL(str(self.library))
        Meas = _struct("ddc_measurement", _double_fields(meta["measurement"]))
        Ref = _struct("ddc_reference", [("theta", ctypes.c_double * self.n), ("tau_ff", ctypes.c_double * self.n)])
        Out = _struct("ddc_output", [("tau", ctypes.c_double * self.n), ("saturated", ctypes.c_int)])
        Par = _struct("ddc_parameters", _double_fields(meta["parameters"]))
        State = _struct("ddc_state", [("parameters", Par), ("x", ctypes.c_double * nx)])
        self._state, self._m, self._ref, self._out = State(), Meas(), Ref(), Out()
        self.x = np.ctypeslib.as_array(self._state.x)
        self.p = self._view(self._state.parameters, meta["parameters"])
        self.m = self._view(self._m, meta["measurement"])
        self.ref = np.ctypeslib.as_array(self._ref.theta)
        self.tau_ff = np.ctypeslib.as_array(self._ref.tau_ff)   # zero unless a caller feeds a torque forward
        self.tau = np.ctypeslib.as_array(self._out.tau)
        try:
            self._bind(State, Meas, Ref, Out)
        except AttributeError as e:    # an entry point missing: another version's export
            raise ExportError(f"{self.folder}: {e}; export again") from None
        self._args = tuple(ctypes.byref(s) for s in (self._state, self._m, self._ref, self._out))
        self.init()

    def _bind(self, State, Meas, Ref, Out) -> None:
        self._dll.ddc_init.argtypes = [ctypes.POINTER(State)]
        self._dll.ddc_step.argtypes = [ctypes.POINTER(State), ctypes.POINTER(Meas), ctypes.POINTER(Ref),
                                       ctypes.POINTER(Out)]
        self._dll.ddc_step.restype = ctypes.c_int
        self._dll.ddc_reset.argtypes = [ctypes.POINTER(State), ctypes.POINTER(Meas)]
        self._dll.ddc_reset.restype = ctypes.c_int

    @staticmethod
    def _view(struct: ctypes.Structure, layout: list[dict]) -> np.ndarray:
        """The struct of doubles as one NumPy vector (its fields in order, no padding between doubles)."""
        size = sum(f["size"] for f in layout)
        if ctypes.sizeof(struct) != 8 * size:
            raise ExportError(f"{type(struct).__name__} is not {size} packed doubles on this platform")
        return np.frombuffer((ctypes.c_double * size).from_buffer(struct), dtype=np.float64)

    def init(self) -> None:
        """``ddc_init``: the design's parameters and the state at rest."""
        self._dll.ddc_init(self._args[0])

    def reset(self) -> int:
        """``ddc_reset`` at the readings :attr:`m`; returns its status."""
        return self._dll.ddc_reset(*self._args[:2])

    def step(self) -> int:
        """``ddc_step`` on :attr:`m`, :attr:`ref`; returns its status (0 ``DDC_OK``)."""
        return self._dll.ddc_step(*self._args)

    @property
    def saturated(self) -> bool:
        return bool(self._out.saturated)

    def check(self, sim: Simulator) -> None:
        """:class:`ExportMismatch` unless the export was made for ``sim``'s robot and vehicle mode."""
        meta = self.meta
        if meta["vehicle"] != sim.vehicle:
            raise ExportMismatch(f"{self.folder}: exported for a {meta['vehicle']} vehicle, the run simulates a "
                                 f"{sim.vehicle} one; export again with --vehicle {sim.vehicle}")
        if meta["robot_fingerprint"] != robot_fingerprint(sim.robot):
            raise ExportMismatch(f"{self.folder}: exported for another robot file (robot.toml there differs from "
                                 f"this run's robot, nominal pose aside); export again with this robot")

    def load_parameters(self, sim: Simulator, P: np.ndarray) -> None:
        """The parameter struct from the simulator's ``P`` (by name); a baked value that differs from
        ``P``'s is an :class:`ExportMismatch`."""
        parts = sim.parameters.split(np.asarray(P, dtype=float))
        for name, value in self.meta["baked"].items():
            if not np.array_equal(parts[name], np.atleast_1d(value)):
                raise ExportMismatch(f"{self.folder}: parameter {name} is baked in as {value:g}, the run has "
                                     f"{parts[name].tolist()}; export again for this run")
        for f in self.meta["parameters"]:
            self.p[f["offset"]:f["offset"] + f["size"]] = parts[f["name"]]

    def measurement_index(self, sim: Simulator) -> np.ndarray:
        """Indices into the simulator's measurement vector of :attr:`m`'s entries."""
        sl = sim.measurement.slices
        return np.concatenate([np.arange(sl[f["name"]].start, sl[f["name"]].stop) for f in self.meta["measurement"]])


def _plant_side(sim: Simulator) -> ca.Function:
    """``(x, e, tau, sat, t, F, P) -> (x_next, e_next, y)``: the simulator's ``plant_step`` with the
    energy balance and outputs of its period (:meth:`Simulator._sampled_period`, the controller
    taken out)."""
    from ..simulation.simulator import ENERGY

    plant, n = sim.plant, sim.n
    x, e = ca.SX.sym("x", plant.state.size), ca.SX.sym("e", ENERGY.size)
    tau, sat, t = ca.SX.sym("tau", n), ca.SX.sym("sat"), ca.SX.sym("t")
    F, P = ca.SX.sym("F", 3), ca.SX.sym("P", sim.parameters.size)
    pm, es = plant_parameters(sim.parameters.split(P)), ENERGY.split(e)
    xs, power = sim.plant_step(x, tau, t, F, P)
    W, absP = work_integrals(power, sim.dt / sim.substeps, es["W"], es["absP"])
    y = plant.outputs(t, x, pm, tau, sat, plant.energy(t, x, pm) - es["E0"], es["W"])
    return ca.Function("sil_plant_side", [x, e, tau, sat, t, F, P], [xs, ENERGY.join(W=W, absP=absP, E0=es["E0"]), y])


class _LoopIO:
    """The simulator's ``measure`` and plant side on shared NumPy buffers: compiled when the
    simulator is (``sim.jit``), CasADi's virtual machine otherwise (no build time: short runs)."""

    def __init__(self, sim: Simulator):
        side = _plant_side(sim)
        lib = build_library([sim.measure, side], ("-O1",))[0] if sim.jit else None
        z = np.zeros
        self.x, self.taup, self.t = z(sim.plant.state.size), z(sim.n), z(1)
        self.noise, self.F, self.P = z(3), z(3), z(sim.parameters.size)
        self.m, self.e, self.tau, self.sat = z(sim.measurement.size), z(3), z(sim.n), z(1)
        self.x_next, self.e_next, self.y = z(self.x.size), z(3), z(sim.nY)
        calls = []
        for fn, ins, outs in ((sim.measure, [self.x, self.taup, self.t, self.noise, self.F, self.P], [self.m]),
                              (side, [self.x, self.e, self.tau, self.sat, self.t, self.F, self.P],
                               [self.x_next, self.e_next, self.y])):
            calls.append(NativeCall(lib, fn.name(), ins, outs) if lib is not None else BufferedFunction(fn, ins, outs).run)
        self.measure, self.plant = calls


_IO: dict[int, tuple[Simulator, _LoopIO]] = {}


def _loop_io(sim: Simulator) -> _LoopIO:
    hit = _IO.get(id(sim))
    if hit is None or hit[0] is not sim:
        hit = _IO[id(sim)] = (sim, _LoopIO(sim))
    return hit[1]


def run_in_loop(sim: Simulator, controller: CompiledController, duration_s: float,
                motion: BaseMotion | None = None, options: SimulationOptions | None = None,
                rng: np.random.Generator | None = None, X0: np.ndarray | None = None,
                observe=None) -> SimulationResult:
    """:meth:`Simulator.run` (sampled mode, no tip force) with ``controller``, the compiled export,
    in place of the CasADi controller: the same initial state, noise draws and parameters.

    ``observe(k, c, m, ref, P)``, if given, is called before each C step with the controller's state
    ``c``, the simulator's full measurement ``m``, the set-point and ``P`` (copies), and its return
    value is ignored: a hook to run a second controller beside it. :class:`ExportMismatch` when the
    export was made for another robot, vehicle mode or baked value.
    """
    motion, options = motion or BaseMotion(), options or SimulationOptions()
    rng = rng if rng is not None else np.random.default_rng(0)
    controller.check(sim)
    N = int(round(duration_s / sim.dt))
    t = np.arange(N) * sim.dt
    P = sim.params(motion, options)
    controller.load_parameters(sim, P)
    X = sim.initial_state(motion, options) if X0 is None else sim._reset_energy(np.asarray(X0, dtype=float), P)
    noise = sim.draw_noise(options, rng, N)
    io, s = _loop_io(sim), sim.state.split(X)
    io.x[:], io.P[:], io.F[:] = s["x"], P, 0.0
    io.e[:] = np.concatenate([s["W"], s["absP"], s["E0"]])
    controller.x[:] = s["c"]
    thd = sim.parameters.split(P)["thd"]
    controller.ref[:] = thd
    midx, taup = controller.measurement_index(sim), sim.controller_state.slices["taup"]
    Y = np.empty((sim.nY, N))
    for k in range(N):
        io.t[0], io.noise[:], io.taup[:] = t[k], noise[:, k], controller.x[taup]
        io.measure()
        controller.m[:] = io.m[midx]
        if observe is not None:
            observe(k, controller.x.copy(), io.m.copy(), thd.copy(), P)
        status = controller.step()
        if status != 0:
            raise RuntimeError(f"ddc_step returned status {status} at t = {t[k]:.6g} s")
        io.tau[:], io.sat[0] = controller.tau, float(controller.saturated)
        io.plant()
        Y[:, k] = io.y
        io.x[:], io.e[:] = io.x_next, io.e_next
    X_end = sim.state.join(x=io.x, c=controller.x, W=io.e[:1], absP=io.e[1:2], E0=io.e[2:])
    return sim._result(Y, X_end, options, motion)
