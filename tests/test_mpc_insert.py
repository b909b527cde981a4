"""ddc insert --controller mpc: the MPC as the cooperative master's joint controller in the chain,
sample by sample (design.cooperative.mpc_master), the package's controller as the slave's."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from design import cooperative as co
from design.cooperative import run as run_module
from reports.cli import main

_PLAN = co.CooperativeScenario().plan
#: The paper's scene cut to its first 0.6 s (approach).
SHORT = dataclasses.replace(co.CooperativeScenario(), plan=dataclasses.replace(_PLAN, max_s=0.6))
#: Through the approach, the hold and the start of the guarded descent (5.5 s).
DESCENT = dataclasses.replace(co.CooperativeScenario(), plan=dataclasses.replace(_PLAN, max_s=6.0))


class _SampledMaster(co.SampledJoint):
    """The package's controller in the master's place (what the fused step inlines)."""

    def __init__(self, model, settings, substeps=2):
        super().__init__(model)

    def stats(self):
        return co.MpcMasterStats(tau=np.zeros((1, 3)), solve_s=np.zeros(1), status=np.zeros(1, int),
                                 fallbacks=0, bad_measurements=0, refreshes=0)


@pytest.mark.slow
def test_the_loop_with_sampled_joints_reproduces_the_fused_chain(monkeypatch):
    """The chain cut around the joint controllers, with the package's controller on both sides, is
    the fused compiled step (to rounding): the loop the MPC master runs in drops nothing."""
    ref = co.run_insertion(SHORT, True)
    monkeypatch.setattr(run_module, "MpcMaster", _SampledMaster)
    got = co.run_insertion(SHORT, True, mpc=co.COOPERATIVE_MPC)
    assert got.t.size == ref.t.size > 500
    for key in ("tauA", "tauB", "qA", "qB", "seg", "wmA", "wmB"):
        scale = max(1.0, float(np.max(np.abs(ref.y[key]))))
        np.testing.assert_allclose(got.y[key], ref.y[key], rtol=0, atol=1e-10 * scale, err_msg=key)


@pytest.mark.slow
def test_mpc_master_keeps_every_torque_within_its_limits():
    run = co.run_insertion(DESCENT, True, mpc=co.COOPERATIVE_MPC)
    limit = np.asarray(co.chain_model(DESCENT)[0].robot.actuators.torque_limit, dtype=float)
    tau = run.y["tauA"]
    assert tau.shape[0] == run.t.size > 5000
    assert np.all(np.abs(tau) <= limit * (1 + 1e-12))
    m = run.mpc
    assert m["within_limits"] and m["fallbacks"] == 0 and m["bad_measurements"] == 0
    np.testing.assert_allclose(m["peak_torque_nm"], np.max(np.abs(tau), axis=0), rtol=1e-12)
    # the master tracked the approach: the segment is held (both robots share its weight)
    assert abs(run.load_n["master"] + run.load_n["slave"] - 2 * 9.81) < 1.0
    # not seated within 6 s: the run reports why, one sentence naming the criteria
    assert not run.success and "not seated" in m["failure"]
    # the descent's set-point ramp does not shake the segment into a false contact (the former tuning
    # read 2.2 N at 5.54 s, before any contact; the first contact is at about 7.5 s)
    assert not np.any(run.y["fmax"] > 0)
    assert not any("contact detected" in text for _, text in run.events)
    assert run.phase[-1] == co.PHASES.index("descend")


@pytest.mark.slow
def test_insert_cli_with_mpc_reports_the_master(capsys):
    import json
    code = main(["insert", "--controller", "mpc", "--json", "--quiet"])
    out = json.loads(capsys.readouterr().out)
    sc = co.CooperativeScenario()
    for key in ("with_ddc", "without_ddc"):
        r = out[key]
        assert r["mpc"]["within_limits"] and r["mpc"]["fallbacks"] == 0
        assert (r["mpc"]["failure"] == "") == r["success"]
        # the segment ends in the slot, at its depth and angle, below the damage force
        assert abs(r["final_y_m"] - sc.stage.target_height) <= sc.limits.position_tol
        assert abs(r["final_angle_deg"] - (90.0 - sc.stage.slant_deg)) <= sc.limits.angle_tol_deg
        assert r["peak_contact_force_n"] < sc.limits.damage_force
    # with the slave's controller without DDC the MPC master seats the segment
    assert out["without_ddc"]["success"]
    assert code == (0 if out["with_ddc"]["success"] else 1)


def test_insert_rejects_mpc_with_a_folder(capsys):
    assert main(["insert", "--controller", "mpc", "somewhere"]) == 2
    assert "--controller must be" in capsys.readouterr().err
