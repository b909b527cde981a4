"""Report section: the headline results, ours beside the paper's, gathered from the other sections.

Built last (``BUILD_LAST``) from what the other sections computed in this run (``ctx.cache``),
shown first. A result whose section is absent is left out, never invented.
"""

from __future__ import annotations

from typing import Any

from .. import paper

ORDER = 1
BUILD_LAST = True
TITLE = "Summary of results"


def _fmt(x: Any, spec: str = ".3g") -> str:
    return "n/a" if x is None else format(x, spec)


def _rows(ctx) -> list[list[str]]:
    c = ctx.cache
    rows: list[list[str]] = []
    bode = c.get("bode_default")
    if bode is not None:
        for f in (0.5, 1.0):
            if f in bode.requested_hz:
                k = bode.marked[bode.requested_hz.index(f)]
                sx = bode.suppression("x_err_vehicle", "theta_v")[k]
                sy = bode.suppression("y_err_vehicle", "theta_v")[k]
                rows.append([f"DDC suppression, linear model, theta_v at {f:g} Hz (x / y)",
                             f"{sx:.0f}x / {sy:.0f}x", "about 26-30x (Table 2)", "Linear model"])
    t2 = c.get("table2")
    if t2 is not None:
        for r in t2.to_dict()["rows"]:
            ref = next((p for p in paper.TABLE2 if p["frequency_hz"] == r["frequency_hz"]), None)
            if r["frequency_hz"] in (0.5, 1.0) and ref is not None:
                w, d, p = r["without_ddc"], r["with_ddc"], ref
                rows.append([f"Table 2 at {r['frequency_hz']:g} Hz, without -> with DDC, x / y (mm)",
                             f"{_fmt(w['x_mm'])} -> {_fmt(d['x_mm'])} / {_fmt(w['y_mm'])} -> {_fmt(d['y_mm'])}",
                             f"{_fmt(p['without_ddc']['x_mm'])} -> {_fmt(p['with_ddc']['x_mm'])} / "
                             f"{_fmt(p['without_ddc']['y_mm'])} -> {_fmt(p['with_ddc']['y_mm'])}",
                             "Time-domain simulation"])
    cert = c.get("certificate")
    if cert is not None:
        rows.append(["Stability certificate (report's reduced grid)",
                     f"{'certified' if cert.passed else 'NOT certified'}"
                     + ("" if cert.passed else f" (failed: {', '.join(ch.name for ch in cert.failed)})"),
                     "Lyapunov argument for prescribed base motion (Eqs. 17-19)", "Stability certificate"])
    z = c.get("zmp_scenario")
    if z is not None:
        s = z.summary()
        rows.append(["ZMP range in the fast swing, without -> with filter (m)",
                     f"[{s['without_filter']['zmp_min']:.3f}, {s['without_filter']['zmp_max']:.3f}] -> "
                     f"[{s['with_filter']['zmp_min']:.3f}, {s['with_filter']['zmp_max']:.3f}] "
                     f"(footprint [{s['footprint'][0]:g}, {s['footprint'][1]:g}])", "not given", "Tip-over"])
    st = c.get("contact_fig11")
    if st is not None:
        rows.append([f"Contact location RMS error at {st.noise_n[-1]:g} N F/T noise",
                     f"{st.rms_error_m[-1] * 1e3:.1f} mm, state identified {st.state_accuracy[-1]:.0%}",
                     "Fig. 11 (no numbers printed)", "Contact-state estimation"])
    coop = c.get("cooperative")
    if coop is not None:
        s = coop.summary()
        for key, label in (("with_ddc", "with DDC"), ("without_ddc", "without DDC")):
            r = s[key]
            rows.append([f"Cooperative insertion, {label}",
                         f"{'inserted' if r['success'] else 'FAILED'}: y {r['final_y_m']:.3f} m, "
                         f"{r['final_angle_deg']:.2f} deg, loads {r['load_n']['master']:.1f} / "
                         f"{r['load_n']['slave']:.1f} N",
                         "inserted at 1.0 m, 84 deg, 10 N each" if key == "with_ddc" else "fails",
                         "Cooperative insertion"])
    return rows


def build(ctx) -> str:
    rows = _rows(ctx)
    if not rows:
        return "<p>No results to summarise.</p>"
    return (ctx.table(["result", "ours (this run)", "paper", "section"], rows,
                      "Headline results, computed by the sections below in this run")
            + "<p class='how'>Each row is read from the section named on its right, which explains "
              "how it was computed and why it differs from the paper where it does.</p>")
