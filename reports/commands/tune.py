"""ddc tune: controller gains that minimise the worst-case tip error subject to a specification.

Exit 0 when the tuned gains meet the specification (and are certified, unless the specification
says ``certify = false``), 1 when they cannot (the binding constraint named; the best gains found
are still written), 2 on bad input.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from linmodel import strict_json
from ..cli import add_force_argument, add_quiet_argument, add_robot_argument, load_robot_arg
from ..output import SIGNATURE, OutputError, check_file, write_text
from ..progress import Progress

NAME = "tune"
HELP = "tune the joint PID gains, derivative filter and estimator bandwidth to a specification; write a robot file"

#: First line of a robot file ``ddc tune`` wrote (how --out recognises its own file).
HEADER = f"# Written by {SIGNATURE}: ddc tune"

#: Expected seconds of each stage on the paper's robot (two shared cores): the search is bounded by
#: the specification's time limit; the certificate takes about 30 s (plus the compilation of the
#: sampled loop's Jacobians, about 40-80 s, the first time a tuned estimator bandwidth is seen).
CERTIFY_SECONDS = 90.0
#: Seconds of the nonlinear check on the paper's robot (two simulators built, 16 runs).
NONLINEAR_SECONDS = 20.0
#: Seconds per evaluation of the linear model (paper's robot, loaded two-core machine).
SECONDS_PER_EVALUATION = 0.06


#: What a positive normalised violation of each constraint means.
VIOLATION_TEXT = {"disk_margin": "(required - alpha) / required",
                  "damping": "(required - min damping) / required",
                  "torque_noise": "3-sigma torque noise / (fraction x limit) - 1, worst joint",
                  "no_worse": "forced response / the starting gains' - 1, worst Table 2 frequency in the band",
                  "no_worse_nonlinear": "forced response on the nonlinear sampled loop / the starting gains' - 1, "
                                        "worst Table 2 frequency in the band"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_robot_argument(p)
    p.add_argument("--spec", metavar="FILE", type=Path, default=None,
                   help="specification TOML with a [tune] table (band, margins, damping, torque noise, ...; "
                        "default: the built-in specification, see README)")
    p.add_argument("--out", metavar="FILE", type=Path, default=Path("tuned_robot.toml"),
                   help="robot file with the tuned gains (default tuned_robot.toml; written atomically; an existing "
                        "file only if ddc tune wrote it, any other with --force)")
    add_force_argument(p, "let --out replace an existing file ddc tune did not write")
    p.add_argument("--json", action="store_true", help="print the before/after figures as JSON")
    add_quiet_argument(p)


def robot_file_is_ours(head: bytes) -> bool:
    """A robot file ``ddc tune`` wrote (its first line is :data:`HEADER`)."""
    return head.startswith(HEADER.encode("utf-8"))


def tuned_robot_toml(result, source: str) -> str:
    """The tuned robot as TOML, with a header saying where it came from."""
    import dataclasses

    from linmodel.config import to_toml

    lines = [HEADER, f"# from {source}; multi-loop disk margin {result.alpha_after:.3f} (was {result.alpha_before:.3f}), "
             f"min damping {result.after.damping:.3f} (was {result.before.damping:.3f}), worst-case tip error "
             f"{1e3 * result.after.objective:.3f} mm (was {1e3 * result.before.objective:.3f} mm) on the linear model"]
    robot = result.tuned_robot
    robot = dataclasses.replace(robot, name=f"{robot.name}, gains by ddc tune")
    return "\n".join(lines) + "\n" + to_toml(robot)


def tune_json(result, spec) -> dict[str, Any]:
    """Before/after figures, the gains, the constraints and the verdict."""
    def side(g, e, alpha):
        return {"gains": g.to_dict(), "multi_loop_disk_margin": alpha, **e.summary(),
                "forced_with_ddc_mm": (1e3 * e.forced_with).tolist(),
                "forced_without_ddc_mm": (1e3 * e.forced_without).tolist()}
    return {"spec": spec.to_dict(), "band_hz": result.band_hz.tolist(),
            "before": side(result.start, result.before, result.alpha_before),
            "after": side(result.gains, result.after, result.alpha_after),
            "violations": result.violations_after, "certified": result.certified,
            "certificate": None if result.certificate is None else result.certificate.verdict,
            "feasible": result.feasible, "binding": result.binding,
            "nonlinear": None if result.nonlinear is None else result.nonlinear.to_dict(),
            "evaluations": result.evaluations, "seconds": result.seconds}


def run(args: argparse.Namespace) -> int:
    from design.tuning import TuningSpec, load_tuning_spec, tune

    robot = load_robot_arg(args.robot)
    spec = load_tuning_spec(args.spec) if args.spec is not None else TuningSpec()
    check_file(args.out, args.force, robot_file_is_ours)
    if spec.certify:            # the certificate's free-vehicle loop: refused now, not after the search
        import linmodel
        from design.stability import SUBSTEPS
        linmodel.check_rk4_step(linmodel.derive(robot.with_payload(0.0)), SUBSTEPS, "the certificate's RK4 substeps",
                                fixed=True)
    per = SECONDS_PER_EVALUATION * robot.n / 3
    stages = [("search (linear model)", min(spec.time_limit_s, per * spec.max_evaluations)), ("exact disk margins", 1.0)]
    if spec.no_worse:
        stages.append(("nonlinear check (Table 2 frequencies)", NONLINEAR_SECONDS * robot.n / 3))
    if spec.certify:
        stages.append(("certificate of the tuned gains", CERTIFY_SECONDS))
    # tune()'s two search stages share one bar; every other stage is its own label
    names = {"local search (SLSQP)": stages[0][0], "local search (Nelder-Mead, penalised)": stages[0][0]}
    with Progress("tune", stages, enabled=not args.quiet) as bar:
        current: list = []

        def progress(stage: str) -> None:
            label = names.get(stage, stage)
            if current and current[0][0] == label:
                return
            if current:
                current.pop()[1].__exit__(None, None, None)
            cm = bar.stage(label)
            cm.__enter__()
            current.append((label, cm))

        try:
            result = tune(robot, spec, progress=progress)
        finally:
            if current:
                current.pop()[1].__exit__(None, None, None)
    failed = None
    try:
        write_text(args.out, tuned_robot_toml(result, str(args.robot or "the paper's robot")), force=args.force,
                   ours=robot_file_is_ours)
    except OutputError as e:                # the figures are still printed; then one line about the file
        failed = e
    if args.json:
        strict_json.dump(tune_json(result, spec), sys.stdout, indent=1)
        sys.stdout.write("\n")
    else:
        _print(result, spec, args.out)
    if failed is not None:
        sys.stdout.flush()
        raise failed
    return 0 if result.feasible else 1


def _print(result, spec, out: Path) -> None:
    b, a = result.before, result.after
    print(f"ddc tune: {result.evaluations} evaluations of the linear model, {result.seconds:.1f} s")
    print(f"{'':34} {'before':>12} {'after':>12}   required")
    print(f"{'multi-loop disk margin alpha':34} {result.alpha_before:>12.3f} {result.alpha_after:>12.3f}   "
          f">= {spec.min_disk_margin:.3f} ({spec.gain_margin_db:g} dB / {spec.phase_margin_deg:g} deg)")
    print(f"{'min damping ratio':34} {b.damping:>12.3f} {a.damping:>12.3f}   >= {spec.min_damping:g}")
    print(f"{'worst-case tip error [mm]':34} {1e3 * b.objective:>12.3f} {1e3 * a.objective:>12.3f}   minimised "
          f"({spec.band_hz[0]:g}-{spec.band_hz[1]:g} Hz, forced + {spec.noise_sigmas:g} x noise RMS)")
    print(f"{'  forced, with DDC, worst [mm]':34} {1e3 * b.forced_with.max():>12.4f} {1e3 * a.forced_with.max():>12.4f}")
    print(f"{'  noise RMS x / y [mm]':34} {1e3 * b.noise_rms[0]:>5.3f}/{1e3 * b.noise_rms[1]:<6.3f} "
          f"{1e3 * a.noise_rms[0]:>5.3f}/{1e3 * a.noise_rms[1]:<6.3f}")
    tb = "/".join(f"{v:.1f}" for v in 3 * b.torque_rms)
    ta = "/".join(f"{v:.1f}" for v in 3 * a.torque_rms)
    print(f"{'3-sigma torque noise [N m]':34} {tb:>12} {ta:>12}   <= {spec.torque_noise_fraction:g} x limit")
    g = result.gains
    fmt = lambda v: ", ".join(f"{x:.4g}" for x in v)  # noqa: E731
    print(f"tuned: kp [{fmt(g.kp)}], kd [{fmt(g.kd)}], ki [{fmt(g.ki)}], derivative filter "
          f"{1e3 * g.derivative_filter_s:.3g} ms, estimator {g.estimator_bandwidth_hz:.3g} Hz")
    if result.nonlinear is not None:
        ratio, f, ddc, axis = result.nonlinear.worst
        print(f"nonlinear sampled loop, forced response at {', '.join(f'{x:g}' for x in result.nonlinear.frequencies_hz)}"
              f" Hz: worst after/before {ratio:.3f} ({'xy'[axis]} at {f:g} Hz {'with' if ddc else 'without'} DDC)")
    cert = "not run" if result.certificate is None else result.certificate.verdict
    print(f"certificate (default box): {cert}; wrote {out}")
    if not result.feasible:
        v = result.violations_after.get(result.binding)
        print(f"specification not met: {result.binding} binds"
              + ("" if v is None else f" (normalised violation {v:.3g}: {VIOLATION_TEXT[result.binding]})"))
