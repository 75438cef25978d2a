"""`robbit brake build|flash`: the brake board's firmware image for the Arduino Uno
(host/brake_build.py: avr-gcc and the Arduino AVR core, no IDE) and its upload with avrdude."""

from __future__ import annotations

import argparse
import os
import shlex
import shutil
import subprocess
import sys
from typing import TYPE_CHECKING

from robbit.commands.next_step import say

if TYPE_CHECKING:
    from robbit.commands.args import SubParsers


def add_parsers(subparsers: SubParsers) -> None:
    """Register `brake` on an argparse subparsers object."""
    p = subparsers.add_parser(
        "brake", help="build the brake board's firmware for the Arduino Uno, or flash it",
        description="build: compile firmware/arduino_brake and the Arduino AVR core into "
                    "build/arduino_brake/arduino_brake.elf and .hex (warnings are errors) and print the flash "
                    "and RAM use against the ATmega328P's 32 KB / 2 KB. flash: upload the .hex through the "
                    "Uno's bootloader with avrdude (--dry-run prints the command only).")
    sub = p.add_subparsers(dest="action", metavar="ACTION")
    b = sub.add_parser("build", help="compile the image")
    b.set_defaults(func=_build)
    f = sub.add_parser("flash", help="upload the image with avrdude")
    f.add_argument("--port", required=True, metavar="PORT", help="the Uno's serial port, e.g. /dev/ttyACM0")
    f.add_argument("--hex", default=None, metavar="FILE", help="image to write (build/arduino_brake/arduino_brake.hex)")
    f.add_argument("--baud", type=int, default=115200, metavar="BAUD",
                   help="bootloader speed (default: %(default)s, Optiboot's)")
    f.add_argument("--dry-run", action="store_true", help="print the avrdude command, run nothing")
    f.set_defaults(func=_flash)
    p.set_defaults(func=lambda args: _usage(p))


def _usage(p: argparse.ArgumentParser) -> int:
    p.print_usage(sys.stderr)
    print("robbit brake: say what to do: build or flash", file=sys.stderr)
    return 2


def _build(args: argparse.Namespace) -> int:
    from host import brake_build

    try:
        res = brake_build.build()
    except brake_build.BrakeBuildError as exc:
        print("robbit brake build: %s" % exc, file=sys.stderr)
        return 1
    print(res.report())
    print("  hex   %s" % res.hex)
    say(["brake", "flash", "--port", "/dev/ttyACM0", "--dry-run"],
        why="the avrdude command it would run; the Uno's port may differ: ls /dev/ttyACM* /dev/ttyUSB*")
    return 0


def _flash(args: argparse.Namespace) -> int:
    from host import brake_build

    hexfile = args.hex or str(brake_build.BUILD_DIR / "arduino_brake.hex")
    if not os.path.isfile(hexfile):
        print("robbit brake flash: no image %s (build it first: robbit brake build)" % hexfile, file=sys.stderr)
        return 2
    if args.baud <= 0:
        print("robbit brake flash: --baud must be a positive number of bits/s, got %d" % args.baud, file=sys.stderr)
        return 2
    cmd = brake_build.flash_command(args.port, hexfile, baud=args.baud)
    if args.dry_run:
        print(shlex.join(cmd))
        say(["brake", "flash", "--port", args.port] + (["--hex", args.hex] if args.hex else [])
            + (["--baud", str(args.baud)] if args.baud != 115200 else []), why="uploads it",
            stream=sys.stderr)  # stdout is the command alone, for scripts
        return 0
    if shutil.which(cmd[0]) is None:
        print("robbit brake flash: avrdude not found (Debian: apt-get install avrdude)", file=sys.stderr)
        return 1
    if not os.path.exists(args.port):
        print("robbit brake flash: no port %s (is the Uno plugged in? ls /dev/ttyACM* /dev/ttyUSB*)" % args.port,
              file=sys.stderr)
        return 2
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        # avrdude ends with "avrdude done.  Thank you."; the reason is the line before
        lines = [ln.strip() for ln in r.stderr.splitlines() if ln.strip() and "Thank you" not in ln]
        print("robbit brake flash: avrdude failed (exit %d): %s" % (r.returncode, lines[-1] if lines else "no output"),
              file=sys.stderr)
        return 1
    print("flashed %s to %s" % (hexfile, args.port))
    say(["run", "--config", "lab.toml"], why="its pre-flight waits for the board's READY and tries an engage and "
                                              "a release before any torque; [brake] port = %s" % args.port)
    return 0
