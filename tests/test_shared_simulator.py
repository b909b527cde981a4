"""A sweep's variants simulate through one build of their structure (the physical numbers a
run-time vector), and each run is the robot's own: Table 2 by the shared build equals Table 2 by
the robot's own simulator to rounding (encoder quantisation off: one count amplifies a rounding
difference into a different reading), and the Functions are the structure's."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import linmodel
from design.simulation import SimulationOptions, shared_simulator, simulator, structure_of
from design.simulation.table2 import Table2Scenario, run_table2

PAPER = linmodel.paper_robot()


def _variant(h: float, length: float, k_y: float) -> linmodel.Robot:
    v = dataclasses.replace(PAPER.vehicle, mount=(PAPER.vehicle.mount[0], h), wheels=(),
                            stiffness=(3e5, k_y, 4e4), damping=(3e3, 2.5e3, 400.0))
    links = (dataclasses.replace(PAPER.links[0], length=length),) + PAPER.links[1:]
    return dataclasses.replace(PAPER, vehicle=v, links=links).with_payload(3.0)


def test_variants_share_the_structures_functions_and_keep_their_own_numbers(monkeypatch):
    a, b = _variant(0.05, 0.75, 2e5), _variant(0.3, 0.9, 8e5)
    shared_simulator(_variant(0.1, 0.8, 3e5))           # the structure built
    built, real_init = [], linmodel.Dynamics.__init__
    monkeypatch.setattr(linmodel.Dynamics, "__init__", lambda self, r: (built.append(r), real_init(self, r))[1])
    sa, sb = shared_simulator(a), shared_simulator(b)
    assert built == []                                  # a variant derives nothing of its own
    monkeypatch.setattr(linmodel.Dynamics, "__init__", real_init)
    np.testing.assert_allclose(sa.dyn.tip(sa.dyn.rest_state()), linmodel.derive(a).tip(sa.dyn.rest_state()),
                               rtol=1e-12)
    assert sa.step_fn is sb.step_fn and sa.robot is a and sb.robot is b
    assert not np.array_equal(sa.dyn.tip(sa.dyn.rest_state()), sb.dyn.tip(sb.dyn.rest_state()))
    with pytest.raises(ValueError, match="shared_simulator"):
        simulator(structure_of(a), "prescribed", True, 2, geometry_parameter=True).run(0.01)


@pytest.mark.parametrize("h, length, k_y", [(0.05, 0.75, 2e5), (0.3, 0.9, 8e5)])
def test_table2_through_the_shared_build_is_the_robots_own(h, length, k_y):
    robot = _variant(h, length, k_y)
    sc = Table2Scenario(frequencies_hz=(0.5, 1.0), payload_kg=3.0, settle_s=1.0, window_s=1.0)
    opts = SimulationOptions(quantise=False)
    own, shared = run_table2(robot, sc, options=opts), run_table2(robot, sc, options=opts, shared=True)
    for x, y in zip(own.rows, shared.rows):
        for key in ("without_ddc", "with_ddc"):
            p, q = getattr(x, key), getattr(y, key)
            assert q.x == pytest.approx(p.x, rel=1e-9) and q.y == pytest.approx(p.y, rel=1e-9), (x.frequency_hz, key)
