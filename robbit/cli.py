"""The ``robbit`` command line: one subcommand per job, each in its own module."""

import argparse
import importlib
import sys

# Modules under robbit.commands that define add_parsers(subparsers); each parser sets
# ``func`` to a callable taking the parsed arguments and returning an exit status.
COMMAND_MODULES = (
    "robbit.commands.hil",
    "robbit.commands.simulate",
    "robbit.commands.fixed_points",
    "robbit.commands.stability",
    "robbit.commands.figures",
    "robbit.commands.run",
    "robbit.commands.epos2",
    "robbit.commands.deploy",
    "robbit.commands.sweep",
    "robbit.commands.accel",
    "robbit.commands.brake",
)


def build_parser():
    parser = argparse.ArgumentParser(
        prog="robbit",
        description="Robbit: hop controller, hardware-in-the-loop harness and locomotion analysis.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).add_parsers(sub)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("robbit: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
