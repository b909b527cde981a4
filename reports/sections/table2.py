"""Report section: Table 2 by nonlinear simulation, Fig. 13 time plots, DDC sensitivity, 100 Hz limits."""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from .. import paper

ORDER = 40
TITLE = "Time-domain simulation: Table 2 and Fig. 13 with and without DDC"

#: Sensitivity grid (reduced for the report's time budget; the CLI runs the same functions).
NOISE_SCALES = (0.0, 1.0, 3.0, 10.0, 30.0)
MASS_ERRORS = (-0.2, -0.1, 0.0, 0.1, 0.2)
SENS_HZ = 0.5


def _table2(ctx):
    from design.simulation.table2 import Table2Scenario, run_table2
    if "table2" not in ctx.cache:
        t0 = time.perf_counter()
        res = run_table2(ctx.robot, Table2Scenario(), keep={0.5, 0.06})
        ctx.cache["table2"] = res
        ctx.cache["table2_seconds"] = time.perf_counter() - t0
    return ctx.cache["table2"]


def _sensitivity(ctx, res):
    from design.simulation import SimulationOptions
    from design.simulation.table2 import run_case
    if "table2_sensitivity" in ctx.cache:
        return ctx.cache["table2_sensitivity"]
    r, sc = res.robot, res.scenario
    noise = [(s, run_case(r, sc, SENS_HZ, True, SimulationOptions(accel_noise=s))) for s in NOISE_SCALES]
    mass = [(e, run_case(r, sc, SENS_HZ, True, SimulationOptions(model_payload_kg=r.payload.mass * (1 + e))))
            for e in MASS_ERRORS]
    limits = {
        "unlimited": run_case(r, sc, 100.0, True, SimulationOptions(torque_limits=False)),
        "unlimited_ideal": run_case(r, sc, 100.0, True, SimulationOptions(torque_limits=False, ideal=True)),
    }
    out = {"noise": noise, "mass": mass, "limits": limits}
    ctx.cache["table2_sensitivity"] = out
    return out


def _mm(v: float) -> str:
    return f"{1e3 * v:.3g}"


def _paper(f, key, axis):
    ref = next((r for r in paper.TABLE2 if abs(r["frequency_hz"] - f) < 1e-9), None)
    if ref is None:
        return "-"
    v = ref[key][axis]
    return "* (sensor resolution)" if v is None else f"{v:g}"


def _fig13(res):
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex="row")
    for i, f in enumerate((0.5, 0.06)):
        row = next(r for r in res.rows if r.frequency_hz == f)
        for j, axis in enumerate(("x", "y")):
            ax = axes[i, j]
            for a, label, style in ((row.without_ddc, "without DDC", "-"), (row.with_ddc, "with DDC", "-")):
                sim = a.result
                err = sim.error if res.scenario.error_frame == "vehicle" else sim.error_world
                step = max(1, sim.t.size // 3000)     # plotted decimated (the amplitudes use every sample)
                ax.plot(sim.t[::step], 1e3 * err[::step, j], style, lw=0.8, label=label)
            pw = _paper(f, "without_ddc", f"{axis}_mm")
            if pw not in ("-",) and not pw.startswith("*"):
                for s in (1, -1):
                    ax.axhline(s * float(pw), color="k", ls=":", lw=0.8,
                               label="paper amplitude without DDC" if s == 1 else None)
            ax.set_title(f"{f:g} Hz: {axis} error ({res.scenario.error_frame} frame)")
            ax.set_ylabel("mm")
            ax.grid(True, alpha=0.3)
        axes[i, 0].legend(fontsize=7, loc="upper right")
    for ax in axes[1]:
        ax.set_xlabel("t [s]")
    fig.tight_layout()
    return fig


def _sens_fig(sens, res):
    import matplotlib.pyplot as plt
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.4))
    s = [v for v, _ in sens["noise"]]
    a1.plot(s, [1e3 * max(a.x, a.y) for _, a in sens["noise"]], "o-", label="amplitude (half peak-to-peak)")
    a1.plot(s, [1e3 * max(a.x_fundamental, a.y_fundamental) for _, a in sens["noise"]], "s--",
            label="fundamental (Fourier)")
    a1.set_xscale("symlog", linthresh=1.0)
    a1.set_xlabel("accelerometer noise / robot file's density")
    a1.set_ylabel("residual with DDC [mm]")
    a1.set_title(f"{SENS_HZ:g} Hz, residual vs accelerometer noise")
    a1.legend(fontsize=7)
    e = [100 * v for v, _ in sens["mass"]]
    a2.plot(e, [1e3 * max(a.x, a.y) for _, a in sens["mass"]], "o-", label="amplitude")
    a2.plot(e, [1e3 * max(a.x_fundamental, a.y_fundamental) for _, a in sens["mass"]], "s--", label="fundamental")
    a2.set_xlabel("payload-mass error in the DDC's model [%]")
    a2.set_title(f"{SENS_HZ:g} Hz, residual vs model error")
    a2.legend(fontsize=7)
    for ax in (a1, a2):
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return fig


def build(ctx) -> str:
    res = _table2(ctx)
    sens = _sensitivity(ctx, res)
    sc, r = res.scenario, res.robot
    rows = []
    for row in res.rows:
        f = row.frequency_hz
        a, b = row.without_ddc, row.with_ddc
        rows.append([f"{f:g}", _mm(a.x), _mm(a.y), _paper(f, "without_ddc", "x_mm"), _paper(f, "without_ddc", "y_mm"),
                     _mm(b.x), _mm(b.y), _paper(f, "with_ddc", "x_mm"), _paper(f, "with_ddc", "y_mm"),
                     f"{row.reduction:.3g}", f"{_mm(b.x_fundamental)} / {_mm(b.y_fundamental)}",
                     f"{100 * max(a.window_agreement, 0):.2g}% / {100 * b.window_agreement:.2g}%",
                     "/".join(f"{t:.0f}" for t in b.max_torque), f"{100 * b.saturated_fraction:.0f}%"])
    table = ctx.table(
        ["f (Hz)", "w/o DDC x (mm)", "w/o y", "paper w/o x", "paper w/o y", "DDC x (mm)", "DDC y", "paper DDC x",
         "paper DDC y", "ratio", "DDC fundamental x / y (mm)", "window change w/o / DDC",
         "max |tau| DDC (N m)", "DDC saturated"], rows,
        f"Table 2: end-effector error amplitude, {sc.error_frame} frame, roll {sc.roll_deg:g} deg, pitch "
        f"{sc.pitch_deg:g} deg, payload {sc.payload_kg:g} kg (ours beside the paper's)")
    lim = sens["limits"]
    r100 = next(x for x in res.rows if x.frequency_hz == 100.0) if any(x.frequency_hz == 100.0 for x in res.rows) else None
    w = 2 * math.pi * 100.0
    thdd = math.radians(sc.pitch_deg) * w ** 2
    delay = r.sensors.delay_s
    phase_deg = math.degrees(w * delay + math.atan(100.0 / r.sensors.gyro_bandwidth_hz) + w * r.controller.sample_rate_hz ** -1)
    ok = [row for row in res.rows if row.frequency_hz in (0.5, 1.0)]
    verdict = all(row.reduction >= 10 for row in ok)
    noise_rows = [[f"{s:g}", _mm(a.x), _mm(a.y), _mm(a.x_fundamental), _mm(a.y_fundamental)] for s, a in sens["noise"]]
    mass_rows = [[f"{100 * e:+.0f}", _mm(a.x), _mm(a.y), _mm(a.x_fundamental), _mm(a.y_fundamental)] for e, a in sens["mass"]]
    parts = [
        f"<p>Every number below is a nonlinear simulation of this run: the CasADi dynamics of "
        f"<code>linmodel.derive</code>, the vehicle motion prescribed, the joint controller of Eq. 16 with Table 1's "
        f"integral action sampled at {r.controller.sample_rate_hz:g} Hz with zero-order hold, gravity compensation at "
        f"the <em>{sc.gravity_attitude}</em> attitude, DDC from the same model, the robot file's sensors "
        f"(accelerometer and gyro noise, low-pass, {1e3 * delay:g} ms delay, {r.sensors.encoder_bits}-bit encoders) "
        f"and torque limits. RK4, {sc.substeps} steps per control period.</p>",
        f"<p><b>Reading of the paper's two angles</b> (the model is planar): {res.notes['reading']}. The error is the "
        f"{res.notes['error']}. With the error in the world frame instead (scenario key <code>error_frame</code>), "
        "a joint controller holding its set point cannot remove the vehicle's own rotation (2 deg times the reach).</p>",
        table,
        f"<p class='{'pass' if verdict else 'fail'}'>DDC reduces the steady-state amplitude "
        + ", ".join(f"{row.reduction:.0f}x at {row.frequency_hz:g} Hz" for row in ok)
        + f" (acceptance: at least 10x at 0.5 and 1 Hz; the paper reports about 26-30x).</p>",
        "<p><b>Steady state.</b> Table 1's integral gains put closed-loop poles at time constants of minutes, and a "
        "lightly damped joint mode near 0.25 Hz decays with a time constant near 10 s. Each run starts on the periodic "
        "steady state of the sampled loop linearised about rest (which removes every transient to first order in the "
        f"amplitude), runs {sc.settle_s:g} s, then measures two successive windows of whole periods (at least "
        f"{sc.window_s:g} s each); 'window change' is the relative change between them. The amplitude is half the "
        "peak-to-peak error in the last window after removing a linear trend; with DDC the residual is partly sensor "
        "noise, so its fundamental (Fourier) amplitude is shown too, and the noise-driven peaks differ between windows "
        "more than the deterministic part does.</p>",
        "<p><b>Why our numbers differ from the paper's.</b> The paper gives neither the nominal pose, the joint-1 mount, "
        "the link centres of mass, the sensor models nor how the two angles enter; we use the robot file's documented "
        "choices. Our undamped response without DDC has the arm's lightly damped mode near 0.25 Hz, so 0.5 Hz is close "
        "to resonance (large y error) while the paper's amplitudes grow monotonically to 1 Hz. Below 0.1 Hz the "
        "disturbance torques are tiny (accelerations scale with f^2) and our gravity compensation uses the measured "
        "attitude, so the error without DDC is mm-level; the paper's 5-6 mm floor suggests its gravity compensation "
        "did not follow the roll (set <code>gravity_attitude = \"nominal\"</code> to see that case). With DDC the residual "
        "at low frequency is the sensors': accelerometer noise, fed forward through F_v, excites the arm's lightly "
        "damped 0.25 Hz mode (sub-mm to mm of position noise; the angular acceleration is the differenced gyro "
        "through the latency-compensated tracking filter, sensors.thv_ddot_estimator, which keeps its noise "
        "off the torque limits), and the sensors' lag "
        "(low-pass, delay, sample-and-hold) leaves a residual growing with frequency.</p>",
        ctx.figure(_fig13(res), "Fig. 13: end-effector error with and without DDC at 0.5 and 0.06 Hz"),
        "<p>Fig. 13 (ours): the measured windows at 0.5 Hz (top) and 0.06 Hz (bottom), with and without DDC; dotted: the "
        "paper's Table 2 amplitude without DDC. With DDC at 0.06 Hz what remains is mostly the arm's lightly damped "
        "mode near 0.25 Hz, driven by the sensor noise through F_v (mostly the accelerometer's, partly the differentiated gyro's).</p>",
        f"<h3>Sensitivity of the residual with DDC ({SENS_HZ:g} Hz)</h3>",
        ctx.figure(_sens_fig(sens, res), "residual with DDC vs accelerometer noise and payload-mass error"),
        ctx.table(["accelerometer noise scale", "x (mm)", "y (mm)", "fundamental x", "fundamental y"], noise_rows,
                  f"Accelerometer noise density scaled from the robot file's {r.sensors.accel_noise_density:.3g} "
                  "m/s^2/sqrt(Hz) (gyro as in the file)"),
        ctx.table(["payload error in the DDC model (%)", "x (mm)", "y (mm)", "fundamental x", "fundamental y"], mass_rows,
                  f"DDC's model payload = {r.payload.mass:g} kg x (1 + error); the plant keeps {r.payload.mass:g} kg"),
        "<p>The residual grows about linearly with the size of the model error, of either sign (F_v is affine in "
        "the payload mass: an error e leaves e times the payload's share of the disturbance torque "
        "uncompensated). Accelerometer noise enters as a broadband torque F_v a_noise; the arm's lightly damped "
        "mode near 0.25 Hz picks it up, and in a window of one period that shows up even in the 0.5 Hz Fourier "
        "component. At the file's density it is comparable to the residual the sensors' lag leaves; from a few "
        "times that density on it dominates.</p>",
        "<h3>Honest limits at 100 Hz</h3>",
        f"<p>At 100 Hz the prescribed pitch alone is an angular acceleration of {thdd:,.0f} rad/s^2; DDC asks for peak "
        f"torques of {', '.join(f'{t:,.0f}' for t in lim['unlimited'].max_torque)} N m (joints 1-{r.n}) against limits of "
        f"{', '.join(f'{t:g}' for t in (r.actuators.torque_limit or ()))} N m: the demand grows with f^2 and "
        + (f"with the limits DDC saturates {100 * r100.with_ddc.saturated_fraction:.0f}% of the time and the arm is "
           f"no longer held (amplitude {_mm(max(r100.with_ddc.x, r100.with_ddc.y))} mm, far worse than without DDC, "
           f"{_mm(max(r100.without_ddc.x, r100.without_ddc.y))} mm). " if r100 else "")
        + f"Even without limits the sensors' lag (delay, low-pass and the sample-and-hold, about {phase_deg:.0f} deg of "
        f"phase at 100 Hz) leaves {_mm(max(lim['unlimited'].x, lim['unlimited'].y))} mm, and with ideal sensors the "
        f"1 kHz sample-and-hold alone leaves {_mm(max(lim['unlimited_ideal'].x, lim['unlimited_ideal'].y))} mm. "
        "Without DDC the arm barely follows a 100 Hz rotation (its inertia filters it), so the error relative to the "
        "vehicle is the vehicle's rotation times the reach. Beyond the numbers the model stops being credible here: a "
        "prescribed 100 Hz, 2 deg rotation of a vehicle whose suspension modes are near 13-25 Hz, rigid links and "
        "ideal torque sources with no bandwidth, and 10 control samples per period. The paper's 100 Hz row (2 mm "
        "without DDC, 0.6 mm with) is not reproducible with these assumptions.</p>",
        "<p class='how'>Simulation: <code>design.simulation</code> (one CasADi Function per control period, RK4 sub-steps "
        "plus the controller update, run with <code>mapaccum</code>, jit-compiled); Table 2: <code>design.table2</code>, "
        "also <code>ddc table2 [--json]</code>. Reduced for the report: the sensitivity study at one frequency "
        f"({SENS_HZ:g} Hz) and {len(NOISE_SCALES)} + {len(MASS_ERRORS)} points. Integrator check: the energy balance "
        f"E - E0 - W relative to the work done stays below {max(max(x.without_ddc.energy_residual, x.with_ddc.energy_residual) for x in res.rows):.1e} "
        f"in every Table 2 run. Table 2 sweep computed in {ctx.cache.get('table2_seconds', float('nan')):.1f} s "
        "(including compilation).</p>",
    ]
    return "".join(parts)
