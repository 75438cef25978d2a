"""What to do next: the line each command's human output ends with (never in --json
output). ``next: robbit WORDS  (why)``, the command quoted as a shell would need it, so
that it can be pasted, and parsed back (tests/test_next_steps.py runs them)."""

from __future__ import annotations

import re
import shlex
import sys
from collections.abc import Sequence
from typing import IO

PREFIX = "next: "


def line(argv: Sequence[object], why: str | None = None, before: str | None = None) -> str:
    """``next: [before; ]robbit ARGV[  (why)]``; ``argv`` the words after ``robbit``."""
    text = "robbit " + shlex.join(str(a) for a in argv)
    if before:
        text = before + "; " + text
    if why:
        text += "  (" + why + ")"
    return PREFIX + text


def say(argv: Sequence[object], why: str | None = None, before: str | None = None,
        stream: IO[str] | None = None) -> None:
    """Print ``line(argv, why, before)`` on ``stream`` (stdout by default)."""
    stream = stream or sys.stdout
    stream.write(line(argv, why, before) + "\n")
    stream.flush()


def commands_in(text: str) -> list[list[str]]:
    """The robbit command lines (lists of words after ``robbit``) that the next lines of
    ``text`` suggest: the reader side of ``line``, for the tests. The why in brackets is
    not read; a command runs to a semicolon or the end."""
    found = []
    for ln in text.splitlines():
        ln = ln.lstrip("# ")
        if ln.startswith(PREFIX):
            head = ln[len(PREFIX):].split("  (", 1)[0]
            for m in re.finditer(r"(?:^|\s)robbit ([^;]+)", head):
                found.append(shlex.split(m.group(1)))
    return found
