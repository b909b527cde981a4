"""A Function called through its buffer gives the bits of a plain call, for dense and sparse
outputs, matrix and scalar arguments, and its results are copies (a later call leaves them)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from linmodel.buffered import BufferedFunction, buffered


def _plain(fn, *args):
    return [np.asarray(o.full()).ravel(order="F") for o in fn.call([ca.DM(np.asarray(a, float)) for a in args])]


def test_buffered_call_equals_the_plain_call_bit_for_bit():
    x, M, t = ca.SX.sym("x", 3), ca.SX.sym("M", 2, 3), ca.SX.sym("t")
    fn = ca.Function("f", [x, M, t], [ca.sin(M @ x) * t, ca.vertcat(ca.dot(x, x), ca.exp(t))])
    call = buffered(fn)
    assert isinstance(call, BufferedFunction)
    rng = np.random.default_rng(3)
    for _ in range(5):
        args = (rng.normal(size=3), rng.normal(size=(2, 3)), float(rng.normal()))
        got = call(*args)
        for a, b in zip(got, _plain(fn, *args)):
            assert np.array_equal(a, b)
    first = call(*args)[0]
    keep = first.copy()
    call(np.zeros(3), np.zeros((2, 3)), 0.0)
    assert np.array_equal(first, keep)


def test_a_sparse_output_falls_back_to_the_plain_call():
    x = ca.SX.sym("x", 3)
    fn = ca.Function("g", [x], [ca.jacobian(ca.vertcat(x[0] ** 2, x[2]), x)])   # structural zeros
    call = buffered(fn)
    assert not isinstance(call, BufferedFunction)
    v = np.array([1.5, -2.0, 0.25])
    assert np.array_equal(call(v)[0], np.array([3.0, 0.0, 0.0, 0.0, 0.0, 1.0]))


def test_simulator_run_through_buffers_equals_the_plain_mapped_calls():
    """``Simulator.run`` calls its mapped chunks through their buffers (P repeated per step): the
    outputs and the final state of a run of one full and one partial chunk equal, bit for bit,
    the plain ``Function`` calls with ``P`` broadcast by CasADi."""
    import linmodel
    from design.simulation import SimulationOptions, simulator
    from design.simulation.motion import BaseMotion
    sim = simulator(linmodel.paper_robot(), "prescribed", True, 2)
    motion = BaseMotion(frequency_hz=0.5, pitch_rad=0.03, roll_rad=0.1)
    opts = SimulationOptions()
    N = sim.chunk + 700
    noise = sim.draw_noise(opts, np.random.default_rng(4), N)
    res = sim.run(N * sim.dt, motion, opts, noise=noise)
    X = sim.initial_state(motion, opts)
    X = sim._reset_energy(X, sim.params(motion, opts))
    P = sim.params(motion, opts)
    t = np.arange(N) * sim.dt
    F = np.zeros((sim._map(1).size1_in(3), N))
    Ys = []
    for k0 in range(0, N, sim.chunk):
        k1 = min(k0 + sim.chunk, N)
        Xall, Y = sim._map(k1 - k0)(X, t[None, k0:k1], noise[:, k0:k1], F[:, k0:k1], P)
        X = Xall[:, -1].full().ravel()
        Ys.append(Y.full())
    assert np.array_equal(res.final_state, X)
    q = sim.outputs.split(np.hstack(Ys))["q"].T
    assert np.array_equal(res.q, q)
