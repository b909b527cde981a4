"""The stability certificate's figure: closed-loop poles over the grid, in the z plane."""

from __future__ import annotations

import numpy as np
from matplotlib.layout_engine import ConstrainedLayoutEngine
from matplotlib.ticker import MaxNLocator

from design.stability.certificate import Certificate

from . import axes_or_new

__all__ = ["poles_figure", "POLE_PANELS"]

#: (key of ``Certificate.extras``, panel title).
POLE_PANELS = (("sampled_eigs", "prescribed base motion (sampled PID)"),
               ("coupled_eigs", "free vehicle, sensors + reaction-aware DDC"),
               ("coupled_naive_eigs", "free vehicle, naive DDC (information)"))


#: Poles within this distance of z = 1 are shown again, magnified, in an inset.
_ZOOM_RADIUS = 0.15


def _zoom_inset(ax, z: np.ndarray, colour: str) -> None:
    """An inset (upper left, where the unit disc leaves room) magnifying the poles near z = 1: the
    slow integral and arm modes, a dense cluster at the panel's scale."""
    near = z[np.abs(z - 1) < _ZOOM_RADIUS]
    if near.size == 0:
        return
    pad = 0.002 + 0.1 * max(np.ptp(near.real), np.ptp(near.imag))
    x0, x1 = near.real.min() - pad, max(near.real.max(), 1.0) + pad
    half = max(np.abs(near.imag).max() + pad, 0.5 * (x1 - x0))
    ins = ax.inset_axes([0.13, 0.62, 0.34, 0.34])     # its tick labels inside the panel, clear of the axis's
    ins.xaxis.set_major_locator(MaxNLocator(3))
    ins.yaxis.set_major_locator(MaxNLocator(3))
    ins.scatter(near.real, near.imag, s=4, alpha=0.4, color=colour)
    t = np.linspace(-np.arcsin(min(half, 1.0)), np.arcsin(min(half, 1.0)), 200)
    ins.plot(np.cos(t), np.sin(t), "k-", lw=0.8)
    ins.set_xlim(x0, x1)
    ins.set_ylim(-half, half)
    ins.tick_params(labelsize=6)
    ins.set_xlabel("near z = 1", fontsize=7, labelpad=1)
    ax.indicate_inset_zoom(ins, edgecolor="0.4")


def poles_figure(cert: Certificate, axes=None):
    """One panel per loop of :data:`POLE_PANELS` (hidden where the certificate has none); unit
    circle drawn; an inset magnifies the poles near z = 1."""
    # padded: with equal-aspect panels one pass of constrained layout leaves the x labels a few
    # pixels below the canvas at its default pad
    fig, axes = axes_or_new(axes, 1, len(POLE_PANELS), figsize=(14, 4.8),
                            layout=ConstrainedLayoutEngine(h_pad=0.15))
    Ts = 1.0 / cert.robot.controller.sample_rate_hz
    for ax, (key, title) in zip(axes, POLE_PANELS):
        ev = cert.extras.get(key)
        if ev is None:
            ax.set_visible(False)
            continue
        z = ev.ravel()
        colour = "C1" if np.abs(z).max() >= 1 else "C0"
        ax.scatter(z.real, z.imag, s=4, alpha=0.4, color=colour)
        t = np.linspace(0, 2 * np.pi, 400)
        ax.plot(np.cos(t), np.sin(t), "k-", lw=0.8)
        ax.set_aspect("equal")
        ax.set_xlabel("Re z")
        ax.set_ylabel("Im z")
        ax.set_title(f"{title}\nmax |z| = {np.abs(z).max():.6g}", fontsize=9)
        _zoom_inset(ax, z, colour)
    fig.suptitle(f"Closed-loop poles (z plane, Ts = {Ts * 1e3:g} ms) over {cert.grid.size} grid points",
                 fontsize=10)
    return fig
