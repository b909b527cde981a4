"""The tip-over figure: the zero-moment point (Eq. 20) of the fast swing, without and with the QP filter."""

from __future__ import annotations

import numpy as np

from design.zmp.scenario import ZmpScenarioResult

from . import axes_or_new

__all__ = ["zmp_figure"]


def zmp_figure(res: ZmpScenarioResult, axes=None):
    """Top: ZMP [m] with the footprint (solid) and the margin (dashed); bottom: joint 1 [deg]."""
    fig, (ax, ax2) = axes_or_new(axes, 2, 1, figsize=(8, 6), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    wo, wi = res.without_filter, res.with_filter
    rear, front = res.footprint
    m = res.margin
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
    return fig
