"""`robbit stability`: eigenvalues and classification of the fixed points (Fig. 5a)."""

from __future__ import annotations

import argparse
import os
import sys
from typing import TYPE_CHECKING

from robbit.commands.args import fail, grid_int
from robbit.commands.fixed_points import save_and_report

if TYPE_CHECKING:
    from robbit.commands.args import SubParsers


def add_parsers(subparsers: SubParsers) -> None:
    p = subparsers.add_parser("stability", help="eigenvalues and classification of the fixed points (Fig. 5a)")
    p.add_argument("--in", dest="in_dir", required=True, help="folder with fixed_points.npz")
    p.add_argument("--cycles", type=grid_int, default=150, help="cycles simulated per unstable point")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (or plain lines in a pipe) on stderr")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_stability)


def cmd_stability(args: argparse.Namespace) -> int:
    from analysis import fixed_points, stability
    path = os.path.join(args.in_dir, "fixed_points.npz")
    if not os.path.isfile(path):
        return fail("no fixed_points.npz in %s (run `robbit fixed-points --out %s` first)" % (args.in_dir, args.in_dir))
    res = fixed_points.load_npz(path)
    sys.stderr.write("stability: classifying %d unstable points ...\n" % int((res["max_abs_eig"] > 1.0).sum()))
    res["unstable_class"] = stability.classify_unstable(res, n_cycles=args.cycles,
                                                      progress=not args.no_progress)
    return save_and_report(res, path, args.json,
                           next_hint=["figures", "--in", args.in_dir, "--out", "FIGURES_DIR"])
