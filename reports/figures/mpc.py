"""The MPC's solve-time histogram (Table 2 runs and the ZMP swing)."""

from __future__ import annotations

import numpy as np

from . import axes_or_new

__all__ = ["solve_time_figure"]


def solve_time_figure(solve_s: dict, axes=None):
    """Histogram of the per-sample QP solve times [us] of each run (``{label: seconds}``), log x."""
    fig, ax = axes_or_new(axes, 1, 1, figsize=(8, 3.5))
    t_all = np.concatenate([np.asarray(v, dtype=float) for v in solve_s.values()]) * 1e6
    t_all = t_all[t_all > 0]
    lo, hi = (max(1.0, t_all.min()), t_all.max() * 1.01) if t_all.size else (1.0, 10.0)
    bins = np.logspace(np.log10(lo), np.log10(max(hi, 1.01 * lo)), 50)
    for label, v in solve_s.items():
        t = np.asarray(v, dtype=float) * 1e6
        ax.hist(t[t > 0], bins=bins, histtype="step", lw=1.4,
                label=f"{label}: median {np.median(t):.0f} us, p99 {np.percentile(t, 99):.0f} us")
    ax.set_xscale("log")
    ax.set_xlabel("QP solve time per sample (us)")
    ax.set_ylabel("samples")
    ax.legend(loc="upper right", fontsize=8)
    return fig
