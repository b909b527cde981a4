"""ddc contact: Fig. 11 (contact-location error against F/T-sensor noise) and the insertion study."""

from __future__ import annotations

import argparse
import math
import sys

from design.contact.geometry import paper_geometry
from design.contact.montecarlo import DEFAULT_NOISE_LEVELS, location_error_study
from design.contact.planner import insertion_study

from linmodel import strict_json
from ..cli import seed, InputError, add_quiet_argument
from ..progress import Progress

NAME = "contact"
HELP = ("contact-state estimation (Eqs. 21-25): Fig. 11 Monte Carlo of the contact-location error "
        "against sensor noise, and the success rate of quasi-static insertion")

#: Monte Carlo trials per noise level, and insertion runs per planner (the report runs fewer).
DEFAULT_TRIALS = 1000
DEFAULT_RUNS = 20

#: Seconds per Monte Carlo trial and noise level, and per insertion run (each planner), two cores.
SECONDS_PER_TRIAL = 1.2e-3
SECONDS_PER_RUN = {"least_resistance": 0.25, "blind": 0.07}


#: Bounds on the work asked for (run time grows linearly with each; the estimate is in the message).
MAX_TRIALS, MAX_RUNS, MAX_NOISE_LEVELS = 100_000, 1_000, 50


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--trials", type=int, default=DEFAULT_TRIALS,
                   help=f"Monte Carlo trials per noise level (default {DEFAULT_TRIALS})")
    p.add_argument("--seed", type=seed, default=11, help="seed of the numpy Generator (default 11)")
    p.add_argument("--runs", type=int, default=DEFAULT_RUNS,
                   help=f"insertion runs from random offsets/tilts (default {DEFAULT_RUNS}; 0 skips)")
    p.add_argument("--noise", type=float, nargs="+", metavar="N", default=list(DEFAULT_NOISE_LEVELS),
                   help="force-noise standard deviations, N (default 0 0.05 0.1 0.2 0.5 1)")
    add_quiet_argument(p)


def _stages(args: argparse.Namespace) -> list[tuple[str, float]]:
    """The progress stages: Fig. 11's study, then each planner's insertions (if any)."""
    stages = [(f"Fig. 11: {args.trials} trials x {len(args.noise)} noise levels",
               SECONDS_PER_TRIAL * args.trials * len(args.noise))]
    if args.runs:
        stages += [(f"insertion, {p.replace('_', '-')} planner: {args.runs} runs", s * args.runs)
                   for p, s in SECONDS_PER_RUN.items()]
    return stages


def run(args: argparse.Namespace) -> int:
    if not 1 <= args.trials <= MAX_TRIALS:
        raise InputError(f"--trials must be in [1, {MAX_TRIALS:,}] (got {args.trials}; a bound on run time: "
                         f"about {SECONDS_PER_TRIAL * MAX_TRIALS:.0f} s per noise level at the bound)")
    if not 0 <= args.runs <= MAX_RUNS:
        raise InputError(f"--runs must be in [0, {MAX_RUNS:,}] (got {args.runs}; a bound on run time: "
                         f"about {sum(SECONDS_PER_RUN.values()) * MAX_RUNS:.0f} s at the bound)")
    if len(args.noise) > MAX_NOISE_LEVELS:
        raise InputError(f"--noise takes at most {MAX_NOISE_LEVELS} levels (got {len(args.noise)})")
    if any(not math.isfinite(s) or s < 0 for s in args.noise):
        raise InputError(f"--noise values must be finite and >= 0 (got {args.noise})")
    geom = paper_geometry()
    stages = _stages(args)
    with Progress("contact", stages, enabled=not args.quiet) as bar:
        with bar.stage(stages[0][0]):
            st = location_error_study(geom, args.noise, trials=args.trials, seed=args.seed)
        studies = {}
        for (label, _), planner in zip(stages[1:], SECONDS_PER_RUN):
            with bar.stage(label):
                studies[planner] = insertion_study(geom, runs=args.runs, seed=args.seed, planner=planner)
    out = {
        "noise_n": st.noise_n,
        "rms_error_m": st.rms_error_m,
        "trials_per_level": st.trials_per_level,
        "state_accuracy": st.state_accuracy,
        "details": {
            "moment_noise_length_m": st.moment_length_m,
            "pose_sigma": {"x_m": st.pose_sigma[0], "y_m": st.pose_sigma[1], "theta_rad": st.pose_sigma[2]},
            "rms_error_by_state_m": st.rms_by_state_m,
            "state_accuracy_by_state": st.accuracy_by_state,
            "median_confidence": st.median_confidence,
            "seed": st.seed,
            "geometry": {"object_width_m": geom.obj.width, "object_length_m": geom.obj.length,
                         "site_width_m": geom.site.width, "site_depth_m": geom.site.depth,
                         "site_slant_rad": geom.site.slant, "mu": geom.mu},
        },
    }
    if args.runs:
        ins, blind = studies["least_resistance"], studies["blind"]
        out["insertion"] = {p.planner: {"success_rate": p.success_rate, "runs": p.runs,
                                        "peak_force_max_n": p.peak_force_max,
                                        "peak_force_median_n": p.peak_force_median,
                                        "mean_steps": p.mean_steps}
                            for p in (ins, blind)}
    if args.json:
        strict_json.dump(out, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    print(f"Fig. 11: contact-location RMS error vs F/T noise ({st.trials_per_level} trials per level, "
          f"moment noise = force noise x {st.moment_length_m:g} m)")
    print(f"{'noise N':>8} {'RMS mm':>8} {'state ok':>9}")
    for s, e, a in zip(st.noise_n, st.rms_error_m, st.state_accuracy):
        print(f"{s:8.3g} {1e3 * e:8.3f} {a:9.3f}")
    if args.runs:
        for name, v in out["insertion"].items():
            print(f"insertion ({name}): success {v['success_rate']:.0%} of {v['runs']} runs, "
                  f"peak contact force max {v['peak_force_max_n']:.3g} N, median {v['peak_force_median_n']:.3g} N")
    return 0
