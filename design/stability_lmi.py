"""Robust certificate: one quadratic Lyapunov function for a set of sampled closed loops (LMI).

For discrete closed-loop matrices ``A_k`` (one per vertex of the pose x payload box) we
look for one ``P = P^T > 0`` with ``A_k^T P A_k - P < 0`` for every k. Solved as an LMI with
cvxpy (Clarabel, SCS as fallback) in a better-conditioned but *equivalent* form:

- Cayley/Tustin transform ``T_k = (2 / Ts) (A_k - I)(A_k + I)^-1``. Since
  ``A^T P A - P = 2 (I - A_c)^-T (A_c^T P + P A_c)(I - A_c)^-1`` with ``A_c = (Ts/2) T``,
  the discrete condition holds iff ``T_k^T P + P T_k < 0``, for the same P (a congruence).
  ``T_k`` has rates in 1/s, close to the loop's continuous-time eigenvalues.
- A state scaling ``x = S z`` from the Lyapunov matrix of the centre point
  (``S = P0^-1/2``, ``P0`` from ``control.lyap``), so that the sought P is near the identity.

LMI: maximise ``t`` s.t. ``I <= P <= cap I`` and ``T_k^T P + P T_k <= -t I`` for all k. The
certificate holds when the solver reports optimal and ``t > 0``; ``t`` [1/s, in the scaled
coordinates] is its margin. A quadratic function common to the vertices does not by
itself cover the interior (the loop is not affine in pose and payload), so the P found is
checked *a posteriori* at every grid point (:func:`check_common_lyapunov`).
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

__all__ = ["LMIResult", "tustin", "robust_lmi", "check_common_lyapunov"]


@dataclass(frozen=True, eq=False)
class LMIResult:
    """Outcome of :func:`robust_lmi`.

    status : the solver's status (``"optimal"``, ``"infeasible"``, ...), or why not solved.
    solver : which solver answered.
    margin : the optimal ``t`` [1/s] (> 0 certifies); nan when not solved.
    P : the Lyapunov matrix in the original coordinates (or None).
    vertices : number of closed loops in the LMI.
    reason : in words, when no certificate was found.
    """

    status: str
    solver: str
    margin: float
    P: np.ndarray | None
    vertices: int
    reason: str = ""

    @property
    def certified(self) -> bool:
        return self.P is not None and self.status == "optimal" and self.margin > 0


def tustin(A: np.ndarray, Ts: float) -> np.ndarray:
    """``(2/Ts)(A - I)(A + I)^-1`` for stacked (N, n, n) discrete matrices."""
    n = A.shape[-1]
    I = np.eye(n)
    # (A - I)(A + I)^-1 = ((A + I)^-T (A - I)^T)^T
    X = np.linalg.solve(np.swapaxes(A + I, -1, -2), np.swapaxes(A - I, -1, -2))
    return (2.0 / Ts) * np.swapaxes(X, -1, -2)


def _scaling(Tc: np.ndarray) -> np.ndarray:
    """S = P0^-1/2 with ``Tc^T P0 + P0 Tc = -I`` (``control.lyap(Tc.T, I)``: python-control's
    ``lyap(A, Q)`` solves ``A X + X A^T + Q = 0``); identity if Tc is not Hurwitz."""
    n = Tc.shape[0]
    if np.linalg.eigvals(Tc).real.max() >= 0:
        return np.eye(n)
    P0 = ct.lyap(Tc.T, np.eye(n))
    P0 = 0.5 * (P0 + P0.T)
    w, V = np.linalg.eigh(P0)
    if w.min() <= 0:
        return np.eye(n)
    return V @ np.diag(w ** -0.5) @ V.T


def robust_lmi(A: np.ndarray, Ts: float, centre: int = 0, cap: float = 1e4) -> LMIResult:
    """A common quadratic Lyapunov function for the discrete closed loops ``A`` (N, n, n).

    Parameters
    ----------
    A : closed-loop transition matrices of the vertices.
    Ts : sample time [s].
    centre : index of the loop used for the state scaling.
    cap : bound on P's condition (``I <= P <= cap I``) that makes ``t`` bounded.
    """
    import cvxpy as cp

    N, n, _ = A.shape
    rho = np.abs(np.linalg.eigvals(A)).max(axis=1)
    if np.any(rho >= 1):
        k = int(rho.argmax())
        return LMIResult("not attempted", "", float("nan"), None, N,
                         f"loop {k} is unstable (spectral radius {rho[k]:.6g} >= 1): "
                         "no Lyapunov function can exist")
    T = tustin(A, Ts)
    S = _scaling(T[centre])
    Si = np.linalg.inv(S)
    Tz = Si @ T @ S                                       # z coordinates, x = S z
    norm = max(1.0, float(np.abs(Tz).max()))
    Tz = Tz / norm                                        # rates in units of `norm` 1/s
    P = cp.Variable((n, n), symmetric=True)
    t = cp.Variable()
    I = np.eye(n)
    cons = [P >> I, P << cap * I]
    for k in range(N):
        M = Tz[k].T @ P + P @ Tz[k]
        cons.append(0.5 * (M + M.T) << -t * I)
    prob = cp.Problem(cp.Maximize(t), cons)
    status, solver = "not solved", ""
    for name in ("CLARABEL", "SCS"):
        try:
            prob.solve(solver=name)
            status, solver = str(prob.status), name
            if status in ("optimal", "optimal_inaccurate", "infeasible", "infeasible_inaccurate"):
                break
        except (cp.error.SolverError, ValueError) as exc:
            status, solver = f"solver error: {exc}", name
    if status != "optimal" or P.value is None:
        return LMIResult(status, solver, float("nan"), None, N,
                         f"the LMI over {N} vertex loops has no solution (solver status {status})")
    margin = float(t.value) * norm
    Pz = 0.5 * (P.value + P.value.T)
    Px = Si.T @ Pz @ Si                                   # V = z^T Pz z = x^T Si^T Pz Si x
    reason = "" if margin > 0 else (f"the best common decrease rate is {margin:.3g} 1/s <= 0: "
                                    "no common quadratic Lyapunov function over the vertices")
    return LMIResult(status, solver, margin, Px, N, reason)


def check_common_lyapunov(P: np.ndarray, A: np.ndarray, Ts: float) -> np.ndarray:
    """Largest eigenvalue of ``T_k^T P + P T_k`` (Tustin form, 1/s scale) normalised by
    ``lambda_max(P)``, for every loop of the stack ``A`` (N, n, n). Negative everywhere = P is a
    common Lyapunov function of all of them (equivalently ``A_k^T P A_k - P < 0``)."""
    T = tustin(A, Ts)
    M = np.swapaxes(T, -1, -2) @ P + P @ T
    lam = np.linalg.eigvalsh(0.5 * (M + np.swapaxes(M, -1, -2)))[:, -1]
    return lam / np.linalg.eigvalsh(P)[-1]
