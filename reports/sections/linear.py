"""Report section: the linear model (Eqs. 8-14), the closed loops with and without DDC, Bode, margins."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import linmodel
from design.loops.frequency import BodeData, bode_data
from design.loops.suppression import SuppressionStudy, suppression_study
from linmodel.linearise import joint_names, joint_rate_names

from .. import paper
from ..figures import png_data_uri
from ..figures.bode import bode_figure
from ..templating import render as _render

ORDER = 30
TITLE = "Linear model, DDC closed loops and Bode responses (Eqs. 8-16, Table 2)"

#: Frequencies of the ideal-sensor and no-predictor comparisons [Hz].
STUDY_HZ = (0.5, 1.0)


@dataclass(frozen=True)
class GainRow:
    """|error / theta_v| [m/rad] at one frequency, without and with DDC; Table 2's reduction there."""

    frequency_hz: float
    output: str
    without_ddc: float
    with_ddc: float
    paper_reduction: float | None = None

    @property
    def suppression(self) -> float:
        return self.without_ddc / self.with_ddc if self.with_ddc > 0 else float("inf")

    @property
    def exact(self) -> bool:
        """With DDC zero to rounding (ideal sensors, exact model)."""
        return self.with_ddc < 1e-12 * self.without_ddc


@dataclass(frozen=True)
class LinearSection:
    """Eq. 14's matrices, Eq. 10's F_v, the Bode data and DDC's suppression study at the nominal pose."""

    bode: BodeData
    study: SuppressionStudy
    is_paper_robot: bool
    joints_rad: tuple[float, ...]
    state_names: tuple[str, ...]
    joint_names: tuple[str, ...]
    torque_names: tuple[str, ...]
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    F_v: np.ndarray
    gravity_stiffness: np.ndarray       # columns theta_v, theta1..n
    sensors: str                        # the sensor model, described
    rows: tuple[GainRow, ...]           # default sensors, requested frequencies
    ideal_rows: tuple[GainRow, ...]     # ideal sensors, STUDY_HZ
    x_suppression_half_hz: float        # x from theta_v at 0.5 Hz (nan if not requested)
    y_suppression_high: float           # y from theta_v at the highest requested frequency
    derivative_filter_s: float
    paper_range: tuple[float, float]    # Table 2's reductions at 0.5 and 1 Hz


def _gain_rows(data: BodeData, with_paper: bool) -> tuple[GainRow, ...]:
    rows = []
    for f, k in zip(data.requested_hz, data.marked):
        for out, axis in (("x_err_vehicle", "x"), ("y_err_vehicle", "y")):
            rows.append(GainRow(float(f), out, float(data.gain("without_ddc", out, "theta_v")[k]),
                                float(data.gain("with_ddc", out, "theta_v")[k]),
                                paper.table2_reduction(f, axis) if with_paper else None))
    return tuple(rows)


#: Bode points between the requested frequencies (``ddc report --quick``: QUICK_DENSE).
DENSE, QUICK_DENSE = 200, 80


def compute(robot: linmodel.Robot, bode: BodeData | None = None, quick: bool = False) -> LinearSection:
    data = bode or bode_data(robot, dense=QUICK_DENSE if quick else DENSE)
    lin = data.blocks.linearisation
    n = lin.n
    at = lambda out, f: (float(data.suppression(out, "theta_v")[data.marked[data.requested_hz.index(f)]])
                         if f in data.requested_hz else float("nan"))
    study = suppression_study(robot, data, STUDY_HZ)
    return LinearSection(
        bode=data, study=study, is_paper_robot=robot == linmodel.paper_robot(),
        joints_rad=tuple(float(v) for v in lin.q_e[3:]),
        state_names=tuple(joint_names(n) + joint_rate_names(n)), joint_names=tuple(joint_names(n)),
        torque_names=tuple(f"tau{i + 1}" for i in range(n)), A=lin.A, B=lin.B, C=lin.C, D=lin.D, F_v=lin.F_v,
        gravity_stiffness=np.hstack([lin.gravity_vehicle[:, 2:], lin.gravity_joints]),
        sensors=data.blocks.sensor_model.describe(), rows=_gain_rows(data, True),
        ideal_rows=_gain_rows(study.ideal, False), x_suppression_half_hz=at("x_err_vehicle", 0.5),
        y_suppression_high=float(data.suppression("y_err_vehicle", "theta_v")[data.marked[-1]]),
        derivative_filter_s=robot.controller.derivative_filter_s, paper_range=paper.table2_reduction_range())


def render(result: LinearSection) -> str:
    return _render("linear.html.j2", r=result, s=result.study,
                   bode_png=png_data_uri(bode_figure(result.bode)))
