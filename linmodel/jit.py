"""CasADi JIT compilation settings shared by every compiled function in the package.

CasADi's ``jit`` writes its C source and objects into the current directory unless told
otherwise; here they go to one private temporary directory per process (removed at exit),
so running ``ddc`` never litters the user's folder. Without a working C compiler callers
fall back to the SX virtual machine (same results, slower).
"""

from __future__ import annotations

import atexit
import functools
import shutil
import tempfile

__all__ = ["jit_options", "compiler_available"]


@functools.lru_cache(maxsize=1)
def _workdir() -> str:
    d = tempfile.mkdtemp(prefix="mobile-ddc-jit-")
    atexit.register(shutil.rmtree, d, True)
    return d


@functools.lru_cache(maxsize=1)
def compiler_available() -> bool:
    """True when a C compiler is on PATH and CasADi's shell compiler can build a function."""
    if shutil.which("gcc") is None and shutil.which("cc") is None:
        return False
    try:
        import casadi as ca
        x = ca.SX.sym("x")
        f = ca.Function("probe", [x], [2 * x], jit_options())
        return float(f(1.0)) == 2.0
    except Exception:  # no usable compiler: the SX VM it is
        return False


def jit_options(flags: tuple[str, ...] = ("-O1",)) -> dict:
    """``casadi.Function`` options that compile with the system C compiler, out of the cwd."""
    # CasADi's own cleanup would run after the atexit removal of the directory and warn;
    # the directory is removed whole instead.
    return {"jit": True, "compiler": "shell", "jit_name": "ddc_jit", "jit_temp_suffix": True,
            "jit_cleanup": False,
            "jit_options": {"flags": list(flags), "verbose": False, "directory": _workdir(),
                            "cleanup": False}}
