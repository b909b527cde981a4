"""Closed loops with and without DDC against a hand-derived transfer matrix, and the acceptance ratios."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

import linmodel
from design.loops.closed_loop import closed_loop, default_blocks, joint_loop
from design.loops.frequency import frequency_gain, continuous_joint_margins
from design.blocks.sensors import SensorModel

F_HZ = np.array([0.06, 0.5, 1.0, 7.0, 100.0])


@pytest.fixture(scope="module")
def robot():
    return linmodel.paper_robot()


@pytest.fixture(scope="module")
def lin(robot):
    dyn = linmodel.derive(robot)
    return linmodel.linearise(dyn, dyn.rest_state())


def _S(bw, delay, order, s):
    num, den = ct.pade(delay, order)
    return 1 / (s / (2 * np.pi * bw) + 1) * np.polyval(num, s) / np.polyval(den, s)


def hand_response(robot, lin, lin_model, sensors: SensorModel, with_ddc: bool, s):
    """(errors x 3 inputs x freqs) from H_M s^2 theta = tau - F_v s^2 d - dG theta - Gv thv, tau = PID + G + DDC."""
    c = robot.controller
    kp, ki, kd, tf = (np.diag(c.kp), np.diag(c.ki), np.diag(c.kd), c.derivative_filter_s)
    out = np.zeros((4, 3, s.size), complex)
    for k, sk in enumerate(s):
        if sensors.ideal:
            Sa = Sg = 1.0
        else:
            Sa = _S(sensors.accel_bandwidth_hz, sensors.delay_s, sensors.pade_order, sk)
            Sg = _S(sensors.gyro_bandwidth_hz, sensors.delay_s, sensors.pade_order, sk)
        M = lin.H_M * sk**2 + kp + ki / sk + kd * sk / (tf * sk + 1)
        Sdd = Sg
        if not sensors.ideal and sensors.thv_ddot_estimator == "tracking":
            # the tracking filter (1 + a s) / (1 + s / w)^3, a = 3 / w + delay + 1 / (2 pi f_gyro)
            we = 2 * np.pi * sensors.estimator_bandwidth_hz
            a = 3 / we + sensors.delay_s + 1 / (2 * np.pi * sensors.gyro_bandwidth_hz)
            Sdd = Sg * (1 + a * sk) / (1 + sk / we) ** 3
        Sdiag = np.array([Sa, Sa, Sdd])
        torque = -lin.F_v * sk**2                       # per unit x_v, y_v, theta_v
        # Gravity compensation sees the attitude advanced by T_lat with the measured rate.
        torque[:, 2] -= lin.gravity_vehicle[:, 2] * (1 - Sg * (1 + sensors.attitude_latency_s * sk))
        if with_ddc:
            torque += lin_model.F_v * Sdiag * sk**2
        theta = np.linalg.solve(M, torque)
        out[:2, :, k] = lin.tip_vehicle_jacobian[:, 3:] @ theta
        out[2:, :, k] = lin.tip_world_jacobian[:, :3] + lin.tip_world_jacobian[:, 3:] @ theta
    return out


@pytest.mark.parametrize("ideal", [True, False])
@pytest.mark.parametrize("with_ddc", [False, True])
def test_interconnection_equals_hand_transfer(robot, lin, ideal, with_ddc):
    blocks = default_blocks(robot, linearisation=lin, ideal_sensors=ideal)
    cl = closed_loop(blocks, with_ddc)
    ref = hand_response(robot, lin, lin, blocks.sensor_model, with_ddc, 2j * np.pi * F_HZ)
    G = cl.response(F_HZ)[:4]
    assert np.abs(G - ref).max() < 1e-11 * np.abs(ref).max()
    # The position-input realisation .ss: same response, to the conditioning of its A^2 B columns.
    Gss = frequency_gain(cl.ss, F_HZ)[:4]
    assert np.abs(Gss - ref).max() < 1e-7 * np.abs(ref).max()
    assert np.all(cl.ss.poles().real < 0)  # the loop is stable


def test_payload_mismatch_of_the_ddc_model(robot, lin):
    dyn6 = linmodel.derive(robot.with_payload(6.0))
    lin6 = linmodel.linearise(dyn6, lin.q_e)
    blocks = default_blocks(robot, linearisation=lin, ideal_sensors=True, model_payload=6.0)
    assert blocks.notes["model_payload"] == 6.0
    G = closed_loop(blocks, True).response(F_HZ)[:4]
    ref = hand_response(robot, lin, lin6, blocks.sensor_model, True, 2j * np.pi * F_HZ)
    assert np.abs(G - ref).max() < 1e-8 * np.abs(ref).max()
    assert np.abs(G[:2]).max() > 1e-4  # a 2 kg model error leaves a visible residual


RATIO_CASES = [(True, 0.5, "x_err_vehicle", 100), (True, 0.5, "y_err_vehicle", 100),
               (True, 1.0, "x_err_vehicle", 100), (True, 1.0, "y_err_vehicle", 100),
               (False, 0.5, "x_err_vehicle", 25),
               (False, 0.5, "y_err_vehicle", 25),
               (False, 1.0, "x_err_vehicle", 25), (False, 1.0, "y_err_vehicle", 25)]


@pytest.mark.parametrize("ideal,f_hz,output,factor", RATIO_CASES)
def test_ddc_suppression_acceptance(robot, lin, ideal, f_hz, output, factor):
    blocks = default_blocks(robot, linearisation=lin, ideal_sensors=ideal)
    o = ["x_err_vehicle", "y_err_vehicle"].index(output)
    g = [abs(closed_loop(blocks, w).response([f_hz])[o, 2, 0]) for w in (False, True)]
    assert g[0] >= factor * g[1], f"{output} at {f_hz} Hz: {g[0]:.4g} vs {g[1]:.4g} ({g[0] / g[1]:.3g}x)"


def test_attitude_prediction_is_what_lifts_x_at_half_a_hertz(robot, lin):
    """Without the attitude predictor the lagged attitude's gravity residual dominates: x falls to ~16x."""
    from dataclasses import replace
    raw = replace(robot, sensors=replace(robot.sensors, attitude_prediction=False))
    g = {}
    for name, r in (("raw", raw), ("predicted", robot)):
        blocks = default_blocks(r, linearisation=lin)
        g[name] = [abs(closed_loop(blocks, w).response([0.5])[0, 2, 0]) for w in (False, True)]
    # Gravity compensation uses the attitude with or without DDC, so both loops change a little.
    assert g["raw"][0] == pytest.approx(g["predicted"][0], rel=0.05)
    assert g["raw"][0] / g["raw"][1] < 25 < 100 < g["predicted"][0] / g["predicted"][1]


def test_names_survive_interconnection_and_blocks_swap(robot, lin):
    blocks = default_blocks(robot, linearisation=lin)
    cl = closed_loop(blocks, True)
    assert list(cl.ss.input_labels) == ["x_v", "y_v", "theta_v"]
    assert list(cl.ss.output_labels)[:4] == ["x_err_vehicle", "y_err_vehicle", "x_err_world", "y_err_world"]
    assert list(cl.ss.output_labels)[4:] == ["theta1", "theta2", "theta3"]
    assert any(s.startswith("plant") and s.endswith("theta1_dot") for s in cl.ss.state_labels)
    assert any("thv_ddot" in s for s in cl.ss.state_labels)  # the sensor's states
    # Indexing by name works on the result (python-control issue #902 loses names elsewhere).
    sub = cl.ss[["y_err_vehicle"], ["theta_v"]]
    assert list(sub.input_labels) == ["theta_v"] and list(sub.output_labels) == ["y_err_vehicle"]
    # Swap the DDC block for a user's zero feed-forward: the loop equals the one without DDC.
    zero = ct.ss(np.zeros((0, 0)), np.zeros((0, 6)), np.zeros((3, 0)), np.zeros((3, 6)), name="ddc",
                 inputs=list(blocks.ddc.input_labels), outputs=list(blocks.ddc.output_labels))
    G0 = frequency_gain(closed_loop(blocks.replace(ddc=zero), True).ss, F_HZ)
    G1 = frequency_gain(closed_loop(blocks, False).ss, F_HZ)
    assert np.allclose(G0, G1, rtol=1e-9, atol=1e-14)


def test_gravity_compensation_at_the_nominal_attitude_is_worse(robot, lin):
    g = {}
    for mode in ("measured", "nominal"):
        b = default_blocks(robot, linearisation=lin, ideal_sensors=True, gravity=mode)
        g[mode] = abs(closed_loop(b, True).response([0.1])[1, 2, 0])
    # Measured attitude: exact cancellation; nominal: the uncompensated dG/dtheta_v tilts the arm.
    assert g["measured"] < 1e-9 and g["nominal"] > 1e-2


def test_joint_margins_are_read_at_their_crossovers(robot, lin):
    blocks = default_blocks(robot, linearisation=lin)
    margins = continuous_joint_margins(blocks)
    assert [m["joint"] for m in margins] == ["theta1", "theta2", "theta3"]
    for j, m in enumerate(margins):
        L = joint_loop(blocks, j)
        if m["gain_crossover_hz"] is not None:
            Lw = frequency_gain(L, [m["gain_crossover_hz"]])[0, 0, 0]
            assert abs(abs(Lw) - 1) < 1e-6
            assert abs((180 + np.degrees(np.angle(Lw))) % 360 - m["phase_margin_deg"] % 360) < 1e-4
        if m["gain_margin"] is not None:
            Lw = frequency_gain(L, [m["phase_crossover_hz"]])[0, 0, 0]
            assert abs(Lw.imag) < 1e-6 * abs(Lw) and Lw.real < 0
            assert m["gain_margin"] == pytest.approx(1 / abs(Lw), rel=1e-6)
            assert m["gain_margin_db"] == pytest.approx(20 * np.log10(m["gain_margin"]))
