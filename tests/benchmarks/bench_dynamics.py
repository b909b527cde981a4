"""Speed of the dynamics, each figure against a peer run in the same process.

Run: ``pytest tests/benchmarks/bench_dynamics.py`` (add ``-s`` to see the summary table).

- Deriving H, C and G with their casadi.Functions (``linmodel.derive``) against SymPy's
  ``sympy.physics.mechanics.LagrangesMethod`` on the same model (mass matrix and forcing
  formed; no lambdify), for the paper's robot and an 8-link arm on the same vehicle. The
  8-link SymPy derivation runs in a subprocess under a time box (``$BENCH_SYMPY_TIMEOUT_S``,
  default 120 s) and is reported as "> X s" when it does not finish.
- Evaluating H, C qd and G: one call (``linmodel.fast_hcg``) against Pinocchio's
  ``crba + nonLinearEffects + computeGeneralizedGravity``, and a batch of 10,000 states
  (``linmodel.batch_hcg``: ``Function.map`` compiled; and its SX-VM fallback) against a
  Pinocchio loop in Python. Plain ``HCG_fn`` calls and ``casadi.external`` on the same
  compiled library are timed for comparison.

Times are the minimum over rounds (the least disturbed by other load on the machine).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest
import sympy as sp
from sympy.physics import mechanics as me

import linmodel
import pinocchio_model

RESULTS: dict[str, float | str] = {}
N_BATCH = 10_000
SYMPY_TIMEOUT_S = float(os.environ.get("BENCH_SYMPY_TIMEOUT_S", "120"))


def arm_robot(n: int) -> linmodel.Robot:
    """An n-link arm (0.5 m, 2 kg links) with the paper's vehicle and 8 kg payload."""
    import tomllib
    data = tomllib.loads(linmodel.example_toml())
    data["links"] = [{"length": 0.5, "mass": 2.0, "inertia": 0.05, "com": 0.5} for _ in range(n)]
    for k in ("kp", "kd", "ki", "kfp", "kfi"):
        data["controller"][k] = [1.0] * n
    data["actuators"]["torque_limit"] = [100.0] * n
    data["nominal"]["joints"] = [0.2] * n
    return linmodel.robot_from_dict(data)


MODELS = {"paper": linmodel.paper_robot(), "8link": arm_robot(8)}


def lagranges_method(robot: linmodel.Robot):
    """The same model through SymPy: returns (mass matrix, forcing, coordinates, speeds).

    Vehicle, links and payload as in the README's Conventions; potential energy: gravity, the suspension
    springs and the weight preload (damping does not enter H, C, G and is left out).
    """
    n = robot.n
    qs = me.dynamicsymbols(f"q0:{n + 3}")
    g, v = robot.world.gravity, robot.vehicle
    N = me.ReferenceFrame("N")
    O = me.Point("O")
    O.set_vel(N, 0)
    B = N.orientnew("B", "Axis", [qs[2], N.z])
    cg = O.locatenew("cg", qs[0] * N.x + qs[1] * N.y)
    bodies = [me.RigidBody("vehicle", cg, B, v.mass, (me.inertia(B, 0, 0, v.inertia), cg))]
    joint, frame = cg.locatenew("j1", v.mount[0] * B.x + v.mount[1] * B.y), B
    for i, link in enumerate(robot.links):
        frame = frame.orientnew(f"A{i + 1}", "Axis", [qs[3 + i], frame.z])
        com = joint.locatenew(f"c{i + 1}", link.com * link.length * frame.x)
        bodies.append(me.RigidBody(f"link{i + 1}", com, frame, link.mass,
                                   (me.inertia(frame, 0, 0, link.inertia), com)))
        joint = joint.locatenew(f"j{i + 2}", link.length * frame.x)
    if robot.payload.mass > 0:
        bodies.append(me.Particle("payload", joint, robot.payload.mass))
    for b in bodies:
        b.masscenter.set_vel(N, b.masscenter.pos_from(O).dt(N))
        b.potential_energy = b.mass * g * b.masscenter.pos_from(O).dot(N.y)
    L = me.Lagrangian(N, *bodies)
    L -= sum(sp.Rational(1, 2) * float(k) * q ** 2 for k, q in zip(v.stiffness, qs[:3]))
    L += robot.total_mass * g * qs[1]
    lm = me.LagrangesMethod(L, qs, frame=N)
    lm.form_lagranges_equations()
    return lm.mass_matrix, lm.forcing, qs, [q.diff(me.dynamicsymbols._t) for q in qs]


def _run(benchmark, key: str, fn, rounds: int | None = None):
    if rounds is None:
        out = benchmark(fn)
    else:
        out = benchmark.pedantic(fn, rounds=rounds, iterations=1, warmup_rounds=0)
    stats = getattr(benchmark, "stats", None)
    if stats is not None:
        RESULTS[key] = stats.stats.min
    return out


# -- Deriving ------------------------------------------------------------------------------
@pytest.mark.benchmark(group="derive")
@pytest.mark.parametrize("model", list(MODELS))
def test_derive_casadi(benchmark, model):
    dyn = _run(benchmark, f"derive_{model}", lambda: linmodel.derive(MODELS[model]))
    assert dyn.H_fn.n_out() == dyn.C_fn.n_out() == dyn.G_fn.n_out() == 1


@pytest.mark.benchmark(group="derive")
@pytest.mark.parametrize("model", list(MODELS))
def test_derive_casadi_all_functions(benchmark, model):
    """For information: derive plus the lazily built HCG_fn, fd_fn and energy_fn."""
    def full():
        d = linmodel.derive(MODELS[model])
        return d.HCG_fn, d.fd_fn, d.energy_fn
    _run(benchmark, f"derive_all_{model}", full)


@pytest.mark.benchmark(group="derive")
def test_derive_sympy_paper(benchmark):
    robot = MODELS["paper"]
    M, forcing, qs, us = _run(benchmark, "sympy_paper", lambda: lagranges_method(robot), rounds=3)
    # Same model: SymPy's mass matrix and forcing against ours at a state.
    dyn = linmodel.derive(robot)
    rng = np.random.default_rng(5)
    q, qd = rng.uniform(-1, 1, dyn.nq), rng.uniform(-1, 1, dyn.nq)
    sub = {**dict(zip(us, qd)), **dict(zip(qs, q))}
    M_s = np.array(M.subs(sub).evalf(), dtype=float)
    f_s = np.array(forcing.subs(sub).evalf(), dtype=float).ravel()
    H, Cqd, G = (x.full().ravel() for x in dyn.HCG_fn(q, qd))
    K = np.diag(robot.vehicle.stiffness)
    spring = np.concatenate([-K @ q[:3] + [0.0, robot.total_mass * robot.world.gravity, 0.0],
                             np.zeros(robot.n)])
    assert np.allclose(M_s, H.reshape(dyn.nq, dyn.nq), rtol=1e-10, atol=1e-9)
    assert np.allclose(f_s, spring - Cqd - G, rtol=1e-10, atol=1e-8)


def test_derive_sympy_8link_time_boxed():
    """SymPy on the 8-link arm, in a subprocess killed after SYMPY_TIMEOUT_S."""
    here = Path(__file__).resolve()
    code = (f"import sys, time; sys.path[:0] = [{str(here.parent)!r}, {str(here.parents[1])!r}]\n"
            "import bench_dynamics as b\n"
            "r = b.MODELS['8link']\n"
            "t = time.perf_counter(); b.lagranges_method(r); print(time.perf_counter() - t)\n")
    try:
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             timeout=SYMPY_TIMEOUT_S, check=True)
        RESULTS["sympy_8link"] = float(out.stdout.strip().splitlines()[-1])
    except subprocess.TimeoutExpired:
        RESULTS["sympy_8link"] = f"> {SYMPY_TIMEOUT_S:.0f} s (time box)"


# -- Evaluating ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def setup():
    out = {}
    for name, robot in MODELS.items():
        dyn = linmodel.derive(robot)
        model, data = pinocchio_model.build(robot)
        rng = np.random.default_rng(11)
        Q = rng.uniform(-np.pi, np.pi, (N_BATCH, dyn.nq))
        Q[:, :2] = rng.uniform(-0.5, 0.5, (N_BATCH, 2))
        QD = rng.uniform(-2.0, 2.0, (N_BATCH, dyn.nq))
        out[name] = dict(dyn=dyn, model=model, data=data, Q=Q, QD=QD, q=Q[0].copy(), qd=QD[0].copy(),
                         fast=linmodel.fast_hcg(dyn), batch=linmodel.batch_hcg(dyn, N_BATCH))
    return out


@pytest.mark.benchmark(group="one call")
@pytest.mark.parametrize("model", list(MODELS))
def test_one_call_pinocchio(benchmark, setup, model):
    s = setup[model]
    m, d, q, qd = s["model"], s["data"], s["q"], s["qd"]

    def call():
        pin.crba(m, d, q)
        pin.nonLinearEffects(m, d, q, qd)
        return pin.computeGeneralizedGravity(m, d, q)
    _run(benchmark, f"pin_one_{model}", call)


@pytest.mark.benchmark(group="one call")
@pytest.mark.parametrize("model", list(MODELS))
def test_one_call_fast_hcg(benchmark, setup, model):
    s = setup[model]
    fast, q, qd = s["fast"], s["q"], s["qd"]
    assert fast.compiled, fast.reason
    H, Cqd, G = _run(benchmark, f"fast_one_{model}", lambda: fast(q, qd))
    for a, b in zip((H, Cqd, G), pinocchio_model.hcg(s["model"], s["data"], q, qd)):
        assert np.abs(a - b).max() <= 1e-9 * max(np.abs(b).max(), 1.0)


@pytest.mark.benchmark(group="one call")
@pytest.mark.parametrize("model", list(MODELS))
def test_one_call_plain_casadi(benchmark, setup, model):
    s = setup[model]
    f, q, qd = s["dyn"].HCG_fn, s["q"], s["qd"]
    _run(benchmark, f"casadi_one_{model}", lambda: f(q, qd))


@pytest.mark.benchmark(group="one call")
@pytest.mark.parametrize("model", list(MODELS))
def test_one_call_casadi_external(benchmark, setup, model):
    s = setup[model]
    ext = ca.external(s["fast"].name, str(s["fast"].library))
    q, qd = s["q"], s["qd"]
    _run(benchmark, f"external_one_{model}", lambda: ext(q, qd))


@pytest.mark.benchmark(group="batch 10000")
@pytest.mark.parametrize("model", list(MODELS))
def test_batch_pinocchio_loop(benchmark, setup, model):
    s = setup[model]
    m, d, Q, QD = s["model"], s["data"], s["Q"], s["QD"]

    def loop():
        for k in range(N_BATCH):
            q = Q[k]
            pin.crba(m, d, q)
            pin.nonLinearEffects(m, d, q, QD[k])
            pin.computeGeneralizedGravity(m, d, q)
    _run(benchmark, f"pin_batch_{model}", loop, rounds=5)


@pytest.mark.benchmark(group="batch 10000")
@pytest.mark.parametrize("model", list(MODELS))
def test_batch_compiled(benchmark, setup, model):
    s = setup[model]
    batch = s["batch"]
    assert batch.compiled, batch.reason
    H, Cqd, G = _run(benchmark, f"batch_{model}", lambda: batch(s["Q"], s["QD"]), rounds=10)
    for k in (0, N_BATCH // 2, N_BATCH - 1):
        ref = pinocchio_model.hcg(s["model"], s["data"], s["Q"][k], s["QD"][k])
        for a, b in zip((H[k], Cqd[k], G[k]), ref):
            assert np.abs(a - b).max() <= 1e-9 * max(np.abs(b).max(), 1.0)


@pytest.mark.benchmark(group="batch 10000")
@pytest.mark.parametrize("model", list(MODELS))
def test_batch_sx_vm_fallback(benchmark, setup, model):
    s = setup[model]
    vm = linmodel.batch_hcg(s["dyn"], N_BATCH, compiler=False)
    assert not vm.compiled
    _run(benchmark, f"batch_vm_{model}", lambda: vm(s["Q"], s["QD"]), rounds=3)


# -- Summary and targets -------------------------------------------------
def _fmt(t) -> str:
    if isinstance(t, str):
        return t
    return f"{t * 1e6:.2f} us" if t < 1e-3 else f"{t * 1e3:.2f} ms" if t < 1 else f"{t:.2f} s"


def test_summary_and_targets(capsys):
    r = RESULTS
    need = ["derive_paper", "sympy_paper", "derive_8link", "pin_one_paper", "fast_one_paper",
            "pin_batch_paper", "batch_paper"]
    if any(k not in r for k in need):
        pytest.skip("run the whole file with benchmarks enabled for the summary")
    rows = []
    for model in MODELS:
        sym = r.get(f"sympy_{model}")
        rows.append((f"derive {model}: linmodel.derive / SymPy LagrangesMethod",
                     f"{_fmt(r[f'derive_{model}'])} / {_fmt(sym)}",
                     f"{sym / r[f'derive_{model}']:.0f}x faster" if isinstance(sym, float) else ""))
        rows.append((f"derive {model} incl. HCG_fn, fd_fn, energy_fn", _fmt(r[f"derive_all_{model}"]), ""))
        p1 = r[f"pin_one_{model}"]
        for k, label in (("fast_one", "fast_hcg (ctypes)"), ("external_one", "casadi.external"),
                         ("casadi_one", "HCG_fn from NumPy")):
            rows.append((f"one call {model}: {label} / Pinocchio", f"{_fmt(r[f'{k}_{model}'])} / {_fmt(p1)}",
                         f"{r[f'{k}_{model}'] / p1:.2f}x Pinocchio's time"))
        pb = r[f"pin_batch_{model}"]
        for k, label in (("batch", "batch_hcg compiled"), ("batch_vm", "batch_hcg SX VM")):
            rows.append((f"batch {N_BATCH} {model}: {label} / Pinocchio loop",
                         f"{_fmt(r[f'{k}_{model}'])} / {_fmt(pb)}", f"{pb / r[f'{k}_{model}']:.1f}x faster"))
    with capsys.disabled():
        print("\n\n| measurement | time (ours / peer) | ratio |\n|---|---|---|")
        for row in rows:
            print("| " + " | ".join(row) + " |")
    assert r["sympy_paper"] / r["derive_paper"] >= 300
    assert r["derive_8link"] < 0.2
    assert r["pin_batch_paper"] / r["batch_paper"] >= 3
    assert r["fast_one_paper"] <= 5 * r["pin_one_paper"]
