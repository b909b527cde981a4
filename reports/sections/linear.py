"""Report section: the linear model (Eqs. 8-14), the closed loops with and without DDC, Bode, margins."""

from __future__ import annotations

import numpy as np

from reports import paper

ORDER = 30
TITLE = "Linear model, DDC closed loops and Bode responses (Eqs. 8-16, Table 2)"


def _bode(ctx):
    from design.loops.frequency import bode_data
    if "bode_default" not in ctx.cache:
        ctx.cache["bode_default"] = bode_data(ctx.robot, dense=200)
    return ctx.cache["bode_default"]


def build(ctx) -> str:
    from design.loops.frequency import bode_data
    from linmodel.linearise import joint_names, joint_rate_names

    from ..figures_bode import bode_figure

    data = _bode(ctx)
    lin = data.blocks.linearisation
    sm = data.blocks.sensor_model
    ideal = bode_data(ctx.robot, [0.5, 1.0], dense=0, linearisation=lin, ideal_sensors=True)
    n = lin.n
    xs = joint_names(n) + joint_rate_names(n)
    us = [f"tau{i + 1}" for i in range(n)]
    q = np.degrees(lin.q_e[3:])
    parts = [
        f"<p>Operating point (the nominal pose of the robot file): vehicle at rest, joints "
        f"{', '.join(f'{v:.1f}' for v in q)} deg. Deviation coordinates, SI units.</p>",
        "<p>Eq. 14 (computed torque, x = [theta, theta_dot], u = computed torque):</p>",
        "<p>A =</p>" + ctx.matrix(lin.A, xs, col_labels=xs),
        "<p>B =</p>" + ctx.matrix(lin.B, xs, col_labels=us),
        "<p>C =</p>" + ctx.matrix(lin.C, joint_names(n), col_labels=xs),
        "<p>D =</p>" + ctx.matrix(lin.D, joint_names(n), col_labels=us),
        "<p>Eq. 10 partitions: F_v = H[3:, :3] (columns x_v, y_v, theta_v), the DDC's inertial "
        "feed-forward; f_v = C[3:, :3] is zero at rest, so the linear DDC is F_v(q_e) d_ddot:</p>",
        ctx.matrix(lin.F_v, joint_names(n), col_labels=["x_v", "y_v", "theta_v"]),
        "<p>Gravity stiffness dG_arm/dq (the joint part is cancelled by gravity compensation from "
        "the measured joint angles; the theta_v column by the measured attitude):</p>",
        ctx.matrix(np.hstack([lin.gravity_vehicle[:, 2:], lin.gravity_joints]), joint_names(n),
                   col_labels=["theta_v"] + joint_names(n)),
        f"<p>Sensors feeding DDC and gravity compensation: {ctx.esc(sm.describe())}. Joint encoders "
        "are ideal in the linear model (quantisation and noise belong to the time-domain work).</p>",
    ]
    parts.append(ctx.figure(bode_figure(data), "Bode magnitude and phase with and without DDC"))

    rows = []
    for f, k in zip(data.requested_hz, data.marked):
        ref = next((r for r in paper.TABLE2 if r["frequency_hz"] == f), None)
        for out, key in (("x_err_vehicle", "x_mm"), ("y_err_vehicle", "y_mm")):
            g0 = data.gain("without_ddc", out, "theta_v")[k]
            g1 = data.gain("with_ddc", out, "theta_v")[k]
            pr = ""
            if ref and ref["with_ddc"][key]:
                pr = f"{ref['without_ddc'][key] / ref['with_ddc'][key]:.0f}x"
            rows.append([f, out, g0, g1, g0 / g1 if g1 > 0 else float("inf"), pr])
    parts.append(ctx.table(["f [Hz]", "output", "without DDC [m/rad]", "with DDC [m/rad]",
                            "suppression", "paper (Table 2 amplitudes)"], rows,
                           caption=f"From theta_v, default sensors ({sm.describe()})"))
    irows = []
    for f, k in zip(ideal.requested_hz, ideal.marked):
        for out in ("x_err_vehicle", "y_err_vehicle"):
            g0, g1 = ideal.gain("without_ddc", out, "theta_v")[k], ideal.gain("with_ddc", out, "theta_v")[k]
            irows.append([f, out, g0, g1, "exact cancellation" if g1 < 1e-12 * g0 else f"{g0 / g1:.3g}"])
    parts.append(ctx.table(["f [Hz]", "output", "without DDC [m/rad]", "with DDC [m/rad]", "suppression"],
                           irows, caption="From theta_v, ideal sensors, exact DDC model"))
    mrows = [[m["joint"], m["gain_margin"], m["gain_margin_db"], m["phase_margin_deg"],
              m["phase_crossover_hz"], m["gain_crossover_hz"], m["stability_margin"],
              m["open_loop_unstable_poles"]] for m in data.margins]
    parts.append(ctx.table(["loop", "gain margin (ratio)", "gain margin [dB]", "phase margin [deg]",
                            "phase crossover [Hz]", "gain crossover [Hz]", "min |1 + L|",
                            "open-loop RHP poles"], mrows,
                           caption="Joint loops, one at a time (others closed), continuous time, broken at the "
                                   "plant's torque input (so the joint's gravity compensation is opened with it: "
                                   "an open-loop unstable loop, gain margin < 1 = tolerated gain reduction); "
                                   "control.stability_margins; empty = no crossover (infinite margin). The "
                                   "certificate's sampled margins open the loop at the PID output instead "
                                   "(gravity compensation closed) and so read differently."))
    from design.loops.closed_loop import closed_loop
    from design.blocks.sensors import sensor_block
    from dataclasses import replace as _replace
    raw_sm = _replace(sm, attitude_prediction=False)
    swapped = data.blocks.replace(sensors=sensor_block(raw_sm))
    g0, g1 = (np.abs(closed_loop(swapped, w).response([0.5, 1.0])[:2, 2]) for w in (False, True))
    raw = g0 / g1
    x05 = data.suppression("x_err_vehicle", "theta_v")[data.marked[data.requested_hz.index(0.5)]] \
        if 0.5 in data.requested_hz else float("nan")
    f100 = data.suppression("y_err_vehicle", "theta_v")[data.marked[-1]]
    tot = (1 / (2 * np.pi * sm.gyro_bandwidth_hz) + sm.delay_s) if not sm.ideal else 0.0
    parts.append(
        "<p><b>How far DDC suppresses, and why it falls off.</b> With ideal sensors and the exact model "
        "the feed-forward F_v d_ddot cancels the vehicle's inertial torque on the arm exactly and gravity "
        "compensation from the measured attitude cancels the gravity change, so the vehicle-frame error "
        "vanishes (up to rounding). With real sensors the residual torque is the disturbance times "
        "1 - LP(jw) exp(-jwT), about w (tau_LP + T) at low frequency "
        f"(tau_LP + T = {tot * 1e3:.2f} ms: about {1 / (2 * np.pi * 0.5 * tot) if tot else float('inf'):.0f}x "
        f"at 0.5 Hz, {1 / (2 * np.pi * tot) if tot else float('inf'):.0f}x at 1 Hz). "
        "Towards 100 Hz the low-pass and the delay lag the measurement by tens of degrees "
        "(26.6 deg + 36 deg at 100 Hz for 200 Hz and 1 ms), 1 - LP exp(-jwT) approaches 1 and DDC no "
        f"longer helps ({f100:.2f}x on y at {data.requested_hz[-1]:g} Hz). There the arm barely moves "
        "anyway: its inertia holds the tip still in the world, so the vehicle-frame error is the "
        "vehicle's own motion at the tip's lever arm, and DDC (which would make the arm follow the "
        "vehicle) raises the world-frame error instead. "
        f"The x error at 0.5 Hz is suppressed {x05:.0f}x. At this pose the x response without DDC "
        "has an anti-resonance near 0.5 Hz (a small gain to divide by), so x is the sensitive axis: "
        "without the attitude predictor (sensors.attitude_prediction = false, the attitude only "
        "low-passed and delayed) the lagged attitude's gravity residual, which does not share that "
        "zero, dominates and the suppression falls to "
        f"x {raw[0, 0]:.0f}x / y {raw[1, 0]:.0f}x at 0.5 Hz and x {raw[0, 1]:.0f}x / y {raw[1, 1]:.0f}x "
        f"at 1 Hz (computed now). The predictor advances the attitude by "
        f"{sm.attitude_latency_s * 1e3:.2f} ms with the gyro rate, leaving a second-order residual. "
        "The nominal pose stays the documented default (45, -45, -45 deg): the paper gives none. "
        "Joint 1's loop has a thin phase margin with the Table 1 gains on "
        "this 8 kg payload: the lightly damped mode near 0.25 Hz visible in the Bode plot. The paper reports 26-30x on both axes; its pose, "
        "sensor bandwidths and delays are not given.</p>"
        "<p class='how'>Linearisation: exact CasADi Jacobians of linmodel.derive's functions "
        "(<code>linmodel.linearise</code>), checked against Pinocchio (F_v, H_M, f_v, h_M, gravity "
        "stiffness) and against the nonlinear equations integrated with SciPy. Closed loops: "
        "<code>control.interconnect</code> of the named blocks plant, sensors (first-order low-pass, "
        "Pade order-3 delay), controller (PID with derivative on the measurement, roll-off "
        f"{ctx.robot.controller.derivative_filter_s * 1e3:g} ms, gravity compensation) and DDC "
        "(<code>design.closed_loop</code>); the response to a vehicle position is G_p + s G_v + s^2 G_a "
        "of the position, rate and acceleration channels. Checked against a hand-derived transfer "
        "matrix. Gains in m/rad (from theta_v) and m/m (from x_v, y_v); the same numbers as "
        "<code>ddc bode --json</code>.</p>")
    return "".join(parts)
