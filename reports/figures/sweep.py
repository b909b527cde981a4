"""Figures of a design sweep: the distribution of one result column over the variants."""

from __future__ import annotations

import numpy as np

from . import axes_or_new

__all__ = ["histogram_figure"]


def histogram_figure(values: np.ndarray, name: str, log: bool = False, ax=None):
    """Histogram of ``values`` (finite) labelled ``name``; ``log``: of ``log10(values)`` (positive values)."""
    fig, ax = axes_or_new(ax, figsize=(3.6, 2.3))
    v = np.asarray(values, float)
    if log and np.all(v > 0):
        v, name = np.log10(v), f"log10 {name}"
    ax.hist(v, bins=30, color="#4a6fa5", edgecolor="white", linewidth=0.4)
    ax.set_xlabel(name, fontsize=7)
    ax.set_ylabel("variants", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)
    return fig
