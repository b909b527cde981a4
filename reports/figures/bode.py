"""The Bode figure of ``ddc bode`` and the report, drawn from a :class:`design.loops.BodeData`.

No physics here: every number plotted is read from the ``BodeData`` that also gives the
JSON rows (one code path); the requested (Table 2) frequencies are marked on the curves.
"""

from __future__ import annotations

from typing import Sequence

from design.loops.frequency import BodeData


__all__ = ["bode_figure", "UNITS", "OUTPUT_WORDS"]

#: Gain units by input.
UNITS = {"x_v": "m/m", "y_v": "m/m", "theta_v": "m/rad"}

#: The closed loops' output names in words (the legend's).
OUTPUT_WORDS = {"x_err_vehicle": "x error (vehicle frame)", "y_err_vehicle": "y error (vehicle frame)",
                "x_err_world": "x error (world frame)", "y_err_world": "y error (world frame)"}


def bode_figure(data: BodeData, inputs: Sequence[str] | None = None,
                outputs: Sequence[str] = ("x_err_vehicle", "y_err_vehicle"), axes=None):
    """Magnitude and phase, with and without DDC, one column per input; returns the figure.

    Markers (``o`` without DDC, ``s`` with) sit at ``data.requested_hz`` and carry the
    gid ``"mark:<key>:<output>:<input>"`` so a test can read them back.
    """
    import matplotlib.pyplot as plt  # the backend is chosen once, in reports.figures

    inputs = list(inputs or data.inputs)
    fig, axes = plt.subplots(2, len(inputs), figsize=(4.6 * len(inputs), 6.4), sharex=True,
                             squeeze=False)
    f = data.frequencies_hz
    styles = {"without_ddc": ("-", "o", "without DDC"), "with_ddc": ("--", "s", "with DDC")}
    colours = dict(zip(outputs, ["C0", "C3", "C2", "C1"]))
    for c, inp in enumerate(inputs):
        mag_ax, ph_ax = axes[0, c], axes[1, c]
        for key, (ls, marker, label) in styles.items():
            for out in outputs:
                g = data.gain(key, out, inp)
                ph = data.phase_deg(key, out, inp)
                col = colours[out]
                mag_ax.loglog(f, g, ls, color=col, lw=1.4, label=f"{OUTPUT_WORDS.get(out, out)}, {label}")
                ph_ax.semilogx(f, ph, ls, color=col, lw=1.2)
                k = list(data.marked)
                (pts,) = mag_ax.loglog(f[k], g[k], marker, color=col, ms=5, mfc="none", ls="none")
                pts.set_gid(f"mark:{key}:{out}:{inp}")
        for fm in data.requested_hz:
            mag_ax.axvline(fm, color="0.8", lw=0.7, zorder=0)
            ph_ax.axvline(fm, color="0.8", lw=0.7, zorder=0)
        mag_ax.set_title(f"from {inp}")
        mag_ax.set_ylabel(f"gain [{UNITS.get(inp, 'SI')}]")
        ph_ax.set_ylabel("phase [deg]")
        ph_ax.set_xlabel("frequency [Hz]")
        mag_ax.grid(True, which="both", alpha=0.3)
        ph_ax.grid(True, which="both", alpha=0.3)
    fig.suptitle("End-effector error (vehicle frame) per unit vehicle motion; "
                 "grey lines: requested (Table 2) frequencies", fontsize=9)
    # below the panels, off the curves (inside, every corner of some panel has data)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)
    return fig
