"""Benchmark: the default `ddc certify` run on the paper's robot (1,296 grid points).

Run: pytest tests/benchmarks/bench_certify.py
The peer in the same process is the sampled loop alone: the period map linearised about its
equilibrium at every grid point, and its eigenvalues.
"""

from __future__ import annotations

import warnings

import numpy as np

import linmodel
from design.stability.certificate import certify
from design.stability.grid import certification_grid, evaluate_grid
from design.stability.period_loop import period_loop


def test_certify_default(benchmark):
    robot = linmodel.paper_robot()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cert = benchmark.pedantic(certify, args=(robot,), rounds=2, iterations=1)
    assert cert.grid.size >= 1000 and cert.passed      # ddc certify exits 0


def test_sampled_eigen_sweep(benchmark):
    robot = linmodel.paper_robot()

    def sweep():
        d = evaluate_grid(robot, certification_grid(robot))
        return np.abs(np.linalg.eigvals(period_loop(robot, d).A)).max()

    assert benchmark.pedantic(sweep, rounds=3, iterations=1) < 1
