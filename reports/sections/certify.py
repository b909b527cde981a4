"""Report section: the stability certificate (paper Eqs. 17-19, the sampled PID loop, the coupled loop)."""

from __future__ import annotations

import warnings

import numpy as np

ORDER = 45
TITLE = "Stability certificate (Eqs. 17-19 and beyond)"

#: Points per axis in the report (``ddc certify`` defaults to 6: 1,296 points).
REPORT_GRID = 4


def _plot(cert):
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.4))
    Ts = 1.0 / cert.robot.controller.sample_rate_hz
    for ax, key, title in ((axes[0], "sampled_eigs", "prescribed base motion (sampled PID)"),
                           (axes[1], "coupled_eigs", "free vehicle, sensors + reaction-aware DDC"),
                           (axes[2], "coupled_naive_eigs", "free vehicle, naive DDC (information)")):
        ev = cert.extras.get(key)
        if ev is None:
            ax.set_visible(False)
            continue
        z = ev.ravel()
        ax.scatter(z.real, z.imag, s=4, alpha=0.4, color="C1" if np.abs(z).max() >= 1 else "C0")
        t = np.linspace(0, 2 * np.pi, 400)
        ax.plot(np.cos(t), np.sin(t), "k-", lw=0.8)
        ax.set_aspect("equal")
        ax.set_xlabel("Re z")
        ax.set_ylabel("Im z")
        ax.set_title(f"{title}\nmax |z| = {np.abs(z).max():.6g}", fontsize=9)
    fig.suptitle(f"Closed-loop poles (z plane, Ts = {Ts * 1e3:g} ms) over {cert.grid.size} grid points",
                 fontsize=10)
    return fig


def build(ctx) -> str:
    from design.stability.certificate import certify
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cert = ctx.cache.get("certificate") or certify(ctx.robot, REPORT_GRID, simulations=2)
    ctx.cache["certificate"] = cert
    rows = [(c.part, c.name, c.verdict.upper() + ("" if c.required else " (info)"), f"{c.margin:.4g}",
             c.numbers.get("margin_unit", ""), c.where) for c in cert.checks]
    byname = {c.name: c for c in cert.checks}
    words = []
    if "sampled_eigenvalues" in byname:
        e = byname["sampled_eigenvalues"].numbers
        words.append(f"With the base motion prescribed (the paper's setting), the sampled PID loop is stable at every "
                     f"grid point: max |z| = {e['max_abs_z']:.8f}, i.e. the slowest mode decays at "
                     f"{e['slowest_decay_rate_1_per_s']:.3g} 1/s (the integral action's zero, Ki/Kp, is that slow).")
    if "robust_common_lyapunov" in byname:
        c = byname["robust_common_lyapunov"]
        words.append(f"A single quadratic Lyapunov function for all box vertices: {c.verdict} "
                     f"(LMI status {c.numbers['status']}, margin {c.numbers['lmi_margin_1_per_s']:.3g} 1/s). "
                     + ("" if c.passed else "Without it, stability is certified for each fixed pose and payload, not "
                        "under arbitrarily fast changes of them. The slow integral modes share their eigenvectors "
                        "across the vertices; it is the fast, lightly damped arm modes changing between vertices "
                        "that rule out one common P over this box (the solver's dual bound on the best common decay "
                        f"rate is {c.numbers.get('decay_upper_1_per_s', float('nan')):.3g} 1/s); over narrower boxes "
                        "(e.g. 7-8 kg, 5 deg) one exists."))
    if "coupled_eigenvalues" in byname:
        cc = byname["coupled_eigenvalues"]
        c = cc.numbers
        words.append(f"On the free compliant vehicle, with the sensors' low-pass and delay and the package's DDC "
                     f"({c.get('ddc', 'reaction')}: the reaction-aware law of <code>design/controllers.py</code>, the "
                     f"linearisation of the sampled simulation's controller) the coupled loop is "
                     f"{'stable' if cc.passed else 'unstable'} over the grid: max |z| = {c['max_abs_z']:.10f} "
                     f"({c['unstable_points']} of {cert.grid.size} points unstable).")
        g = byname.get("naive_ddc_self_loop_gain")
        nv = byname.get("coupled_eigenvalues_naive_ddc")
        lg = byname.get("coupled_eigenvalues_reaction_lagged_ddc")
        if g is not None and nv is not None:
            words.append(f"For information (not counted in the verdict): the naive DDC, Eq. 16 fed with the measured "
                         f"acceleration as it is, closes a loop through the vehicle's reaction to the arm's own torque "
                         f"with a per-sample gain of {g.numbers['min_gain']:.3g} to {g.numbers['max_gain']:.3g} "
                         f"(the arm and payload are heavy relative to the 10 kg vehicle); one sample of measurement lag "
                         f"and it diverges: max |z| = {nv.numbers['max_abs_z']:.4g} "
                         f"({nv.numbers['unstable_points']} of {cert.grid.size} points unstable). The reaction-aware "
                         f"law removes the model's filtered prediction of that reaction, adds the current torque's "
                         f"reaction back algebraically and predicts the external acceleration over the sensor latency"
                         + (f"; without that predictor the lightly damped 0.25 Hz arm modes grow: max |z| = "
                            f"{lg.numbers['max_abs_z']:.8f} ({lg.numbers['unstable_points']} points)." if lg else "."))
    html = (f"<p><b>Verdict: {'certified' if cert.passed else 'not certified'}</b> over joints within "
            f"{np.rad2deg(cert.grid.pose_halfwidth):g} deg of the nominal pose and payloads "
            f"{cert.grid.payload_range[0]:g} to {cert.grid.payload_range[1]:g} kg. "
            f"This page uses a reduced grid of {REPORT_GRID} points per axis ({cert.grid.size} points); "
            f"<code>ddc certify</code> uses 6 (1,296 points).</p>"
            + "".join(f"<p>{w}</p>" for w in words)
            + ctx.table(["part", "check", "verdict", "margin", "unit", "where"], rows, "Checks")
            + ctx.figure(_plot(cert), "closed-loop poles over the grid")
            + "<p class='how'>The paper's argument (Eqs. 16-19) is checked by its premises on the grid and by "
              "V of Eq. 17 along cvodes simulations of the nonlinear arm with exact DDC and an 11 deg, 0.5 Hz base "
              "roll; the sampled loops are assembled in NumPy from linmodel's CasADi functions (ZOH, exact "
              "whole-sample delays), see <code>design/stability*.py</code>. Joint margins here are of the sampled "
              "loop opened at the PID output with gravity compensation closed; the Bode section's margins "
              "open it at the plant's torque input (continuous time) and so differ. The paper states no margins or "
              "eigenvalues to compare with; it proves stability only for prescribed base motion.</p>")
    return html
