"""A CasADi Function called many times from a Python loop, without DM conversions.

``Function.__call__`` converts every NumPy argument to a ``DM`` and every result back: about
100 us a call for the simulator's ``measure`` (87 instructions), most of a per-sample loop's time.
:class:`BufferedFunction` evaluates through ``Function.buffer`` instead, into arrays made once:
the same evaluation (the same virtual machine or compiled code), so the same numbers bit for
bit.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["BufferedFunction", "buffered", "evaluate_once"]


class BufferedFunction:
    """``fn`` evaluated on fixed NumPy arrays (dense inputs and outputs only): ``inputs`` and
    ``outputs`` the caller's (one contiguous float array per argument, column-major values; they
    must stay alive), or made here. :meth:`run` evaluates at the inputs' current values into the
    outputs; calling it with arguments copies them in and returns copies of the outputs."""

    def __init__(self, fn: ca.Function, inputs: list[np.ndarray] | None = None,
                 outputs: list[np.ndarray] | None = None):
        self.fn = fn
        self._buf, self._run = fn.buffer()
        self.inputs = inputs if inputs is not None else [np.zeros(fn.numel_in(i)) for i in range(fn.n_in())]
        self.outputs = outputs if outputs is not None else [np.zeros(fn.numel_out(i)) for i in range(fn.n_out())]
        for i, a in enumerate(self.inputs):
            self._buf.set_arg(i, memoryview(a))
        for i, a in enumerate(self.outputs):
            self._buf.set_res(i, memoryview(a))

    def run(self) -> None:
        self._run()

    def __call__(self, *args) -> tuple[np.ndarray, ...]:
        for dest, value in zip(self.inputs, args):
            dest[:] = np.ravel(value, order="F") if np.ndim(value) > 1 else value
        self._run()
        return tuple(o.copy() for o in self.outputs)


def buffered(fn: ca.Function):
    """``fn`` as a callable returning a tuple of 1-D arrays (column-major values of each output):
    :class:`BufferedFunction` where every input and output is dense, else a plain call whose
    results are converted."""
    dense = all(fn.sparsity_in(i).is_dense() for i in range(fn.n_in())) and \
        all(fn.sparsity_out(i).is_dense() for i in range(fn.n_out()))
    if dense:
        return BufferedFunction(fn)

    def call(*args) -> tuple[np.ndarray, ...]:
        out = fn.call(list(args))
        return tuple(np.asarray(o.full()).ravel(order="F") for o in out)
    return call


def evaluate_once(fn: ca.Function, *args) -> list[np.ndarray]:
    """``fn`` (dense inputs and outputs) at NumPy arguments through a buffer made for this call
    (thread-safe, unlike a :class:`BufferedFunction` kept between calls): each output's
    column-major values, 1-D. About a quarter of ``fn(*args)``'s time on a small Function (its
    ``DM`` conversions); the same numbers."""
    if not all(fn.sparsity_in(i).is_dense() for i in range(fn.n_in())) or \
            not all(fn.sparsity_out(j).is_dense() for j in range(fn.n_out())):
        raise ValueError(f"{fn.name()}: evaluate_once needs dense inputs and outputs (ca.densify them)")
    buf, run = fn.buffer()
    keep = [np.ascontiguousarray(np.ravel(a, order="F") if np.ndim(a) > 1 else a, dtype=float) for a in args]
    for i, a in enumerate(keep):
        if a.size != fn.numel_in(i):
            raise ValueError(f"{fn.name()}: argument {fn.name_in(i)} needs {fn.numel_in(i)} values (got {a.size})")
        buf.set_arg(i, memoryview(a))
    outs = [np.zeros(fn.numel_out(i)) for i in range(fn.n_out())]
    for i, o in enumerate(outs):
        buf.set_res(i, memoryview(o))
    run()
    return outs
