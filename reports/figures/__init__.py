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
import numpy as np

matplotlib.use("Agg")

import matplotlib.colors as mcolors  # noqa: E402
import matplotlib.image as mimage  # noqa: E402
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
    """The figure saved as ``fmt`` (``"png"`` or ``"svg"``), tight, without time stamps; closes it.

    A PNG is drawn once and cropped to its tight bounding box (:func:`_cropped_png`); where an
    artist lies partly outside the canvas, matplotlib's tight save grows the canvas to hold it
    (two drawing passes)."""
    with plt.rc_context(_RC):
        data = _cropped_png(fig, dpi) if fmt == "png" else None
        if data is None:
            buf = io.BytesIO()
            fig.savefig(buf, format=fmt, dpi=dpi, bbox_inches="tight", metadata=_METADATA.get(fmt))
            data = buf.getvalue()
    plt.close(fig)
    return data


#: The margin around a cropped figure's tight bounding box [in]: matplotlib's ``savefig.pad_inches``.
PAD_INCHES = 0.1


def _cropped_png(fig, dpi: int) -> bytes | None:
    """The figure drawn once at ``dpi`` and cropped to its tight bounding box padded by
    :data:`PAD_INCHES` (what ``bbox_inches="tight"`` saves, without its second, layout-only
    drawing pass); None where the box leaves the canvas (an artist the canvas cuts)."""
    fig.set_dpi(dpi)
    fig.canvas.draw()
    box = fig.get_tightbbox(fig.canvas.get_renderer())          # inches, from the bottom left
    W, H = fig.canvas.get_width_height()
    x0, y0, x1, y1 = (v * dpi for v in box.extents)
    if not (x0 >= 0 and y0 >= 0 and x1 <= W and y1 <= H):
        return None
    pad = int(round(PAD_INCHES * dpi))
    c0, c1 = round(x0) - pad, round(x1) + pad
    r0, r1 = H - round(y1) - pad, H - round(y0) + pad
    out = np.empty((r1 - r0, c1 - c0, 4), np.uint8)
    out[:] = np.round(np.asarray(mcolors.to_rgba(fig.get_facecolor())) * 255).astype(np.uint8)
    rgba = np.asarray(fig.canvas.buffer_rgba())
    s0, s1, t0, t1 = max(r0, 0), min(r1, H), max(c0, 0), min(c1, W)
    out[s0 - r0:s1 - r0, t0 - c0:t1 - c0] = rgba[s0:s1, t0:t1]
    buf = io.BytesIO()
    mimage.imsave(buf, out, format="png", dpi=dpi, metadata=_METADATA["png"])
    return buf.getvalue()


def png_data_uri(fig, dpi: int = 110) -> str:
    """The figure as a ``data:image/png;base64,...`` URI (the report embeds its figures); closes it."""
    return "data:image/png;base64," + base64.b64encode(figure_bytes(fig, "png", dpi)).decode("ascii")
