"""``robbit deploy --port PORT [--dry-run] [--config FILE] [--no-compile]``: compile the
firmware with mpy-cross and copy it to a MicroPython board with mpremote."""

from __future__ import annotations

import argparse
import sys
import tempfile
from typing import IO, TYPE_CHECKING

from host import board_probe as B
from host import deploy as D
from robbit.commands.exits import EXIT_DEVICE
from robbit.commands.next_step import say

if TYPE_CHECKING:
    from robbit.commands.args import SubParsers


def add_parsers(sub: SubParsers) -> None:
    p = sub.add_parser("deploy", help="compile firmware/ with mpy-cross and copy it to a MicroPython board")
    p.add_argument("--port", help="the board's serial port (e.g. /dev/ttyACM0; mpremote's connect argument)")
    p.add_argument("--dry-run", action="store_true",
                   help="compile and list what would be written (source, board path, size) and the board "
                        "firmware and memory it needs; touch no board")
    p.add_argument("--config", metavar="FILE", help="board configuration (JSON), validated, written as robbit.json beside main.py")
    p.add_argument("--no-compile", action="store_true", help="copy the .py sources instead of .mpy")
    p.add_argument("--reset", choices=D.RESETS, default="soft",
                   help="after copying: soft, hard (runs main.py at once) or none")
    p.add_argument("--staging", metavar="DIR", help="keep the staged files in DIR (default: a temporary folder)")
    p.set_defaults(func=cmd_deploy)


class NoBoard(Exception):
    """No MicroPython board answered on --port (the README's exit status 3)."""


def cmd_deploy(args: argparse.Namespace, out: IO[str] | None = None, err: IO[str] | None = None) -> int:
    """The deploy command; returns an exit status (0 ok, 1 deploy failed or the board
    refused, 2 usage, 3 no board on --port: a device that could not be opened)."""
    out = out or sys.stdout
    err = err or sys.stderr
    if not args.dry_run and not args.port:
        err.write("robbit deploy: --port is required (or use --dry-run)\n")
        return 2
    try:
        if args.staging:
            return _run(args, args.staging, out)
        with tempfile.TemporaryDirectory(prefix="robbit-deploy-") as staging:
            return _run(args, staging, out)
    except NoBoard as e:
        err.write("robbit deploy: %s\n" % e)
        return EXIT_DEVICE
    except (D.DeployError, B.BoardCheckError) as e:
        err.write("robbit deploy: %s\n" % e)
        return 1


def _run(args: argparse.Namespace, staging: str, out: IO[str]) -> int:
    compile_ = not args.no_compile
    mpremote = None if args.dry_run else D.find_mpremote()  # fail before compiling
    mpy_cross = D.find_mpy_cross() if compile_ else None
    entries = D.stage(staging, compile=compile_, config=args.config, mpy_cross=mpy_cross)
    probed = None
    if not args.dry_run:
        assert mpremote is not None  # found above for every run but a dry one
        # the board is asked first, before the plan is printed: a missing board is one
        # line, not the file table and then the failure
        try:
            probed = B.probe_board(args.port, mpremote)
        except B.BoardCheckError as e:
            raise NoBoard(str(e)) from None
    if compile_:
        out.write("compiled with %s\n" % D.mpy_cross_version(mpy_cross))
    out.write(D.format_plan(entries) + "\n")
    out.write("\n".join(B.requirements(entries)) + "\n")
    if args.dry_run:
        out.write("dry run: nothing written to a board\n")
        say(["deploy", "--port", args.port or "/dev/ttyACM0"] + _same(args), stream=out,
            why="writes it, after asking the board%s" % ("" if args.port else "; the board's port may differ"))
        return 0
    assert mpremote is not None and probed is not None
    # another MicroPython or too little memory is refused before anything is written
    info = B.check_board(probed, entries, compiled=compile_)
    out.write("board on %s: MicroPython %d.%d.%d (.mpy %s), %s, heap %d bytes, file system %s\n" % (
        args.port, info.version[0], info.version[1], info.version[2], B.V.mpy_abi_text(info.mpy), info.machine,
        info.heap_total, "%d bytes free" % info.fs_free if info.fs_free >= 0 else "free space unknown"))
    D.deploy(args.port, entries, mpremote=mpremote, reset=args.reset, echo=lambda argv: out.write("$ %s\n" % " ".join(
        a if "\n" not in a else "'<%d lines of code>'" % a.count("\n") for a in argv)))
    out.write("deployed %d files to %s\n" % (len(entries), args.port))
    say(["hil", "--runtime", "micropython"], stream=out,
        before="main.py runs now" if args.reset == "hard" else "reset the board to start main.py",
        why="the same firmware inside MicroPython against the emulated robot, to compare with the board's run")
    return 0


def _same(args: argparse.Namespace) -> list[str]:
    """The options of this call that the real deploy must repeat."""
    words = []
    for opt, value in (("--config", args.config), ("--staging", args.staging)):
        if value:
            words += [opt, value]
    if args.no_compile:
        words.append("--no-compile")
    if args.reset != "soft":
        words += ["--reset", args.reset]
    return words
