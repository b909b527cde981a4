"""ddc insert --controller c DIR: the exported C controller as both robots' joint controller in the
cooperative chain, sample by sample (design.cooperative.chain_loop)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import linmodel
from design import cooperative as co
from reports.cli import main

CC = linmodel.compile.find_compiler(None)
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler on this machine (gcc, cc or $CC)")

#: The paper's scene cut to its first 0.6 s (approach): the loop is a Python loop per sample.
SHORT = dataclasses.replace(co.CooperativeScenario(),
                            plan=dataclasses.replace(co.CooperativeScenario().plan, max_s=0.6))


@pytest.fixture(scope="module")
def export_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("sil") / "ctrl"
    assert main(["export", "--vehicle", "free", "--payload-kg", "0", "--out", str(out)]) == 0
    return out


def test_c_controllers_reproduce_the_casadi_chain(export_dir):
    from design.export import CompiledController
    ref = co.run_insertion(SHORT, True)
    got = co.run_insertion(SHORT, True, controller=CompiledController(export_dir))
    assert got.t.size == ref.t.size > 500
    for key in ("tauA", "tauB", "qA", "qB", "seg", "wmA", "wmB"):
        scale = max(1.0, float(np.max(np.abs(ref.y[key]))))
        np.testing.assert_allclose(got.y[key], ref.y[key], rtol=0, atol=1e-12 * scale, err_msg=key)


def test_the_c_step_is_what_runs(export_dir, monkeypatch):
    """Doubling kd in the master's C parameter struct changes the master's torques (and not the
    CasADi run's): the torques come from the compiled export."""
    from design.export import CompiledController
    load = co.ChainLoop.load

    def doubled(self, P):
        load(self, P)
        meta = {f["name"]: f for f in self.controllers[0].meta["parameters"]}["kd"]
        self.controllers[0].p[meta["offset"]:meta["offset"] + meta["size"]] *= 2.0

    monkeypatch.setattr(co.ChainLoop, "load", doubled)
    ref = co.run_insertion(SHORT, True)
    got = co.run_insertion(SHORT, True, controller=CompiledController(export_dir))
    assert np.max(np.abs(got.y["tauA"] - ref.y["tauA"])) > 1e-3


def test_an_export_for_another_robot_is_one_line_exit_2(tmp_path, capsys):
    out = tmp_path / "ctrl"
    assert main(["export", "--vehicle", "free", "--out", str(out)]) == 0   # the paper's payload, not 0 kg
    capsys.readouterr()
    assert main(["insert", "--controller", "c", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--payload-kg 0" in err
