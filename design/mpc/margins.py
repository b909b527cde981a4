r"""The unconstrained MPC as a linear controller, and its stability margins at the plant input.

Without the torque bounds and the soft rows the QP's solution is linear in the data: from the
condensed form (:meth:`design.mpc.problem.QpStructure.condensed`), ``U = -H^{-1} g`` with ``g``
affine in ``x_0``, ``u_{-1}``, the preview and the references, so the first input is

    u_k = -K_x x_k + K_u u_{k-1} + (feed-forward terms),

a dynamic state feedback (its state the last input, through the increment weight). On the sampled
model ``x_{k+1} = A x_k + B u_k`` the return ratio at the plant input is
``L(z) = (I - K_u z^{-1})^{-1} K_x (zI - A)^{-1} B``. Per input channel (the other loops closed)
:func:`mpc_margins` gives the classical gain and phase margins and the balanced disk margin
``alpha = 1 / max |S_i - 1/2|`` (``S_i = 1/(1 + l_i)``; gain within ``[(1 - alpha/2)/(1 + alpha/2),
(1 + alpha/2)/(1 - alpha/2)]`` together with a phase within ``+-2 atan(alpha/2)``), and for all
loops at once the lower bound ``1 / max sigma_max(S - I/2)`` of the multi-loop disk margin (an
upper bound on it needs mu analysis). All on a frequency grid up to the Nyquist frequency.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .problem import QpStructure

__all__ = ["LinearMpc", "MpcMargins", "linear_mpc", "mpc_margins"]


@dataclass
class LinearMpc:
    """``u_k = -Kx x_k + Ku u_{k-1}`` (scaled units of the structure's model)."""

    Kx: np.ndarray
    Ku: np.ndarray


@dataclass
class MpcMargins:
    """Per input channel: ``gain_margin`` ``(lower, upper)`` ratios (the loop gain may fall to
    ``lower`` or rise to ``upper`` before instability; 0 and inf where the phase never crosses
    -180 deg there: the integral action makes the loop conditionally stable), ``gain_margin_db``, ``phase_margin_deg``, ``disk_margin`` (balanced, loop at a time);
    ``disk_margin_all`` the multi-loop lower bound; ``stable`` the closed loop's eigenvalues inside
    the unit circle."""

    gain_margin: list[tuple[float, float]]
    gain_margin_db: list[tuple[float, float]]
    phase_margin_deg: list[float]
    disk_margin: list[float]
    disk_margin_all: float
    stable: bool


def linear_mpc(structure: QpStructure) -> LinearMpc:
    """The unconstrained MPC's gains (the QP without bounds and soft rows)."""
    m = structure.model
    nx, nu, _, _ = m.sizes
    nU = structure.nb * nu
    cm = structure._condensed_matrices()
    H = cm["H"][:nU, :nU]
    G_x = cm["SuQ"] @ cm["Sx"]                      # d g / d x0
    G_u = np.zeros((nU, nu))
    G_u[:nu] = -structure.weights.Rd                # d g / d u_prev
    Hi = np.linalg.solve(H, np.eye(nU))[:nu]
    return LinearMpc(Kx=Hi @ G_x, Ku=-Hi @ G_u)


def _loop(A, B, lin: LinearMpc, z: complex) -> np.ndarray:
    nx, nu = B.shape
    P = np.linalg.solve(z * np.eye(nx) - A, B)
    return np.linalg.solve(np.eye(nu) - lin.Ku / z, lin.Kx @ P)


def mpc_margins(structure: QpStructure, T: float, points: int = 2000) -> MpcMargins:
    """The margins of the module docstring for the structure's model sampled at ``T`` [s]."""
    m = structure.model
    lin = linear_mpc(structure)
    nx, nu = m.B.shape
    w = np.logspace(-2, np.log10(np.pi / T), points)
    Ls = np.array([_loop(m.A, m.B, lin, np.exp(1j * wi * T)) for wi in w])
    gm, pm, dm = [], [], []
    for i in range(nu):
        o = [j for j in range(nu) if j != i]
        Lo = Ls[:, o][:, :, o]
        li = Ls[:, i, i] - np.einsum("ka,kab,kb->k", Ls[:, i, o], np.linalg.inv(np.eye(len(o)) + Lo), Ls[:, o, i])
        # phase crossover: the imaginary part changes sign on the negative real axis
        k = np.nonzero((np.sign(li.imag[:-1]) != np.sign(li.imag[1:])) & (li.real[:-1] < 0))[0]
        g = -1 / li.real[k]
        gm.append((float(g[g < 1].max()) if np.any(g < 1) else 0.0, float(g[g >= 1].min()) if np.any(g >= 1)
                   else float("inf")))
        mag = np.abs(li)
        c = np.nonzero(np.sign(mag[:-1] - 1) != np.sign(mag[1:] - 1))[0]
        pm.append(float(min(180 - np.degrees(np.abs(np.angle(li[c]))))) if c.size else float("inf"))
        dm.append(float(1 / np.max(np.abs(1 / (1 + li) - 0.5))))
    S = np.linalg.inv(np.eye(nu)[None] + Ls)
    sig = np.linalg.svd(S - 0.5 * np.eye(nu)[None], compute_uv=False)[:, 0]
    Acl = np.block([[m.A - m.B @ lin.Kx, m.B @ lin.Ku], [-lin.Kx, lin.Ku]])
    stable = bool(np.max(np.abs(np.linalg.eigvals(Acl))) < 1)
    db = [tuple(float(20 * np.log10(x)) if 0 < x < np.inf else (float("-inf") if x == 0 else float("inf"))
                for x in g) for g in gm]
    return MpcMargins(gain_margin=gm, gain_margin_db=db,
                      phase_margin_deg=pm, disk_margin=dm, disk_margin_all=float(1 / sig.max()), stable=stable)
