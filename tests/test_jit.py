"""JIT scratch files stay out of the working directory."""

import os

import casadi as ca
import pytest

from linmodel import compile_function, compiler_available


@pytest.mark.skipif(not compiler_available(), reason="no C compiler")
def test_jit_compiles_outside_the_cwd(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    x = ca.SX.sym("x", 2)
    f = compile_function(ca.Function("f", [x], [ca.sin(x)]))
    assert abs(float(f([0.5, 0.0])[0]) - 0.479425538604203) < 1e-15
    assert os.listdir(tmp_path) == []


def _derive(calls):
    def build():
        calls.append(1)
        x = ca.SX.sym("x", 3)
        return ca.Function("derived", [x], [ca.jacobian(ca.vertcat(ca.sin(x[0] * x[1]), x[2] ** 3), x)])
    return build


def test_stored_function_loads_what_was_derived(tmp_path, monkeypatch):
    """A stored derivation loads on the next call without deriving, and evaluates bit for bit as
    the derived one; another source Function is another key; a damaged file is derived again."""
    from linmodel.compile import stored_function
    monkeypatch.setenv("MOBILE_DDC_CACHE", str(tmp_path))
    x = ca.SX.sym("x", 3)
    src = ca.Function("src", [x], [ca.sin(x)])
    calls = []
    f1, k1 = stored_function("derived", [src, "option=1"], _derive(calls))
    f2, k2 = stored_function("derived", [src, "option=1"], _derive(calls))
    assert calls == [1] and k1 == k2
    v = [0.3, -1.2, 2.0]
    assert (f1(v).full() == f2(v).full()).all()
    _, k3 = stored_function("derived", [ca.Function("src", [x], [ca.cos(x)]), "option=1"], _derive(calls))
    _, k4 = stored_function("derived", [src, "option=2"], _derive(calls))
    assert len({k1, k3, k4}) == 3 and calls == [1, 1, 1]
    (stored,) = tmp_path.glob(f"derived_*_{k1}.casadi")
    stored.write_text("not a function")
    stale = tmp_path / "derived_000000000000_0123.casadi"          # another version's file
    stale.write_text("old")
    f5, _ = stored_function("derived", [src, "option=1"], _derive(calls))
    assert len(calls) == 4 and (f5(v).full() == f1(v).full()).all()
    assert not stale.exists() and len(list(tmp_path.glob("derived_*.casadi"))) == 3


@pytest.mark.skipif(not compiler_available(), reason="no C compiler")
def test_keyed_library_loads_without_generating_code(tmp_path, monkeypatch):
    """With a content key the second build finds the library through the key's record: no code
    generation (the generator is made to fail), same results."""
    from linmodel import compile as cmod
    monkeypatch.setenv("MOBILE_DDC_CACHE", str(tmp_path))
    x = ca.SX.sym("x", 2)
    fn = ca.Function("keyed", [x], [ca.exp(x)])
    f1 = cmod.compile_function(fn, key="k-1")
    assert f1.is_a("External")

    class Broken:
        def __init__(self, *a, **k):
            raise RuntimeError("code generation must not run")
    monkeypatch.setattr(cmod.ca, "CodeGenerator", Broken)
    f2 = cmod.compile_function(fn, key="k-1", enabled=True)
    assert float(f2([1.0, 0.0])[0]) == float(f1([1.0, 0.0])[0])
    with pytest.raises(cmod.CompileError):
        cmod.compile_function(fn, key="k-2", enabled=True)      # a new key generates: here it cannot


def test_stored_function_with_an_unwritable_cache_still_derives(tmp_path, monkeypatch):
    """Saving fails (the cache folder refuses new files): the derived Function is returned all the
    same, nothing half-written is left, and the next call derives again."""
    from linmodel import compile as cmod
    monkeypatch.setenv("MOBILE_DDC_CACHE", str(tmp_path))

    def refuse(*args, **kwargs):
        raise PermissionError("read-only cache")
    monkeypatch.setattr(cmod.tempfile, "mkstemp", refuse)
    calls = []
    x = ca.SX.sym("x", 3)
    src = ca.Function("src", [x], [x])
    fn, _ = cmod.stored_function("derived", [src], _derive(calls))
    cmod.stored_function("derived", [src], _derive(calls))
    assert calls == [1, 1] and fn.n_in() == 1
    assert list(tmp_path.iterdir()) == []
