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


def test_estimate_against_the_run():
    """``ddc certify``'s default grid on the paper's robot and on 5- and 8-link arms made from
    ``ddc robot --example``: the estimate made before the run (design.stability.certify_cost)
    against the wall time and the peak memory of the command in a new process."""
    import os
    import resource
    import subprocess
    import sys
    import tempfile
    import time

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
    from strategies import example_arm

    from design.stability.cost import certify_cost, default_grid
    with tempfile.TemporaryDirectory() as tmp:
        for n in (3, 5, 8):
            robot = linmodel.paper_robot() if n == 3 else linmodel.robot_from_dict(example_arm(n))
            path = os.path.join(tmp, f"arm{n}.toml")
            with open(path, "w") as f:
                f.write(linmodel.robot_to_toml(robot))
            g = default_grid(robot)
            cost = certify_cost(robot, g)
            before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
            t0 = time.perf_counter()
            rc = subprocess.run([sys.executable, "-m", "reports.cli", "certify", "--robot", path, "--quiet", "--json"],
                                capture_output=True).returncode
            wall = time.perf_counter() - t0
            peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
            print(f"\n{n} links, --grid {g} ({cost.points} points, {'C' if cost.compiled else 'VM'}): estimate "
                  f"{cost.seconds:.0f} s, {cost.bytes / 1e9:.2f} GB; run {wall:.0f} s (exit {rc}), peak "
                  f"{max(peak, before) / 1e6:.2f} GB; load {os.getloadavg()[0]:.1f}")
            assert rc in (0, 1)
