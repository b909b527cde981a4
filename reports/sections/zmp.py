"""Report section: the zero-moment point (Eq. 20) of a fast swing, without and with the QP filter."""

from __future__ import annotations

import numpy as np

ORDER = 60
TITLE = "Tip-over: the zero-moment point and the QP filter (Eq. 20)"


def _scenario(ctx):
    if "zmp_scenario" not in ctx.cache:
        from design.zmp.scenario import run_zmp_scenario
        ctx.cache["zmp_scenario"] = run_zmp_scenario(ctx.dynamics)
    return ctx.cache["zmp_scenario"]


def build(ctx) -> str:
    import matplotlib.pyplot as plt

    res = _scenario(ctx)
    s = res.summary()
    wo, wi = res.without_filter, res.with_filter
    rear, front = res.footprint
    m = res.margin
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    ax.plot(wo.t, wo.zmp, color="tab:red", label="without filter")
    ax.plot(wi.t, wi.zmp, color="tab:blue", label="with filter")
    for x in (rear, front):
        ax.axhline(x, color="k", lw=1.2)
    for x in (rear + m, front - m):
        ax.axhline(x, color="k", lw=0.8, ls="--")
    lo = min(np.nanmin(wo.zmp), rear) - 0.1
    hi = max(np.nanmax(wo.zmp), front) + 0.1
    ax.set_ylim(max(lo, 3 * rear), min(hi, 3 * front))
    ax.set_ylabel("ZMP x (m, world)")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("true ZMP (Eq. 20 with the plant's accelerations); footprint solid, shrunk by the margin dashed",
                 fontsize=9)
    ax2.plot(wo.t, np.degrees(wo.ref[:, 0]), color="k", lw=0.8, ls=":", label="reference joint 1")
    ax2.plot(wo.t, np.degrees(wo.joints[:, 0]), color="tab:red", label="joint 1 without")
    ax2.plot(wi.t, np.degrees(wi.joints[:, 0]), color="tab:blue", label="joint 1 with")
    ax2.set_xlabel("t (s)")
    ax2.set_ylabel("joint 1 (deg)")
    ax2.legend(loc="upper right", fontsize=8)
    fig_html = ctx.figure(fig, "ZMP with and without the filter")
    sc = res.scenario
    from design.zmp.scenario import _endpoints
    q0, q1 = _endpoints(ctx.robot, sc)
    table = ctx.table(["run", "ZMP min (m)", "ZMP max (m)", "filter active steps", "infeasible steps",
                       "max joint error (rad)", "tracking cost ((rad/s^2)^2 s)"], [
        ["without filter", s["without_filter"]["zmp_min"], s["without_filter"]["zmp_max"], "", "",
         wo.max_error_rad, ""],
        ["with filter", s["with_filter"]["zmp_min"], s["with_filter"]["zmp_max"], s["with_filter"]["active_steps"],
         s["with_filter"]["infeasible_steps"], wi.max_error_rad, wi.tracking_cost],
    ], f"Footprint [{rear:.3g}, {front:.3g}] m, margin {m:.3g} m, {wi.t.size} steps at "
       f"{ctx.robot.controller.sample_rate_hz:.0f} Hz")
    verdict = ("<span class='pass'>inside the footprint with the filter</span>" if res.inside_with_filter
               else "<span class='fail'>the ZMP leaves the footprint even with the filter</span>")
    out_wo = "leaves the footprint" if res.outside_without_filter else "stays inside the footprint"
    return (f"<p>A computed-torque tracker swings the arm with its {ctx.robot.payload.mass:.3g} kg payload from "
            f"joint angles {', '.join(f'{x:.0f}' for x in np.degrees(q0))} deg to "
            f"{', '.join(f'{x:.0f}' for x in np.degrees(q1))} deg in {sc.move_s:.2g} s (rest-to-rest quintic), "
            f"on the full nonlinear model with the compliant suspension. Without the filter the ZMP {out_wo}; "
            f"with it the result is: {verdict}.</p>{table}{fig_html}"
            "<p class='how'>ZMP: Eq. 20 on the ground line y = -cg_height, all bodies with their rotational "
            "terms I*phi_ddot (which the paper's point-mass form leaves out), checked in the tests against "
            "Pinocchio's centroidal momentum rate and against the suspension's wrench. On a compliant "
            "suspension the instantaneous ZMP is fixed by the suspension's deflection and rate, not by the "
            "torque; the filter (default mode 'predicted') keeps the ZMP predicted "
            f"{sc.filter.horizon_s * 1e3:.0f} ms ahead inside the footprint shrunk by the margin, acting on its "
            "rate through the suspension damping; it is the weighted least-squares nearest admissible "
            "joint acceleration, with torque and acceleration limits, solved by OSQP (set up once, warm "
            "started, polished) and checked against cvxpy in the tests. The paper gives no footprint or CG "
            "height; this package's defaults are [-0.8, 0.8] m and 0.3 m (the paper's nominal pose with the "
            "8 kg payload has its static ZMP at 0.66 m, outside a +-0.5 m footprint). The ZMP is sampled at "
            "the control instants.</p>")
