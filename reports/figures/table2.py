"""Figures of the Table 2 experiment: Fig. 13's error windows and the residual's sensitivity."""

from __future__ import annotations

from typing import Callable

from design.simulation.sensitivity import DdcSensitivity
from design.simulation.table2 import Table2Result

from . import axes_or_new

__all__ = ["fig13_figure", "sensitivity_figure"]


def fig13_figure(res: Table2Result, paper_amplitude_mm: Callable[[float, str], float | None],
                 frequencies_hz=(0.5, 0.06), axes=None):
    """End-effector error with and without DDC, one row per frequency (x and y columns) [mm].

    ``paper_amplitude_mm(f, axis)``: the paper's amplitude without DDC, drawn dotted (None: not drawn).
    The runs at ``frequencies_hz`` must have kept their time series.
    """
    fig, axes = axes_or_new(axes, len(frequencies_hz), 2, figsize=(10, 6), sharex="row")
    frame = res.scenario.error_frame
    for i, f in enumerate(frequencies_hz):
        row = next(r for r in res.rows if r.frequency_hz == f)
        for j, axis in enumerate(("x", "y")):
            ax = axes[i, j]
            for a, label in ((row.without_ddc, "without DDC"), (row.with_ddc, "with DDC")):
                sim = a.result
                err = sim.error if frame == "vehicle" else sim.error_world
                step = max(1, sim.t.size // 3000)     # plotted decimated (the amplitudes use every sample)
                ax.plot(sim.t[::step], 1e3 * err[::step, j], "-", lw=0.8, label=label)
            pw = paper_amplitude_mm(f, axis)
            if pw is not None:
                for s in (1, -1):
                    ax.axhline(s * pw, color="k", ls=":", lw=0.8,
                               label="paper amplitude without DDC" if s == 1 else None)
            ax.set_title(f"{f:g} Hz: {axis} error ({frame} frame)")
            ax.set_ylabel("mm")
            ax.grid(True, alpha=0.3)
        axes[i, 0].legend(fontsize=7, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.tight_layout()
    return fig


def sensitivity_figure(sens: DdcSensitivity, axes=None):
    """Residual with DDC [mm] against accelerometer noise scale and payload-mass error in the model."""
    fig, (a1, a2) = axes_or_new(axes, 1, 2, figsize=(10, 3.4))
    s = [v for v, _ in sens.noise]
    a1.plot(s, [1e3 * max(a.x, a.y) for _, a in sens.noise], "o-", label="amplitude (half peak-to-peak)")
    a1.plot(s, [1e3 * max(a.x_fundamental, a.y_fundamental) for _, a in sens.noise], "s--",
            label="fundamental (Fourier)")
    a1.set_xscale("symlog", linthresh=1.0)
    a1.set_xlabel("accelerometer noise / robot file's density")
    a1.set_ylabel("residual with DDC [mm]")
    a1.set_title(f"{sens.frequency_hz:g} Hz, residual vs accelerometer noise")
    a1.legend(fontsize=7)
    e = [100 * v for v, _ in sens.mass]
    a2.plot(e, [1e3 * max(a.x, a.y) for _, a in sens.mass], "o-", label="amplitude")
    a2.plot(e, [1e3 * max(a.x_fundamental, a.y_fundamental) for _, a in sens.mass], "s--", label="fundamental")
    a2.set_xlabel("payload-mass error in the DDC's model [%]")
    a2.set_title(f"{sens.frequency_hz:g} Hz, residual vs model error")
    a2.legend(fontsize=7, loc="upper center")     # the residual dips at zero error: the top is free
    for ax in (a1, a2):
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return fig
