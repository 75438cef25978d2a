"""``robbit rig``: the emulated robot as the lab PC sees the real one, for rehearsing
``robbit run`` (the same interactive command, arm prompt and status line included).

stdout carries only the lab configuration (``robbit rig > rig.toml`` works);
stderr carries the rig's own status and events.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time

from robbit.commands.plant import PLANT_HELP, plant_scenario


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "rig", help="rehearsal rig: the emulated robot on an slcan pty and a brake pty, for `robbit run`",
        description="Start the emulated robot (EPOS2 behind an emulated slcan USB-CAN adapter, Arduino brake "
                    "on a second pseudo-terminal, the plant paced by the wall clock) and print the lab "
                    "configuration that points at it. Then, in another terminal: robbit run --config FILE. "
                    "Ctrl-C stops the rig.")
    p.add_argument("--write-config", metavar="FILE", default=None,
                   help="also write the lab configuration to FILE (for robbit run --config FILE)")
    p.add_argument("--record", metavar="DIR", default="runs", help="run.record in the written configuration")
    p.add_argument("--duration-s", type=_duration, default=6.0, metavar="S",
                   help="run.duration_s in the written configuration [s]")
    p.add_argument("--fault", action="append", default=[], metavar="NAME",
                   help="inject a fault into the rig, in the first run against it (repeatable); names: "
                        "robbit hil --list-faults")
    p.add_argument("--fault-at-s", type=_fault_at, default=1.5, metavar="S",
                   help="when the faults start, after the controller first commands torque [s]")
    p.add_argument("--motive-folder", default=None, metavar="DIR",
                   help="where the rig writes each run's plant truth as a Motive CSV take (250 Hz), named in the "
                        "written configuration's [tracking] folder (default: motive/ beside --write-config, else "
                        "in the working directory); each time the drive is enabled after a run the plant is put "
                        "back at rest on the start mark (robbit campaign)")
    p.add_argument("--seed", type=_seed, default=0, help="where the brake pins start")
    p.add_argument("--brake-board", choices=("python", "avr"), default="python",
                   help="the brake board behind the brake pty: python (the twin) or avr (the sketch's real image, "
                        "as a lab flashes it, run by simavr paced to the wall clock)")
    p.add_argument("--shape", default="disc", help="foot: disc, disc:R_M,A_M or ellipse:SEMI_X,SEMI_Y[,OX,OY] in m")
    p.add_argument("--status-every-s", type=_status_every, default=1.0, metavar="S",
                   help="rig status line interval [s]")
    p.add_argument("--stop-after-s", type=_stop_after, default=None, metavar="S",
                   help="stop the rig by itself after S seconds (scripts); default: run until Ctrl-C")
    p.add_argument("--no-rt-priority", dest="rt_priority", action="store_false",
                   help="do not ask for SCHED_FIFO for the emulated robot's loop")
    p.add_argument("--plant", metavar="FILE", default=None, help=PLANT_HELP)
    p.set_defaults(func=run)


def _conv(name, lo, hi, unit, integer=False):
    from robbit.commands.args import bounded_float, bounded_int

    return bounded_int(name, lo, hi, unit) if integer else bounded_float(name, lo, hi, unit)


_duration = _conv("--duration-s", 0.01, 3600.0, "s")
_fault_at = _conv("--fault-at-s", 0.0, 3600.0, "s")
_seed = _conv("--seed", 0, 2 ** 31 - 1, "", integer=True)
_status_every = _conv("--status-every-s", 0.05, 3600.0, "s")
_stop_after = _conv("--stop-after-s", 0.1, 7 * 86400.0, "s")


def run(args: argparse.Namespace) -> int:
    """``robbit rig``: start the rig, print its lab configuration, serve it until Ctrl-C
    (or ``--stop-after-s``); 0, 2 (bad arguments) or 1 (the rig cannot run / its brake
    board failed)."""
    problem = _write_config_problem(args.write_config)
    if problem:
        print("robbit rig: --write-config %s" % problem, file=sys.stderr)
        return 2
    built = _start_rig(args)
    if isinstance(built, int):
        return built
    sc, scheduling, rig = built
    try:
        _announce(args, sc, scheduling, rig)
        t, by = _serve(args, rig)
        return _report_end(sc, rig, t, by)
    finally:
        rig.close()


def _write_config_problem(path: str | None) -> str | None:
    """Why ``--write-config path`` cannot be written (None: it can, or none was given)."""
    from robbit.commands.args import out_place_problem

    if not path:
        return None
    problem = out_place_problem(os.path.dirname(os.path.abspath(path)))
    if problem or os.path.isdir(path):
        return problem or "%s is a folder; give a file name" % path
    return None


def _start_rig(args: argparse.Namespace) -> tuple | int:
    """(scenario, what scheduling was granted, the started rig), or the exit status
    after saying why it could not start."""
    from hil.lockstep import StartUpError
    from hil.rig import EmulatedRobot, ask_realtime_priority, check_faults
    from hil.scenario import Scenario, ScenarioError

    try:
        sc = Scenario(shape=args.shape, seed=args.seed, duration_s=args.duration_s,
                      brake_board=args.brake_board).validate()
        on_plant = plant_scenario(sc, args.plant, "rig")
        if on_plant is None:
            return 2
        sc = on_plant
        check_faults(args.fault, args.fault_at_s, args.duration_s)
        scheduling = ask_realtime_priority() if args.rt_priority else "normal scheduling"
        return sc, scheduling, EmulatedRobot(sc, faults=args.fault, fault_at_s=args.fault_at_s,
                                             takes_folder=_motive_folder(args))
    except ScenarioError as e:
        print("robbit rig: %s" % e, file=sys.stderr)
        return 2
    except StartUpError as e:  # the AVR image or its simulator cannot run here
        print("robbit rig: %s" % e, file=sys.stderr)
        return 1


def _motive_folder(args: argparse.Namespace) -> str:
    """The takes' folder, absolute (the written configuration is read from elsewhere)."""
    if args.motive_folder:
        return os.path.abspath(args.motive_folder)
    base = os.path.dirname(os.path.abspath(args.write_config)) if args.write_config else os.getcwd()
    return os.path.join(base, "motive")


def _announce(args: argparse.Namespace, sc, scheduling: str, rig) -> None:
    """The lab configuration on stdout (and in --write-config), the ready line and the
    next step on stderr."""
    from hil.wall_devices import toml_text
    from robbit.commands.next_step import say

    text = toml_text(rig.lab_sections(record=args.record))
    if args.write_config:
        with open(args.write_config, "w", encoding="utf-8") as f:
            f.write("# lab configuration of the rehearsal rig (robbit rig); valid while the rig runs\n")
            f.write(text)
    sys.stdout.write(text)
    sys.stdout.flush()
    err = sys.stderr
    err.write("rig ready (%s): drive behind slcan %s, brake on %s (%s)%s\n" % (
        scheduling, "%s (%s)" % (rig.links.paths["can"], rig.adapter.path),
        "%s (%s)" % (rig.links.paths["brake"], rig.brake.path),
        "the AVR image under simavr" if sc.brake_board == "avr" else "the python board",
        "; faults %s at %.2f s after the first torque"
        % (", ".join(args.fault), args.fault_at_s) if args.fault else ""))
    say(["run", "--config", args.write_config or "FILE"], stream=err, before="in another terminal",
        why="%sCtrl-C here stops the rig" % ("" if args.write_config else "FILE: the lab configuration this printed on "
                                                                "stdout, saved (robbit rig > FILE does it); "))


class _StopFlag:
    """SIGINT / SIGTERM as a flag, not an exception: the rig closes its ptys in order.
    A context manager that installs the handlers and restores the previous ones."""

    def __init__(self, limit_s: float | None) -> None:
        self.limit_s = limit_s
        self.by: int | None = None  # the signal that stopped the rig
        self._started = time.monotonic()
        self._previous: dict = {}

    def __enter__(self) -> "_StopFlag":
        # SIGINT explicitly: a rig started from a script may have inherited it ignored
        self._previous = {sig: signal.signal(sig, self._stop) for sig in (signal.SIGINT, signal.SIGTERM)}
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def _stop(self, signum, frame) -> None:
        self.by = signum

    def __call__(self) -> bool:
        """True once a signal came or the time limit [s] is up."""
        return self.by is not None or (self.limit_s is not None and time.monotonic() - self._started >= self.limit_s)


def _serve(args: argparse.Namespace, rig) -> tuple[float, int | None]:
    """Serve the rig until stopped, its events and status on stderr; (rig time [s],
    the signal that stopped it or None)."""
    err = sys.stderr

    def on_event(t, kind, text):
        err.write("rig t %7.2f s  %s: %s\n" % (t, kind, text))
        err.flush()

    def on_status(t, line):
        err.write(line + "\n")
        err.flush()

    with _StopFlag(args.stop_after_s) as should_stop:
        t = rig.serve(should_stop, on_event=on_event, on_status=on_status, status_every_s=args.status_every_s)
    return t, should_stop.by


def _report_end(sc, rig, t: float, by: int | None) -> int:
    """The closing lines on stderr (and simavr's pacing); the exit status."""
    err = sys.stderr
    hows: dict[int | None, str] = {signal.SIGINT: " (Ctrl-C)", signal.SIGTERM: " (SIGTERM)"}
    how = hows.get(by, "")
    err.write("\nrig stopped%s after %.1f s\n" % (how, t))
    if sc.brake_board == "avr":
        from hil.realtime_brake import brake_timing

        p = brake_timing(sc, rig.brake)["avr_pacing"]
        err.write("simavr: %s simulated MHz while running (real time needs 16), worst window %.2f of real "
                  "time, kept up: %s\n" % (p["simulated_MHz"], p["busy_max"], "yes" if p["kept_up"] else "NO"))
    if rig.brake_failed:
        err.write("robbit rig: %s\n" % rig.brake_failed)
        return 1
    return 0
