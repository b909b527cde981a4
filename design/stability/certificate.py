"""Stability certificates (paper Eqs. 17-19 and beyond): :func:`certify`.

Three parts, each a list of named :class:`Check` results (where it was evaluated, its
numbers, a verdict and a signed margin: > 0 passed by that much, < 0 failed by that much):

``paper``
    The paper's argument for PD + gravity compensation + exact DDC with prescribed base
    motion (:mod:`design.stability.lyapunov`): premises over the grid, and ``V`` of Eq. 17
    along nonlinear simulations (non-increasing, Eq. 18's energy balance, LaSalle's
    convergence).
``sampled``
    The loop that runs, with the vehicle prescribed at rest: the exact linearisation of the
    simulator's sampled period map (:mod:`design.stability.period_loop`: sensors, PID with
    integral action, gravity compensation, DDC, torque limits, sampled at
    ``controller.sample_rate_hz``) about its equilibrium at every grid point: eigenvalues
    ``|z| < 1``, a Lyapunov matrix ``P > 0`` from ``control.dlyap`` on the pose-dependent part of
    the loop (the arm's strongly connected states; the rest, the sensor chain of the vehicle's
    motion, is the same at every point and checked by its eigenvalues), gain and phase margins
    per joint loop broken at the plant input (nominal pose, every payload), and a robust
    certificate: one quadratic Lyapunov function of the pose-dependent part for all vertices
    (:mod:`design.stability.lmi`), checked a posteriori on the whole grid. Frozen-parameter stability (the eigenvalues) is what the exit status
    requires by default; the common Lyapunov function (stability under arbitrarily fast
    pose and payload changes) is reported, and required with ``require_robust=True``.
``coupled``
    The free compliant vehicle with the sensors and the package's DDC in the loop (the
    reaction-aware law of :mod:`design.blocks.ddc`, ``options.ddc``): the exact linearisation of
    the simulator's period map about the closed loop's equilibrium (Newton, its residual checked)
    at every grid point, eigenvalues and ``dlyap`` (required). For information, not counted in the verdict: the per-sample gain of the
    *naive* DDC's reaction loop (:func:`ddc_loop_gain`) and the eigenvalues of the coupled loop
    with the naive law (Eq. 16 with the measured acceleration as it is) and with the
    reaction-aware law without its latency predictor, which show why the package does not
    use them on a free vehicle.

``Certificate.to_dict()`` is self-contained (robot, grid, options, package version).
"""

from __future__ import annotations

import time
from dataclasses import asdict, replace
from typing import Sequence

import control as ct
import numpy as np

import linmodel

from ..blocks.ddc import ddc_mode
from .checks import Certificate, Check, _check, _point
from .grid import (DEFAULT_GRID, DEFAULT_POSE_HALFWIDTH, CertificationGrid, GridData,
                             certification_grid, evaluate_grid)
from .statics import ddc_torque_check, statics_checks
from .period_loop import (EQUILIBRIUM_STEP_TOL, LoopOptions, PeriodLoop, broken_loop, check_loop_step, coupled_blocks,
                          ddc_loop_gain, period_loop)
from .lmi import MAX_SOLVE_SECONDS, LMIResult, check_common_lyapunov, robust_lmi, solve_seconds
from .lyapunov import check_premises, lyapunov_runs
from .disk_margin_check import disk_margin_check

__all__ = ["certify", "SCOPES", "dlyap_certificates", "sampled_joint_margins", "loop_margins",
           "SKEW_TOL", "BALANCE_TOL", "CONVERGENCE_RATIO"]

SCOPES = ("paper", "sampled", "coupled")
#: Tolerances of the numeric checks (relative).
SKEW_TOL = 1e-9
BALANCE_TOL = 1e-6
INCREASE_TOL = 1e-8
CONVERGENCE_RATIO = 1e-4
LYAP_RESIDUAL_TOL = 1e-6


def dlyap_certificates(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per loop: ``P`` from ``control.dlyap(A.T, I)`` (python-control solves
    ``A X A^T - X + Q = 0``; the certificate ``A^T P A - P = -I`` needs ``A.T``), its
    smallest eigenvalue normalised by the largest, and the relative residual."""
    N, n, _ = A.shape
    I = np.eye(n)
    lam, res = np.zeros(N), np.zeros(N)
    for k in range(N):
        P = ct.dlyap(A[k].T, I)
        P = 0.5 * (P + P.T)
        w = np.linalg.eigvalsh(P)
        lam[k] = w[0] / max(abs(w[-1]), 1e-300)
        res[k] = np.abs(A[k].T @ P @ A[k] - P + I).max() / max(np.abs(P).max(), 1.0)
    return lam, res


def loop_margins(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, Ts: float,
                 points: int = 4000) -> dict:
    """Gain and phase margins of a discrete SISO loop ``L(z)`` (negative feedback) from its
    frequency response on ``points`` log-spaced frequencies up to Nyquist.

    ``control.stability_margins`` returned inconsistent numbers here for loops with
    poles at ``z = 1`` (the PID's integrator on a double integrator), so the crossings are
    found directly: phase crossovers where ``Im L`` changes sign with ``Re L < 0`` (gain
    margin ``1 / |L|``: the upper one from crossings with ``|L| < 1``, the lower one from
    those with ``|L| > 1``), gain crossovers where ``|L|`` crosses 1 (phase margin
    ``180 deg + angle L``, the smallest in magnitude).
    """
    w = np.logspace(np.log10(1e-3), np.log10(np.pi / Ts * 0.999), points)
    z = np.exp(1j * w * Ts)
    n = A.shape[0]
    X = np.linalg.solve(z[:, None, None] * np.eye(n) - A, np.broadcast_to(B, (z.size,) + B.shape))
    L = (C @ X)[:, 0, 0] + D.item()
    re, im, mag = L.real, L.imag, np.abs(L)
    upper, lower, wpc = np.inf, 0.0, None
    for k in np.flatnonzero(np.sign(im[:-1]) != np.sign(im[1:])):
        f = im[k] / (im[k] - im[k + 1])
        r = re[k] + f * (re[k + 1] - re[k])
        if r < 0:
            g = 1.0 / abs(r)
            if g > 1 and g < upper:
                upper, wpc = g, float(w[k])
            elif g <= 1:
                lower = max(lower, g)
    pm, wgc = np.inf, None
    for k in np.flatnonzero(np.sign(mag[:-1] - 1) != np.sign(mag[1:] - 1)):
        ph = np.degrees(np.angle(-L[k]))          # 180 + angle(L), wrapped to (-180, 180]
        if abs(ph) < abs(pm):
            pm, wgc = float(ph), float(w[k])
    return {"gain_margin": float(upper), "gain_margin_db": float(20 * np.log10(upper)),
            "lower_gain_margin": float(lower), "phase_margin_deg": float(pm),
            "phase_crossover_rad_s": wpc, "gain_crossover_rad_s": wgc}


def sampled_joint_margins(loop: PeriodLoop, points: Sequence[int]) -> list[dict]:
    """Gain (ratio and dB) and phase [deg] margins per joint loop at grid ``points``, one
    SISO loop at a time broken at the plant input with the others closed (:func:`loop_margins`)."""
    out = []
    for k in points:
        for j in range(loop.n):
            A, B, C, D = broken_loop(loop, int(k), [j])
            out.append({"point": int(k), "joint": j + 1, **loop_margins(A, B, C, D, loop.Ts)})
    return out


def _eig_check(name: str, part: str, A: np.ndarray, grid: CertificationGrid, Ts: float,
               extras: dict, key: str) -> Check:
    ev = np.linalg.eigvals(A)
    rho = np.abs(ev).max(axis=1)
    extras[key] = ev
    k = int(rho.argmax())
    worst = float(rho[k])
    sigma = float(-np.log(worst) / Ts) if worst > 0 else float("inf")
    return _check(name, part, f"all {grid.size} grid points (worst at point {k})", worst < 1.0,
                  1.0 - worst,
                  {"max_abs_z": worst, "min_abs_z_worst_point": float(np.abs(ev[k]).min()),
                   "slowest_decay_rate_1_per_s": sigma, "unstable_points": int((rho >= 1).sum()),
                   "states": int(A.shape[1]), "worst_point": _point(grid, k),
                   "margin_unit": "1 - max|z|"})


def _equilibrium_check(name: str, part: str, loop: PeriodLoop, grid: CertificationGrid) -> Check:
    """The closed loop's equilibrium about which ``loop`` is linearised: Newton's residual."""
    k = int(loop.residual.argmax())
    bad = int((~loop.converged).sum())
    beyond = 0 if loop.beyond_limits is None else int(loop.beyond_limits.sum())
    note = "fixed point d = F(d) of the simulator's period map, by Newton's method"
    if beyond:
        note += (f"; at {beyond} points gravity asks more of a joint than its torque limit: "
                 "no equilibrium there, Newton not run")
    return _check(name, part, f"all {grid.size} grid points (worst at point {k})", bad == 0,
                  EQUILIBRIUM_STEP_TOL - float(loop.residual.max()),
                  {"max_residual": float(loop.residual.max()), "tolerance": EQUILIBRIUM_STEP_TOL,
                   "points_without_equilibrium": bad, "points_beyond_torque_limits": beyond,
                   "worst_point": _point(grid, k),
                   "margin_unit": "tolerance - max |F(d) - d| (the state's units)"},
                  note=note)


def _lyap_check(name: str, part: str, A: np.ndarray, grid: CertificationGrid) -> Check:
    lam, res = dlyap_certificates(A)
    k = int(lam.argmin())
    ok = bool(lam.min() > 0 and res.max() < LYAP_RESIDUAL_TOL)
    return _check(name, part, f"all {grid.size} grid points (worst at point {k})", ok, float(lam.min()),
                  {"min_eig_ratio": float(lam.min()), "max_residual": float(res.max()),
                   "worst_point": _point(grid, k), "margin_unit": "lambda_min(P)/lambda_max(P)"},
                  note="P solves A^T P A - P = -I (control.dlyap(A.T, I))")


def _paper_checks(robot: linmodel.Robot, grid: CertificationGrid, data: GridData, rng: np.random.Generator,
                  kp: np.ndarray, kd: np.ndarray, simulations: int, extras: dict) -> list[Check]:
    """The paper's argument (Eqs. 17-18): premises over the grid, V along nonlinear simulations."""
    checks = []
    pr = check_premises(robot, data, rng, kp=kp, kd=kd)
    w = f"all {grid.size} grid points"
    checks.append(_check("kp_positive_definite", "paper", "K_P", pr.kp_symmetric and pr.kp_min_eig > 0,
                         pr.kp_min_eig, {"min_eig": pr.kp_min_eig, "symmetric": pr.kp_symmetric,
                                         "margin_unit": "N m/rad"}))
    checks.append(_check("kd_positive_definite", "paper", "K_D", pr.kd_symmetric and pr.kd_min_eig > 0,
                         pr.kd_min_eig, {"min_eig": pr.kd_min_eig, "symmetric": pr.kd_symmetric,
                                         "margin_unit": "N m s/rad"},
                         note="Eq. 18 needs K_D > 0 for Vdot = -e_dot^T K_D e_dot <= 0"))
    checks.append(_check("inertia_positive_definite", "paper", w, pr.hm_min_eig > 0, pr.hm_min_eig,
                         {"min_eig_kgm2": pr.hm_min_eig, "max_eig_kgm2": pr.hm_max_eig,
                          "min_at": _point(grid, pr.hm_argmin), "max_at": _point(grid, pr.hm_argmax),
                          "margin_unit": "kg m^2"}))
    checks.append(_check("skew_symmetry", "paper", w + " at random joint and vehicle velocities",
                         pr.skew_residual < SKEW_TOL, SKEW_TOL - pr.skew_residual,
                         {"relative_residual": pr.skew_residual, "tolerance": SKEW_TOL,
                          "max_abs_Hdot_M": pr.skew_scale, "margin_unit": "relative"},
                         note="Hdot_M - 2 h_M with h_M = C[3:, 3:](q, qd), full qd"))
    runs = lyapunov_runs(robot, grid, rng, count=simulations, kp=kp, kd=kd, shared=data.shared)
    extras["lyapunov_runs"] = runs
    return checks + _simulation_checks(runs)


def _simulation_checks(runs: list) -> list[Check]:
    """Eq. 17's V along the nonlinear Lyapunov simulations: non-increasing, Eq. 18's balance, LaSalle."""
    if not runs:
        return [Check(name, "paper", "no nonlinear simulation requested (simulations = 0)", "not run",
                      float("nan"), {"reason": "simulations = 0"})
                for name in ("lyapunov_nonincreasing", "energy_balance", "lasalle_convergence")]
    where = f"{len(runs)} nonlinear simulations, base oscillating 0.5 Hz, 11 deg roll"
    inc = max(r.max_increase for r in runs)
    bal = max(r.balance_error for r in runs)
    ratio = max(r.final_ratio for r in runs)
    div = [i for i, r in enumerate(runs) if r.diverged]
    sims = [{"payload_kg": r.payload, "theta_d_deg": np.rad2deg(r.theta_d).round(3).tolist(),
             "e0_deg": np.rad2deg(r.e0).round(3).tolist(), "duration_s": float(r.t[-1]),
             "max_increase": r.max_increase, "balance_error": r.balance_error,
             "final_ratio": r.final_ratio, "final_error_rad": r.final_error,
             "diverged": r.diverged, "message": r.message} for r in runs]
    return [
        _check("lyapunov_nonincreasing", "paper", where, not div and inc <= INCREASE_TOL,
               INCREASE_TOL - inc, {"max_relative_increase": inc, "tolerance": INCREASE_TOL,
                                    "simulations": sims, "margin_unit": "relative to V(0)"}),
        _check("energy_balance", "paper", where, not div and bal <= BALANCE_TOL,
               BALANCE_TOL - bal, {"max_relative_error": bal, "tolerance": BALANCE_TOL,
                                   "margin_unit": "relative to V(0)"},
               note="V(t) - V(0) = -int e_dot^T K_D e_dot dt (Eq. 18 integrated)"),
        _check("lasalle_convergence", "paper", where, not div and ratio <= CONVERGENCE_RATIO,
               CONVERGENCE_RATIO - ratio,
               {"max_final_ratio": ratio, "threshold": CONVERGENCE_RATIO,
                "max_final_error_rad": max(r.final_error for r in runs),
                "margin_unit": "V(T)/V(0) below the threshold"}),
    ]


def _pose_dependent(A: np.ndarray) -> np.ndarray:
    """The states of the loop's pose-dependent part (the union of its strongly connected blocks
    that change over the grid, in block order): with the others, which are the same at every
    point, the loop is block-triangular."""
    blocks = coupled_blocks(A)
    return np.sort(np.concatenate(blocks)) if blocks else np.arange(A.shape[1])


def _sampled_checks(robot: linmodel.Robot, grid: CertificationGrid, data: GridData, options: LoopOptions,
                    robust: bool, require_robust: bool, information: bool, extras: dict,
                    compiled: bool | None = None) -> list[Check]:
    """The simulator's sampled loop with the vehicle prescribed at rest: equilibrium, eigenvalues,
    dlyap, margins, robust LMI (``robust``), disk margins (``information``)."""
    loop = period_loop(robot, data, "prescribed", options, compiled)
    A = loop.A
    idx = _pose_dependent(A)
    extras["sampled_loop"], extras["sampled_A"] = loop, A
    extras["sampled_states"] = [loop.states[i] for i in idx]
    Ap = A[:, idx][:, :, idx]
    lyap = _lyap_check("sampled_lyapunov_matrix", "sampled", Ap, grid)
    lyap.numbers["states"] = extras["sampled_states"]
    checks = [_equilibrium_check("sampled_equilibrium", "sampled", loop, grid),
              _eig_check("sampled_eigenvalues", "sampled", A, grid, loop.Ts, extras, "sampled_eigs"), lyap]
    near = np.flatnonzero(grid.nominal_mask())
    pts = np.array([near[grid.masses[near] == m][0] for m in grid.payloads])
    mg = sampled_joint_margins(loop, pts)
    gm_db = min(x["gain_margin_db"] for x in mg)
    pm = min(x["phase_margin_deg"] for x in mg)
    checks.append(_check("joint_margins", "sampled",
                         f"{len(pts)} points (nominal pose, every payload), each joint loop broken at the "
                         "plant input (its torque), the others closed; sampled loop",
                         gm_db > 0 and pm > 0, min(gm_db, pm),
                         {"min_gain_margin_db": gm_db, "min_gain_margin": 10 ** (gm_db / 20),
                          "min_phase_margin_deg": pm, "loops": mg, "broken_at": "plant input",
                          "loop": "sampled", "margin_unit": "min(dB, deg) above 0"}))
    if information:
        checks.append(disk_margin_check(robot, grid, loop, pts, options))
    return checks + ([_robust_check(robot, grid, Ap, loop.Ts, require_robust, extras)] if robust else [])


def _robust_check(robot: linmodel.Robot, grid: CertificationGrid, A: np.ndarray, Ts: float,
                  require_robust: bool, extras: dict) -> Check:
    """One quadratic Lyapunov function of the pose-dependent part ``A`` for the box vertices
    (LMI), checked on the whole grid."""
    vidx = np.flatnonzero(grid.vertex_mask())
    used = "box vertices"
    if vidx.size == 0:  # a grid too coarse to hold the box's corners (one point per axis): its points
        vidx, used = np.arange(grid.size), "grid points (the grid holds no box vertex)"
    centre = int(np.argmin(np.abs(grid.masses[vidx] - robot.payload.mass)))
    estimate = solve_seconds(len(vidx), A.shape[1])
    if estimate > MAX_SOLVE_SECONDS and not require_robust:
        reason = (f"not attempted: {len(vidx)} vertex LMIs of {A.shape[1]} states, one SDP estimated at "
                  f"{estimate:,.0f} s (limit {MAX_SOLVE_SECONDS:g} s); ddc certify --require-robust runs it anyway")
        return Check("robust_common_lyapunov", "sampled", f"{len(vidx)} {used} (LMI)", "not run", float("nan"),
                     {"reason": reason, "estimated_seconds_per_solve": estimate, "vertices": int(len(vidx)),
                      "states": int(A.shape[1]), "status": "not attempted"}, required=False)
    # the verdict, not the best rate: a bracket refined past a verified sign costs seconds
    lmi: LMIResult = robust_lmi(A[vidx], Ts, centre=centre, refine=False)
    extras["lmi"] = lmi
    nums = {**lmi.summary(), "lmi_margin_1_per_s": lmi.margin, "states": int(A.shape[1]),
            "margin_unit": "1/s (checked common decay rate)"}
    ok = lmi.certified
    if lmi.P is not None:
        post = check_common_lyapunov(lmi.P, A, Ts)
        nums["a_posteriori_max_eig"] = float(post.max())
        nums["a_posteriori_points"] = grid.size
        ok = ok and bool(post.max() < 0)
    return _check("robust_common_lyapunov", "sampled", f"{len(vidx)} {used} (LMI), "
                  f"then all {grid.size} grid points", ok, lmi.margin if np.isfinite(lmi.margin) else -1.0,
                  nums, required=require_robust,
                  note="" if ok else (lmi.reason or "the common P fails at some grid point"))


def _coupled_checks(robot: linmodel.Robot, grid: CertificationGrid, data: GridData, options: LoopOptions,
                    extras: dict, information: bool = True, compiled: bool | None = None) -> list[Check]:
    """The free vehicle with sensors and the package's DDC (required), and for information the
    naive DDC's self-loop gain and the loops with the naive and the lagged reaction-aware laws."""
    mode = ddc_mode(options.ddc)
    cl = period_loop(robot, data, "free", options, compiled)
    Ac = cl.A
    extras["coupled_loop"] = cl
    c = _eig_check("coupled_eigenvalues", "coupled", Ac, grid, cl.Ts, extras, "coupled_eigs")
    c.numbers["ddc"] = mode
    c.note = f"free vehicle, sensors and the {mode} DDC in the loop"
    checks = [_equilibrium_check("coupled_equilibrium", "coupled", cl, grid), c,
              _lyap_check("coupled_lyapunov_matrix", "coupled", Ac, grid)]
    if mode == "off" or not information:
        return checks
    model_H = None
    if options.model_payload is not None:
        model_H = _model_inertia(robot, data, float(options.model_payload))
    g = ddc_loop_gain(data, model_H)
    checks.append(_check("naive_ddc_self_loop_gain", "coupled", f"all {grid.size} grid points",
                         g.max() < 1, 1 - float(g.max()),
                         {"max_gain": float(g.max()), "min_gain": float(g.min()),
                          "margin_unit": "1 - gain"}, required=False,
                         note="information: per-sample gain of the naive DDC (Eq. 16 with the measured "
                              "acceleration) through the vehicle's reaction to the arm's own torque; above 1 "
                              "a delayed measurement makes it diverge. The reaction-aware DDC removes this loop."))
    for variant, key in (("naive", "coupled_naive_eigs"), ("reaction_lagged", "coupled_lagged_eigs")):
        if variant == mode:
            continue
        alt = period_loop(robot, data, "free", replace(options, ddc=variant), compiled)
        ci = _eig_check(f"coupled_eigenvalues_{variant}_ddc", "coupled", alt.A, grid, alt.Ts, extras, key)
        ci.required = False
        ci.numbers["ddc"] = variant
        ci.note = ("information, not the package's DDC: " +
                   ("Eq. 16 with the measured acceleration as it is" if variant == "naive" else
                    "the reaction-aware DDC without its latency predictor"))
        checks.append(ci)
    return checks


def _model_inertia(robot: linmodel.Robot, data: GridData, payload: float) -> np.ndarray:
    """``H`` (K, nq, nq) of the DDC's model with ``payload`` [kg] at the free vehicle's equilibria."""
    from .grid import _pieces
    return _pieces(data.dynamics(robot, payload), data.q_eq)[0]


def certify(robot: linmodel.Robot, n_per_axis: int = DEFAULT_GRID,
            payload_range: Sequence[float] | None = None,
            pose_halfwidth: float = DEFAULT_POSE_HALFWIDTH, *, scope: Sequence[str] = SCOPES,
            options: LoopOptions = LoopOptions(), seed: int = 0, simulations: int = 4,
            require_robust: bool = False, lmi_points: str = "vertices", ddc_torque: bool = True,
            robust: bool = True, information: bool = True, compiled: bool | None = None,
            shared: bool = False) -> Certificate:
    """Certify the stability of ``robot``'s joint controller over a pose x payload box.

    Parameters
    ----------
    robot : the robot (gains, sensors, sample rate from its file).
    n_per_axis : grid points per joint axis and on the payload axis.
    payload_range : (min, max) [kg]; default ``(0, robot.payload.mass)``.
    pose_halfwidth : box half-width about the nominal pose [rad].
    scope : which parts to run (:data:`SCOPES`).
    options : the loop variant (gain overrides, DDC model payload, sensors).
    seed : seeds the random initial errors and velocities.
    simulations : number of nonlinear Lyapunov simulations.
    require_robust : make the common-Lyapunov (LMI) check count for the verdict.
    ddc_torque : run the Table 2 cases with DDC to report the peak torques (information).
    robust : run the common-Lyapunov LMI (information unless ``require_robust``; most of the
        time of a small grid): ``False`` leaves that check out.
    information : run the coupled part's information checks (the naive and lagged DDC laws);
        ``False`` leaves them out (the verdict does not read them).
    compiled : evaluate the loops through C; None: where the grid is large
        (:func:`design.stability.cost.compile_worth_it`). A sweep passes True when its variants'
        points together are (one build serves them all).
    shared : evaluate the robot's dynamics (grid, premises, Lyapunov runs, statics, step check)
        through its view of its structure's symbolic model (:func:`design.zmp.dynamics_of`): a
        sweep's variants then derive nothing of their own. Same checks, same numbers to rounding.

    The static checks (equilibrium, tip-over, holding torque) run whatever the scope; a scope
    that leaves out a check of :data:`REQUIRED_CHECKS` gives "not certified: <check> not run".
    The coupled part simulates the free vehicle with :data:`design.stability.period_loop.SUBSTEPS`
    RK4 steps a period: a suspension they cannot resolve is refused before anything runs
    (:func:`design.stability.check_loop_step`, RobotConfigError), not certified as unstable.
    """
    t0 = time.perf_counter()
    bad = [s for s in scope if s not in SCOPES]
    if bad:
        raise ValueError(f"scope entries must be among {SCOPES} (got {bad})")
    if "coupled" in scope:   # the loop simulator's own check, before the other parts' minutes
        check_loop_step(robot, shared)
    rng = np.random.default_rng(seed)
    grid = certification_grid(robot, n_per_axis, payload_range, pose_halfwidth)
    data = evaluate_grid(robot, grid, shared)
    extras: dict = {"grid_data": data}
    kp = np.asarray(options.kp if options.kp is not None else robot.controller.kp, float)
    kd = np.asarray(options.kd if options.kd is not None else robot.controller.kd, float)
    lo, hi = grid.payload_range
    m = robot.payload.mass
    checks = [_check("operating_point_covered", "set", "robot file", lo <= m <= hi, min(m - lo, hi - m),
                     {"payload_kg": m, "payload_range_kg": [lo, hi], "margin_unit": "kg"},
                     note="the robot's own payload must lie in the certified payload range")]
    checks += statics_checks(robot, data, extras)
    if ddc_torque:
        try:
            checks.append(ddc_torque_check(robot))
        except (ValueError, linmodel.RobotConfigError) as e:  # a robot the Table 2 scenario does not fit
            checks.append(Check("ddc_peak_torque", "statics", "Table 2 with DDC", "not run", float("nan"),
                                {"reason": str(e)}, required=False))
    if "paper" in scope:
        checks += _paper_checks(robot, grid, data, rng, kp, kd, simulations, extras)
    if "sampled" in scope:
        checks += _sampled_checks(robot, grid, data, options, require_robust or robust, require_robust, information,
                                  extras, compiled)
    if "coupled" in scope:
        checks += _coupled_checks(robot, grid, data, options, extras, information, compiled)
    opts = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(options).items()}
    opts.update({"seed": seed, "simulations": simulations, "require_robust": require_robust,
                 "sample_rate_hz": robot.controller.sample_rate_hz})
    return Certificate(robot, grid, tuple(scope), opts, checks, time.perf_counter() - t0, extras)
