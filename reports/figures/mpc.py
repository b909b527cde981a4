"""The MPC's solver effort: iteration-count and solve-time histograms (Table 2 runs and the ZMP swing)."""

from __future__ import annotations

import numpy as np

from . import axes_or_new

__all__ = ["iteration_figure", "solve_time_figure"]


def iteration_figure(iterations: dict, axes=None):
    """Histogram of the QP's iteration counts per sample of each run (``{label: counts}``), log axes,
    one bin per count up to 10 (the counts are the solver's own: the same on every run of the
    same data, so the figure belongs on a page that is the same bytes for the same robot)."""
    fig, ax = axes_or_new(axes, 1, 1, figsize=(8, 3.5), layout="constrained")
    runs = {k: np.asarray(v, dtype=int) for k, v in iterations.items()}
    hi = max([int(v.max()) for v in runs.values() if v.size] + [1])
    edges = np.unique(np.concatenate([np.round(np.logspace(0, np.log10(hi + 1), 40)), [hi + 1]])) - 0.5
    for label, it in runs.items():
        shown = it[it >= 1]
        if not shown.size:
            continue
        ax.hist(shown, bins=edges, histtype="step", lw=1.4,
                label=(f"{label}: median {np.median(it):g}, p99 {np.percentile(it, 99):.0f}, max {it.max()}"
                       + (f", {it.size - shown.size} samples without a solve" if shown.size < it.size else "")))
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("QP iterations per sample (the solver's own count)")
    ax.set_ylabel("samples")
    ax.legend(loc="upper right", fontsize=8)
    return fig


def solve_time_figure(solve_s: dict, axes=None):
    """Histogram of the per-sample QP solve times [us] of each run (``{label: seconds}``), log x."""
    fig, ax = axes_or_new(axes, 1, 1, figsize=(8, 3.5), layout="constrained")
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
