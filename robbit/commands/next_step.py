"""What to do next: the line each command's human output ends with (never in --json
output). ``next: robbit WORDS  # why``: the command exactly as the README's user types
it (``robbit`` on PATH after ``source .venv/bin/activate``), quoted as a shell needs it,
prose only after ``#``, so that the part after ``next: `` pastes into bash and runs
(tests/test_next_steps.py pastes them), and parses back (``commands_in``)."""

from __future__ import annotations

import shlex
import sys
from collections.abc import Sequence
from typing import IO

PREFIX = "next: "


def line(argv: Sequence[object], why: str | None = None, before: str | None = None) -> str:
    """``next: robbit ARGV[  # before; why]``; ``argv`` the words after ``robbit``;
    ``before`` and ``why`` are prose for the person (a comment to bash)."""
    text = "robbit " + shlex.join(str(a) for a in argv)
    notes = "; ".join(" ".join(str(n).split()) for n in (before, why) if n)
    if notes:
        text += "  # " + notes
    return PREFIX + text


def say(argv: Sequence[object], why: str | None = None, before: str | None = None,
        stream: IO[str] | None = None) -> None:
    """Print ``line(argv, why, before)`` on ``stream`` (stdout by default)."""
    stream = stream or sys.stdout
    stream.write(line(argv, why, before) + "\n")
    stream.flush()


def pasted(text: str) -> list[str]:
    """What a person pastes of each next line of ``text``: the part after ``next: ``
    (a next line printed as a comment, ``# next: ...``, too)."""
    out = []
    for ln in text.splitlines():
        ln = ln.lstrip("# ")
        if ln.startswith(PREFIX):
            out.append(ln[len(PREFIX):])
    return out


def commands_in(text: str) -> list[list[str]]:
    """The robbit command lines (lists of words after ``robbit``) that the next lines of
    ``text`` suggest, read as bash reads them (the comment dropped): the reader side of
    ``line``, for the tests."""
    found = []
    for cmd in pasted(text):
        words = shlex.split(cmd, comments=True)
        if words and words[0] == "robbit":
            found.append(words[1:])
    return found
