"""JIT scratch files stay out of the working directory."""

import os

import casadi as ca
import pytest

from linmodel.jit import compiler_available, jit_options


@pytest.mark.skipif(not compiler_available(), reason="no C compiler")
def test_jit_compiles_outside_the_cwd(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    x = ca.SX.sym("x", 2)
    f = ca.Function("f", [x], [ca.sin(x)], jit_options())
    assert abs(float(f([0.5, 0.0])[0]) - 0.479425538604203) < 1e-15
    assert os.listdir(tmp_path) == []
