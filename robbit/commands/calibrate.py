"""``robbit calibrate RUN_DIR... --out plant.toml``: the plant file fitted to a robot's
recordings (issue 25): the drive from each charge, the brake from each engagement, the
body from the tracked pose; prints each parameter with its uncertainty and each run's
mismatch before and after, writes the plant file, a JSON report and a figure."""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from typing import TYPE_CHECKING

from robbit.commands.exits import EXIT_OK, EXIT_USAGE

if TYPE_CHECKING:
    from hil.calibrate import Calibration
    from robbit.commands.args import SubParsers

HEADER = """Robbit plant file fitted by robbit calibrate to %d run(s): %s
Fields the data did not determine keep the prior's values (%s); see %s."""


def add_parsers(subparsers: SubParsers) -> None:
    p = subparsers.add_parser(
        "calibrate", help="fit the plant file to run folders (drive, brake, body from the tracked pose)",
        description="Fit the simulated robot's plant to recorded runs (lab, rig or HIL): kt gear / I_R and the "
                    "bearing from each charge, the servo's travel time and the pin wait from each engagement, "
                    "I_R, I_S, a_m and mu from the tracked pose (tracking.csv, else plant.csv) by replaying each "
                    "run hop by hop in the plant. Writes the plant file, a JSON report and a figure.")
    p.add_argument("runs", nargs="+", metavar="RUN_DIR", help="run folders (robbit hil / rig / run)")
    # dest out_file: --out here names a file, not the run-output folder robbit checks as "out"
    p.add_argument("--out", dest="out_file", required=True, metavar="FILE",
                   help="the calibrated plant file to write (TOML)")
    p.add_argument("--plant", metavar="FILE", help="prior plant file: start values and what the data cannot "
                                                    "determine (default: the built-in robot)")
    p.add_argument("--report", metavar="FILE", help="JSON report (default: the plant file's name + .json)")
    p.add_argument("--figure", metavar="FILE", help="PNG figure (default: the plant file's name + .png)")
    p.add_argument("--no-body", action="store_true", help="skip the body fit (drive and brake only)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Exit 0 (written), 2 (no usable folder, a refused prior)."""
    from robbit.commands.next_step import say as say_next
    from hil.calibrate import calibrate, report_dict, write_json
    from hil.calibrate_io import CalibrationInputError
    from hil.robot import default_plant
    from sim_plant.plant_file import PlantFileError, format_plant, load_plant

    t0 = time.monotonic()
    problem = _out_problem(args.out_file)
    if problem:  # before anything is computed
        print("robbit calibrate: --out %s" % problem, file=sys.stderr)
        return EXIT_USAGE

    def say(line: str) -> None:
        print("[%5.1f s] %s" % (time.monotonic() - t0, line), file=sys.stderr, flush=True)

    try:
        prior = load_plant(args.plant, default_plant()) if args.plant else default_plant()
        cal = calibrate(args.runs, prior, say, body=not args.no_body)
    except (PlantFileError, CalibrationInputError) as e:
        print("robbit calibrate: %s" % e, file=sys.stderr)
        return EXIT_USAGE
    stem = os.path.splitext(args.out_file)[0]
    report_path, figure_path = args.report or stem + ".json", args.figure or stem + ".png"
    kept = [k for k, v in cal.parameters.items() if not v["supported"]]
    header = HEADER % (len(cal.recordings), ", ".join(r.name for r in cal.recordings[:4]),
                       ", ".join(kept) or "none", report_path)
    with open(args.out_file, "w", encoding="utf-8") as f:
        f.write(format_plant(cal.plant, header))
    write_json(report_path, report_dict(cal, args.out_file))
    _figure(cal, figure_path, say)
    for line in summary_lines(cal):
        print(line)
    print("wrote %s, %s%s" % (args.out_file, report_path, ", " + figure_path if cal.replays[0] else ""))
    say_next(["hil", "--plant", args.out_file], why="the HIL on the calibrated robot")
    return EXIT_OK


def _out_problem(path: str) -> str | None:
    """Why the plant file cannot be written at ``path`` (None: it can)."""
    if os.path.isdir(path):
        return "%s is a folder; give the plant file's name (e.g. %s)" % (path, os.path.join(path, "plant.toml"))
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        return "%s: its folder %s does not exist; make it first" % (path, parent)
    if not os.access(parent, os.W_OK):
        return "%s: its folder %s is not writable; choose another place" % (path, parent)
    return None


def _figure(cal: Calibration, path: str, say: object) -> None:
    if not cal.replays[0]:
        return
    from analysis.calibrate.figure import calibration_figure

    tracked = [r for r in cal.recordings if r.pose is not None]
    calibration_figure(path, tracked, cal.replays[0], cal.replays[1])


def summary_lines(cal: Calibration) -> list[str]:
    """The parameters with their uncertainties, then the mismatch per run."""
    lines = ["parameter                        value          sigma        unit           determined by"]
    for name, e in cal.parameters.items():
        sig = "-" if e["sigma"] is None or not math.isfinite(e["sigma"]) else "%.4g" % e["sigma"]
        lines.append("%-32s %-14.6g %-12s %-14s %s" % (name, e["value"], sig, e["unit"], e["determined_by"]))
    if cal.body is not None:
        b = cal.body
        lines.append("body fit: cost %.4g -> %.4g, residual scale %.3g, condition number %.3g, %d evaluations%s"
                     % (b.cost_before, b.cost_after, b.residual_scale, b.condition, b.evaluations,
                        "; poorly determined directions: %d (see the report)" % len(b.weak_directions)
                        if b.weak_directions else ""))
    for m in cal.mismatch:
        bf, af = m["before"], m["after"]
        lines.append("mismatch %-40s x %.1f -> %.1f mm, y %.1f -> %.1f mm, phi %.3f -> %.3f rad, w %.2f -> %.2f rad/s"
                     % (m["run"][:40], bf["x_mm"], af["x_mm"], bf["y_mm"], af["y_mm"], bf["phi_rad"], af["phi_rad"],
                        bf["w_rad_s"], af["w_rad_s"]))
    return lines
