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
