"""The ``robbit`` command line: one subcommand per job, each in its own module.

Habits shared by every command live here, not in the command modules: ``--version``,
defaults shown in every ``--help``, and one top-level handler that turns a known user
error (a refused value, a missing or unreadable file, a folder that cannot be written)
into one line naming cause and fix, with exit status 2, instead of a traceback.

Exit statuses (documented in ``robbit --help`` and the README): 0 done; 2 usage or
configuration refused; 3 a device could not be opened; 4 pre-flight refused the
start-up; 5 not armed; 6 the run ended in a fault; 130 interrupted (Ctrl-C, SIGTERM).
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import sys
from collections.abc import Sequence
from typing import Any

from robbit.commands.exits import (EXIT_CODES_TEXT, EXIT_DEVICE, EXIT_FAULT, EXIT_INTERRUPTED,  # noqa: F401
                                   EXIT_NOT_ARMED, EXIT_OK, EXIT_PREFLIGHT, EXIT_USAGE)

# The commands and the modules under robbit.commands that define them: each module's
# add_parsers(subparsers) registers its command, whose parser sets ``func`` to a callable
# taking the parsed arguments and returning an exit status. The one-line help is here
# too, so that ``robbit --help`` (and a mistyped command) imports no command module:
# they pull in canopen, numpy, the firmware ... (tests/test_cli_lazy.py checks that
# each line matches the module's own).
COMMANDS = (
    ("hil", "robbit.commands.hil",
     "run the controller against the simulated robot (default: the paper's experiment, lock-step)"),
    ("simulate", "robbit.commands.simulate", "simulate the hopper from rest (reduced or full model)"),
    ("fixed-points", "robbit.commands.fixed_points",
     "fixed-point controls beta* on the angle-energy grid (Fig. 4)"),
    ("stability", "robbit.commands.stability", "eigenvalues and classification of the fixed points (Fig. 5a)"),
    ("figures", "robbit.commands.figures",
     "regenerate Figs. 3, 4a/4b, 5a, 5b, 7 (reduced and full model) and a Fig. 12 analogue from HIL runs"),
    ("run", "robbit.commands.run", "run the real robot (EPOS2 over CAN, Arduino brake over serial)"),
    ("rig", "robbit.commands.rig",
     "rehearsal rig: the emulated robot on an slcan pty and a brake pty, for `robbit run`"),
    ("report", "robbit.commands.report", "look at a run afterwards: states, faults, hops, brake link, figure"),
    ("campaign", "robbit.commands.campaign", "the experiment series: every control pair, one pre-flight, resumable"),
    ("epos2", "robbit.commands.epos2", "Maxon EPOS2 over CANopen: scan, inspect, configure, store"),
    ("deploy", "robbit.commands.deploy", "compile firmware/ with mpy-cross and copy it to a MicroPython board"),
    ("sweep", "robbit.commands.sweep", "full-model sweep from rest over fixed-point or box controls (Figs. 7, 3)"),
    ("accel", "robbit.commands.accel",
     "compile the simulation's per-tick modules (Cython), or show which load compiled"),
    ("brake", "robbit.commands.brake", "build the brake board's firmware for the Arduino Uno, or flash it"),
    ("plant", "robbit.commands.plant", "print the default plant file (the simulated robot's physics) or check one"),
    ("calibrate", "robbit.commands.calibrate",
     "fit the plant file to run folders (drive, brake, body from the tracked pose)"),
)
COMMAND_MODULES = tuple(module for _, module, _ in COMMANDS)


class Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows each option's default; keeps help texts that already name it unchanged."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        d = action.default
        if (d is None or d is argparse.SUPPRESS or d == [] or d == () or action.nargs == 0  # flags: no default
                or not action.option_strings
                or "%(default)" in text or re.search(r"\(default:? %s\)" % re.escape(str(action.default)), text)):
            return text
        return text + " (default: %(default)s)"


class _SubParsers(argparse._SubParsersAction):
    """Every subcommand (and their subcommands) gets the Formatter."""

    def add_parser(self, name: str, **kwargs: Any) -> argparse.ArgumentParser:
        kwargs.setdefault("formatter_class", Formatter)
        parser = super().add_parser(name, **kwargs)
        parser.register("action", "parsers", _SubParsers)
        return parser


def _version() -> str:
    try:
        from importlib.metadata import version  # ~0.1 s to import: only for --version

        return version("robbit")
    except Exception:  # not installed (run from a checkout): the source's own figure
        return "0.1.0 (not installed)"


class _VersionAction(argparse.Action):
    """``--version``: the installed version, looked up only when asked for."""

    def __init__(self, option_strings: Sequence[str], dest: str = argparse.SUPPRESS,
                 default: str = argparse.SUPPRESS, help: str = "show program's version number and exit") -> None:
        super().__init__(option_strings=option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        parser._print_message("robbit %s\n" % _version(), sys.stdout)  # where argparse's own prints it
        parser.exit()


def _command_word(argv: Sequence[str]) -> str | None:
    """The command named in ``argv`` (its first word that is not an option), or None."""
    for word in argv:
        if not word.startswith("-"):
            return word
    return None


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The command line. With ``argv`` (the words to parse), only the module of the
    command they name is imported, the others are listed by name and help; without,
    every module of COMMANDS adds its commands (the whole tree, for tests and docs)."""
    parser = argparse.ArgumentParser(
        prog="robbit", formatter_class=Formatter, epilog=EXIT_CODES_TEXT,
        description="Robbit: hop controller, hardware-in-the-loop harness and locomotion analysis.",
    )
    parser.register("action", "parsers", _SubParsers)
    parser.add_argument("--version", action=_VersionAction)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    wanted = None if argv is None else _command_word(argv)
    for name, module, help_text in COMMANDS:
        if argv is None or name == wanted:
            importlib.import_module(module).add_parsers(sub)
        else:
            sub.add_parser(name, help=help_text)
    return parser


def known_error_line(exc: BaseException) -> str | None:
    """The one line for a user error, or None for a bug (which keeps its traceback)."""
    from firmware.config import ConfigError

    name = getattr(exc, "filename", None)
    if isinstance(exc, IsADirectoryError):
        return "%s is a folder where a file is expected; give a file path" % name
    if isinstance(exc, NotADirectoryError):
        return "%s: a file is in the way where a folder is expected; choose another --out/folder" % name
    if isinstance(exc, FileNotFoundError):
        return "%s not found; check the path" % name
    if isinstance(exc, PermissionError):
        return "%s: permission denied; choose a place you can write to (or fix its permissions)" % name
    if isinstance(exc, FileExistsError):
        return "%s already exists; choose another name" % name
    if isinstance(exc, UnicodeDecodeError):
        return "a file is not valid UTF-8 text (%s); save it as UTF-8" % exc.reason
    if isinstance(exc, OSError) and exc.errno is not None and name is not None:
        return "%s: %s" % (name, exc.strerror)
    if isinstance(exc, ConfigError):
        return str(exc)
    if isinstance(exc, RecursionError):
        return "the input is nested too deeply to read; flatten it"
    if isinstance(exc, ValueError) and "Exceeds the limit" in str(exc):
        return "a number in the input has too many digits: %s" % exc
    return None


EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE, as a shell reports a writer that a pipe's reader left


def _reader_gone() -> int:
    """stdout's reader went away (``robbit report RUN | head``): quietly, as the Python
    docs' recipe for SIGPIPE does: point stdout at devnull so that the flush at exit
    cannot raise again, and exit 141."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # stdout replaced by an object without a descriptor
        pass
    finally:
        os.close(devnull)
    return EXIT_BROKEN_PIPE


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line (``argv``: the words after ``robbit``; default sys.argv); the exit
    status (141, quietly, when stdout's reader went away: ``robbit report RUN | head``)."""
    try:
        return _main(argv)
    except BrokenPipeError:  # --help and the usage errors print before a command runs
        return _reader_gone()


def _main(argv: Sequence[str] | None) -> int:
    from sim_plant.numba_cache import ensure_cache_dir

    ensure_cache_dir()  # before a command defines numba's cached kernels (analysis/ first, too)
    # a path from the command line may hold bytes that are not UTF-8 (surrogate escapes):
    # printing it must not end the run with a traceback
    for stream in (sys.stdout, sys.stderr):
        if hasattr(stream, "reconfigure"):
            stream.reconfigure(errors="backslashreplace")
    words = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(words)
    args = parser.parse_args(words)
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_USAGE
    for option in ("out", "staging"):
        place = getattr(args, option, None)
        if isinstance(place, str):
            from robbit.commands.args import out_place_problem

            problem = out_place_problem(place)
            if problem:  # before anything is computed: no work lost to a file in the way
                print("robbit %s: --%s %s" % (args.command, option, problem), file=sys.stderr)
                return EXIT_USAGE
    try:
        status = int(args.func(args) or 0)
        sys.stdout.flush()  # inside the try: a reader gone ends here, not at exit
        return status
    except BrokenPipeError:
        return _reader_gone()
    except KeyboardInterrupt:
        print("robbit: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as e:
        line = known_error_line(e)
        if line is None:
            raise
        print("robbit %s: %s" % (args.command, line), file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
