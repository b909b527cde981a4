"""Report section: contact states (Figs. 5-10), Fig. 11 and quasi-static insertion."""

from __future__ import annotations

import math

import numpy as np

from design.contact.detection import detect_contacts
from design.contact.geometry import paper_geometry, relative_pose
from design.contact.states import STATE_LABELS, ContactState, configure_state
from design.contact.montecarlo import location_error_study
from design.contact.planner import insertion_study

ORDER = 70
TITLE = "Contact-state estimation and insertion (Eqs. 21-25, Figs. 5-11)"

REPORT_TRIALS = 60   # per noise level; `ddc contact` runs 1000
REPORT_RUNS = 3      # insertion runs per planner; `ddc contact` runs 20

_EXAMPLES = [
    (ContactState.NONE, "", 0.0, 0.5),
    (ContactState.EDGE_ON_END, "MR", 0.06, 0.55),
    (ContactState.EDGE_ON_SIDE, "MR", -0.12, 0.5),
    (ContactState.CORNER_ON_SITE, "BL@top_left", 0.06, 0.985),
    (ContactState.BRIDGING, "left", math.radians(40), 0.0),
    (ContactState.CORNER_AND_EDGE, "left", -0.1, 0.0),
]


def _draw_states(geom):
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 6, figsize=(15, 3.2))
    o, s = geom.obj, geom.site
    W, D, h = s.width, s.depth, o.width / 2
    show = 0.16
    for ax, (st, var, tilt, par) in zip(axes, _EXAMPLES):
        pose = configure_state(st, geom, variant=var, tilt=tilt, param=par)
        rel = relative_pose(pose, s)
        R = np.array([[math.cos(rel.theta), -math.sin(rel.theta)], [math.sin(rel.theta), math.cos(rel.theta)]])
        p = np.array([rel.x, rel.y])
        # site (site frame, slant drawn upright; the slant only rotates the picture)
        ax.fill([-W / 2 - 0.05, -W / 2, -W / 2, W / 2, W / 2, W / 2 + 0.05, W / 2 + 0.05, -W / 2 - 0.05],
                [0, 0, -D, -D, 0, 0, -D - 0.02, -D - 0.02], color="#bbb", lw=0)
        box = np.array([[-h, 0], [h, 0], [h, show], [-h, show], [-h, 0]]) @ R.T + p
        ax.fill(box[:, 0], box[:, 1], color="#8ab", alpha=0.8, lw=1, ec="#246")
        pairs = detect_contacts(pose, geom, tol=1e-9)
        for c in pairs:
            pw, nw = R @ c.point + p, R @ c.normal
            ax.plot(*pw, "o", color="#a11", ms=5)
            ax.annotate("", pw, pw - 0.03 * nw, arrowprops=dict(arrowstyle="->", color="#a11", lw=1.5))
        ax.set_title(f"{int(st)}: " + STATE_LABELS[st].replace(" (", "\n("), fontsize=7.5)
        ax.set_aspect("equal")
        ax.set_xlim(-0.08, 0.08)
        ax.set_ylim(-D - 0.02, 0.08)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle("Contact states, drawn from design.contact.configure_state (site frame; red: contact "
                 "point and force direction on the object)", fontsize=9)
    return fig


def _fig11(st):
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    ax[0].plot(st.noise_n, 1e3 * np.array(st.rms_error_m), "o-", label="all single-point trials")
    for name, v in st.rms_by_state_m.items():
        ax[0].plot(st.noise_n, 1e3 * np.array(v), ".--", lw=0.8, label=name)
    ax[0].set_xlabel("force noise sigma (N); moment noise = sigma x %.2g m" % st.moment_length_m)
    ax[0].set_ylabel("RMS location error (mm)")
    ax[0].legend(fontsize=7)
    ax[0].grid(alpha=0.3)
    ax[1].plot(st.noise_n, st.state_accuracy, "o-")
    ax[1].set_xlabel("force noise sigma (N)")
    ax[1].set_ylabel("fraction of states identified")
    ax[1].set_ylim(0, 1.02)
    ax[1].grid(alpha=0.3)
    fig.suptitle(f"Fig. 11 analogue: {st.trials_per_level} trials per level (report); paper's curve not "
                 "available in the text", fontsize=9)
    return fig


def build(ctx) -> str:
    geom = paper_geometry()
    states_fig = ctx.figure(_draw_states(geom), "contact states")
    st = location_error_study(geom, trials=REPORT_TRIALS)
    ctx.cache["contact_fig11"] = st
    fig11 = ctx.figure(_fig11(st), "Fig. 11")
    rows = [[f"{s:g}", f"{1e3 * e:.3g}", f"{a:.2f}", f"{c:.2f}"]
            for s, e, a, c in zip(st.noise_n, st.rms_error_m, st.state_accuracy, st.median_confidence)]
    tab = ctx.table(["force noise (N)", "RMS error (mm)", "state accuracy", "median confidence"], rows,
                    f"Fig. 11 in numbers ({st.trials_per_level} trials per level in the report)")
    lr = insertion_study(geom, runs=REPORT_RUNS)
    bl = insertion_study(geom, runs=REPORT_RUNS, planner="blind")
    ins = ctx.table(["planner", "runs", "success rate", "peak contact force max (N)", "median (N)", "mean steps"],
                    [[p.planner, p.runs, f"{p.success_rate:.0%}", f"{p.peak_force_max:.3g}",
                      f"{p.peak_force_median:.3g}", f"{p.mean_steps:.0f}"] for p in (lr, bl)],
                    "Quasi-static insertion from random offsets (within the object's width) and tilts (within 3 deg)")
    g = geom
    return (f"<p>Object {g.obj.width * 1e3:.0f} mm x {g.obj.length:.2f} m (the paper's 2 kg, 0.21 kg m^2 "
            f"segment), slot {g.site.width * 1e3:.0f} mm wide, {g.site.depth * 1e3:.0f} mm deep, slanted "
            f"{math.degrees(g.site.slant):.0f} deg (insertion angle 84 deg), mu = {g.mu:g}. State definitions "
            "are ours (the paper's Figs. 5-10 are not in its text): see <code>design/contact.py</code>.</p>"
            f"{states_fig}{fig11}{tab}"
            "<p class='how'>Each trial draws a single-point state (1-3), a configuration, forces inside the "
            "friction cone (normal 5-20 N), a pose error (1 mm, 0.5 deg) and sensor noise; the estimator "
            "locates the point where the force's line of action meets the object face (states 1-2) or takes the "
            "corner (state 3). The error is in the sensor's frame; the non-zero error at zero noise comes from "
            "trials whose state the pose error made ambiguous. The report uses "
            f"{REPORT_TRIALS} trials per level to stay within its time budget; <code>ddc contact</code> runs "
            "1000 and prints the same quantities as JSON.</p>"
            f"{ins}<p class='how'>Least resistance: the goal increment projected onto the motions that do not "
            "push into any estimated contact, with the believed pose corrected by located contacts. Blind: "
            f"the same goal increments without estimation, accumulated into the command. {REPORT_RUNS} runs per "
            "planner here to keep the report fast; <code>ddc contact</code> runs 20.</p>")
