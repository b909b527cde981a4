"""Report section: H and G at the nominal pose, and how they were obtained."""

from __future__ import annotations

import numpy as np

ORDER = 20
TITLE = "Dynamics at the nominal pose (Eqs. 2-7)"


def build(ctx) -> str:
    d = ctx.dynamics
    q = d.rest_state()
    names = ["x_v", "y_v", "theta_v"] + [f"theta{i + 1}" for i in range(d.n)]
    H, G = d.H(q), d.G(q)
    # A check a reader can repeat: Hdot - 2C is skew-symmetric at a random velocity.
    rng = np.random.default_rng(0)
    qd = rng.standard_normal(d.nq)
    eps = 1e-6
    Hdot = (d.H(q + eps * qd) - d.H(q - eps * qd)) / (2 * eps)
    N = Hdot - 2 * d.C(q, qd)
    skew = float(np.abs(N + N.T).max() / max(np.abs(N).max(), 1e-300))
    tip = d.tip(q)
    eig = np.linalg.eigvalsh(H)
    return (f"<p>Nominal pose: vehicle at rest, joints "
            f"{', '.join(f'{x:.1f}' for x in np.degrees(q[3:]))} deg; tip (payload) at "
            f"x = {tip[0]:.4f} m, y = {tip[1]:.4f} m (world, from the vehicle CG).</p>"
            f"<p>Augmented inertia H(q) (Eq. 3), SI units; eigenvalues {eig.min():.4g} to {eig.max():.4g}:</p>"
            f"{ctx.matrix(H, names)}"
            f"<p>Generalised gravity G(q) (Eq. 5) (N on x_v, y_v; N m on angles):</p>"
            f"{ctx.matrix(G[None, :], ['G'], col_labels=names)}"
            f"<p>Check: |(Hdot - 2C) + (Hdot - 2C)^T| / |Hdot - 2C| = {skew:.1e} at a random velocity "
            f"(Hdot by central difference).</p>"
            "<p class='how'>Derived symbolically with CasADi SX by <code>linmodel.derive</code>: body "
            "kinematics (Eq. 6), H = sum m J_L^T J_L + I J_A^T J_A (Eq. 3), G the gradient of the potential "
            "energy (Eq. 5), C from the Christoffel symbols of the first kind (so that Hdot - 2C is "
            "skew-symmetric; the printed Eq. 4 is not). The test suite checks H, C qd and G against "
            "Pinocchio on random robots and states to 1e-9.</p>")
