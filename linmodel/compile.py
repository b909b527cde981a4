"""The package's one path from a ``casadi.Function`` to compiled code.

``compile_function(fn)`` returns a Function with the same signature that runs compiled C
when a C compiler works here, and ``fn`` itself (CasADi's SX virtual machine: same results,
slower) otherwise, with the reason in :func:`compile_status`.
"""

from __future__ import annotations

import casadi as ca

from .jit import compiler_available, jit_options

__all__ = ["compile_function", "compiler_available", "compile_status"]


def compile_status() -> str:
    """One sentence: how :func:`compile_function` builds code on this machine."""
    return ("C compiler found: CasADi functions are compiled" if compiler_available()
            else "no working C compiler (gcc or cc on PATH): CasADi functions run in the SX virtual machine")


def compile_function(fn: ca.Function, flags: tuple[str, ...] = ("-O1",), enabled: bool | None = None) -> ca.Function:
    """``fn`` compiled to C (``enabled`` None: when a compiler works), else ``fn`` unchanged."""
    use = compiler_available() if enabled is None else enabled
    if not use:
        return fn
    return ca.Function(fn.name(), fn.sx_in() if fn.is_a("SXFunction") else fn.mx_in(),
                       fn.call(fn.sx_in() if fn.is_a("SXFunction") else fn.mx_in()),
                       fn.name_in(), fn.name_out(), jit_options(flags))
