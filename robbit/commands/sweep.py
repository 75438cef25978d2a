"""`robbit sweep`: the full-model sweep from rest (Fig. 7, Fig. 3).

Wired in with `add_parsers(subparsers)`; the parser sets `func`. Also runnable
alone: `python -m robbit.commands.sweep --grid 2 --duration-s 0.5 --out /tmp/s`.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from robbit.commands.args import add_renamed, bounded_float, bounded_int, positive_float
from robbit.commands.plant import PLANT_HELP, sweep_robot

if TYPE_CHECKING:
    from robbit.commands.args import SubParsers


def add_parsers(subparsers: SubParsers) -> argparse.ArgumentParser:
    """Register `sweep` on an argparse subparsers object."""
    p = subparsers.add_parser(
        "sweep", help="full-model sweep from rest over fixed-point or box controls (Figs. 7, 3)",
        description="Simulate the frictional full model from rest for a set of controls "
                    "(T [Nm], dzeta_lim [Nms]); writes sweep.npz, sweep.csv, PNG figures and "
                    "summary.json; an interrupted sweep resumes from its stored chunks.")
    p.add_argument("--grid", type=bounded_int("--grid", 1, 1000, "points per axis"), default=30,
                   help="points per axis (fixed-point grid or box grid)")
    add_renamed(p, "--duration-s", "--duration", dest="duration", type=positive_float("--duration-s [s]", 3600.0),
                metavar="S", default=20.0, help="run length [s] (metrics over the second half)")
    add_renamed(p, "--dt-s", "--dt", dest="dt", type=bounded_float("--dt-s", 1e-7, 1e-2, "s"), default=2e-4,
                metavar="S", help="integration step [s]")
    p.add_argument("--out", required=True, help="output folder (chunks, npz, csv, png, summary.json)")
    p.add_argument("--controls", choices=("fixed-points", "box"), default="fixed-points",
                   help="fixed-point controls of the grid x grid analysis grid, or a uniform box "
                        "T in [0.1, 0.3] Nm x dzeta_lim in [0.04, 0.07] Nms")
    p.add_argument("--scheduler", default=None, help="Dask scheduler address (tcp://host:8786)")
    p.add_argument("--workers", type=bounded_int("--workers", 0, 256), default=None,
                   help="local worker processes (0 = in-process), default 1")
    p.add_argument("--threads", type=bounded_int("--threads", 1, 256), default=None,
                   help="numba threads per worker, default cores // workers (1 per Dask task)")
    p.add_argument("--chunk-size", type=bounded_int("--chunk-size", 1, 10 ** 6, "controls"), default=64,
                   help="controls per chunk (unit of work and of resume)")
    p.add_argument("--resume-mode", choices=("touchdown", "pause"), default="touchdown",
                   help="torque resumes at touchdown (paper) or after --pause-s")
    add_renamed(p, "--pause-s", "--pause", dest="pause", type=bounded_float("--pause-s", 0.0, 10.0, "s"), default=0.1,
                metavar="S", help="pause after the brake [s]")
    p.add_argument("--fixed-points-npz", default=None,
                   help="reuse a fixed_points.npz (from `robbit fixed-points`) of the same grid")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--no-fig3", action="store_true", help="skip the Fig. 3 shape trajectories")
    p.add_argument("--no-reduced", action="store_true", help="skip the reduced-model speed comparison")
    p.add_argument("--overwrite", action="store_true", help="discard chunks of an earlier sweep in --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--plant", metavar="FILE", default=None, help=PLANT_HELP + "; the sweep takes its [robot]")
    p.set_defaults(func=cmd_sweep)
    return p


def _fail(msg: str) -> int:
    sys.stderr.write("robbit sweep: error: %s\n" % msg)
    return 2


def cmd_sweep(args: argparse.Namespace) -> int:
    from analysis.sweep import ControlsUnavailableError, SweepError, SweepStoreError
    from analysis.sweep.performance import run_performance
    robot = sweep_robot(args.plant)
    if robot is None:
        return 2
    try:
        s = run_performance(args.out, controls=args.controls, grid=args.grid, duration_s=args.duration,
                            dt_s=args.dt, resume=args.resume_mode, pause_s=args.pause,
                            workers=args.workers, threads=args.threads, scheduler=args.scheduler,
                            chunk_size=args.chunk_size, progress=not args.no_progress,
                            make_figures=not args.no_figures, with_fig3=not args.no_fig3,
                            with_reduced=not args.no_reduced, overwrite=args.overwrite,
                            fixed_points_npz=args.fixed_points_npz, **robot)
    except (ControlsUnavailableError, SweepError, SweepStoreError, ValueError, OSError, RuntimeError) as exc:
        return _fail(str(exc))
    if args.json:
        sys.stdout.write(json.dumps(s, sort_keys=True) + "\n")
    else:
        _print(s)
        from robbit.commands.next_step import say

        fig7 = s["files"].get("fig7")
        say(["hil", "--motor-torque-Nm", "0.16", "--impulse-limit-Nms", "0.059"],
            before="open %s" % (fig7 + " (Fig. 7)" if fig7 else s["files"]["csv"]),
            why="the experiment's control on the HIL robot, to set beside it")
    return 0


def _print(s: dict[str, Any]) -> None:
    w = sys.stdout.write
    w("controls            %s (%d run, %d grid points without a fixed point skipped)\n"
      % (s["controls"], s["n_controls"], s["skipped_no_fixed_point"]))
    w("run                 %g s from rest at dt %g s, torque resumes at %s\n" % (s["duration_s"], s["dt_s"], s["resume"]))
    w("backend             %s; %d chunks (%d run, %d reused)\n" % (s["backend"], s["chunks"], s["ran_chunks"],
                                                                 s["reused_chunks"]))
    rate = s["robot_steps_per_s"]
    w("sweep wall time     %.2f s%s\n" % (s["sweep_wall_s"], ", %.3g robot-steps/s" % rate if rate else ""))
    w("finite / forward    %d / %d of %d; LCP fallbacks %d\n" % (s["finite"], s["forward"], s["n_controls"],
                                                                  s["lcp_fallbacks"]))
    for key, unit in (("mean_speed_m_per_s", "m/s"), ("impulse_per_distance_Ns", "Ns")):
        st = s.get(key)
        if st:
            w("%-19s min %.4g, median %.4g, max %.4g %s\n" % (key, st["min"], st["median"], st["max"], unit))
    if "stable_fixed_points" in s:
        w("stable fixed points %d\n" % s["stable_fixed_points"])
    if s.get("epsilon_fit") is not None:
        w("cube eps fitted     %.3f to the %d most impulse-effective stable points (paper: 0.87)\n"
          % (s["epsilon_fit"], s["epsilon_fit_points"]))
    if s.get("epsilon_fit_most_stable") is not None:
        w("cube eps fitted     %.3f to the %d most stable points (smallest max |eigenvalue|)\n"
          % (s["epsilon_fit_most_stable"], s["epsilon_fit_most_stable_points"]))
    agr = s.get("reduced_vs_full_speed")
    if agr:
        if agr.get("available"):
            w("reduced vs full     median |du| %s m/s, %s within 10 %%, r = %s (%d controls)\n"
              % (_g(agr["median_abs_diff_m_per_s"]), _g(agr["share_within_10pct"]), _g(agr["pearson_r"]), agr["n"]))
            sub = agr.get("flywheel_torque_le_0.3Nm")
            if sub:
                w("  T <= 0.3 Nm       median |du| %s m/s, %s within 10 %%, r = %s (%d controls)\n"
                  % (_g(sub["median_abs_diff_m_per_s"]), _g(sub["share_within_10pct"]), _g(sub["pearson_r"]), sub["n"]))
        else:
            w("reduced vs full     not available: %s\n" % agr["reason"])
    for k, v in sorted(s["files"].items()):
        w("%-19s %s\n" % ("file " + k, v))


def _g(v: float | None) -> str:
    return "n/a" if v is None else "%.3g" % v


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m robbit.commands.sweep ARGS``: the sweep command alone."""
    ap = argparse.ArgumentParser(prog="robbit")
    add_parsers(ap.add_subparsers(dest="command"))
    args = ap.parse_args(["sweep"] + list(sys.argv[1:] if argv is None else argv))
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
