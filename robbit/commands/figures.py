"""`robbit figures`: regenerate the paper's figures and the HIL's Fig. 12 analogue."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from robbit.commands.args import add_renamed, fail, grid_int, grid_or_zero, positive_float

if TYPE_CHECKING:
    from robbit.commands.args import SubParsers


def add_parsers(subparsers: SubParsers) -> None:
    p = subparsers.add_parser(
        "figures", help="regenerate Figs. 3, 4a/4b, 5a, 5b, 7 (reduced and full model) and a Fig. 12 analogue from HIL runs",
        description="Fig. 4a/4b and 5a from the fixed-point grid; Fig. 7 from rest in the reduced model "
                    "(fig7_reduced_*) and in the full frictional model (sweep/fig7_*, with Fig. 3 in "
                    "sweep/fig3_shapes.png), Fig. 5b (fig5b_trajectory_types); Fig. 12 analogue from lock-step HIL runs over "
                    "the experiment's motor torque 0.1-0.3 Nm "
                    "and dzeta_lim in [0.04, 0.07] Nms (fig12_hil_*).")
    p.add_argument("--out", required=True, help="output folder for PNG and npz files")
    p.add_argument("--grid", type=grid_int, default=150, help="points per axis when computing")
    p.add_argument("--in", dest="in_dir", default=None, help="reuse fixed_points.npz from this folder")
    p.add_argument("--sub", type=grid_int, default=30, help="subgrid per axis simulated from rest")
    add_renamed(p, "--duration-s", "--duration", dest="duration", type=positive_float("duration [s]", 3600.0),
                metavar="S", default=20.0, help="run length of the from-rest simulations [s]")
    p.add_argument("--sweep-grid", type=grid_or_zero, default=30,
                   help="fixed-point grid per axis for the full-model Fig. 7 sweep (0: skip)")
    p.add_argument("--fig12-grid", type=grid_or_zero, default=4,
                   help="HIL controls per axis for the Fig. 12 analogue, 6 s each (0: skip)")
    p.add_argument("--experiment", action="append", default=[], metavar="RUN_DIR",
                   help="a lab run with a measured distance (robbit report --distance-m / --tracking-csv): "
                        "its point goes into the Fig. 12 analogue beside the HIL runs (repeatable)")
    p.set_defaults(func=cmd_figures)


def _experiments(dirs: Sequence[str]) -> tuple[list[dict[str, Any]], str | None]:
    """(the measured points of the lab runs in ``dirs``, None), or ([], an error line)
    for a run without one."""
    from hil.run_report import ReportError, RunFolder, experiment_point

    points = []
    for d in dirs:
        try:
            point = experiment_point(RunFolder(d))
        except ReportError as e:
            return [], "--experiment: %s" % e
        if point is None:
            return [], ("--experiment %s has no measured distance; first: robbit report %s --distance-m M "
                        "(or --tracking-csv FILE)" % (d, d))
        points.append(point)
    return points, None


def cmd_figures(args: argparse.Namespace) -> int:
    from analysis import figures
    experiments, problem = _experiments(args.experiment)
    if problem:  # before hours of computing
        return fail(problem)
    if experiments and not args.fig12_grid:
        return fail("--experiment points go into the Fig. 12 analogue: give --fig12-grid N > 0")
    res = None
    if args.in_dir:
        from robbit.commands.stability import read_fixed_points

        res, problem = read_fixed_points(args.in_dir)
        if res is None:
            return fail(problem or "")
    paths = figures.make_all(args.out, grid=args.grid, n_sub=args.sub, duration_s=args.duration, res=res)
    eps_fit = None
    if args.sweep_grid:
        from analysis.sweep.performance import run_performance

        sweep_dir = os.path.join(args.out, "sweep")
        summary = run_performance(sweep_dir, controls="fixed-points", grid=args.sweep_grid, duration_s=args.duration,
                                  fixed_points_npz=None)
        eps_fit = summary.get("epsilon_fit")
        paths += [os.path.join(sweep_dir, n) for n in ("fig7_speed_vs_impulse.png", "fig3_shapes.png")
                  if os.path.exists(os.path.join(sweep_dir, n))]
    if args.fig12_grid:
        from hil.fig12 import hil_grid, plot_fig12

        results = hil_grid(args.out, n=args.fig12_grid)
        paths.append(plot_fig12(results, args.out, eps_fit, experiments=experiments))
    for p in paths:
        sys.stdout.write(p + "\n")
    from robbit.commands.next_step import say

    # stderr: stdout is the list of files, for scripts
    again = ["--sub", str(args.sub), "--duration-s", "%g" % args.duration, "--sweep-grid", str(args.sweep_grid)]
    if args.fig12_grid:
        again += ["--fig12-grid", str(args.fig12_grid)]
    say(["figures", "--out", args.out, "--in", args.out] + again + ["--experiment", "RUN_DIR"], stream=sys.stderr,
        before="open the PNGs above beside the paper's figures",
        why="a lab run's measured point beside the HIL runs, once its report has --distance-m; "
            "--in reuses this grid")
    return 0
