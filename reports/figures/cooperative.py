"""Figures of the cooperative insertion (paper Figs. 14-16): scene snapshots, endpoints and forces, segment."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from design.cooperative import CooperativeRun, CooperativeScenario, InsertionComparison, Scene
from linmodel.frames import rotation

from . import axes_or_new, plt

__all__ = ["Snapshot", "snapshots_figure", "endpoints_figure", "segment_figure"]


@dataclass(frozen=True)
class Snapshot:
    """One instant to draw: master and slave points (vehicle CG, joints, tip; world, m), segment pose."""

    label: str
    t: float
    master: np.ndarray
    slave: np.ndarray
    segment: np.ndarray        # centre x, y [m], angle [rad]


def _draw_stage(ax, scene: Scene, sc: CooperativeScenario) -> None:
    O, xs, ys = scene.mouth, scene.xs, scene.ys
    W, D = sc.stage.slot_width, sc.stage.slot_depth
    for s in (-1, 1):
        poly = np.array([O + s * W / 2 * xs, O + s * 0.35 * xs, O + s * 0.35 * xs - 0.25 * ys,
                         O + s * W / 2 * xs - 0.25 * ys])
        ax.fill(poly[:, 0], poly[:, 1], color="tan")
    fl = np.array([O - W / 2 * xs - D * ys, O + W / 2 * xs - D * ys, O + W / 2 * xs - 0.25 * ys,
                   O - W / 2 * xs - 0.25 * ys])
    ax.fill(fl[:, 0], fl[:, 1], color="tan")


def _draw_scene(ax, snap: Snapshot, scene: Scene, sc: CooperativeScenario, zoom: bool = False) -> None:
    """Both robots (vehicle, links), the segment and the stage with its slot."""
    for pts, col in ((snap.master, "C0"), (snap.slave, "C1")):
        ax.plot(pts[:, 0], pts[:, 1], "-o", color=col, ms=2 if zoom else 3, lw=1.2 if zoom else 2)
        ax.add_patch(plt.Rectangle((pts[0, 0] - 0.5, -0.3), 1.0, 0.3, color=col, alpha=0.3))
    c = snap.segment
    box = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1], [-1, -1]]) * [scene.w / 2, scene.L / 2]
    b = box @ rotation(c[2]).T + c[:2]
    ax.fill(b[:, 0], b[:, 1], color="0.4")
    _draw_stage(ax, scene, sc)
    ax.set_aspect("equal")
    if zoom:
        O = scene.mouth
        ax.set_xlim(O[0] - 0.09, O[0] + 0.09)
        ax.set_ylim(O[1] - 0.12, O[1] + 0.06)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.text(0.03, 0.03, "slot, 18 cm x 18 cm", transform=ax.transAxes, fontsize=7)
    else:
        ax.axhline(-0.3, color="k", lw=0.8)
        ax.set_xlim(-0.6, 3.1)
        ax.set_ylim(-0.35, 1.35)


def snapshots_figure(snapshots: Sequence[Snapshot], scene: Scene, sc: CooperativeScenario, axes=None):
    """2 x 2 panels (sized to the scene's 3.7 m x 1.7 m) with a zoom on the slot in each."""
    fig, axes = axes_or_new(axes, 2, 2, figsize=(11, 5.6), sharex=True, sharey=True, layout="constrained")
    for ax, snap in zip(axes.flat, snapshots):
        _draw_scene(ax, snap, scene, sc)
        ins = ax.inset_axes([0.69, 0.42, 0.30, 0.55])
        _draw_scene(ins, snap, scene, sc, zoom=True)
        ax.indicate_inset_zoom(ins, edgecolor="0.5")
        ax.set_title(f"{snap.label}, t = {snap.t:.1f} s", fontsize=9)
    for ax in axes[1]:
        ax.set_xlabel("x (m)")
    for ax in axes[:, 0]:
        ax.set_ylabel("y (m)")
    fig.suptitle("Fig. 14 analogue: master (left, blue) and slave (right, orange), with DDC", fontsize=10)
    return fig


def _runs(res: InsertionComparison) -> tuple[tuple[CooperativeRun, str, str], ...]:
    return ((res.with_ddc, "-", "with DDC"), (res.without_ddc, "--", "without DDC"))


def endpoints_figure(res: InsertionComparison, load_per_robot_n: float, axes=None):
    """Endpoint positions [m] and the forces each robot exerts on the segment [N] (half the segment's weight dotted)."""
    fig, ax = axes_or_new(axes, 2, 2, figsize=(12, 6.4), sharex=True, layout="constrained")
    for r, ls, lab in _runs(res):
        for row, key, who in ((0, "tipA", "master"), (1, "tipB", "slave")):
            ax[row, 0].plot(r.t, r.y[key][:, 0], ls, label=f"{who} x, {lab}")
            ax[row, 0].plot(r.t, r.y[key][:, 1], ls, label=f"{who} y, {lab}")
            w = r.y["wA" if row == 0 else "wB"]
            ax[row, 1].plot(r.t, -w[:, 0], ls, label=f"F_x, {lab}")
            ax[row, 1].plot(r.t, -w[:, 1], ls, label=f"F_y, {lab}")
    for row in (0, 1):
        ax[row, 1].axhline(load_per_robot_n, color="k", lw=0.6, ls=":")
        ax[row, 0].set_ylabel("endpoint (m)")
        ax[row, 1].set_ylabel("force carried (N)")
        for c in (0, 1):
            ax[row, c].legend(fontsize=7)
    ax[0, 0].set_title("master endpoint (world)")
    ax[0, 1].set_title(f"master: force it exerts on the segment\n(half the weight: {load_per_robot_n:.3g} N, dotted)")
    ax[1, 0].set_title("slave endpoint (world)")
    ax[1, 1].set_title("slave: force it exerts on the segment")
    ax[1, 0].set_xlabel("t (s)")
    ax[1, 1].set_xlabel("t (s)")
    fig.suptitle("Fig. 15 analogue: endpoint positions and forces of master and slave", fontsize=10)
    return fig


def segment_figure(res: InsertionComparison, target_height_m: float, insertion_angle_deg: float, axes=None):
    """Master endpoint height [m], segment orientation [deg] and the largest contact force [N]."""
    fig, ax = axes_or_new(axes, 1, 3, figsize=(12, 3.8), layout="constrained")
    for r, ls, lab in _runs(res):
        ax[0].plot(r.t, r.y["tipA"][:, 1], ls, label=lab)
        ax[1].plot(r.t, np.degrees(r.y["seg"][:, 2]) + 90, ls, label=lab)
        ax[2].plot(r.t, r.y["fmax"][:, 0], ls, label=lab)
    ax[0].axhline(target_height_m, color="k", lw=0.6, ls=":")
    ax[1].axhline(insertion_angle_deg, color="k", lw=0.6, ls=":")
    ax[0].set_title(f"master endpoint y (m); target {target_height_m:g} m")
    ax[1].set_title(f"segment orientation (deg); target {insertion_angle_deg:g}")
    ax[2].set_title("largest contact force (N)")
    for x in ax:
        x.set_xlabel("t (s)")
        x.legend(fontsize=7)
    fig.suptitle("Fig. 16 analogue: segment position and orientation during insertion", fontsize=10)
    return fig
