"""ddc insert: two robots insert a truss segment (paper Figs. 12, 14-16), with and without DDC."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from linmodel import strict_json
from ..cli import InputError, add_controller_argument, add_quiet_argument, add_robot_argument, load_controller_arg, load_robot_arg
from ..progress import Progress

NAME = "insert"
HELP = "simulate the cooperative truss insertion with and without DDC (exit 0 if it succeeds with DDC)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", metavar="FILE", type=Path, default=None,
                   help="scenario TOML file (default: the paper's scene; see design.cooperative)")
    add_robot_argument(p)
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    add_controller_argument(p, "as both robots' joint controller, sample by sample (export it for the scene's robot: "
                               "`ddc export --vehicle free --payload-kg 0`)",
                            mpc="the constrained MPC (design.mpc, design.cooperative.COOPERATIVE_MPC) as the "
                                "master's joint controller, the package's controller the slave's; its peak torques, "
                                "solve times and fallbacks in each run's \"mpc\" entry")
    add_quiet_argument(p)


#: Seconds of both simulations of the paper's scene, two cores (with the compiled export in the
#: loop, sample by sample).
SECONDS = 2.5
C_SECONDS = 8.0
#: With the MPC as the master (Python, sample by sample; a failed run goes on to the planner's limit).
MPC_SECONDS = 50.0


def _check_export(controller, sc, robot=None) -> None:
    """InputError (one line, exit 2) unless the export fits the scene's robots (robot file with
    the scene's payload, free vehicle, the chain's controller state)."""
    from design.cooperative import chain_model
    from design.cooperative import software_loop
    from design.export import ExportMismatch

    _, model = chain_model(sc, robot)
    try:
        software_loop(model, controller)
    except ExportMismatch as e:
        raise InputError(f"--controller: {e} (the scene's robots: `ddc export --vehicle free --payload-kg "
                         f"{sc.scene.robot_payload:g}`)") from None


def run(args: argparse.Namespace) -> int:
    from design.cooperative import (CooperativeScenario, compare_insertion, insertion_not_applicable,
                                    load_cooperative_scenario)
    sc = CooperativeScenario() if args.scenario is None else load_cooperative_scenario(args.scenario)
    # two copies of --robot, the scenario's payload each (the segment is the load)
    robot = None if args.robot is None else load_robot_arg(args.robot).with_payload(sc.scene.robot_payload)
    # the scene's own stage may be out of reach too (a scenario file), not only another robot's
    kind, reason = insertion_not_applicable(sc, robot if robot is not None else
                                            load_robot_arg(None).with_payload(sc.scene.robot_payload))
    if kind:
        if kind == "structure":
            raise InputError(f"--robot {args.robot}: {reason}")
        if kind == "reach":           # the analysis's answer: it cannot be done (exit 1)
            out = {"applicable": False, "reason": reason}
            sys.stdout.write(strict_json.dumps(out, indent=2) + "\n" if args.json
                             else f"not applicable to this robot: {reason}\n")
            return 1
    controller = load_controller_arg(args.controller, mpc=True)
    mpc = None
    if controller == "mpc":
        from design.cooperative import COOPERATIVE_MPC
        controller, mpc = None, COOPERATIVE_MPC
    if controller is not None:
        _check_export(controller, sc, robot)
    label = "simulating the insertion with and without DDC"
    seconds = MPC_SECONDS if mpc is not None else (SECONDS if controller is None else C_SECONDS)
    with Progress("insert", [(label, seconds)], enabled=not args.quiet) as bar, bar.stage(label):
        res = compare_insertion(sc, controller, robot, mpc=mpc)
    out = res.summary()
    if args.json:
        sys.stdout.write(strict_json.dumps(out, indent=2) + "\n")
    else:
        for key, label in (("with_ddc", "with DDC"), ("without_ddc", "without DDC")):
            r = out[key]
            sys.stdout.write(
                f"{label:12s} {'inserted' if r['success'] else 'FAILED':8s} final y {r['final_y_m']:.4f} m "
                f"(target {sc.stage.target_height:g}), angle {r['final_angle_deg']:.2f} deg "
                f"(target {90 - sc.stage.slant_deg:g}), load master {r['load_n']['master']:.2f} N, "
                f"slave {r['load_n']['slave']:.2f} N, peak contact {r['peak_contact_force_n']:.1f} N "
                f"(damage {sc.limits.damage_force:g}), base deflection {r['max_base_deflection_m'] * 1e3:.3f} mm\n")
            if "mpc" in r:
                m = r["mpc"]
                sys.stdout.write(
                    f"{'':12s} master MPC: peak torques {', '.join(f'{v:.1f}' for v in m['peak_torque_nm'])} N m "
                    + ("(no torque limits), " if m["torque_limit_nm"] is None else
                       f"(limits {', '.join(f'{v:g}' for v in m['torque_limit_nm'])}; "
                       f"{'within' if m['within_limits'] else 'BEYOND'} on every step), ")
                    + f"solve median {m['solve_us_median']:.0f} us, p99 {m['solve_us_p99']:.0f} us, "
                      f"{m['fallbacks']} fallbacks\n"
                    + (f"{'':12s} failed: {m['failure']}\n" if m["failure"] else ""))
    return 0 if out["with_ddc"]["success"] else 1
