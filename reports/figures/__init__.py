"""Figures of the report and the ``ddc`` commands: one module per subject, data in, figure out.

Each function takes the data it draws (results of ``design``) and an optional ``ax`` (or
``axes``), like python-control's plot functions, and returns the figure. The non-interactive
backend is chosen here, once; :func:`figure_bytes` and :func:`png_data_uri` save deterministically
(no date or library version, fixed SVG ids, so the same data give the same bytes) and sign the
file as the package's (``reports.output.SIGNATURE``: a later run may replace it).
"""

from __future__ import annotations

import base64
import io

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402  (after the backend is chosen)

from ..output import SIGNATURE  # noqa: E402

__all__ = ["figure_bytes", "png_data_uri", "axes_or_new"]

#: No date, no library version (two saves of one figure are equal), the package as the creator.
_METADATA = {"png": {"Software": SIGNATURE}, "svg": {"Date": None, "Creator": SIGNATURE}}

#: SVG element ids are salted at random unless a salt is set.
_RC = {"svg.hashsalt": SIGNATURE}


def axes_or_new(ax, nrows: int = 1, ncols: int = 1, **subplot_kw):
    """``(figure, axes)``: the figure of the given ``ax`` (axes array), or a new one with a grid of axes."""
    if ax is not None:
        first = ax.flat[0] if hasattr(ax, "flat") else ax
        return first.figure, ax
    return plt.subplots(nrows, ncols, **subplot_kw)


def figure_bytes(fig, fmt: str = "png", dpi: int = 110) -> bytes:
    """The figure saved as ``fmt`` (``"png"`` or ``"svg"``), tight, without time stamps; closes it."""
    buf = io.BytesIO()
    with plt.rc_context(_RC):
        fig.savefig(buf, format=fmt, dpi=dpi, bbox_inches="tight", metadata=_METADATA.get(fmt))
    plt.close(fig)
    return buf.getvalue()


def png_data_uri(fig, dpi: int = 110) -> str:
    """The figure as a ``data:image/png;base64,...`` URI (the report embeds its figures); closes it."""
    return "data:image/png;base64," + base64.b64encode(figure_bytes(fig, "png", dpi)).decode("ascii")
