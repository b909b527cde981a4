"""Saving figures (reports.figures.figure_bytes): cropped to the ink like matplotlib's tight box."""

from __future__ import annotations

import io

import matplotlib.pyplot as plt
from matplotlib.figure import Figure
import numpy as np
import pytest
from PIL import Image

from reports.figures import figure_bytes
from reports.output import SIGNATURE

DPI = 110


def _image(data: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(data)).convert("RGBA"))


def _ink_box(rgba: np.ndarray) -> tuple[int, int, int, int]:
    ink = (rgba != rgba[0, 0]).any(axis=2)
    rows, cols = np.flatnonzero(ink.any(axis=1)), np.flatnonzero(ink.any(axis=0))
    return rows[0], ink.shape[0] - 1 - rows[-1], cols[0], ink.shape[1] - 1 - cols[-1]


def _figure(text_x: float = 0.5, layout: str | None = "constrained"):
    fig, ax = plt.subplots(figsize=(4, 3), layout=layout)
    if layout is None:                                  # room for the labels, white margin around
        fig.subplots_adjust(left=0.2, bottom=0.2, right=0.8, top=0.8)
    ax.plot(np.linspace(0, 1, 50) ** 2, label="a curve")
    ax.set_xlabel("x label")
    ax.legend()
    fig.text(text_x, 0.5, "a long note placed by hand", ha="left")
    return fig


def _savefig_calls(monkeypatch) -> list:
    calls, save = [], Figure.savefig
    monkeypatch.setattr(Figure, "savefig", lambda self, *a, **k: (calls.append(k), save(self, *a, **k))[1])
    return calls


def test_a_figure_within_its_canvas_is_cropped_as_matplotlibs_tight_save(monkeypatch):
    """One drawing pass (no ``savefig``) gives what ``bbox_inches="tight"`` saves in two: the same
    size and the same margins around the ink (to the pixel matplotlib's fractional box rounds),
    signed as the package's."""
    buf = io.BytesIO()
    _figure(0.3, None).savefig(buf, format="png", dpi=DPI, bbox_inches="tight")
    calls = _savefig_calls(monkeypatch)
    data = figure_bytes(_figure(0.3, None), dpi=DPI)
    assert calls == []
    img = _image(data)
    tight = _image(buf.getvalue())
    assert abs(img.shape[0] - tight.shape[0]) <= 1 and abs(img.shape[1] - tight.shape[1]) <= 1
    assert all(abs(a - b) <= 1 for a, b in zip(_ink_box(img), _ink_box(tight)))
    assert img.shape[1] < 4 * DPI                       # cropped: the canvas's white margin gone
    assert Image.open(io.BytesIO(data)).info.get("Software") == SIGNATURE


def test_an_artist_cut_by_the_canvas_is_saved_whole_by_the_tight_box(monkeypatch):
    """Text running past the figure's right edge: cropping the canvas would cut it, so the tight
    bounding box grows the image to hold it (wider than the 4 in canvas)."""
    calls = _savefig_calls(monkeypatch)
    img = _image(figure_bytes(_figure(0.8), dpi=DPI))
    assert [k.get("bbox_inches") for k in calls] == ["tight"]
    assert img.shape[1] > 4 * DPI
    assert _ink_box(img)[3] > 0


@pytest.mark.parametrize("fmt", ["png", "svg"])
def test_two_saves_are_the_same_bytes(fmt):
    assert figure_bytes(_figure(0.3), fmt, DPI) == figure_bytes(_figure(0.3), fmt, DPI)
