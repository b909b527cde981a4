"""Figures of the contact section: the contact states (Figs. 5-10) and Fig. 11's error curves."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from design.contact import (STATE_LABELS, ContactState, InsertionGeometry, configure_state, detect_contacts,
                            relative_pose)
from design.contact.montecarlo import LocationStudy
from linmodel.frames import rotation

from . import axes_or_new

__all__ = ["contact_states_figure", "fig11_figure"]

#: Object height drawn above the mouth [m].
_SHOW = 0.16


def _draw_state(ax, geom: InsertionGeometry, state: ContactState, variant: str, tilt: float, param: float) -> None:
    """One state in the site frame (the slant only rotates the picture, so it is drawn upright)."""
    s, h = geom.site, geom.obj.width / 2
    W, D = s.width, s.depth
    pose = configure_state(state, geom, variant=variant, tilt=tilt, param=param)
    rel = relative_pose(pose, s)
    R, p = rotation(rel.theta), np.array([rel.x, rel.y])
    ax.fill([-W / 2 - 0.05, -W / 2, -W / 2, W / 2, W / 2, W / 2 + 0.05, W / 2 + 0.05, -W / 2 - 0.05],
            [0, 0, -D, -D, 0, 0, -D - 0.02, -D - 0.02], color="#bbb", lw=0)
    box = np.array([[-h, 0], [h, 0], [h, _SHOW], [-h, _SHOW], [-h, 0]]) @ R.T + p
    ax.fill(box[:, 0], box[:, 1], color="#8ab", alpha=0.8, lw=1, ec="#246")
    for c in detect_contacts(pose, geom, tol=1e-9):
        pw, nw = R @ c.point + p, R @ c.normal
        ax.plot(*pw, "o", color="#a11", ms=5)
        ax.annotate("", pw, pw - 0.03 * nw, arrowprops=dict(arrowstyle="->", color="#a11", lw=1.5))
    ax.set_title(f"{int(state)}: " + STATE_LABELS[state].replace(" (", "\n("), fontsize=7.5)
    ax.set_aspect("equal")
    ax.set_xlim(-0.08, 0.08)
    ax.set_ylim(-D - 0.02, 0.08)
    ax.set_xticks([])
    ax.set_yticks([])


def contact_states_figure(geom: InsertionGeometry, examples: Sequence[tuple[ContactState, str, float, float]],
                          axes=None):
    """One panel per ``(state, variant, tilt [rad], param)`` of ``examples``, drawn with its contacts."""
    fig, axes = axes_or_new(axes, 1, len(examples), figsize=(15, 3.2))
    for ax, example in zip(np.ravel(axes), examples):
        _draw_state(ax, geom, *example)
    fig.suptitle("Contact states, drawn from design.contact.configure_state (site frame; red: contact "
                 "point and force direction on the object)", fontsize=9)
    return fig


def _state_words(name: str) -> str:
    """``"EDGE_ON_END"`` (the study's key) as the legend shows it: ``"1: mouth edge on the end face (Eq. 21)"``."""
    state = ContactState.__members__.get(name)
    return name if state is None else f"{int(state)}: {STATE_LABELS[state]}"


def fig11_figure(st: LocationStudy, axes=None):
    """RMS location error [mm] (all trials and by state) and state accuracy against force noise [N]."""
    fig, ax = axes_or_new(axes, 1, 2, figsize=(10, 3.6), layout="constrained")
    ax[0].plot(st.noise_n, 1e3 * np.array(st.rms_error_m), "o-", label="all single-point trials")
    for name, v in st.rms_by_state_m.items():
        ax[0].plot(st.noise_n, 1e3 * np.array(v), ".--", lw=0.8, label=_state_words(name))
    ax[0].set_xlabel("force noise sigma (N); moment noise = sigma x %.2g m" % st.moment_length_m)
    ax[0].set_ylabel("RMS location error (mm)")
    ax[0].legend(fontsize=7)
    ax[0].grid(alpha=0.3)
    ax[1].plot(st.noise_n, st.state_accuracy, "o-")
    ax[1].set_xlabel("force noise sigma (N)")
    ax[1].set_ylabel("fraction of states identified")
    ax[1].set_ylim(0, 1.02)
    ax[1].grid(alpha=0.3)
    fig.suptitle(f"Fig. 11 analogue: {st.trials_per_level} trials per level (report); paper's curve not "
                 "available in the text", fontsize=9)
    return fig
