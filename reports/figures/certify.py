"""The stability certificate's figure: closed-loop poles over the grid, in the z plane."""

from __future__ import annotations

import numpy as np

from design.stability.certificate import Certificate

from . import axes_or_new

__all__ = ["poles_figure", "POLE_PANELS"]

#: (key of ``Certificate.extras``, panel title).
POLE_PANELS = (("sampled_eigs", "prescribed base motion (sampled PID)"),
               ("coupled_eigs", "free vehicle, sensors + reaction-aware DDC"),
               ("coupled_naive_eigs", "free vehicle, naive DDC (information)"))


def poles_figure(cert: Certificate, axes=None):
    """One panel per loop of :data:`POLE_PANELS` (hidden where the certificate has none); unit circle drawn."""
    fig, axes = axes_or_new(axes, 1, len(POLE_PANELS), figsize=(14, 4.4))
    Ts = 1.0 / cert.robot.controller.sample_rate_hz
    for ax, (key, title) in zip(axes, POLE_PANELS):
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
