"""Report section: the cooperative insertion (paper Figs. 14-16), with and without DDC."""

from __future__ import annotations

import numpy as np

from .. import paper

ORDER = 80
TITLE = "Cooperative insertion of a truss segment (paper Figs. 12, 14-16)"


def _runs(ctx):
    if "cooperative" not in ctx.cache:
        from design.cooperative import compare_insertion
        ctx.cache["cooperative"] = compare_insertion()
    return ctx.cache["cooperative"]


def _draw_scene(ax, plt, r, k, robot, scene, sc, zoom: bool = False) -> None:
    """One snapshot of the scene at sample ``k``: both robots (vehicle, links), the segment, the stage."""
    for q, mirrored, col in ((r.y["qA"][k], False, "C0"), (r.y["qB"][k], True, "C1")):
        pts = [q[:2]]
        phi = q[2]
        p = q[:2].copy()
        for i, lk in enumerate(robot.links):
            phi = phi + q[3 + i]
            p = p + lk.length * np.array([np.cos(phi), np.sin(phi)])
            pts.append(p.copy())
        pts = np.array(pts)
        if mirrored:
            pts[:, 0] = scene.d - pts[:, 0]
        ax.plot(pts[:, 0], pts[:, 1], "-o", color=col, ms=2 if zoom else 3, lw=1.2 if zoom else 2)
        ax.add_patch(plt.Rectangle((pts[0, 0] - 0.5, -0.3), 1.0, 0.3, color=col, alpha=0.3))
    c = r.y["seg"][k]
    R = np.array([[np.cos(c[2]), -np.sin(c[2])], [np.sin(c[2]), np.cos(c[2])]])
    box = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1], [-1, -1]]) * [scene.w / 2, scene.L / 2]
    b = box @ R.T + c[:2]
    ax.fill(b[:, 0], b[:, 1], color="0.4")
    # the stage with its slot
    O, xs, ys = scene.mouth, scene.xs, scene.ys
    W, D = sc.stage.slot_width, sc.stage.slot_depth
    for s in (-1, 1):
        poly = np.array([O + s * W / 2 * xs, O + s * 0.35 * xs, O + s * 0.35 * xs - 0.25 * ys,
                         O + s * W / 2 * xs - 0.25 * ys])
        ax.fill(poly[:, 0], poly[:, 1], color="tan")
    fl = np.array([O - W / 2 * xs - D * ys, O + W / 2 * xs - D * ys, O + W / 2 * xs - 0.25 * ys,
                   O - W / 2 * xs - 0.25 * ys])
    ax.fill(fl[:, 0], fl[:, 1], color="tan")
    ax.set_aspect("equal")
    if zoom:
        ax.set_xlim(O[0] - 0.09, O[0] + 0.09)
        ax.set_ylim(O[1] - 0.12, O[1] + 0.06)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.text(0.03, 0.03, "slot, 18 cm x 18 cm", transform=ax.transAxes, fontsize=7)
    else:
        ax.axhline(-0.3, color="k", lw=0.8)
        ax.set_xlim(-0.6, 3.1)
        ax.set_ylim(-0.35, 1.35)


def _snapshots(res, plt):
    from design.cooperative import PHASES, CooperativeScenario, Scene
    import linmodel
    r = res.with_ddc
    sc = CooperativeScenario()
    robot = linmodel.paper_robot().with_payload(sc.scene.robot_payload)
    scene = Scene(sc, robot)
    # 2 x 2 panels sized to the scene's aspect (3.7 m x 1.7 m each), so that the panels fill the figure
    fig, axes = plt.subplots(2, 2, figsize=(11, 5.6), sharex=True, sharey=True, layout="constrained")
    picks = [0, int(np.argmax(r.phase == PHASES.index("hold"))), int(np.argmax(r.phase >= PHASES.index("sense"))),
             len(r.t) - 1]
    labels = ["start", "pre-insertion (vision estimate)", "first contact", "inserted"]
    for ax, k, lab in zip(axes.flat, picks, labels):
        _draw_scene(ax, plt, r, k, robot, scene, sc)
        ins = ax.inset_axes([0.69, 0.42, 0.30, 0.55])
        _draw_scene(ins, plt, r, k, robot, scene, sc, zoom=True)
        ax.indicate_inset_zoom(ins, edgecolor="0.5")
        ax.set_title(f"{lab}, t = {r.t[k]:.1f} s", fontsize=9)
    for ax in axes[1]:
        ax.set_xlabel("x (m)")
    for ax in axes[:, 0]:
        ax.set_ylabel("y (m)")
    fig.suptitle("Fig. 14 analogue: master (left, blue) and slave (right, orange), with DDC", fontsize=10)
    return fig


def build(ctx) -> str:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from design.cooperative import PHASES, CooperativeScenario
    try:
        res = _runs(ctx)
    except Exception as e:  # noqa: BLE001  a section must never break the report
        return f"<p class='fail'>The cooperative simulation failed: {ctx.esc(e)}</p>"
    sc = CooperativeScenario()
    a, b = res.with_ddc, res.without_ddc
    figs = [ctx.figure(_snapshots(res, plt), "scene snapshots")]

    fig, ax = plt.subplots(2, 2, figsize=(12, 6.4), sharex=True, layout="constrained")
    for r, ls, lab in ((a, "-", "with DDC"), (b, "--", "without DDC")):
        for row, key, who in ((0, "tipA", "master"), (1, "tipB", "slave")):
            ax[row, 0].plot(r.t, r.y[key][:, 0], ls, label=f"{who} x, {lab}")
            ax[row, 0].plot(r.t, r.y[key][:, 1], ls, label=f"{who} y, {lab}")
            w = r.y["wA" if row == 0 else "wB"]
            ax[row, 1].plot(r.t, -w[:, 0], ls, label=f"F_x, {lab}")
            ax[row, 1].plot(r.t, -w[:, 1], ls, label=f"F_y, {lab}")
    for row in (0, 1):
        ax[row, 1].axhline(paper.INSERTION["load_per_robot_n"], color="k", lw=0.6, ls=":")
        ax[row, 0].set_ylabel("endpoint (m)")
        ax[row, 1].set_ylabel("force carried (N)")
        for c in (0, 1):
            ax[row, c].legend(fontsize=7)
    ax[0, 0].set_title("master endpoint (world)")
    ax[0, 1].set_title("master: force it exerts on the segment (paper: 10 N, dotted)")
    ax[1, 0].set_title("slave endpoint (world)")
    ax[1, 1].set_title("slave: force it exerts on the segment")
    ax[1, 0].set_xlabel("t (s)")
    ax[1, 1].set_xlabel("t (s)")
    fig.suptitle("Fig. 15 analogue: endpoint positions and forces of master and slave", fontsize=10)
    figs.append(ctx.figure(fig, "endpoints and forces"))

    fig, ax = plt.subplots(1, 3, figsize=(12, 3.8), layout="constrained")
    for r, ls, lab in ((a, "-", "with DDC"), (b, "--", "without DDC")):
        ax[0].plot(r.t, r.y["tipA"][:, 1], ls, label=lab)
        ax[1].plot(r.t, np.degrees(r.y["seg"][:, 2]) + 90, ls, label=lab)
        ax[2].plot(r.t, r.y["fmax"][:, 0], ls, label=lab)
    ax[0].axhline(paper.INSERTION["target_height_m"], color="k", lw=0.6, ls=":")
    ax[1].axhline(paper.INSERTION["insertion_angle_deg"], color="k", lw=0.6, ls=":")
    ax[0].set_title("master endpoint y (m); paper 1.0 m")
    ax[1].set_title("segment orientation (deg); paper 84")
    ax[2].set_title("largest contact force (N)")
    for x in ax:
        x.set_xlabel("t (s)")
        x.legend(fontsize=7)
    fig.suptitle("Fig. 16 analogue: segment position and orientation during insertion", fontsize=10)
    figs.append(ctx.figure(fig, "segment"))

    rows = []
    for key, lab, p in (("final_y_m", "final master endpoint y (m)", paper.INSERTION["target_height_m"]),
                        ("final_angle_deg", "final segment angle (deg)", paper.INSERTION["insertion_angle_deg"])):
        rows.append([lab, getattr(a, key), getattr(b, key), p])
    rows += [["load carried, master (N)", a.load_n["master"], b.load_n["master"], 10.0],
             ["load carried, slave (N)", a.load_n["slave"], b.load_n["slave"], 10.0],
             ["peak single contact force (N)", a.peak_contact_force_n, b.peak_contact_force_n,
              f"not given (damage threshold, ours: {sc.limits.damage_force:g})"],
             ["max vehicle deflection (mm)", a.max_base_deflection_m * 1e3, b.max_base_deflection_m * 1e3,
              "'significant' (no number)"],
             ["master RMS tracking error, approach (mm)", a.approach_rms_error_m * 1e3,
              b.approach_rms_error_m * 1e3, "not given"],
             ["inserted", str(a.success), str(b.success), "with DDC: yes; without: implied no"],
             ["simulated time (s), wall (s)", f"{a.t[-1]:.1f}, {a.wall_s:.1f}", f"{b.t[-1]:.1f}, {b.wall_s:.1f}", ""]]
    table = ctx.table(["quantity", "ours, with DDC", "ours, without DDC", "paper"], rows,
                      "Cooperative insertion: this run beside the paper's Figs. 15-16")
    events = "".join(f"<li>{t:.2f} s: {ctx.esc(m)}</li>" for t, m in a.events)
    return (
        "<p>Two robots of Table 1, vehicle CGs 2.5 m apart, the slave mirrored; a 2 kg, 0.21 kg m^2 segment "
        f"(a uniform bar: {sc.length:.3f} m long, {sc.segment.width * 1e3:.0f} mm wide) held through stiff, "
        "damped grasps; slot slanted 6 deg (axis at 84 deg), 2 mm clearance, 100 mm deep; both vehicles free on "
        "their suspensions. Master: joint PID + gravity compensation + DDC + the model-based feed-forward of "
        "the load it expects; slave: force control (Kfp, Kfi of Table 1) carrying half the weight, damping "
        "referenced to the master's planned motion. The planner approaches a vision estimate 10 mm and 0.5 deg "
        "off, tilted 2 deg, then feels its way in: each contact is pressed to 3 N and read by the contact-state "
        "estimator (Eqs. 21-25) fed by both wrist wrenches (the segment's inertia added back), and "
        "design.insertion_planner (the same least-resistance planner as the contact section's quasi-static "
        "study) corrects the believed pose and moves in the direction of least resistance. In this moving chain "
        "a 1-3 N contact read 1.1 m from the wrist locates to about a centimetre, so several readings (half "
        "of each correction applied) are needed: the events below.</p>"
        + "".join(figs) + table +
        f"<p>Planner events (with DDC):</p><ol>{events}</ol>"
        "<p><b>Where we differ from the paper.</b> The paper reports that base motion from the interaction "
        "forces is 'significant' and that DDC negates it. In our model the 200 kN/m suspensions move by about "
        f"{a.max_base_deflection_m * 1e3:.2f} mm under the ~10 N loads, so the insertion succeeds without DDC "
        "too and the master's tracking error changes by "
        f"{abs(a.approach_rms_error_m - b.approach_rms_error_m) * 1e3:.1f} mm: the tracking error is dominated "
        "by the soft joint PID of Table 1 (tip stiffness of order 100 N/m), not by the base. Sampled DDC on a "
        "free 10 kg vehicle also needs the model's prediction of the vehicle's reaction to the arm's own torque "
        "(the measured-acceleration loop has a gain near 10 and diverges otherwise): see design.cooperative_sim.</p>"
        "<p class='how'>Both runs are computed here by design.cooperative.run.compare_insertion (1 kHz control, "
        "RK4 with 2 sub-steps, the whole step one compiled CasADi Function run with mapaccum), full length, "
        "once per report (ctx.cache).</p>")
