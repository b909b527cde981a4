"""The ``linear`` analysis of a sweep for a batch of robots: Bode gains with and without DDC, margins.

The numbers of ``ddc bode`` (:func:`design.loops.bode_data`: the gains from the vehicle motion to
the end-effector errors at the requested frequencies, and
:func:`design.loops.continuous_joint_margins`) for many robots at once: one parametric arm
linearisation (:mod:`linmodel.parametric`, Eqs. 8-14) mapped over the batch, the loops of
:mod:`design.sweep.batch_loops`, the margins of :mod:`design.sweep.margins`. Each robot gets a
flat row of columns (gains in SI: m/rad from ``theta_v``, m/m from ``x_v``, ``y_v``):

- ``gain_<input>_<output>_<f>hz`` and ``gain_ddc_<input>_<output>_<f>hz``: without / with DDC;
- ``suppression_<input>_<output>_<f>hz``: their ratio;
- ``<joint>_gain_margin_db``, ``<joint>_phase_margin_deg``, ``<joint>_stability_margin``,
  ``<joint>_unstable_poles``; ``min_stability_margin`` over the joints;
- ``closed_loop_stable``: every pole of the closed loop with DDC in the open left half-plane.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

import linmodel
from linmodel.linearise import ERRORS, VEHICLE, joint_names
from linmodel.parametric import parametric_model

from .batch_loops import batch_loops, motion_response
from .margins import batch_margins

__all__ = ["linear_rows", "frequency_label"]


def frequency_label(f: float) -> str:
    """``0.5`` -> ``"0.5hz"`` (a column-name part)."""
    return f"{f:g}hz"


def linear_rows(robots: Sequence[linmodel.Robot], frequencies_hz: Sequence[float],
                inputs: Sequence[str] = ("theta_v",),
                outputs: Sequence[str] = ("x_err_vehicle", "y_err_vehicle")) -> list[dict[str, Any]]:
    """One row per robot (module docstring); the robots must share their number of links."""
    n = robots[0].n
    model = parametric_model(n)
    P = np.stack([model.parameters(r) for r in robots])
    loops = batch_loops(list(robots), model.arm_batch(P))
    response = {key: np.abs(motion_response(m, frequencies_hz)) for key, m in loops.motion.items()}
    margins = batch_margins(loops.joint, joint_names(n))
    poles = np.linalg.eigvals(loops.motion["with_ddc"][0])
    stable = np.all(poles.real < 0, axis=1)
    rows = []
    for k in range(len(robots)):
        row: dict[str, Any] = {}
        for inp in inputs:
            i = VEHICLE.index(inp)
            for out in outputs:
                o = ERRORS.index(out)
                for f_i, f in enumerate(frequencies_hz):
                    tag = f"{inp}_{out}_{frequency_label(f)}"
                    g0 = float(response["without_ddc"][k, o, i, f_i])
                    g1 = float(response["with_ddc"][k, o, i, f_i])
                    row[f"gain_{tag}"] = g0
                    row[f"gain_ddc_{tag}"] = g1
                    row[f"suppression_{tag}"] = g0 / g1 if g1 > 0 else float("inf")
        sms = []
        for m in margins[k]:
            j = m["joint"]
            row[f"{j}_gain_margin_db"] = m["gain_margin_db"]
            row[f"{j}_phase_margin_deg"] = m["phase_margin_deg"]
            row[f"{j}_stability_margin"] = m["stability_margin"]
            row[f"{j}_unstable_poles"] = m["open_loop_unstable_poles"]
            if m["stability_margin"] is not None:
                sms.append(m["stability_margin"])
        row["min_stability_margin"] = min(sms) if sms else None
        row["closed_loop_stable"] = bool(stable[k])
        rows.append(row)
    return rows
