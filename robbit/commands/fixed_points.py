"""`robbit fixed-points`: the fixed-point controls beta* on the angle-energy grid (Fig. 4)."""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING, Any

from robbit.commands.args import add_renamed, fail, grid_int, number

if TYPE_CHECKING:
    from robbit.commands.args import SubParsers


def add_parsers(subparsers: SubParsers) -> None:
    p = subparsers.add_parser("fixed-points", help="fixed-point controls beta* on the angle-energy grid (Fig. 4)")
    p.add_argument("--grid", type=grid_int, default=150, help="points per axis")
    p.add_argument("--out", required=True, help="output folder (writes fixed_points.npz)")
    add_renamed(p, "--phi-range-rad", "--phi-range", dest="phi_range", type=number, nargs=2, metavar=("MIN", "MAX"),
                default=None, help="take-off angle range [rad], inside (-pi, 0)")
    add_renamed(p, "--energy-range-J", "--energy-range", dest="energy_range", type=number, nargs=2,
                metavar=("MIN", "MAX"), default=None, help="take-off energy range [J]")
    p.add_argument("--with-stability", action="store_true", help="also classify unstable points")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (or plain lines in a pipe) on stderr")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_fixed_points)


def _summary(res: dict[str, Any]) -> dict[str, Any]:
    from analysis import fixed_points, stability
    import numpy as np
    ok = res["reason"] == 0
    s = {"grid": list(res["reason"].shape), "fixed_points": int(ok.sum()),
         "reasons": fixed_points.reason_counts(res),
         "stable": int(np.sum(res["max_abs_eig"][ok] < 1.0)), "unstable": int(np.sum(res["max_abs_eig"][ok] >= 1.0)),
         "max_residual": float(np.nanmax(res["residual"])) if ok.any() else None,
         "elapsed_s": float(res["elapsed_s"])}
    if "unstable_class" in res:
        s["unstable_converge_to"] = stability.class_counts(res["unstable_class"])
    if "touchdown_friction_demand" in res:
        from analysis.friction import demand_summary
        s["touchdown_friction_demand"] = demand_summary(res["touchdown_friction_demand"], res["T_Nm"])
    return s


def _print_summary(s: dict[str, Any], as_json: bool) -> None:
    if as_json:
        sys.stdout.write(json.dumps(s, sort_keys=True) + "\n")
        return
    for k, v in _lines(s):
        sys.stdout.write("%-44s %s\n" % (k, v))


def _lines(s: dict[str, Any], prefix: str = "") -> Iterator[tuple[str, Any]]:
    """(dotted key, text) of a nested summary, floats to 4 significant digits."""
    for k, v in s.items():
        if isinstance(v, dict):
            yield from _lines(v, prefix + k + ".")
        else:
            yield prefix + k, ("%.4g" % v) if isinstance(v, float) else v


def cmd_fixed_points(args: argparse.Namespace) -> int:
    from analysis import fixed_points, stability
    kw: dict[str, Any] = {}
    if args.phi_range:
        kw["phi_range_rad"] = tuple(args.phi_range)
    if args.energy_range:
        kw["energy_range_J"] = tuple(args.energy_range)
    sys.stderr.write("fixed points: %d x %d grid ...\n" % (args.grid, args.grid))
    try:
        res = fixed_points.fixed_point_grid(args.grid, args.grid, progress=not args.no_progress, **kw)
    except ValueError as exc:
        return fail(str(exc))
    if args.with_stability:
        sys.stderr.write("stability: classifying unstable points ...\n")
        res["unstable_class"] = stability.classify_unstable(res, progress=not args.no_progress)
    from analysis.friction import touchdown_friction_demand
    # |lambda_T / lambda_N| eq. 5's no-slip touchdown needs, per fixed point (issue 12)
    res["touchdown_friction_demand"] = touchdown_friction_demand(res)
    os.makedirs(args.out, exist_ok=True)
    return save_and_report(res, os.path.join(args.out, "fixed_points.npz"), args.json,
                           next_hint=["figures", "--in", args.out, "--out", "FIGURES_DIR"] if args.with_stability
                           else None)


def save_and_report(res: dict[str, Any], path: str, as_json: bool, next_hint: Sequence[str] | None = None) -> int:
    """Write the grid to ``path`` and print its summary (and, on stderr, what to do
    next: ``next_hint``, the words of a robbit command); the command's exit status."""
    from analysis import fixed_points

    fixed_points.save_npz(res, path)
    s = _summary(res)
    s["written"] = path
    _print_summary(s, as_json)
    if not as_json:  # stderr: stdout is the summary
        from robbit.commands.next_step import say

        say(next_hint or ["stability", "--in", os.path.dirname(path)], stream=sys.stderr)
    return 0
