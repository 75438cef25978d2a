"""``robbit hil``: the unchanged controller hops a simulated Robbit over virtual buses."""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from typing import TYPE_CHECKING, Any, Callable

from firmware.config import ConfigError
from robbit.commands.args import add_renamed
from robbit.commands.exits import EXIT_FAULT, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE
from robbit.commands.plant import PLANT_HELP, plant_scenario

if TYPE_CHECKING:
    from hil.scenario import Scenario

log = logging.getLogger(__name__)
Runner = Callable[..., tuple[str, dict[str, Any]]]  # hil.lockstep.run_lockstep and its kin


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "hil", help="run the controller against the simulated robot (default: the paper's experiment, lock-step)",
        description="Hardware-in-the-loop run: the controller drives the emulated EPOS2 (CANopen on a "
                    "python-can bus) and the emulated Arduino brake (serial protocol), which drive the "
                    "rigid-body plant. Writes a run folder with the CAN log, brake link log, tick records, "
                    "plant state, summary.json and PNG plots.")
    p.add_argument("--motor-torque-Nm", type=float, default=0.16, metavar="NM",
                   help="set torque T at the motor shaft while charging [Nm] (default: %(default)s, the paper's "
                        "experiment; the flywheel gets 2.4x: 0.384 Nm)")
    add_renamed(p, "--impulse-limit-Nms", "--impulse-limit", dest="impulse_limit", type=float, default=0.059,
                metavar="NMS", help="impulse limit dzeta_lim [Nms]")
    add_renamed(p, "--duration-s", "--duration", dest="duration", type=float, default=6.0, metavar="S",
                help="hopping time from rest [s]")
    p.add_argument("--shape", default="disc", help="foot: disc, disc:R,A or ellipse:SEMI_X,SEMI_Y[,OX,OY] in m")
    p.add_argument("--runtime", choices=("cpython", "board", "micropython", "mcu"), default="cpython",
                   help="cpython: the lab PC's firmware; board: the board's whole firmware (brake, EPOS2 "
                        "commissioning, control loop) on CPython; micropython: the same inside MicroPython "
                        "1.29, frames and bytes relayed at their virtual times, logs identical to board's; mcu: "
                        "the same inside MicroPython on an emulated Cortex-M (QEMU), the tick counted in "
                        "instructions")
    p.add_argument("--mcu", choices=("mps2-an385", "mps2-an500"), default=None,
                   help="with --runtime mcu: the QEMU machine, Cortex-M3 or Cortex-M7 (mps2-an385)")
    p.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep",
                   help="lockstep: virtual time, deterministic; realtime: wall clock, controller in its own "
                        "process on slcan and pty ports")
    p.add_argument("--brake-board", choices=("python", "avr"), default="python",
                   help="the brake board in the loop: python (the twin) or avr (the sketch's real image run by "
                        "simavr, in lock-step or paced to the wall clock)")
    p.add_argument("--latency-ms", type=float, default=0.0, metavar="MS",
                   help="controller's brake latency compensation [ms] (default: %(default)s = off)")
    p.add_argument("--speed-hold", action="store_true",
                   help="hold the trigger speed until the pin meets the block (firmware/speed_hold.py)")
    p.add_argument("--seed", type=int, default=0, help="seed: where the brake pins start")
    p.add_argument("--out", default="runs", metavar="DIR", help="folder for run folders")
    p.add_argument("--fault", action="append", default=[], metavar="NAME",
                   help="inject a fault (repeatable); see `robbit hil --list-faults`")
    p.add_argument("--list-faults", action="store_true", help="list the injectable faults and exit")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--plant", metavar="FILE", default=None, help=PLANT_HELP)
    p.set_defaults(func=run)


# the scenario and controller fields behind the options, to name the option in errors
_FLAGS = {"duration_s": "--duration-s", "motor_torque_Nm": "--motor-torque-Nm",
          "impulse_limit_Nms": "--impulse-limit-Nms", "brake_latency_ms": "--latency-ms", "seed": "--seed",
          "shape": "--shape", "runtime": "--runtime", "clock": "--clock", "unknown fault": "--fault",
          "brake_board": "--brake-board"}


def _with_flag(message: str) -> str:
    for field, flag in _FLAGS.items():
        if message.startswith(field):
            return "%s: %s" % (flag, message)
    return message


def _scenario(args: argparse.Namespace) -> Scenario:
    from hil.scenario import Scenario

    return Scenario(motor_torque_Nm=args.motor_torque_Nm, impulse_limit_Nms=args.impulse_limit, duration_s=args.duration,
                    shape=args.shape, runtime=args.runtime, clock=args.clock, seed=args.seed,
                    brake_latency_ms=args.latency_ms, faults=tuple(args.fault),
                    brake_board=args.brake_board,
                    controller={"speed_hold": 1} if args.speed_hold else {}).validate()


def print_summary(folder: str, summary: dict[str, Any], timing: dict[str, Any] | None = None) -> None:
    """The summary's figures as a table on stdout (``timing``: timing.json, if any)."""
    rows = [
        ("run folder", folder),
        ("mean speed (2nd half)", "%.3f m/s" % summary["mean_speed_m_per_s"]),
        ("impulse per distance", "-" if summary["impulse_per_distance_Ns"] is None
         else "%.4f Ns" % summary["impulse_per_distance_Ns"]),
        ("hops", "%d" % summary["hops"]),
        ("gait period", "-" if summary["gait_period_s"] is None else "%.3f s" % summary["gait_period_s"]),
        ("impulse limit", "%.4f Nms" % summary["impulse_limit_Nms"]),
        ("impulse error median", "-" if summary["impulse_error_median_Nms"] is None
         else "%+.5f Nms" % summary["impulse_error_median_Nms"]),
        ("impulse error p95 |.|", "-" if summary.get("impulse_error_p95_abs_Nms") is None
         else "%.5f Nms" % summary["impulse_error_p95_abs_Nms"]),
        ("distance", "%.3f m in %.2f s" % (summary["distance_m"], summary["duration_s"])),
    ]
    if "driven_against_block_max_ms" in summary:
        rows.append(("torque on engaged block", "longest %.1f ms, %d times" % (
            summary["driven_against_block_max_ms"], summary["driven_against_block_stretches"])))
    rows += [
        ("faults", ", ".join("%s at %.3f s" % (f["fault"], f["t_s"]) for f in summary["faults"]) or "none"),
    ]
    if timing:
        rows.append(("wall time", "%.2f s (%.1fx real time)" % (timing["wall_s"], timing["realtime_factor"] or 0)))
        p = timing.get("avr_pacing")
        if p:  # the AVR image in real time: did simavr keep up with the wall clock?
            rows.append(("brake board (simavr)", "%s simulated MHz, 16 needed; AVR %.3f s in %.3f s wall; kept up: %s"
                         % (p["simulated_MHz"], p["avr_s"] or 0, p["wall_s"] or 0, "yes" if p["kept_up"] else "NO")))
    for k, v in rows:
        print("%-24s %s" % (k, v))


def run(args: argparse.Namespace) -> int:
    """``robbit hil``: the scenario of ``args`` run and summarised. Exit 0 (done), 2 (the
    options refused), 1 (the run could not start), 130 (interrupted), 6 (ended in a fault)."""
    if args.list_faults:
        return _list_faults()
    sc = _checked_scenario(args)
    if sc is None:
        return EXIT_USAGE
    sc = plant_scenario(sc, args.plant, "hil")
    if sc is None:
        return EXIT_USAGE
    refusal = _realtime_refusal(sc)
    if refusal:
        print("robbit hil: %s" % refusal, file=sys.stderr)
        return EXIT_USAGE
    outcome = _run(args, sc, _runner(sc))
    if isinstance(outcome, int):
        return outcome
    folder, summary = outcome
    _report(args, folder, summary)
    if not args.no_plots:
        _draw_figures(folder)
    rows = summary.get("fault_injection") or []
    recovered = bool(rows) and all(r.get("recovered") for r in rows)
    return EXIT_FAULT if summary["faults"] and not recovered else EXIT_OK


def _list_faults() -> int:
    """Each injectable fault and its whole description, wrapped to the terminal's width
    (``COLUMNS``; 80 in a pipe) under a 23-column name column."""
    import shutil
    import textwrap

    from hil.faults import FAULTS

    width = max(shutil.get_terminal_size((80, 24)).columns, 60)
    for name, f in sorted(FAULTS.items()):
        print(textwrap.fill(f.doc, width=width, initial_indent="%-22s " % name, subsequent_indent=" " * 23,
                            break_long_words=False, break_on_hyphens=False))
    return EXIT_OK


def _checked_scenario(args: argparse.Namespace) -> Scenario | None:
    """The validated scenario, its controller settings checked too; None (after the
    one-line error naming the option) if either is refused."""
    from firmware.config import ControllerConfig
    from hil.robot import controller_config
    from hil.scenario import ScenarioError

    try:
        sc = _scenario(args)
        ControllerConfig(**controller_config(sc))
    except (ScenarioError, ConfigError) as e:
        print("robbit hil: %s" % _with_flag(str(e)), file=sys.stderr)
        return None
    return sc


def _realtime_refusal(sc: Scenario) -> str | None:
    """Why ``sc`` cannot run on the wall clock (a sentence), or None."""
    if sc.clock != "realtime":
        return None
    # the real-time harness runs the unchanged `robbit run` (CPython) against the
    # emulated devices; it has no injection points: the rehearsal rig has
    if sc.faults:
        return ("--fault is not injected with --clock realtime; use --clock lockstep, or inject it into the "
                "rehearsal rig: robbit rig%s --fault %s (then robbit run --config ...)"
                % (" --brake-board avr" if sc.brake_board == "avr" else "", sc.faults[0]))
    if sc.runtime != "cpython":
        return ("--runtime %s cannot run with --clock realtime: the real-time controller is robbit run on "
                "CPython, as on the lab PC; use --clock lockstep for MicroPython" % sc.runtime)
    return None


def _runner(sc: Scenario) -> Runner:
    """The harness of ``sc``: real time, the board's whole firmware (on CPython or in
    MicroPython), or the lab-PC firmware in lock-step (looked up now: tests patch it)."""
    # the three share the keywords robbit hil passes (out_root, folder, plots)
    if sc.clock == "realtime":
        from hil import realtime
        return realtime.run_realtime_hil
    if sc.runtime != "cpython":
        from hil import board_run
        return board_run.run_board_lockstep
    from hil import lockstep
    return lockstep.run_lockstep


def _run(args: argparse.Namespace, sc: Scenario, runner: Runner) -> tuple[str, dict[str, Any]] | int:
    """(folder, summary) of the run, or the exit status after a one-line error."""
    from hil.board_run import BoardStartUpError
    from hil.lockstep import StartUpError
    from host.micropython_runtime import MicroPythonUnavailable
    from host.recording import new_run_folder
    from sim_plant.avr_board import AvrBoardError

    # the folder first, so that an interrupted run can name it (the board runner makes
    # its own once its interpreter is there: a missing one leaves no empty folder)
    folder = None
    if runner.__name__ != "run_board_lockstep":
        folder = new_run_folder(args.out, sc.label() + ("_rt" if sc.clock == "realtime" else ""))
    extra = {"mcu": getattr(args, "mcu", None)} if sc.runtime == "mcu" else {}  # the emulated board's machine
    try:
        # the figures come after the summary (_draw_figures): the result first
        return runner(sc, out_root=args.out, folder=folder, plots=False, **extra)
    except KeyboardInterrupt:
        print("\nrobbit hil: interrupted; what was recorded is in %s" % (folder or "a folder under " + args.out),
              file=sys.stderr)
        return EXIT_INTERRUPTED
    except (MicroPythonUnavailable, BoardStartUpError, StartUpError, AvrBoardError) as e:
        log.debug("the run did not start", exc_info=True)
        if isinstance(e, MicroPythonUnavailable):
            print("robbit hil: --runtime %s needs %s: %s" % (sc.runtime, "qemu-system-arm and the MicroPython "
                  "image" if sc.runtime == "mcu" else "the pinned MicroPython", e), file=sys.stderr)
        elif isinstance(e, BoardStartUpError):
            print("robbit hil: %s (the run folder keeps the logs)" % e, file=sys.stderr)
        else:  # the run folder keeps what was recorded, with the reason in events.jsonl
            print("robbit hil: %s" % e, file=sys.stderr)
        return 1


def _draw_figures(folder: str) -> None:
    """The run's PNG figures (hil.plots, matplotlib's Agg backend), drawn once the
    summary is out: 1-2 s of matplotlib that the user need not wait for to read it."""
    sys.stdout.flush()
    from hil.plots import plot_run

    plot_run(folder)


def _report(args: argparse.Namespace, folder: str, summary: dict[str, Any]) -> None:
    """The summary as JSON, or as the table with the wall time and the next step."""
    if args.json:
        print(json.dumps({"folder": folder, "summary": summary}, indent=2, sort_keys=True))
        return
    from robbit.commands.next_step import say

    timing = None
    tpath = os.path.join(folder, "timing.json")
    if os.path.exists(tpath):
        with open(tpath) as f:
            timing = json.load(f)
    print_summary(folder, summary, timing)
    say(["report", folder])
