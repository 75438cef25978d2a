"""`robbit simulate`: one simulation from rest in the reduced or the full model."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from robbit.commands.args import add_renamed, bounded_float, fail, jsonable, positive_float
from robbit.commands.exits import EXIT_USAGE
from robbit.commands.plant import PLANT_HELP, simulate_plant

if TYPE_CHECKING:
    from robbit.commands.args import SubParsers


def add_parsers(subparsers: SubParsers) -> None:
    p = subparsers.add_parser("simulate", help="simulate the hopper from rest (reduced or full model)")
    p.add_argument("--model", choices=("reduced", "full"), default="reduced")
    p.add_argument("--flywheel-torque-Nm", type=positive_float("flywheel torque [Nm]", 10.0), default=0.384,
                   metavar="NM", help="torque T at the flywheel while charging [Nm], as in the paper's model "
                                      "(default: %(default)s = the experiment's 0.16 Nm motor torque x the 2.4 gear)")
    add_renamed(p, "--impulse-limit-Nms", "--impulse-limit", dest="impulse_limit", metavar="NMS",
                type=positive_float("impulse limit [Nms]", 1.0), default=0.059, help="impulse limit dzeta_lim [Nms]")
    add_renamed(p, "--duration-s", "--duration", dest="duration", type=positive_float("duration [s]", 3600.0),
                metavar="S", default=20.0, help="run length [s]")
    add_renamed(p, "--resume-mode", "--resume", dest="resume", choices=("touchdown", "pause"), default="touchdown",
                help="torque resumes at touchdown (paper) or a pause after the brake (robot)")
    add_renamed(p, "--pause-s", "--pause", dest="pause", type=positive_float("pause [s]", 10.0), default=0.1,
                metavar="S", help="pause after the brake [s]")
    add_renamed(p, "--dt-s", "--dt", dest="dt", metavar="S", type=positive_float("dt [s]", 0.01), default=2e-4,
                help="integration step [s]")
    p.add_argument("--mu", type=bounded_float("friction coefficient mu", 0.0, 1e9), default=None, metavar="MU",
                   help="Coulomb friction coefficient of the full model (default: Table I's 1.0, or --plant's); the "
                        "reduced model rolls without slip (eq. 4), as the full one does for a large MU")
    p.add_argument("--failed-brake", choices=("locked", "sequential"), default="locked",
                   help="reduced model, a brake that does not lift off (eq. 6 fails): flywheel and body locked "
                        "with the ground impulse (locked, as the full model) or the rule before issue 26 "
                        "(eq. 5 on the body alone, torque at once)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--plant", metavar="FILE", default=None, help=PLANT_HELP)
    p.set_defaults(func=cmd_simulate)


def cmd_simulate(args: argparse.Namespace) -> int:
    from analysis.reduced.simulate import simulate
    problem = _option_problem(args)
    if problem:
        return fail(problem)
    plant = simulate_plant(args.plant, args.model)
    if plant is None:
        return EXIT_USAGE
    # --mu over the plant file's friction (the full model); the failed-brake rule (the reduced)
    kw: dict[str, Any] = dict(plant[0], **({"mu": args.mu} if args.model == "full"
                                            else {"failed_brake": args.failed_brake}))
    try:
        r = simulate(model=args.model, flywheel_torque_Nm=args.flywheel_torque_Nm, impulse_limit_Nms=args.impulse_limit,
                     duration_s=args.duration, resume=args.resume, pause_s=args.pause, dt_s=args.dt, **kw)
    except (ValueError, RuntimeError) as exc:
        return fail(str(exc))
    r.update(plant[1])
    if args.json:
        sys.stdout.write(json.dumps(json_keys(jsonable(r)), sort_keys=True) + "\n")
    else:
        sys.stdout.write("model %s, flywheel torque T = %.4g Nm, dzeta_lim = %.4g Nms, %g s, torque resumes at %s%s\n"
                         % (r["model"], r["flywheel_torque_Nm"], r["impulse_limit_Nms"], r["duration_s"], r["resume"],
                            ", mu = %g" % r["mu"] if "mu" in r else ""))
        for key in ("mean_speed_m_per_s", "impulse_per_distance_Ns", "hops", "gait_period_s", "window_cycles"):
            if key in r:
                sys.stdout.write("  %-26s %s\n" % (key, r[key]))
        _next(args)
    return 0


def _option_problem(args: argparse.Namespace) -> str | None:
    """Options that do not apply to the chosen model, said with the fix (None: fine)."""
    if args.model == "reduced" and args.mu is not None:
        return ("--mu applies to the full model: the reduced model rolls without slip (eq. 4); "
                "add --model full, or drop --mu")
    if args.model == "full" and args.failed_brake != "locked":
        return ("--failed-brake sequential is a rule of the reduced model only (the full model locks flywheel "
                "and body with the ground impulse); add --model reduced, or drop --failed-brake")
    return None


def json_keys(r: Mapping[str, Any]) -> dict[str, Any]:
    """The result under the keys summary.json of a HIL run uses for the same quantities:
    the speed window as ``speed_window_s`` [start, end]."""
    out = dict(r)
    if "window_start_s" in out and "window_end_s" in out:
        out["speed_window_s"] = [out.pop("window_start_s"), out.pop("window_end_s")]
    return out


def _next(args: argparse.Namespace) -> None:
    """The reduced model's control next in the full model; the full model's on the HIL
    robot (motor torque = flywheel torque / gear ratio) when its drive can give it."""
    from firmware.config import field, motor_torque_Nm
    from robbit.commands.next_step import say

    same = ["--impulse-limit-Nms", "%g" % args.impulse_limit, "--duration-s", "%g" % args.duration]
    if args.model == "reduced":
        say(["simulate", "--model", "full", "--flywheel-torque-Nm", "%g" % args.flywheel_torque_Nm] + same
            + (["--resume-mode", "pause", "--pause-s", "%g" % args.pause] if args.resume == "pause" else [])
            + ["--mu", "100"],
            why="the same control in the full frictional model, at a friction (mu 100) where it rolls without slip")
        return
    gear = field("gear_ratio")[5]
    Tm = motor_torque_Nm(args.flywheel_torque_Nm, gear)
    if Tm <= field("motor_torque_limit_Nm")[5] and field("impulse_limit_Nms")[3] <= args.impulse_limit \
            <= field("impulse_limit_Nms")[4] and args.duration <= 600.0:
        say(["hil", "--motor-torque-Nm", "%.4g" % Tm] + same,
            why="the same control on the HIL robot: motor torque = flywheel torque / gear %g" % gear)
    else:
        say(["sweep", "--controls", "box", "--out", "SWEEP_DIR"],
            why="motor torque %.3g Nm (flywheel / gear %g) is beyond the robot's %g Nm: the controls it can give"
                % (Tm, gear, field("motor_torque_limit_Nm")[5]))
