"""``robbit run``: drive the real robot from a lab configuration (TOML).

Order: validate the configuration -> open the ports -> pre-flight checks (no torque) ->
explicit arm (type ``arm``, or ``--yes``) -> real-time run with a live status line ->
safe state and flushed recording, whatever ends the run.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import TYPE_CHECKING, Any, TextIO

from firmware.config import ConfigError, ControllerConfig

if TYPE_CHECKING:
    from host.lab_config import LabConfig
    from host.recording import TickRecord


EPILOG = ("Exit status: 0 the run ended as planned; 2 the configuration or an option is refused; 3 a device "
          "could not be opened; 4 pre-flight refused the start-up; 5 not armed; 6 the run ended in a fault; "
          "130 interrupted (Ctrl-C, SIGTERM). Rehearse against the emulated robot first: robbit rig.")


def add_parsers(sub: argparse._SubParsersAction) -> None:
    from robbit.commands.args import add_renamed

    p = sub.add_parser("run", help="run the real robot (EPOS2 over CAN, Arduino brake over serial)",
                       description="Run the robot from a lab configuration: validate it, open the CAN adapter "
                                   "and the brake port, pre-flight checks without torque, then type 'arm' to "
                                   "start; every way out ends in the safe state. Template: lab.example.toml.",
                       epilog=EPILOG)
    p.add_argument("--config", required=True, metavar="LAB.toml",
                   help="lab configuration (template: lab.example.toml at the repository root)")
    p.add_argument("--check", action="store_true",
                   help="validate the configuration, print the resolved settings and exit; touches no device")
    add_renamed(p, "--duration-s", "--duration", dest="duration", type=float, default=None, metavar="S",
                help="override run.duration_s [s]")
    p.add_argument("--folder", default=None, metavar="DIR", help="recording folder (default: a new one under run.record)")
    p.add_argument("--yes", action="store_true", help="arm without asking (scripts, HIL)")
    p.add_argument("--skip-brake-test", action="store_true", help="pre-flight without the engage/release test")
    p.add_argument("--no-display", action="store_true", help="no live status line")
    p.add_argument("--allow-unsupervised-drive", action="store_true",
                   help="arm although drive.master_heartbeat_ms = 0 (the drive would not notice a dead PC; logged)")
    p.set_defaults(func=run)


def print_resolved(lab: LabConfig, path: str, stream: TextIO | None = None) -> None:
    """Every setting the run would use, with its unit, marking the defaults."""
    from firmware.config import FIELDS
    from host.lab_config import SCHEMA

    stream = stream or sys.stdout

    stream.write("# %s: valid; resolved settings (defaults marked)\n" % path)
    given = lab.given
    for section, fields in SCHEMA.items():
        stream.write("\n[%s]\n" % section)
        for name, spec in fields.items():
            value = getattr(lab, section)[name]
            notes = [n for n in (spec[1], "default" if name not in given.get(section, {}) else "") if n]
            stream.write("%-28s = %-22s # %s\n" % (name, _toml(value), ", ".join(notes)) if notes
                         else "%-28s = %s\n" % (name, _toml(value)))
        if section == "can" and lab.can_options:
            for k, v in lab.can_options.items():
                stream.write("options.%-20s = %s\n" % (k, _toml(v)))
    stream.write("\n[control]\n")
    for row in FIELDS:
        name, unit = row[0], row[1]
        notes = [n for n in (unit, "default" if name not in lab.control_fields else "") if n]
        stream.write("%-28s = %-22s # %s\n" % (name, _toml(getattr(lab.control, name)), ", ".join(notes)) if notes
                     else "%-28s = %s\n" % (name, _toml(getattr(lab.control, name))))


def _toml(v: Any) -> str:
    import json

    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    return repr(v)


def model_speed_estimate(cfg: ControllerConfig, duration_s: float = 10.0) -> float | None:
    """Converged speed [m/s] the full model predicts for this control (the robot has no
    sensor of its own position: the display shows this model figure beside the hop rate)."""
    import numpy as np

    from sim_plant.physics import simulate_batch

    r = simulate_batch(np.array([cfg.flywheel_torque_Nm]), np.array([cfg.impulse_limit_Nms]), duration_s=duration_s,
                       pause_s=cfg.flight_pause_ms * 1e-3, resume="pause")
    v = float(r["mean_speed_m_per_s"][0])
    return v if np.isfinite(v) else None


class StatusLine:
    """Live terminal display: state, flywheel speed, impulse per hop, hop count, and
    while the robot hops the hop rate and the model's speed estimate for the control
    (dropped once stale: fewer than two hops in the last RATE_WINDOW_S, or a fault). A
    fault (``fault(row)``) is named at once, in words with its cause."""

    RATE_WINDOW_S = 3.0

    def __init__(self, cfg: ControllerConfig, hz: float, stream: TextIO | None = None,
                 speed_estimate_m_per_s: float | None = None) -> None:
        self.cfg = cfg
        self.speed_estimate = speed_estimate_m_per_s
        self.every_s = 1.0 / hz if hz > 0 else None
        self.next_s = 0.0
        self.stream = stream or sys.stderr  # the stream of now, not of when this module was imported
        self.hop_times: list[float] = []  # [s] of the brake commands
        self.last_brake = 0
        self.last_impulse = 0
        self.fault_text: str | None = None
        self._width = 0  # of the last line written: a shorter one is padded over it

    def fault(self, row: dict) -> None:
        """The controller faulted (``row``: host.fault_event's): named from the next tick on."""
        from host.fault_event import fault_words

        self.fault_text = fault_words(row)
        self.next_s = 0.0  # at once, not at the next display period

    def __call__(self, t_s: float, rec: TickRecord) -> None:
        if rec.brake and not self.last_brake:
            self.hop_times.append(t_s)
            self.last_impulse = rec.impulse_uNms
        self.last_brake = rec.brake
        if self.every_s is None or t_s < self.next_s:
            return
        self.next_s = t_s + self.every_s
        text = self.text(t_s, rec)
        self.stream.write("\r" + text.ljust(self._width))
        self._width = len(text)
        self.stream.flush()

    def text(self, t_s: float, rec: TickRecord) -> str:
        """The line for the tick record ``rec`` at ``t_s`` [s]."""
        from firmware.states import FAULT, state_name

        w = rec.velocity_rpm * 2 * math.pi / 60.0 / self.cfg.gear_ratio
        state = state_name(rec.state)
        if self.fault_text is not None or rec.state == FAULT:
            state = "FAULT %s" % (self.fault_text or "")
        parts = [" t %6.2f s  %-6s" % (t_s, state.strip()), "flywheel %6.1f rad/s" % w,
                 "impulse/hop %.4f Nms" % (self.last_impulse * 1e-6), "hops %3d" % len(self.hop_times)]
        recent = [t for t in self.hop_times if t > t_s - self.RATE_WINDOW_S]
        if len(recent) > 1 and rec.state != FAULT and self.fault_text is None:
            parts.append("%.2f Hz" % ((len(recent) - 1) / (recent[-1] - recent[0])))
            if self.speed_estimate is not None:
                parts.append("speed %.2f m/s (model)" % self.speed_estimate)
        return "  ".join(parts) + " "


def run(args: argparse.Namespace) -> int:
    """``robbit run``: the exit status (EPILOG)."""
    from robbit.commands.exits import EXIT_USAGE
    from host.recording import new_run_folder

    lab = _load(args.config)
    if lab is None:
        return EXIT_USAGE
    duration = _duration(args, lab)
    if duration is None:
        return EXIT_USAGE
    if args.check:
        return _check_only(lab, args.config)
    if not _record_place_ok(args, lab):
        return EXIT_USAGE
    # before any device is opened: once the drive is commissioned its link must never pause
    speed_estimate = None if args.no_display else model_speed_estimate(lab.control)
    folder = args.folder or new_run_folder(lab.run["record"], "lab")
    return _session(args, lab, duration, folder, speed_estimate)


def _load(path):
    """The lab configuration, or None (said on stderr) when it is refused."""
    from host.lab_config import load_lab_config

    try:
        return load_lab_config(path)
    except ConfigError as e:
        print("robbit run: %s" % e, file=sys.stderr)
        return None


def _duration(args, lab):
    """The run's duration [s] (--duration-s over run.duration_s), or None (said) when out of range."""
    duration = args.duration if args.duration is not None else lab.run["duration_s"]
    if not (math.isfinite(duration) and 0 < duration <= 3600):
        print("robbit run: --duration-s must be in (0, 3600] s, got %s s" % duration, file=sys.stderr)
        return None
    return duration


def _check_only(lab, path):
    """--check: the resolved settings and the next step; touches no device."""
    from robbit.commands.next_step import line

    print_resolved(lab, path)
    print("# " + line(["run", "--config", path], why="pre-flight without torque, then type 'arm'"))
    return 0


def _record_place_ok(args, lab):
    """Whether the recording's place (--folder or run.record) can be written (else said)."""
    from robbit.commands.args import out_place_problem

    place = args.folder or lab.run["record"]
    problem = out_place_problem(place)
    if problem:
        print("robbit run: %s %s" % ("--folder" if args.folder else "run.record", problem), file=sys.stderr)
        return False
    return True


def _session(args, lab, duration, folder, speed_estimate):
    """Open the devices, pre-flight, arm and run; the session makes the robot safe and
    closes everything on every way out. Returns the exit status."""
    from robbit.commands.exits import EXIT_DEVICE, EXIT_INTERRUPTED
    from host.lab import DeviceOpenError, LabSession

    status = session = None
    ran = False
    try:
        with LabSession(lab, folder, allow_unsupervised=args.allow_unsupervised_drive) as session:
            status = _preflight(session, args, lab, folder)
            if status is None:
                status = _arm(session, args, lab, folder)
            if status is None:
                ran = True
                status = _armed_run(session, args, lab, duration, folder, speed_estimate)
    except DeviceOpenError as e:
        from host.ports.adapter_probe import AdapterAbsentError

        print("robbit run: %s%s" % ("" if isinstance(e.cause, AdapterAbsentError) else "cannot open the devices: ", e),
              file=sys.stderr)
        status = EXIT_DEVICE
    except KeyboardInterrupt:
        print("robbit run: interrupted; the robot was made safe; recording: %s" % folder, file=sys.stderr)
        status = EXIT_INTERRUPTED
    if session is not None and session.disarm_error:
        print("robbit run: the drive's watch of this PC could not be switched off (%s): it will report a "
              "heartbeat error (EMCY 0x8130, in its error history); the next pre-flight resets the fault"
              % session.disarm_error, file=sys.stderr)
    if status == EXIT_DEVICE and not args.folder:
        _remove_if_empty(folder)
    if ran:  # the last line, after every way the run ended was said (the robot made safe, the devices closed)
        from robbit.commands.next_step import say

        say(["report", folder])
    return status


def _preflight(session, args, lab, folder, prog="robbit run"):
    """Pre-flight without torque, its report on stderr; None when it passed, else the exit
    status (``prog``: the command that says so, e.g. robbit campaign)."""
    from robbit.commands.exits import EXIT_PREFLIGHT
    from robbit.commands.next_step import say
    from host.lab import PreflightError

    print("pre-flight (no torque): waiting for the brake board's READY on %s (up to %.1f s), then "
          "commissioning the drive (node %d on %s %s)%s ..." % (
              lab.brake["port"], lab.brake["ready_timeout_s"], lab.can["node_id"], lab.can["interface"],
              lab.can["channel"], "" if args.skip_brake_test else ", then a brake engage/release test"),
          file=sys.stderr)
    try:
        report = session.preflight(test_brake=not args.skip_brake_test)
    except PreflightError as e:
        print("%s: pre-flight failed:" % prog, file=sys.stderr)
        for name, ok, detail in e.report:
            print(check_line(name, ok, detail), file=sys.stderr)
        say(["epos2", "--config", args.config, "faults"], stream=sys.stderr, before="fix the failed check",
            why="the drive's error history; then run again; recording: %s" % folder)
        return EXIT_PREFLIGHT
    for name, ok, detail in report:
        print(check_line(name, ok, detail), file=sys.stderr)
    return None


def check_line(name: str, ok: bool, detail: str) -> str:
    """One pre-flight row as printed: ``  [ok] NAME (DETAIL)``, the parentheses left out
    when the check has nothing to add (an empty ``detail``)."""
    text = "  [%s] %s" % ("ok" if ok else "FAILED", name)
    return text + (" (%s)" % detail if detail else "")


def _arm(session, args, lab, folder, prog="robbit run", again=None):
    """The operator's 'arm' (skipped with --yes), the links kept alive meanwhile; None
    when armed with both links still up, else the exit status (``prog`` says so;
    ``again``: the command words to try again, default robbit run's)."""
    from robbit.commands.exits import EXIT_NOT_ARMED, EXIT_PREFLIGHT
    from robbit.commands.next_step import say

    if args.yes:
        return None
    with session.keep_alive():  # the drive's heartbeat consumer must keep hearing us
        try:
            answer = input("Type 'arm' to apply motor torque T = %.3f Nm: " % lab.control.motor_torque_Nm)
        except EOFError:
            answer = ""
        except KeyboardInterrupt:  # the terminal echoed ^C after the prompt: what follows starts a line
            sys.stdout.flush()
            sys.stderr.write("\n")
            raise
    if answer.strip().lower() != "arm":
        session.end_supervision()  # before anything else: our heartbeat pauses from here on
        print("%s: not armed; nothing was driven" % prog, file=sys.stderr)
        say(again or ["run", "--config", args.config], stream=sys.stderr, why="again, and type 'arm' to start")
        return EXIT_NOT_ARMED
    lost = session.link_problem()
    if lost:  # e.g. the drive's heartbeat stopped while the operator decided
        session.end_supervision()
        print("%s: %s while waiting to arm; nothing was driven; run again (pre-flight "
              "commissions the drive afresh); recording: %s" % (prog, lost, folder), file=sys.stderr)
        return EXIT_PREFLIGHT
    return None


def _armed_run(session, args, lab, duration, folder, speed_estimate):
    """The real-time run with the live status line, then its figures and how it ended
    (the next step is _session's, the last line); returns the exit status."""
    from robbit.commands.exits import EXIT_FAULT, EXIT_INTERRUPTED

    display = None
    if not args.no_display:
        display = StatusLine(lab.control, lab.run["display_hz"], speed_estimate_m_per_s=speed_estimate)
        print("running %.1f s; Ctrl-C stops safely" % duration, file=sys.stderr)
    from host.fault_event import fault_words

    wall0 = time.monotonic()
    timing = session.run(duration, on_tick=display, on_fault=None if display is None else display.fault)
    if display is not None:
        sys.stderr.write("\n")
    print("recording: %s" % folder)
    print("hops: %d, faults: %s, ran %.2f s; period error p50 %s us, p99 %s us" % (
        timing["hops"], "; ".join(fault_words(f) for f in timing["faults"]) or "none", time.monotonic() - wall0,
        timing.get("period_error_p50_us"), timing.get("period_error_p99_us")))
    sys.stdout.flush()  # before the lines on stderr: in this order on a terminal and in a pipe alike
    if timing["faults"]:
        first = timing["faults"][0]
        print("robbit run: the run ended in a fault at %.2f s: %s; the robot was made safe"
              % (first["t_s"], fault_words(first)), file=sys.stderr)
    if timing.get("stopped_by"):
        print("robbit run: interrupted (%s); the robot was made safe" % timing["stopped_by"], file=sys.stderr)
        return EXIT_INTERRUPTED
    return EXIT_FAULT if timing["faults"] else 0


def _remove_if_empty(folder):
    """A run that never opened its devices leaves no folder of empty files behind."""
    import os
    import shutil

    try:
        files = [os.path.join(d, f) for d, _, fs in os.walk(folder) for f in fs]
        if all(os.path.getsize(f) == 0 for f in files):
            shutil.rmtree(folder)
    except OSError:  # a folder left behind is untidy, not wrong: the error said what failed
        pass
