"""``robbit report RUN_DIR``: what happened in a run, from its folder (HIL, rehearsal
rig or lab): state and fault names, statusword in hex, impulse per hop, the brake link
decoded frame by frame and a figure, all in one time base (hil.run_report)."""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from hil.run_report import RunFolder
    from robbit.commands.args import SubParsers


def add_parsers(sub: SubParsers) -> None:
    p = sub.add_parser("report", help="look at a run afterwards: states, faults, hops, brake link, figure",
                       description="Read a run folder written by robbit run, robbit hil or a rehearsal on "
                                   "robbit rig and print what happened; writes report.txt, report.json, "
                                   "brake_link.txt and report.png into --out. Times are seconds since the "
                                   "controller's start.")
    p.add_argument("run_dir", metavar="RUN_DIR", help="the run folder")
    p.add_argument("--out", default=None, metavar="DIR", help="folder for the report files (default: RUN_DIR/report)")
    p.add_argument("--distance-m", type=_distance, default=None, metavar="M",
                   help="distance the robot travelled, measured with a tape [m]; stored in RUN_DIR/measured.json")
    p.add_argument("--tracking-csv", default=None, metavar="FILE",
                   help="tracked pose over time (header t_s,x_m,y_m,phi_rad): distance and mean speed "
                        "(second half), stored in RUN_DIR/measured.json")
    p.add_argument("--tracking-motive", default=None, metavar="FILE",
                   help="OptiTrack Motive's CSV export of the run (a rigid body, quaternion rotation): read with "
                        "--config's [tracking] axes, its clock aligned to the run's on the brake engagements "
                        "(residual in ms printed, kept in RUN_DIR/motive/), then used as --tracking-csv")
    p.add_argument("--config", default=None, metavar="LAB_TOML",
                   help="the lab configuration whose [tracking] maps Motive's axes to the robot's "
                        "(default: Y up, X forward, rigid body \"robbit\")")
    p.add_argument("--compare-hil", default=None, metavar="HIL_DIR",
                   help="a lock-step robbit hil folder with the same control: its cycles go in red beside the "
                        "tracked ones in fig11_cycles.png")
    p.add_argument("--no-plots", action="store_true", help="skip report.png")
    p.add_argument("--brake-lines", type=_lines, default=40, metavar="N",
                   help="brake commands and answers printed (all are in brake_link.txt)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=run)


def _conv(name: str, lo: float, hi: float, unit: str, integer: bool = False) -> Callable[[str], float]:
    from robbit.commands.args import bounded_float, bounded_int

    return bounded_int(name, int(lo), int(hi), unit) if integer else bounded_float(name, lo, hi, unit)


_distance = _conv("--distance-m", 0.0, 1000.0, "m")
_lines = _conv("--brake-lines", 0, 100000, "", integer=True)


def run(args: argparse.Namespace) -> int:
    """The report command: print and write the report of ``args.run_dir``; the exit status."""
    from hil.run_report import ReportError, RunFolder

    try:
        folder = RunFolder(args.run_dir)
    except ReportError as e:
        return _refuse(str(e))
    out = args.out or os.path.join(args.run_dir, "report")
    problem = _args_problem(args, out)
    if problem:
        return _refuse(problem)
    if args.tracking_motive:  # aligned to the run's clock, then the --tracking-csv path
        from hil.motive_tracking import motive_tracking

        got = motive_tracking(folder, args.tracking_motive, args.config,
                              other_measurement=args.distance_m is not None or bool(args.tracking_csv))
        if got.problem:
            return _refuse(got.problem)
        args.tracking_csv = got.csv_path
        print(got.line, file=sys.stderr if args.json else sys.stdout)
    if args.distance_m is not None or args.tracking_csv:
        problem = _store_measurement(folder, args.distance_m, args.tracking_csv)
        if problem:
            return _refuse(problem)
    frames, counters = folder.brake_frames()
    lines, data = _report(folder, frames, counters, args.brake_lines)
    point = data["experiment_point"]
    os.makedirs(out, exist_ok=True)
    if not args.no_plots and folder.ticks.get("t_s"):
        _plots(folder, frames, point, args.compare_hil, out, lines)
    _write_files(out, lines, frames, data)
    if args.json:
        print(json.dumps(data, indent=2, sort_keys=True))
    else:
        print("\n".join(lines))
        print("report files: %s" % out)
        _next(folder, point, os.path.join(out, "report.png") if os.path.exists(os.path.join(out, "report.png"))
              else os.path.join(out, "report.txt"))
    return 0


def _refuse(problem: str) -> int:
    """Say on stderr why the command cannot run; the exit status (2)."""
    print("robbit report: %s" % problem, file=sys.stderr)
    return 2


def _args_problem(args: argparse.Namespace, out: str) -> str | None:
    """What is wrong with the options (``--compare-hil`` folder, the ``out`` folder,
    both measurements given), or None."""
    from hil.run_report import ReportError, RunFolder
    from robbit.commands.args import out_place_problem

    if args.compare_hil:
        try:
            RunFolder(args.compare_hil)
        except ReportError as e:
            return "--compare-hil: %s" % e
        if not os.path.exists(os.path.join(args.compare_hil, "plant.csv")):
            return "--compare-hil %s has no plant.csv: give a lock-step robbit hil folder" % args.compare_hil
    problem = out_place_problem(out)
    if problem:
        return "--out %s" % problem
    if args.distance_m is not None and args.tracking_csv:
        return "give --distance-m or --tracking-csv, not both"
    return None


def _store_measurement(folder: RunFolder, distance_m: float | None, tracking_csv: str | None) -> str | None:
    """Store the measured travel (a tape's ``distance_m`` [m], else the tracked pose
    in ``tracking_csv``) with the run and add it to ``folder``; what is wrong with the
    tracking file, or None."""
    from hil.run_report import ReportError, read_tracking
    from host.recording import write_json_atomic

    try:
        measured = (read_tracking(tracking_csv) if tracking_csv
                    else {"distance_m": distance_m, "source": "tape"})
    except ReportError as e:
        return str(e)
    write_json_atomic(os.path.join(folder.path, "measured.json"), measured)
    folder.add_measurement(measured)
    if tracking_csv:  # kept with the run, in the report's time base (t_s since the start)
        import shutil

        shutil.copyfile(tracking_csv, os.path.join(folder.path, "tracking.csv"))
    elif os.path.exists(os.path.join(folder.path, "tracking.csv")):
        os.remove(os.path.join(folder.path, "tracking.csv"))  # a tape measurement replaces it
    return None


def _report(folder: RunFolder, frames: list[dict[str, Any]], counters: dict[str, dict[str, int]],
            brake_lines: int) -> tuple[list[str], dict[str, Any]]:
    """The report's text lines (at most ``brake_lines`` brake frames) and its JSON
    data, with the Fig. 12 point (speed m/s, impulse per travelled distance Ns: N m s
    of impulse per m, the unit of the JSON key and the figures) when the run was measured."""
    from analysis.notation import IPD_KEY, ipd_text
    from hil.run_report import text_report

    lines = text_report(folder, frames, counters, max_brake_lines=brake_lines)
    data = _as_json(folder, frames, counters)
    point = data["experiment_point"]
    if point is not None:
        lines.append("Fig. 12 point  speed %.3f m/s, impulse per travelled distance %s (measured: %s)" % (
            point["mean_speed_m_per_s"], ipd_text(point[IPD_KEY]), point["source"]))
    return lines, data


def _plots(folder: RunFolder, frames: list[dict[str, Any]], point: dict[str, Any] | None,
           compare_hil: str | None, out: str, lines: list[str]) -> None:
    """report.png, the Fig. 11 cycles (beside ``compare_hil``'s, if given; may add to
    ``lines``) and, for a measured run, the Fig. 12 point, into the folder ``out``."""
    from hil.run_report_plots import plot_report

    plot_report(folder, frames, os.path.join(out, "report.png"),
                gear_ratio=folder.summary.get("gear_ratio", 2.4))
    _fig11(folder, compare_hil, out, lines)
    if point is not None:
        from hil.plots import plot_speed_vs_impulse

        plot_speed_vs_impulse([point], os.path.join(out, "fig12_point.png"),
                              title="this run, measured (%s), beside the cube of eq. 21" % point["source"])


def _write_files(out: str, lines: list[str], frames: list[dict[str, Any]], data: dict[str, Any]) -> None:
    """report.txt, brake_link.txt (one frame a line, t_s since the controller's start)
    and report.json into the folder ``out``."""
    with open(os.path.join(out, "report.txt"), "w", encoding="utf-8") as f:
        f.write("\n".join(lines) + "\n")
    with open(os.path.join(out, "brake_link.txt"), "w", encoding="utf-8") as f:
        f.write("# t_s (since the controller's start)  direction  type  seq  fields\n")
        for fr in frames:
            f.write("%.6f %s %s %d %s\n" % (fr["t_s"], fr["dir"], fr["type"], fr["seq"], fr["fields"]))
    with open(os.path.join(out, "report.json"), "w", encoding="utf-8") as f:
        json.dump(data, f, indent=2, sort_keys=True)


def _next(folder: RunFolder, point: dict[str, Any] | None, look: str) -> None:
    """A measured run goes into the Fig. 12 analogue; a lab or rig run without a
    measurement first gets one; a HIL run (the plant knows its distance) is compared
    with the model's prediction of the same control."""
    from robbit.commands.next_step import say

    before = ("the figure: %s" if look.endswith(".png") else "the report: %s") % look
    if point is not None:
        say(["figures", "--out", "FIGURES_DIR", "--experiment", folder.path], before=before,
            why="this run's measured point beside the HIL runs of the Fig. 12 analogue")
    elif not folder.kind.startswith("hil"):
        say(["report", folder.path, "--distance-m", "M"], before=before,
            why="the distance it travelled, taped, in m (or --tracking-csv FILE): its Fig. 12 point")
    else:
        s = folder.summary
        words = ["simulate", "--model", "full"]
        if "flywheel_torque_Nm" in s and "impulse_limit_Nms" in s:
            words += ["--flywheel-torque-Nm", "%.4g" % s["flywheel_torque_Nm"],
                      "--impulse-limit-Nms", "%.4g" % s["impulse_limit_Nms"]]
        say(words, before=before, why="the model's speed and impulse per distance for this control")


def _fig11(folder: RunFolder, compare_dir: str | None, out: str, lines: list[str]) -> None:
    """fig11_cycles.png when the run has a tracking.csv (and a HIL folder to compare)."""
    from hil.run_report import RunFolder, hop_estimates, read_pose_csv
    from hil.run_report_plots import plot_fig11

    track_path = os.path.join(folder.path, "tracking.csv")
    if not os.path.exists(track_path):
        return
    def late_cycles(run: RunFolder) -> list[float]:  # as Fig. 11: without the transient, the second half's cycles
        t_end = run.ticks["t_s"][-1] if run.ticks.get("t_s") else 0.0
        return [t for t, _ in hop_estimates(run.ticks) if t >= 0.5 * t_end]

    sim = sim_starts = None
    if compare_dir:
        hil = RunFolder(compare_dir)
        sim = read_pose_csv(os.path.join(hil.path, "plant.csv"))
        sim_starts = late_cycles(hil)
    n = plot_fig11(read_pose_csv(track_path), late_cycles(folder),
                   os.path.join(out, "fig11_cycles.png"), sim=sim, sim_starts=sim_starts or (),
                   title="Fig. 11 analogue: %s" % os.path.basename(os.path.normpath(folder.path)))
    lines.append("Fig. 11      %d tracked cycles in fig11_cycles.png%s" % (
        n, " beside %s" % compare_dir if compare_dir else ""))


def _as_json(folder: RunFolder, frames: list[dict[str, Any]], counters: dict[str, dict[str, int]]) -> dict[str, Any]:
    from hil.run_report import experiment_point, hop_estimates, transitions

    return {
        "folder": folder.path, "kind": folder.kind, "time_base": "s since the controller's start",
        # the run's summary.json, less what the report gives beside it (one key per quantity)
        "summary": {k: v for k, v in folder.summary.items() if k not in ("faults", "hop_impulses_Nms")},
        "faults": folder.faults(),
        "states": [{"t_s": t, "state": st, "statusword": sw, "fault": fl} for t, st, sw, fl in transitions(folder.ticks)],
        "hop_impulse_estimates_Nms": [e for _, e in hop_estimates(folder.ticks)],
        "hop_impulses_transferred_Nms": folder.transferred_impulses(),
        "brake_frames": len(frames), "brake_link_errors": counters,
        "stopped_by": folder.timing.get("stopped_by"),
        "experiment_point": experiment_point(folder),
    }
