"""linmodel.compiled: compiled H, C qd, G equal the SX functions; clean fallback without a compiler."""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest

import linmodel
import pinocchio_model
from linmodel import compiled
from strategies import states

HAVE_CC = linmodel.compile.find_compiler(None) is not None
needs_cc = pytest.mark.skipif(not HAVE_CC, reason="no C compiler on this machine")


def _robot(n: int, mount=(0.1, -0.05), payload=2.0) -> linmodel.Robot:
    links = [{"length": 0.4 + 0.1 * i, "mass": 1.0 + 0.5 * i, "inertia": 0.02 + 0.01 * i,
              "com": 0.3 + 0.1 * (i % 4)} for i in range(n)]
    gains = {k: [1.0] * n for k in ("kp", "kd", "ki", "kfp", "kfi")}
    return linmodel.robot_from_dict({
        "vehicle": {"mass": 12.0, "inertia": 1.3, "stiffness": [2e5, 2e5, 2e5],
                    "damping": [1e3, 1e3, 1e3], "mount": list(mount)},
        "links": links, "payload": {"mass": payload}, "controller": gains})


ROBOTS = {"paper": linmodel.paper_robot(), "one_link_no_payload": _robot(1, payload=0.0),
          "five_links": _robot(5)}


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """A private library cache shared by this module's tests (compile once per robot)."""
    path = tmp_path_factory.mktemp("mddc-cache")
    old = os.environ.get("MOBILE_DDC_CACHE")
    os.environ["MOBILE_DDC_CACHE"] = str(path)
    yield path
    if old is None:
        os.environ.pop("MOBILE_DDC_CACHE", None)
    else:
        os.environ["MOBILE_DDC_CACHE"] = old


@pytest.fixture(scope="module")
def dyns():
    return {k: linmodel.derive(r) for k, r in ROBOTS.items()}


def _sx(dyn, q, qd):
    H, Cqd, G = dyn.HCG_fn(q, qd)
    return H.full(), Cqd.full().ravel(), G.full().ravel()


def _assert_equal_to_sx(dyn, got, q, qd):
    for a, b in zip(got, _sx(dyn, q, qd)):
        scale = max(np.abs(b).max(), 1.0)
        assert np.abs(a - b).max() <= 1e-12 * scale


@needs_cc
@pytest.mark.parametrize("name", list(ROBOTS))
def test_compiled_single_equals_sx_function(cache, dyns, name):
    dyn = dyns[name]
    fast = compiled.fast_hcg(dyn)
    assert fast.compiled and fast.backend == "ctypes" and fast.reason == ""
    assert fast.library is not None and fast.library.parent == cache
    for seed in range(5):
        q, qd = states(dyn.nq, seed)
        _assert_equal_to_sx(dyn, fast(q, qd), q, qd)


@needs_cc
@pytest.mark.parametrize("name", ["paper", "five_links"])
def test_compiled_batch_equals_sx_function_row_by_row(cache, dyns, name):
    dyn, N = dyns[name], 37
    batch = compiled.batch_hcg(dyn, N)
    assert batch.compiled
    rng = np.random.default_rng(7)
    Q = rng.uniform(-np.pi, np.pi, (N, dyn.nq))
    QD = rng.uniform(-2.0, 2.0, (N, dyn.nq))
    H, Cqd, G = batch(Q, QD)
    assert H.shape == (N, dyn.nq, dyn.nq) and Cqd.shape == G.shape == (N, dyn.nq)
    for k in range(N):
        _assert_equal_to_sx(dyn, (H[k], Cqd[k], G[k]), Q[k], QD[k])


@needs_cc
def test_compiled_matches_pinocchio(cache, dyns):
    """An independent path: Pinocchio's crba, nonLinearEffects - gravity and gravity."""
    robot, dyn = ROBOTS["five_links"], dyns["five_links"]
    model, data = pinocchio_model.build(robot)
    fast = compiled.fast_hcg(dyn)
    for seed in range(5):
        q, qd = states(dyn.nq, seed)
        for a, b in zip(fast(q, qd), pinocchio_model.hcg(model, data, q, qd)):
            assert np.abs(a - b).max() <= 1e-9 * max(np.abs(b).max(), 1.0)


@needs_cc
def test_library_is_cached_and_loads_without_compiler(cache, dyns, monkeypatch):
    dyn = dyns["paper"]
    first = compiled.fast_hcg(dyn)
    monkeypatch.setenv("PATH", "")
    monkeypatch.delenv("CC", raising=False)
    again = compiled.fast_hcg(dyn)
    assert again.compiled and again.library == first.library
    # The atomic write leaves only finished libraries behind, no temporary files.
    assert all(p.suffix == ".so" and not p.name.startswith(".") for p in cache.iterdir())


def test_fallback_without_compiler(tmp_path, dyns, monkeypatch):
    monkeypatch.setenv("MOBILE_DDC_CACHE", str(tmp_path))       # empty: nothing cached
    monkeypatch.setenv("PATH", "")
    monkeypatch.delenv("CC", raising=False)
    dyn = dyns["five_links"]
    fast = compiled.fast_hcg(dyn)
    assert not fast.compiled and fast.backend == "casadi-sx" and fast.library is None
    assert "no C compiler" in fast.reason
    for seed in range(3):
        q, qd = states(dyn.nq, seed)
        _assert_equal_to_sx(dyn, fast(q, qd), q, qd)
    N = 9
    batch = compiled.batch_hcg(dyn, N)
    assert not batch.compiled and "no C compiler" in batch.reason
    rng = np.random.default_rng(3)
    Q, QD = rng.normal(size=(N, dyn.nq)), rng.normal(size=(N, dyn.nq))
    H, Cqd, G = batch(Q, QD)
    for k in range(N):
        _assert_equal_to_sx(dyn, (H[k], Cqd[k], G[k]), Q[k], QD[k])
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(shutil.which("false") is None, reason="no `false` executable")
def test_fallback_when_compilation_fails(tmp_path, dyns, monkeypatch):
    monkeypatch.setenv("MOBILE_DDC_CACHE", str(tmp_path))
    fast = compiled.fast_hcg(dyns["one_link_no_payload"], compiler="false")
    assert not fast.compiled and "failed" in fast.reason
    q, qd = states(fast.nq, 1)
    _assert_equal_to_sx(dyns["one_link_no_payload"], fast(q, qd), q, qd)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("compiler", [None, False])
def test_buffers_reused_and_bad_shapes_rejected(cache, dyns, compiler):
    dyn = dyns["paper"]
    fast = compiled.fast_hcg(dyn, compiler=compiler)
    q1, qd1 = states(dyn.nq, 1)
    q2, qd2 = states(dyn.nq, 2)
    H1 = fast(q1, qd1)[0]
    H1_copy = H1.copy()
    H2 = fast(q2, qd2)[0]
    assert H2 is H1 and not np.allclose(H1_copy, H2)      # documented: views, overwritten
    with pytest.raises(ValueError, match="6 entries"):
        fast(q1[:4], qd1)
    batch = compiled.batch_hcg(dyn, 4, compiler=compiler)
    with pytest.raises(ValueError, match=r"\(4, 6\)"):
        batch(np.zeros((3, 6)), np.zeros((3, 6)))
    with pytest.raises(ValueError, match="positive integer"):
        compiled.batch_hcg(dyn, 0)


def test_compiler_false_forces_fallback(cache, dyns):
    fast = compiled.fast_hcg(dyns["paper"], compiler=False)
    assert not fast.compiled and "disabled" in fast.reason


@needs_cc
def test_native_build_is_keyed_by_the_processor_and_gives_the_o1_numbers(cache, monkeypatch):
    """The simulator's step built with ``-march=native`` (``NATIVE_FLAGS``): a library per kind of
    processor (a shared cache never loads another machine's), and a Table 2 run whose numbers are
    the ``-O1`` build's bit for bit (no fused multiply-add)."""
    import casadi as ca

    from design.simulation import BaseMotion, SimulationOptions
    from design.simulation.simulator import Simulator
    from linmodel.compile import NATIVE_FLAGS, _native_cpu, build_library, compile_function

    assert _native_cpu(("-O1",)) == "" and _native_cpu(NATIVE_FLAGS) != ""
    x = ca.SX.sym("x", 2)
    fn = ca.Function("native_key_probe", [x], [ca.sin(x) * x[0]])
    here = build_library([fn], NATIVE_FLAGS)[0].path
    monkeypatch.setattr(linmodel.compile, "_native_cpu", lambda flags: "another processor")
    there = build_library([fn], NATIVE_FLAGS)[0].path
    assert here != there and here.exists() and there.exists()
    monkeypatch.undo()

    sim = Simulator(linmodel.paper_robot().with_payload(8.0), "prescribed", True, 2)
    motion, options = BaseMotion(frequency_hz=1.0, pitch_rad=0.03, roll_rad=0.19), SimulationOptions(ddc=True)
    assert sim._stepper is not None
    native = sim.run(2.0, motion, options)
    # the -O1 step through CasADi's mapaccum: the native loop is both the -O1 build's numbers and mapaccum's
    sim.step_fn_c, sim._stepper = compile_function(sim.step_fn, ("-O1",), enabled=True), None
    sim._maps.clear(), sim._buffered_maps.clear()
    plain = sim.run(2.0, motion, options)
    assert np.array_equal(native.q, plain.q) and np.array_equal(native.tau, plain.tau)
    assert np.array_equal(native.final_state, plain.final_state)


@needs_cc
def test_stepper_is_mapaccum_over_the_same_step(cache):
    """``compile_stepper``'s C loop: the state carried, per-step inputs advanced, a fixed input read
    as it is, every step's output kept; equal to CasADi's ``mapaccum`` of the compiled step bit for
    bit. Too few columns of a per-step input are refused."""
    import casadi as ca

    from linmodel.compile import compile_stepper

    x, u, p = ca.SX.sym("x", 3), ca.SX.sym("u", 2), ca.SX.sym("p", 2)
    x_next = ca.vertcat(ca.sin(x[1]) * p[0] + u[0], x[2] * ca.cos(x[0]) - u[1] * p[1], x[0] * x[1] + 0.1 * x[2])
    fn = ca.Function("stepper_probe", [x, u, p], [x_next, ca.vertcat(x[0] + u[1], x_next[2] * x_next[2])])
    compiled, stepper = compile_stepper(fn, (True, False), enabled=True)
    n = 57
    rng = np.random.default_rng(4)
    x0, U, P = rng.standard_normal(3), rng.standard_normal((2, n + 5)), rng.standard_normal(2)
    x_end, (Y,) = stepper(x0, [U, P], n)
    Xall, Yall = compiled.mapaccum("probe_acc", n, [0], [0])(x0, U[:, :n], np.repeat(P[:, None], n, axis=1))
    assert np.array_equal(x_end, Xall.full()[:, -1]) and np.array_equal(Y, Yall.full().T)
    xs = x0
    for k in range(n):          # by hand, one call of the step at a time
        xs, y = (v.full().ravel() for v in compiled(xs, U[:, k], P))
        assert np.array_equal(Y[k], y)
    assert np.array_equal(x_end, xs)
    with pytest.raises(ValueError, match="needs 58 columns"):
        stepper(x0, [U[:, :10], P], 58)
    # two threads at once (ctypes lets go of the GIL): each run its own, as when run alone
    import threading
    runs = [(rng.standard_normal(3), rng.standard_normal((2, 20000))) for _ in range(2)]
    alone = [stepper(xa, [Ua, P], 20000) for xa, Ua in runs]
    together = [None, None]

    def run(k):
        together[k] = stepper(runs[k][0], [runs[k][1], P], 20000)
    threads = [threading.Thread(target=run, args=(k,)) for k in range(2)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    for (xa, (ya,)), (xb, (yb,)) in zip(alone, together):
        assert np.array_equal(xa, xb) and np.array_equal(ya, yb)


@needs_cc
def test_processor_flags_fall_back_to_o1_where_refused(cache, monkeypatch):
    """``flags=None``: the processor's flags, and ``-O1`` where the compiler refuses them (a flag
    it does not know stands for a compiler without ``-march=native``); compiled either way."""
    import casadi as ca

    from linmodel.compile import compile_function, compile_stepper
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    fn = ca.Function("fallback_probe", [x, u], [ca.vertcat(x[1], ca.sin(x[0]) + u), x[0] * u])
    monkeypatch.setattr(linmodel.compile, "NATIVE_FLAGS", ("-O2", "--no-such-flag-for-this-test"))
    f = compile_function(fn, None, enabled=True)
    stepped, stepper = compile_stepper(fn, (True,), enabled=True)
    assert f.class_name() == stepped.class_name() == "External" and stepper is not None
    assert float(f(np.array([0.3, 0.1]), 0.5)[1]) == float(fn(np.array([0.3, 0.1]), 0.5)[1])
    with pytest.raises(linmodel.CompileError):
        compile_function(fn, linmodel.compile.NATIVE_FLAGS, enabled=True)


def test_evaluate_once_is_the_call_and_checks_sizes():
    import casadi as ca

    from linmodel.buffered import evaluate_once

    dyn = linmodel.derive(linmodel.paper_robot())
    q = np.array([0.01, -0.02, 0.03, 0.7, -0.7, -0.7])
    assert np.array_equal(dyn.tip(q), dyn.tip_fn(q).full().ravel())
    for bad in (q[:5], np.append(q, 1.0)):
        with pytest.raises(ValueError, match="needs 6 values"):
            evaluate_once(dyn.tip_fn, bad)
    a = ca.SX.sym("a", 2, 2)
    assert np.array_equal(evaluate_once(ca.Function("t", [a], [a.T]), np.array([[1.0, 2.0], [3.0, 4.0]]))[0],
                          [1.0, 2.0, 3.0, 4.0])
