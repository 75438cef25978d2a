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


def read_fixed_points(in_dir: str, needs: tuple[str, ...] = ()) -> tuple[dict | None, str | None]:
    """(the result in ``in_dir``/fixed_points.npz, None) or (None, the one line saying what
    is wrong with it and how to make it again): missing, not an .npz (truncated, another
    file), or without the arrays ``needs``."""
    import zipfile

    from analysis import fixed_points

    path = os.path.join(in_dir, "fixed_points.npz")
    again = "run `robbit fixed-points --out %s` to make it again" % in_dir
    if not os.path.isfile(path):
        return None, "no fixed_points.npz in %s (run `robbit fixed-points --out %s` first)" % (in_dir, in_dir)
    try:
        res = fixed_points.load_npz(path)
    except (zipfile.BadZipFile, EOFError, ValueError, KeyError, OSError) as e:
        # np.load: BadZipFile for a truncated or foreign file, ValueError for one that is
        # no array at all (or needs pickle), EOFError for an empty one
        return None, "%s cannot be read as a fixed-points result (%s: %s); %s" % (
            path, type(e).__name__, e, again)
    missing = [k for k in needs if k not in res]
    if missing:
        return None, "%s has no %s (not a fixed-points result?); %s" % (path, ", ".join(missing), again)
    return res, None


def cmd_stability(args: argparse.Namespace) -> int:
    from analysis import stability
    res, problem = read_fixed_points(args.in_dir, needs=("max_abs_eig",))
    if res is None:
        return fail(problem or "")
    sys.stderr.write("stability: classifying %d unstable points ...\n" % int((res["max_abs_eig"] > 1.0).sum()))
    res["unstable_class"] = stability.classify_unstable(res, n_cycles=args.cycles,
                                                      progress=not args.no_progress)
    return save_and_report(res, os.path.join(args.in_dir, "fixed_points.npz"), args.json,
                           next_hint=["figures", "--in", args.in_dir, "--out", "FIGURES_DIR"])
