"""`robbit accel build|status`: the compiled copies of the simulation's per-tick modules
(``sim_plant.accel``). ``scripts/setup`` runs ``build``."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from robbit.commands.args import SubParsers


def add_parsers(subparsers: SubParsers) -> None:
    """Register `accel` on an argparse subparsers object."""
    p = subparsers.add_parser(
        "accel", help="compile the simulation's per-tick modules (Cython), or show which load compiled",
        description="build: compile the emulator and harness modules whose source has no compiled copy yet "
                    "(about 40 s for all); status: which modules an import loads compiled, which from source. "
                    "The firmware is never compiled. ROBBIT_ACCEL=0 runs everything interpreted.")
    p.add_argument("action", choices=("build", "status"), nargs="?", default="status")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from robbit.commands.next_step import say
    from sim_plant import accel

    if args.action == "build":
        try:
            built = accel.build(log=lambda m: print(m, file=sys.stderr))
        except accel.AccelBuildError as exc:
            print("robbit accel: %s" % exc, file=sys.stderr)
            return 1
        print("accel: %d compiled now, %d up to date, in %s"
              % (len(built), len(accel.ACCELERATED) - len(built), accel.cache_dir()))
        say(["accel", "status"], why="which modules an import now loads compiled")
        return 0
    states = accel.status()
    print(status_table(states))
    if any(v == "source" for v in states.values()):
        say(["accel", "build"], why="compiles the modules marked source")
    elif any(v == "off" for v in states.values()):
        print("next: unset ROBBIT_ACCEL  # it is 0: unset, the compiled modules load")
    else:
        say(["hil"], why="the lock-step run loads them")
    return 0


def status_table(states: Mapping[str, str]) -> str:
    """One line per module, the states in one column whatever the longest name."""
    width = max((len(n) for n in states), default=0)
    return "\n".join("%-*s  %s" % (width, name, state) for name, state in states.items())
