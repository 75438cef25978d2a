"""``robbit campaign``: the experiment series of the paper's Section V on the real robot
(or the rehearsal rig): ``run`` plans every (motor torque, impulse limit) pair in a
seeded order and runs them one after the other with one pre-flight and one arm,
``resume`` goes on with a stopped campaign, ``report`` tabulates it and draws
Figs. 11 and 12. The state machine is hil/campaign/; this module is its terminal.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import TYPE_CHECKING, Any

from robbit.commands.args import bounded_float, bounded_int

if TYPE_CHECKING:
    from hil.campaign.plan import PlanEntry
    from hil.campaign.state import CampaignState
    from host.lab_config import LabConfig

EPILOG = ("Exit status: 0 every run finished, or stopped with q; 2 an option or the configuration is refused; "
          "3 a device could not be opened; 4 pre-flight refused the start-up; 5 not armed; 130 interrupted "
          "(Ctrl-C): the robot made safe, the campaign's state saved: robbit campaign resume DIR goes on.")


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("campaign", help="the experiment series: every control pair, one pre-flight, resumable",
                       description="Run a series of lab runs over a grid of controls (the paper's Section V), "
                                   "resume a stopped one, or report it (table, campaign.csv/json, fig12.png, "
                                   "fig11.png).", epilog=EPILOG)
    cmds = p.add_subparsers(dest="campaign_command", metavar="{run,resume,report}", required=True)
    r = cmds.add_parser("run", help="plan and run a new campaign", epilog=EPILOG,
                        description="Plan every pair of --motor-torque-Nm and --impulse-limit-Nms (each a list "
                                    "a,b,c or START:STOP:COUNT) in an order shuffled from --seed, write "
                                    "DIR/plan.json, pre-flight and arm once, then prompt before each run.")
    r.add_argument("--config", required=True, metavar="LAB.toml", help="lab configuration (lab.example.toml)")
    r.add_argument("--motor-torque-Nm", required=True, metavar="LIST", help="motor torques [Nm]: a,b,c or START:STOP:COUNT")
    r.add_argument("--impulse-limit-Nms", required=True, metavar="LIST",
                   help="impulse limits dzeta_lim [Nms]: a,b,c or START:STOP:COUNT")
    r.add_argument("--duration-s", type=_duration, default=None, metavar="S", help="each run's duration [s] "
                   "(default: the configuration's run.duration_s)")
    r.add_argument("--out", required=True, metavar="DIR", help="the campaign's folder (new, or empty)")
    r.add_argument("--seed", type=_seed, default=0, help="the shuffle of the run order")
    _session_options(r)
    r.set_defaults(func=run_new)
    s = cmds.add_parser("resume", help="go on with a stopped campaign: the runs not yet finished", epilog=EPILOG)
    s.add_argument("out", metavar="DIR", help="the campaign's folder")
    s.add_argument("--config", default=None, metavar="LAB.toml", help="lab configuration (default: the plan's)")
    _session_options(s)
    s.set_defaults(func=resume)
    t = cmds.add_parser("report", help="the campaign's table, campaign.csv/json, fig12.png and fig11.png")
    t.add_argument("out", metavar="DIR", help="the campaign's folder")
    t.add_argument("--config", default=None, metavar="LAB.toml",
                   help="the lab configuration whose [tracking] names the Motive folder (default: the plan's)")
    t.add_argument("--fig11-run", type=_run_number, default=None, metavar="K",
                   help="the run drawn in fig11.png (default: the first tracked one)")
    t.add_argument("--no-hil", action="store_true", help="fig12.png without the lock-step HIL runs of the controls")
    t.set_defaults(func=report)


def _session_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--yes", action="store_true", help="arm without asking (the prompts before each run remain)")
    p.add_argument("--skip-brake-test", action="store_true", help="pre-flight without the engage/release test")
    p.add_argument("--allow-unsupervised-drive", action="store_true",
                   help="arm although drive.master_heartbeat_ms = 0 (logged)")


_duration = bounded_float("--duration-s", 0.01, 3600.0, "s")
_seed = bounded_int("--seed", 0, 2 ** 31 - 1)
_run_number = bounded_int("--fig11-run", 1, 100000)


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def run_new(args: argparse.Namespace) -> int:
    """``robbit campaign run``: plan, then run; the exit status (EPILOG)."""
    from hil.campaign.plan import PLAN_FILE, PlanError, make_plan, parse_axis, write_plan
    from robbit.commands.args import out_place_problem
    from robbit.commands.exits import EXIT_USAGE
    from robbit.commands.run import _load

    problem = out_place_problem(args.out)
    if not problem and os.path.exists(os.path.join(args.out, PLAN_FILE)):
        problem = "%s holds a campaign already: robbit campaign resume %s goes on with it" % (args.out, args.out)
    if problem:
        _say("robbit campaign: --out %s" % problem)
        return EXIT_USAGE
    lab = _load(args.config)
    if lab is None:
        return EXIT_USAGE
    try:
        torques = parse_axis(args.motor_torque_Nm, "--motor-torque-Nm", "Nm", 0.001, 10.0)
        limits = parse_axis(args.impulse_limit_Nms, "--impulse-limit-Nms", "Nms", 0.0001, 1.0)
        plan = make_plan(torques, limits, args.seed)
    except PlanError as e:
        _say("robbit campaign: %s" % e)
        return EXIT_USAGE
    duration = args.duration_s if args.duration_s is not None else lab.run["duration_s"]
    labs = _labs(lab, plan)
    if labs is None:
        return EXIT_USAGE
    os.makedirs(args.out, exist_ok=True)
    write_plan(args.out, plan, {"seed": args.seed, "duration_s": duration, "config": os.path.abspath(args.config),
                                "motor_torque_Nm": torques, "impulse_limit_Nms": limits})
    _say("plan: %d runs in %s/plan.json (seed %d), %.1f s each" % (len(plan), args.out, args.seed, duration))
    from hil.campaign.state import CampaignState

    state = CampaignState(args.out, plan)
    state.save()
    return _campaign(args, lab, labs, state, duration)


def resume(args: argparse.Namespace) -> int:
    """``robbit campaign resume DIR``: the runs not yet finished; the exit status."""
    from hil.campaign.plan import PlanError, read_plan
    from hil.campaign.state import CampaignState, StateError
    from robbit.commands.exits import EXIT_USAGE
    from robbit.commands.next_step import say
    from robbit.commands.run import _load

    try:
        plan, meta = read_plan(args.out)
        state = CampaignState.load(args.out, plan)
    except (PlanError, StateError) as e:
        _say("robbit campaign: %s" % e)
        return EXIT_USAGE
    if state.next_entry() is None:
        _say("robbit campaign: every run of %s is finished (%s)" % (args.out, _counts(state)))
        say(["campaign", "report", args.out], why="the table and the figures")
        return 0
    args.config = args.config or meta.get("config")
    lab = _load(args.config)
    labs = None if lab is None else _labs(lab, plan)
    if labs is None:
        return EXIT_USAGE
    _say("resuming %s: %s; last stopped: %s" % (args.out, _counts(state), state.stopped or "-"))
    return _campaign(args, lab, labs, state, float(meta["duration_s"]))


def _labs(lab: LabConfig, plan: list[PlanEntry]) -> dict[int, LabConfig] | None:
    """Every run's lab configuration, or None (said) when one is refused."""
    from firmware.config import ConfigError
    from hil.campaign.session import run_labs

    try:
        return run_labs(lab, plan)
    except ConfigError as e:
        _say("robbit campaign: %s" % e)
        return None


def _counts(state: CampaignState) -> str:
    return ", ".join("%d %s" % (n, s) for s, n in state.counts().items() if n)


def _campaign(args: argparse.Namespace, lab: LabConfig, labs: dict[int, LabConfig], state: CampaignState,
              duration_s: float) -> int:
    """Open the devices once, pre-flight, arm, then the runner; the robot safe and the
    state saved on every way out. Returns the exit status."""
    from hil.campaign.session import preflight_lab
    from host.lab import DeviceOpenError, LabSession
    from robbit.commands.exits import EXIT_DEVICE, EXIT_INTERRUPTED

    from hil.campaign.report import model_points

    estimates = model_points({k: v.control for k, v in labs.items()}, duration_s)  # before any device
    folder = _session_folder(state.folder)
    first = preflight_lab(labs)
    try:
        with LabSession(first, folder, allow_unsupervised=args.allow_unsupervised_drive) as session:
            status = _start(session, args, first, folder, state)
            if status is not None:
                return status
            outcome = _run_series(session, args, labs, state, duration_s, estimates)
    except DeviceOpenError as e:
        _say("robbit campaign: cannot open the devices: %s" % e)
        return EXIT_DEVICE
    except KeyboardInterrupt:
        sys.stderr.write("\n")
        state.save(stopped=state.stopped or "interrupted (Ctrl-C)")
        outcome = "interrupted"
    return _ending(state, outcome, EXIT_INTERRUPTED)


def _session_folder(out: str) -> str:
    """DIR/session_<N>: the pre-flight, can.log and brake_link.log of this sitting."""
    n = 1
    while os.path.exists(os.path.join(out, "session_%d" % n)):
        n += 1
    return os.path.join(out, "session_%d" % n)


def _start(session: Any, args: argparse.Namespace, lab: LabConfig, folder: str, state: CampaignState) -> int | None:
    """Pre-flight and arm once (robbit run's steps), then the drive disabled until the
    first run; None when the series may start, else the exit status."""
    from robbit.commands.run import _arm, _preflight

    status = _preflight(session, args, lab, folder, prog="robbit campaign")
    if status is None:
        again = ["campaign", "resume", state.folder]
        status = _arm(session, args, lab, folder, prog="robbit campaign", again=again)
    session.safe()
    session.end_supervision()
    return status


def _run_series(session: Any, args: argparse.Namespace, labs: dict[int, LabConfig], state: CampaignState,
                duration_s: float, estimates: dict[int, dict[str, Any]]) -> str:
    """The runner over ``state`` on the armed session; its outcome."""
    from hil.campaign.runner import CampaignRunner
    from hil.campaign.session import CampaignSession

    series = CampaignSession(session, labs, state.folder, duration_s, state)
    _say(series.error_history_change()[1])  # the baseline

    def ask(text: str) -> str:
        with session.hold_disabled():
            try:
                return input(text)
            except EOFError:
                return "q"

    def run_one(entry: PlanEntry) -> dict[str, Any]:
        return _one_run(series, entry, labs[entry.run], estimates.get(entry.run, {}), args.config)

    return CampaignRunner(state, ask, run_one, _say).go()


def _one_run(series: Any, entry: PlanEntry, lab: LabConfig, model: dict[str, Any],
             config_path: str) -> dict[str, Any]:
    """Enable the drive, run with the live line, say the result; the attempt record."""
    from robbit.commands.run import StatusLine, check_line

    _say("run %d: enabling the drive (commissioning) ..." % entry.run)
    folder, failed = series.enable(entry)
    if failed is not None:
        for name, ok, detail in failed:
            _say(check_line(name, ok, detail))
        why = "; ".join("%s: %s" % (n, d) for n, ok, d in failed if not ok)
        _say("run %d: the drive could not be enabled (%s); the robot is safe; fix it, then run it again" % (entry.run, why))
        return {"status": "failed", "why": why}
    display = StatusLine(lab.control, lab.run["display_hz"], speed_estimate_m_per_s=model.get("mean_speed_m_per_s"))
    _say("running %.1f s; Ctrl-C stops safely (the campaign's state is saved)" % series.duration_s)
    attempt = series.run(folder, on_tick=display, on_fault=display.fault)
    sys.stderr.write("\n")
    attempt["drive_errors_new"], history = series.error_history_change()
    attempt["tracking"] = _tracked(series, folder, config_path, attempt["started_unix_s"])
    _say(_result_line(entry, attempt, model))
    _say(history)
    return attempt


def _tracked(series: Any, folder: str, config_path: str, started_s: float) -> dict[str, Any] | None:
    """The run's tracked point when its Motive take is there already (the rig writes it
    at once), else None (robbit campaign report looks again)."""
    from hil.campaign.report import track_run

    return track_run(folder, config_path, series.state, started_s, wait_s=1.5)


def _result_line(entry: PlanEntry, a: dict[str, Any], model: dict[str, Any]) -> str:
    """``run K done: hops, gait period, speed (tracked or the model's), fault; folder``."""
    period = "%.3f s" % a["gait_period_s"] if a.get("gait_period_s") else "-"
    t = a.get("tracking") or {}
    if t.get("mean_speed_m_per_s") is not None:
        speed = "%.3f m/s (tracked, %s)" % (t["mean_speed_m_per_s"], t.get("alignment", ""))
    else:
        v = model.get("mean_speed_m_per_s")
        speed = "not tracked yet (model %s)" % ("%.3f m/s" % v if v is not None else "-")
    words = {"done": "done", "faulted": "FAULTED (the robot was made safe)",
             "interrupted": "interrupted (%s; the robot was made safe)" % a.get("stopped_by")}[a["status"]]
    return ("run %d %s: hops %d, gait period %s, speed %s, fault %s; folder %s"
            % (entry.run, words, a.get("hops", 0), period, speed, a.get("fault") or "none", a.get("folder")))


def _ending(state: CampaignState, outcome: str, interrupted_status: int) -> int:
    """The last lines: what happened and what to do next; the exit status."""
    from robbit.commands.next_step import say

    _say("campaign %s: %s; state saved in %s" % (outcome, _counts(state), state.path))
    if outcome == "finished":
        say(["campaign", "report", state.folder], why="the table, campaign.csv/json, fig12.png and fig11.png")
        return 0
    say(["campaign", "resume", state.folder], why="goes on with the runs not yet finished, repeats none")
    return interrupted_status if outcome == "interrupted" else 0


def report(args: argparse.Namespace) -> int:
    """``robbit campaign report DIR``: the table on stdout, the files in DIR."""
    from hil.campaign.report import CampaignReportError, write_report
    from robbit.commands.exits import EXIT_USAGE

    try:
        lines = write_report(args.out, config=args.config, fig11_run=args.fig11_run, with_hil=not args.no_hil,
                             say=_say)
    except CampaignReportError as e:
        _say("robbit campaign report: %s" % e)
        return EXIT_USAGE
    print("\n".join(lines))
    return 0
