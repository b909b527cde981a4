"""The periodic steady state a run starts on, so that a forced response needs no long settling.

:func:`periodic_start` (:meth:`design.simulation.Simulator.periodic_start`): the periodic solution
of the period map linearised about rest, optionally refined by shooting on the nonlinear loop.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

from .motion import BaseMotion
from .options import SimulationOptions

if TYPE_CHECKING:
    from .simulator import Simulator

__all__ = ["periodic_start", "linear_periodic_start", "SHOOTING_STEPS"]

#: Most Newton (shooting) steps of :func:`periodic_start` with ``refine`` (one is usually enough:
#: the linear start leaves a mismatch of second order in the amplitude).
SHOOTING_STEPS = 2


def periodic_start(sim: "Simulator", motion: BaseMotion, options: SimulationOptions, refine: bool = False) -> np.ndarray:
    """Initial state of ``sim`` on the periodic steady state of the closed loop under ``motion``.

    The period map ``X_{k+1} = F(X_k, t_k)`` is linearised (CasADi AD, encoder quantisation and
    noise off) about the equilibrium at zero amplitude: ``X_{k+1} = A X_k + Re(B e^{j w t_k})``.
    Its periodic solution ``X_k = Re(X_hat e^{j w t_k})``, ``X_hat = (e^{j w T} I - A)^-1 B``,
    started at ``t = 0`` removes the transients (the slow integral modes included) to first
    order in the amplitude; what remains is second order (e.g. the roll's cos term).

    ``refine``: then shooting on the nonlinear loop (quantisation and noise off) over one period
    of the motion, ``N = round(fs / f)`` control periods: Newton steps ``X += (I - A^N)^-1
    (X_N - X)`` on the plant and controller state, at most :data:`SHOOTING_STEPS`, each kept
    only where it shrinks the mismatch ``|X_N - X|``. On the paper's robot with DDC at 0.1 Hz
    the mismatch falls from 4e-3 to 5e-6 in one step, and the forced response no longer
    depends on the settle time (y 0.0145 mm after 2 s, 0.0123 after 20 s from the linear
    start; 0.01272 after either from the refined one).
    """
    X = linear_periodic_start(sim, motion, options)
    if not refine or motion.frequency_hz <= 0:
        return X
    lin_opts = dataclasses.replace(options, quantise=False)
    P = sim.params(motion, lin_opts)
    nd = sim.state.slices["c"].stop            # the plant and controller state lead X
    N = max(1, int(round(1.0 / (motion.frequency_hz * sim.dt))))
    A = sim._A[sim.params(dataclasses.replace(motion, pitch_rad=0.0, roll_rad=0.0, x_m=0.0, y_m=0.0),
                            lin_opts).tobytes()][:nd, :nd]
    with np.errstate(all="ignore"):
        M = np.linalg.matrix_power(A, N)
    if not np.all(np.isfinite(M)):
        return X                    # a loop unstable at rest: no periodic state to refine towards
    # least squares, not solve: a mode on the unit circle (an integrator the loop leaves alone)
    # makes I - A^N singular; each step is kept only where it shrinks the mismatch
    step = np.linalg.pinv(np.eye(nd) - M)

    def mismatch(X0):
        XN = sim.run(N * sim.dt, motion, lin_opts, X0=X0, noise=np.zeros((3, N)))
        return XN.final_state[:nd] - X0[:nd]

    r = mismatch(X)
    for _ in range(SHOOTING_STEPS):
        trial = X.copy()
        trial[:nd] += step @ r
        trial = sim._reset_energy(trial, P)
        r_trial = mismatch(trial)
        if not np.abs(r_trial).max() < np.abs(r).max():      # NaN compares False: kept out
            break
        X, r = trial, r_trial
    return X


def linear_periodic_start(sim: "Simulator", motion: BaseMotion, options: SimulationOptions) -> np.ndarray:
    """The periodic solution of ``sim``'s period map linearised about rest (see :func:`periodic_start`)."""
    lin_opts = dataclasses.replace(options, quantise=False)
    rest = dataclasses.replace(motion, pitch_rad=0.0, roll_rad=0.0, x_m=0.0, y_m=0.0)
    X0 = sim.initial_state(rest, lin_opts)
    P0 = sim.params(rest, lin_opts)
    Pm = sim.params(motion, lin_opts)
    jac_x, jac_p = sim._period_jacobian()
    key = P0.tobytes()
    if key not in sim._A:
        sim._A[key] = jac_x(X0, 0.0, P0).full()
    A = sim._A[key]
    dP = Pm - P0
    w = 2 * np.pi * motion.frequency_hz

    def b(tk):
        return jac_p(X0, tk, P0, dP).full().ravel()

    if w == 0:
        return X0
    B = b(0.0) - 1j * b(np.pi / (2 * w))
    Xhat = np.linalg.solve(np.exp(1j * w * sim.dt) * np.eye(sim.nX) - A, B)
    return sim._reset_energy(X0 + Xhat.real, Pm)
