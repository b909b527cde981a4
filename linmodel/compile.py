"""The package's one path from a ``casadi.Function`` to compiled code.

1. CasADi's code generator writes C for the functions (``casadi_int`` = ``long long``);
2. the system C compiler (``compiler`` argument, else ``$CC``, ``gcc``, ``cc``) builds a
   shared library once; it is cached under ``$MOBILE_DDC_CACHE``, else
   ``$XDG_CACHE_HOME/mobile-ddc``, else ``~/.cache/mobile-ddc``, named by a hash of the
   generated source and the compiler flags, and moved into place by an atomic rename (so
   concurrent processes never load a half-written library). Scratch files are written in
   the cache folder, never in the current directory;
3. the library is loaded either as a ``casadi.Function`` (:func:`compile_function`, through
   ``casadi.external``: same signature, usable in ``map``/``mapaccum``) or through
   :mod:`ctypes` (:class:`NativeCall`, entry point ``f(const double** arg, double** res,
   long long* iw, double* w, int mem)`` bound to preallocated NumPy buffers: the fast path
   of :mod:`linmodel.compiled` and the ZMP filter).

Where no compiler works (or compiling or loading fails) callers keep the Function itself,
evaluated by CasADi's SX virtual machine: same results, slower; the reason is a string
(``build_library``'s second result, :func:`compile_status`).

Deriving a large symbolic Function (a period map's Jacobian: seconds) is also cached there
(:func:`stored_function`): saved with ``Function.save`` under a content key (the serialised
Functions it is derived from, the CasADi version and a digest of the package's own source, so
any change of either derives it again) and loaded on later runs; the compiled library of such a
Function is named by the same key (:func:`compile_function`'s ``key``), so a run that finds both
generates no C at all.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Callable, Sequence

import casadi as ca
import numpy as np

__all__ = ["compile_function", "compiler_available", "compile_status", "CompileError", "cache_dir",
           "find_compiler", "build_library", "SharedLibrary", "NativeCall", "stored_function",
           "source_digest", "Stepper", "compile_stepper"]

#: Flags always passed to the compiler after the caller's (part of the cache key).
LIBRARY_FLAGS: tuple[str, ...] = ("-fPIC", "-shared")
#: Seconds allowed for one compilation before falling back to the SX virtual machine.
COMPILE_TIMEOUT_S = 300.0

_CG_OPTS = {"casadi_int": "long long int", "casadi_real": "double", "with_header": False}
_LAST_FALLBACK: list[str] = []


class CompileError(RuntimeError):
    """Compilation was requested explicitly (``enabled=True``) and could not be done."""


def cache_dir() -> Path:
    """Where compiled libraries are kept: ``$MOBILE_DDC_CACHE``, ``$XDG_CACHE_HOME/mobile-ddc``
    or ``~/.cache/mobile-ddc`` (created on first use)."""
    env = os.environ.get("MOBILE_DDC_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "mobile-ddc"


def find_compiler(compiler: str | None = None) -> str | None:
    """The compiler executable: ``compiler`` if given, else ``$CC``, ``gcc``, ``cc``; None if absent."""
    names = [compiler] if compiler else [os.environ.get("CC") or "", "gcc", "cc"]
    for name in names:
        if name:
            path = shutil.which(name)
            if path:
                return path
    return None


class SharedLibrary:
    """A compiled shared library holding generated CasADi functions, loaded with ctypes."""

    def __init__(self, path: Path):
        self.path = path
        self.dll = ctypes.CDLL(str(path))

    def entry(self, name: str):
        """(ctypes function, (sz_arg, sz_res, sz_iw, sz_w)) of the generated function ``name``."""
        f = getattr(self.dll, name)
        f.restype = ctypes.c_int
        f.argtypes = None
        work = getattr(self.dll, f"{name}_work")
        work.restype = ctypes.c_int
        sz = [ctypes.c_longlong(0) for _ in range(4)]
        if work(*[ctypes.byref(s) for s in sz]) != 0:
            raise RuntimeError(f"{name}_work failed in {self.path}")
        return f, tuple(int(s.value) for s in sz)


def _folder() -> Path:
    """The cache folder, created; a per-user temporary folder when the cache is not writable."""
    try:
        folder = cache_dir()
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        folder = Path(tempfile.gettempdir()) / f"mobile-ddc-{os.getuid() if hasattr(os, 'getuid') else 0}"
        folder.mkdir(parents=True, exist_ok=True)
    return folder


def _unlink(*paths: str) -> None:
    for p in paths:
        try:
            os.unlink(p)
        except OSError:
            pass


def _compile_source(source: str, target: Path, key: str, flags: Sequence[str], compiler: str | None) -> str:
    """Compile ``source`` into ``target`` through a temporary name and an atomic rename; "" or why not."""
    cc = find_compiler(compiler)
    if cc is None:
        return f"no C compiler found ({compiler or os.environ.get('CC') or 'gcc/cc'} not on PATH)"
    fd, src = tempfile.mkstemp(suffix=".c", prefix=f".{key}-", dir=target.parent)
    tmp_so = src[:-2] + ".so"
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(source)
        run = subprocess.run([cc, *flags, "-o", tmp_so, src, "-lm"], capture_output=True, text=True,
                             timeout=COMPILE_TIMEOUT_S)
        if run.returncode != 0:
            first = (run.stderr.strip().splitlines() or ["?"])[0]
            return f"{cc} failed (exit {run.returncode}): {first}"
        os.replace(tmp_so, target)
        return ""
    except (OSError, subprocess.SubprocessError) as e:
        return f"compiling with {cc} failed: {e}"
    finally:
        _unlink(src, tmp_so)


#: The simulator's period step: ``-march=native`` uses the machine's vector instructions (13 %
#: less time a step on the paper's robot), ``-fno-semantic-interposition`` lets the compiler call
#: (and inline) the library's own exported functions directly, as in a program (a further 17 %
#: with :func:`compile_stepper`'s loop), and ``-ffp-contract=off`` keeps every product and sum
#: rounded on its own (no fused multiply-add), so the numbers are those of ``-O1`` bit for bit.
NATIVE_FLAGS: tuple[str, ...] = ("-O2", "-march=native", "-fno-semantic-interposition", "-ffp-contract=off")


def _native_cpu(flags: Sequence[str]) -> str:
    """The processor a library built with ``flags`` is for: its model and instruction-set flags
    where ``-march=native`` is among them (a cache shared by a cluster's machines then holds one
    library per kind of processor), else ""."""
    if "-march=native" not in flags:
        return ""
    try:
        info = Path("/proc/cpuinfo").read_text(encoding="utf-8", errors="replace")
    except OSError:
        info = ""
    lines = [line for line in info.splitlines() if line.split(":")[0].strip() in ("model name", "flags")]
    return "\n".join(dict.fromkeys(lines)) or platform.processor() or platform.machine()


def build_library(functions: Sequence[ca.Function], flags: Sequence[str] = ("-O1",),
                  compiler: str | bool | None = None, key: str | None = None,
                  extra_source: str = "") -> tuple[SharedLibrary | None, str]:
    """Generate C for ``functions``, compile it (or reuse the cached library) and load it.

    ``flags`` are the optimisation flags (``-fPIC -shared`` are added); ``compiler`` as
    :func:`find_compiler`, ``False`` to refuse. A library already in the cache loads without
    a compiler. ``key``: a content key of ``functions`` (:func:`stored_function`); the library
    built for it is recorded under that key, so a later run loads it without generating C (the
    library itself stays named by its source, so a new key with the same code compiles nothing).
    ``extra_source``: C appended to the generated code (part of the library's name), e.g. the
    loop of :func:`compile_stepper`. Returns ``(library, "")``, or ``(None, reason)`` when it
    cannot be done.
    """
    if compiler is False:
        return None, "compilation disabled (compiler=False)"
    all_flags = (*flags, *LIBRARY_FLAGS)
    folder = _folder()
    index = None
    if key is not None:   # the library this content key was built into by an earlier run
        index = folder / f"{functions[0].name()}_{_digest([key, ' '.join(all_flags), _native_cpu(all_flags), extra_source])}.lib"
        try:
            return SharedLibrary(folder / index.read_text(encoding="utf-8").strip()), ""
        except OSError:
            pass                                     # none yet, or gone: generate below
    try:
        cg = ca.CodeGenerator("mddc_lib", _CG_OPTS)
        for f in functions:
            cg.add(f)
        source = cg.dump() + extra_source
    except Exception as e:  # a function CasADi cannot generate C for
        return None, f"code generation failed: {e}"
    digest = _digest([source, " ".join(all_flags), platform.machine(), platform.system(), _native_cpu(all_flags)])
    target = folder / f"{functions[0].name()}_{digest}.so"
    if not target.exists():
        reason = _compile_source(source, target, digest, all_flags, compiler or None)
        if reason:
            return None, reason
    if index is not None:
        _write_atomic(index, target.name)
    try:
        return SharedLibrary(target), ""
    except OSError as e:
        return None, f"loading {target} failed: {e}"


def _pointer_table(size: int, buffers: Sequence[np.ndarray]) -> ctypes.Array:
    table = (ctypes.c_void_p * max(size, len(buffers), 1))()
    for i, b in enumerate(buffers):
        table[i] = b.ctypes.data
    return table


class NativeCall:
    """One generated entry point of ``lib`` bound to fixed NumPy buffers (C-contiguous float64).

    ``inputs`` and ``outputs`` are one buffer per argument and result of the function, in
    CasADi's column-major dense layout; calling the object reads the inputs and overwrites
    the outputs in place.
    """

    def __init__(self, lib: SharedLibrary, name: str, inputs: Sequence[np.ndarray],
                 outputs: Sequence[np.ndarray]):
        self._fn, (sz_arg, sz_res, sz_iw, sz_w) = lib.entry(name)
        self.name = name
        self._iw = np.zeros(max(sz_iw, 1), dtype=np.int64)
        self._w = np.zeros(max(sz_w, 1), dtype=np.float64)
        self._keep = (inputs, outputs)           # the buffers must outlive the pointer tables
        self._args = (_pointer_table(sz_arg, inputs), _pointer_table(sz_res, outputs),
                      ctypes.c_void_p(self._iw.ctypes.data), ctypes.c_void_p(self._w.ctypes.data),
                      ctypes.c_int(0))

    def __call__(self) -> None:
        if self._fn(*self._args) != 0:
            raise RuntimeError(f"generated function {self.name} reported a failure")


_STEPS_C = """
/* {name} iterated n times: x = arg[0] carried from each call's first result to the next call's
   first argument; arguments {per_step} advance by their size each step, the others are read as
   they are; res[0] gets the last state, res[j > 0] every step's j-th result one after another. */
CASADI_SYMBOL_EXPORT int {name}_steps(const casadi_real** arg, casadi_real** res, long long int n,
                                      casadi_int* iw, casadi_real* w) {{
  const casadi_real* a[{sz_arg}];
  casadi_real* r[{sz_res}];
  casadi_real *x = w, *xn = w + {nx}, *swap;
  long long int k;
  int i;
  for (i = 0; i < {sz_arg}; ++i) a[i] = 0;
  for (i = 0; i < {sz_res}; ++i) r[i] = 0;
  for (i = 0; i < {nx}; ++i) x[i] = arg[0][i];
  for (k = 0; k < n; ++k) {{
    a[0] = x;
{args}
    r[0] = xn;
{results}
    if ({name}(a, r, iw, w + 2 * {nx}, 0)) return 1;
    swap = x; x = xn; xn = swap;
  }}
  for (i = 0; i < {nx}; ++i) res[0][i] = x[i];
  return 0;
}}
"""


class Stepper:
    """A step ``fn(x, u_1, ..., u_m) -> (x_next, y_1, ..., y_r)`` iterated ``n`` times by a C loop
    compiled with it (:func:`compile_stepper`): the same compiled step as :func:`compile_function`'s,
    so the same numbers as ``mapaccum`` over it bit for bit, without ``mapaccum``'s copies of every
    intermediate state (on the simulator's period, 2.6 -> 2.0 us a step; 1.6 us with
    :data:`NATIVE_FLAGS`). Each call has its own work arrays: threads may run it at once."""

    def __init__(self, lib: SharedLibrary, fn: ca.Function, per_step: Sequence[bool]):
        self._fn = getattr(lib.dll, f"{fn.name()}_steps")
        self._fn.restype = ctypes.c_int
        self._lib, self.name, self.per_step = lib, fn.name(), tuple(per_step)
        self.nx = fn.numel_in(0)
        self.sizes_in = [fn.numel_in(i) for i in range(1, fn.n_in())]
        self.sizes_out = [fn.numel_out(j) for j in range(1, fn.n_out())]
        self._sz_iw, self._sz_w = max(fn.sz_iw(), 1), 2 * self.nx + max(fn.sz_w(), 1)

    def __call__(self, x0: np.ndarray, inputs: Sequence[np.ndarray], n: int) -> tuple[np.ndarray, list[np.ndarray]]:
        """``(x after n steps (nx,), [every step's y_j (n, size_j)])`` from ``x0`` (nx,); ``inputs``
        in ``fn``'s order after ``x``: a per-step one (size, >= n) as ``mapaccum`` takes it (its
        first ``n`` columns are read), a fixed one (size,)."""
        args = [np.ascontiguousarray(x0, dtype=float).reshape(self.nx)]
        for a, per, size in zip(inputs, self.per_step, self.sizes_in):
            a = np.asarray(a, dtype=float)
            if per:
                a = a.reshape(size, -1)
                if a.shape[1] < n:
                    raise ValueError(f"{self.name}: a per-step input needs {n} columns (got {a.shape[1]})")
                args.append(np.ascontiguousarray(a[:, :n].T))
            else:
                args.append(np.ascontiguousarray(a).reshape(size))
        x_end = np.zeros(self.nx)
        outs = [np.zeros((n, size)) for size in self.sizes_out]
        # work arrays per call: runs in two threads at once do not share them (ctypes lets go of the GIL)
        iw, w = np.zeros(self._sz_iw, dtype=np.int64), np.zeros(self._sz_w)
        arg_t, res_t = _pointer_table(len(args), args), _pointer_table(1 + len(outs), [x_end, *outs])
        if self._fn(arg_t, res_t, ctypes.c_longlong(n), ctypes.c_void_p(iw.ctypes.data),
                    ctypes.c_void_p(w.ctypes.data)) != 0:
            raise RuntimeError(f"generated function {self.name} reported a failure")
        return x_end, outs


def _steps_source(fn: ca.Function, per_step: Sequence[bool]) -> str:
    if len(per_step) != fn.n_in() - 1:
        raise ValueError(f"per_step needs one entry per argument of {fn.name()} after the state")
    if fn.numel_out(0) != fn.numel_in(0):
        raise ValueError(f"{fn.name()}: the first result must be the next value of the first argument")
    args = "\n".join(f"    a[{i}] = arg[{i}] + k * {fn.numel_in(i)};" if per else f"    a[{i}] = arg[{i}];"
                      for i, per in enumerate(per_step, start=1))
    results = "\n".join(f"    r[{j}] = res[{j}] + k * {fn.numel_out(j)};" for j in range(1, fn.n_out()))
    return _STEPS_C.format(name=fn.name(), nx=fn.numel_in(0), sz_arg=max(fn.sz_arg(), fn.n_in()),
                           sz_res=max(fn.sz_res(), fn.n_out()), args=args, results=results,
                           per_step=", ".join(str(i) for i, p in enumerate(per_step, start=1) if p) or "none")


def compile_stepper(fn: ca.Function, per_step: Sequence[bool], flags: tuple[str, ...] | None = None,
                    enabled: bool | None = None) -> tuple[ca.Function, Stepper | None]:
    """``fn`` compiled (as :func:`compile_function`, one library) with the loop of :class:`Stepper`:
    ``(compiled fn, its Stepper)``; ``(fn, None)`` where it is not compiled (``enabled`` as
    :func:`compile_function`'s: True raises :class:`CompileError` instead). ``per_step``: for each
    argument after the state, whether it takes a new value each step. ``flags`` None:
    :data:`NATIVE_FLAGS` (the numbers of ``-O1`` bit for bit), ``-O1`` where the compiler refuses them."""
    if enabled is False or (enabled is None and not compiler_available()):
        return fn, None
    if flags is None:
        try:
            return compile_stepper(fn, per_step, NATIVE_FLAGS, enabled=True)
        except CompileError:
            flags = ("-O1",)
    lib, reason = build_library([fn], flags, extra_source=_steps_source(fn, per_step))
    if lib is not None:
        try:
            return ca.external(fn.name(), str(lib.path)), Stepper(lib, fn, per_step)
        except Exception as e:  # CasADi or ctypes could not load the library
            reason = f"loading {lib.path} failed: {e}"
    if enabled:
        raise CompileError(f"compiling {fn.name()} failed: {reason}")
    _LAST_FALLBACK[:] = [reason]
    return fn, None


@functools.lru_cache(maxsize=1)
def compiler_available() -> bool:
    """True when a C compiler is found and builds (or the cache holds) a probe function."""
    x = ca.SX.sym("x")
    lib, _ = build_library([ca.Function("mddc_probe", [x], [2 * x])])
    if lib is None:
        return False
    out = np.zeros(1)
    NativeCall(lib, "mddc_probe", [np.ones(1)], [out])()
    return float(out[0]) == 2.0


def compile_status() -> str:
    """One sentence: how :func:`compile_function` builds code on this machine."""
    if not compiler_available():
        return ("no working C compiler (gcc or cc on PATH): CasADi functions run in the SX "
                "virtual machine")
    if _LAST_FALLBACK:
        return f"C compiler found, but the last fallback to the SX virtual machine was: {_LAST_FALLBACK[-1]}"
    return "C compiler found: CasADi functions are compiled"


def compile_function(fn: ca.Function, flags: tuple[str, ...] | None = ("-O1",),
                     enabled: bool | None = None, key: str | None = None) -> ca.Function:
    """``fn`` compiled to C and loaded with ``casadi.external`` (same name and signature).

    ``enabled`` None: compiled when :func:`compiler_available`, else ``fn`` itself (the SX
    virtual machine) with the reason in :func:`compile_status`; False: ``fn`` unchanged;
    True: compiled or :class:`CompileError`. ``flags`` None: :data:`NATIVE_FLAGS` (the numbers of
    ``-O1`` bit for bit), ``-O1`` where the compiler refuses them. The result has no derivatives:
    differentiate ``fn``.
    """
    if enabled is False:
        return fn
    if enabled is None and not compiler_available():
        return fn
    if flags is None:
        try:
            return compile_function(fn, NATIVE_FLAGS, True, key)
        except CompileError:
            flags = ("-O1",)
    lib, reason = build_library([fn], flags, key=key)
    if lib is not None:
        try:
            return ca.external(fn.name(), str(lib.path))
        except Exception as e:  # CasADi could not load the library it generated
            reason = f"casadi.external could not load {lib.path}: {e}"
    if enabled:
        raise CompileError(f"compiling {fn.name()} failed: {reason}")
    _LAST_FALLBACK[:] = [reason]
    return fn


def _write_atomic(path: Path, text: str) -> None:
    """``text`` into ``path`` through a temporary name and a rename; an unwritable cache is skipped."""
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}-", dir=path.parent)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except OSError:
        pass


def _digest(parts: Sequence[str]) -> str:
    return hashlib.sha256("\0".join(parts).encode()).hexdigest()[:24]


@functools.lru_cache(maxsize=1)
def source_digest() -> str:
    """A digest of the package's Python source (``linmodel``, ``design``) and the CasADi version:
    part of every stored Function's key, so a changed derivation is never loaded from the cache."""
    h = hashlib.sha256(ca.__version__.encode())
    root = Path(__file__).resolve().parent.parent
    for package in ("linmodel", "design"):
        for path in sorted((root / package).rglob("*.py")):
            h.update(str(path.relative_to(root)).encode())
            h.update(path.read_bytes())
    return h.hexdigest()[:24]


def stored_function(name: str, sources: Sequence[ca.Function | str],
                    build: Callable[[], ca.Function], min_seconds: float = 0.0) -> tuple[ca.Function, str]:
    """The Function ``build()`` derives from ``sources`` (Functions, serialised into the key, and
    strings), loaded from the cache folder when an earlier run stored it, else built and stored
    (``Function.save`` to a temporary name, then an atomic rename). Returns ``(function, key)``;
    ``key`` names its compiled library too (:func:`compile_function`). Saving removes the files
    of ``name`` stored by other versions of the package's source. A derivation faster than
    ``min_seconds`` is not saved (loading would not pay for the file). An unreadable or damaged
    stored file is derived again; an unwritable cache only costs the saving."""
    version = source_digest()
    parts = [name, version] + [s.serialize() if isinstance(s, ca.Function) else str(s) for s in sources]
    key = _digest(parts)
    folder = _folder()
    target = folder / f"{name}_{version[:12]}_{key}.casadi"
    if target.exists():
        try:
            return ca.Function.load(str(target)), key
        except Exception:                            # damaged or from another CasADi build
            pass
    t0 = time.perf_counter()
    fn = build()
    if time.perf_counter() - t0 < min_seconds:
        return fn, key
    try:
        fd, tmp = tempfile.mkstemp(suffix=".casadi", prefix=f".{key}-", dir=folder)
    except OSError:                                  # an unwritable cache: keep the Function unsaved
        return fn, key
    os.close(fd)
    try:
        fn.save(tmp)
        os.replace(tmp, target)
    except Exception:
        pass
    finally:
        _unlink(tmp)
    # derivations stored by another version of the package can never be loaded again: removed
    _unlink(*(str(p) for p in folder.glob(f"{name}_*_*.casadi") if not p.name.startswith(f"{name}_{version[:12]}_")))
    return fn, key
