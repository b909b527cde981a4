"""Bode data of the closed loops with and without DDC, and the joint-loop margins.

One code path: :func:`bode_data` evaluates both closed loops once on one frequency grid
(a dense log grid merged with the requested frequencies); the ``ddc bode`` JSON
(:func:`bode_json`), its figure and the report all read that object.

Conventions (python-control 0.10 wrapped here once): ``frequency_response`` takes rad/s and
returns absolute magnitude and wrapped phase in radians; we store frequencies in Hz,
gains as absolute SI ratios (m/rad from ``theta_v``, m/m from ``x_v``, ``y_v``) and phase
in degrees. ``stability_margins`` is SISO: one joint loop at a time (:func:`continuous_joint_margins`);
gain margins as ratio and dB, ``None`` where there is no phase crossover (infinite).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import control as ct
import numpy as np

import linmodel
from linmodel.linearise import ERRORS, VEHICLE, joint_names

from .closed_loop import Blocks, ClosedLoop, closed_loop, default_blocks, joint_loop
from .disk_margins import disk_margin_summary, joint_loops_broken

__all__ = ["TABLE2_HZ", "BodeData", "bode_data", "bode_json", "continuous_joint_margins", "frequency_gain",
           "margin_summary"]

#: Table 2's base-oscillation frequencies [Hz] (periods 17, 10, 2, 1, 0.01 s).
TABLE2_HZ = (0.06, 0.1, 0.5, 1.0, 100.0)


def frequency_gain(sys: ct.StateSpace, frequencies_hz: Sequence[float]) -> np.ndarray:
    """Complex response of ``sys`` at frequencies in Hz, shape (outputs, inputs, freqs)."""
    w = 2 * np.pi * np.asarray(frequencies_hz, dtype=float)
    return np.asarray(sys.frequency_response(w).complex).reshape(sys.noutputs, sys.ninputs, w.size)


@dataclass(frozen=True)
class BodeData:
    """Both closed loops' responses on one grid.

    ``response[key]`` (key ``"without_ddc"`` / ``"with_ddc"``) is complex, shape
    (len(outputs), len(inputs), len(frequencies_hz)); ``marked`` the indices of the
    requested frequencies in ``frequencies_hz``.
    """

    frequencies_hz: np.ndarray
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    response: dict[str, np.ndarray]
    requested_hz: tuple[float, ...]
    marked: tuple[int, ...]
    margins: list[dict[str, Any]]
    blocks: Blocks
    loops: dict[str, ClosedLoop]
    #: Disk margins of the continuous loop broken at the plant input and at its output
    #: (:func:`design.loops.disk_margins.disk_margin_summary`).
    disk_margins: list[dict[str, Any]] | None = None

    def gain(self, key: str, output: str, input: str) -> np.ndarray:
        """Absolute gain [m/rad or m/m] over ``frequencies_hz``."""
        return np.abs(self.response[key][self.outputs.index(output), self.inputs.index(input)])

    def phase_deg(self, key: str, output: str, input: str) -> np.ndarray:
        """Unwrapped phase [deg] over ``frequencies_hz``."""
        return np.degrees(np.unwrap(np.angle(self.response[key][self.outputs.index(output),
                                                                 self.inputs.index(input)])))

    def rows(self) -> list[dict[str, Any]]:
        """One row per requested frequency, input and output (the ``ddc bode --json`` rows)."""
        out = []
        for i, inp in enumerate(self.inputs):
            for o, outp in enumerate(self.outputs):
                g0, g1 = self.gain("without_ddc", outp, inp), self.gain("with_ddc", outp, inp)
                for n, (f, k) in enumerate(zip(self.requested_hz, self.marked)):
                    out.append((n, i, o, {"frequency_hz": float(f), "input": inp, "output": outp,
                                          "gain_without_ddc": float(g0[k]),
                                          "gain_with_ddc": float(g1[k])}))
        return [r for *_, r in sorted(out, key=lambda t: t[:3])]

    def suppression(self, output: str, input: str) -> np.ndarray:
        """Gain without DDC / gain with DDC over ``frequencies_hz`` (inf where with-DDC is 0)."""
        with np.errstate(divide="ignore"):
            return self.gain("without_ddc", output, input) / self.gain("with_ddc", output, input)


def continuous_joint_margins(blocks: Blocks) -> list[dict[str, Any]]:
    """Gain and phase margins of each joint loop (``control.stability_margins``, loop at a time).

    Each loop is broken at the plant's torque input with the other loops closed
    (:func:`design.loops.closed_loop.joint_loop`). Keys: ``joint``, ``gain_margin`` (ratio),
    ``gain_margin_db``, ``phase_margin_deg``, ``phase_crossover_hz`` (where the gain
    margin is read), ``gain_crossover_hz`` (where the phase margin is read),
    ``stability_margin`` (min |1 + L|), ``open_loop_unstable_poles``. ``None`` = infinite /
    no crossover. Phase crossovers where ``|L| < 1e-6`` (a margin above 120 dB, typically a
    numerical crossing of the -180 deg asymptote far above the loop's bandwidth) count as
    none. Of several crossovers the margin closest to 1 (0 dB) is reported. A gain margin
    below 1 belongs to a loop that is open-loop unstable (here: gravity's negative stiffness
    on a joint whose gravity compensation is broken with the loop): the loop tolerates a
    gain *reduction* down to that ratio.
    """
    out = []
    for j, name in enumerate(joint_names(blocks.n)):
        L = joint_loop(blocks, j)
        try:
            # python-control reads a continuous loop's margins from its transfer function's
            # polynomials, which overflow far above the crossovers on long arms (an 8-link arm's
            # loops) or give NaN (a stiff suspension with a soft arm): there the margins are read
            # on the frequency grid instead, by the same rules (design.sweep.margins; on the 8-link
            # arm the two agree to 1e-9, without the warnings)
            with np.errstate(over="raise", invalid="raise"):
                gm, pm, sm, wpc, wgc, wms = (np.atleast_1d(np.asarray(x, dtype=float))
                                             for x in ct.stability_margins(L, returnall=True))
        except FloatingPointError:
            from ..sweep.margins import batch_margins
            A, B, C, D = (np.asarray(m, dtype=float)[None] for m in (L.A, L.B, L.C, L.D))
            out.append(batch_margins([(A, B, C, D)], [name])[0][0])
            continue
        out.append(margin_summary(name, gm, pm, sm, wpc, wgc, int(np.sum(L.poles().real > 1e-9))))
    return out


def margin_summary(name: str, gm: np.ndarray, pm: np.ndarray, sm: np.ndarray, wpc: np.ndarray,
                   wgc: np.ndarray, unstable: int) -> dict[str, Any]:
    """One joint loop's margins chosen among all its crossovers (``control.stability_margins``'s
    ``returnall`` arrays, or the sweep's batched equivalents): the gain margin closest to 1 in
    log (finite, in (0, 1e6)), the phase margin smallest in magnitude, the smallest stability
    margin; crossovers in Hz; ``None`` where a loop has none."""
    keep = np.isfinite(gm) & (gm > 0) & (gm < 1e6)
    gm_f = wpc_f = None
    if keep.any():
        k = int(np.argmin(np.abs(np.log(gm[keep]))))
        gm_f, wpc_f = float(gm[keep][k]), float(wpc[keep][k])
    pm_f = wgc_f = None
    if np.isfinite(pm).any():
        k = int(np.nanargmin(np.where(np.isfinite(pm), np.abs(pm), np.inf)))
        pm_f, wgc_f = float(pm[k]), float(wgc[k])
    sm_f = float(np.min(sm)) if sm.size and np.isfinite(sm).any() else None
    return {"joint": name, "gain_margin": gm_f,
            "gain_margin_db": None if gm_f is None else 20 * math.log10(gm_f),
            "phase_margin_deg": pm_f,
            "phase_crossover_hz": None if wpc_f is None else wpc_f / (2 * np.pi),
            "gain_crossover_hz": None if wgc_f is None else wgc_f / (2 * np.pi),
            "stability_margin": sm_f, "open_loop_unstable_poles": unstable}


def bode_data(robot: linmodel.Robot, frequencies_hz: Sequence[float] | None = None, *,
              dense: int = 300, band_hz: tuple[float, float] = (0.01, 300.0),
              blocks: Blocks | None = None, **block_kwargs: Any) -> BodeData:
    """Responses from ``x_v, y_v, theta_v`` to the end-effector errors, with and without DDC.

    Parameters
    ----------
    frequencies_hz : the frequencies to report (default :data:`TABLE2_HZ`), > 0.
    dense : points of the log grid over ``band_hz`` added for plotting (0: none).
    blocks : the loop's blocks (default :func:`design.loops.closed_loop.default_blocks`
        with ``block_kwargs``, e.g. ``ideal_sensors=True``, ``model_payload=6.0``).
    """
    req = tuple(float(f) for f in (TABLE2_HZ if frequencies_hz is None else frequencies_hz))
    if not req or any(not (f > 0 and math.isfinite(f)) for f in req):
        raise ValueError(f"frequencies must be finite and > 0 Hz (got {list(req)})")
    blocks = blocks or default_blocks(robot, **block_kwargs)
    loops = {"without_ddc": closed_loop(blocks, False), "with_ddc": closed_loop(blocks, True)}
    grid = np.geomspace(*band_hz, dense) if dense > 0 else np.zeros(0)
    freqs = np.unique(np.concatenate([grid, req]))
    marked = tuple(int(np.searchsorted(freqs, f)) for f in req)
    outputs, inputs = tuple(ERRORS), tuple(VEHICLE)
    response = {}
    rows = [list(cl_out).index(o) for cl_out in [loops["with_ddc"].ss.output_labels] for o in outputs]
    for key, cl in loops.items():
        response[key] = cl.response(freqs)[rows]
    return BodeData(frequencies_hz=freqs, inputs=inputs, outputs=outputs, response=response,
                    requested_hz=req, marked=marked, margins=continuous_joint_margins(blocks),
                    blocks=blocks, loops=loops,
                    disk_margins=[disk_margin_summary(joint_loops_broken(blocks, at)) for at in ("input", "output")])


def bode_json(data: BodeData) -> dict[str, Any]:
    """``{"rows": [...], "margins": [...], "disk_margins": [...]}``: the ``ddc bode --json`` document."""
    return {"rows": data.rows(), "margins": data.margins, "disk_margins": data.disk_margins}
