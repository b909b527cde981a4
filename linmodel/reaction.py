"""The reaction matrix: the vehicle's acceleration per unit joint torque (Eq. 2 with ``Q = [0; tau]``)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from .dynamics import N_VEHICLE

__all__ = ["reaction_matrix"]


def reaction_matrix(H):
    """``B = (H^-1)[vehicle rows, arm columns]`` [m/s^2 / N m, rad/s^2 / N m].

    NumPy ``H`` (..., nq, nq) -> (..., 3, n), batched over leading axes; a CasADi ``H``
    (nq x nq) -> a 3 x n CasADi expression (the same solve, symbolic).
    """
    if isinstance(H, (ca.SX, ca.MX, ca.DM)):
        nq = H.shape[0]
        E = ca.vertcat(ca.DM.zeros(N_VEHICLE, nq - N_VEHICLE), ca.DM.eye(nq - N_VEHICLE))
        return ca.solve(H, E)[:N_VEHICLE, :]
    H = np.asarray(H, float)
    nq = H.shape[-1]
    E = np.zeros(H.shape[:-2] + (nq, nq - N_VEHICLE))
    E[..., N_VEHICLE:, :] = np.eye(nq - N_VEHICLE)
    return np.linalg.solve(H, E)[..., :N_VEHICLE, :]
