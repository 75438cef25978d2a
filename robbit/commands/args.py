"""Argument converters shared by the commands: each names the quantity, its unit and range."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    # what each command module's add_parsers(subparsers) registers its parser on
    SubParsers = argparse._SubParsersAction[argparse.ArgumentParser]


def positive_float(name: str, hi: float | None = None) -> Callable[[str], float]:
    """A converter for a finite number in (0, hi] (no bound: any > 0), ``name`` in its message."""
    def conv(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError("%s must be a number, got %r" % (name, text))
        if not math.isfinite(v) or v <= 0.0 or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError("%s must be in (0, %s], got %r" % (name, hi if hi else "inf", text))
        return v
    return conv


def grid_int(text: str) -> int:
    """Points per axis of a grid: a whole number in [2, 1000]."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError("grid must be an integer, got %r" % text)
    if not 2 <= v <= 1000:
        raise argparse.ArgumentTypeError("grid must be in [2, 1000] points per axis, got %d" % v)
    return v


def number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError("expected a number, got %r" % text)


def grid_or_zero(text: str) -> int:
    """A grid_int, or 0 (skip)."""
    if text.strip() == "0":
        return 0
    return grid_int(text)


def jsonable(d: Mapping[str, Any]) -> dict[str, Any]:
    """``d`` with arrays as lists and non-finite floats as None (JSON has neither)."""
    out = {}
    for k, v in d.items():
        if hasattr(v, "tolist"):
            v = v.tolist()
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        out[k] = v
    return out


def fail(msg: str) -> int:
    """Print ``error: msg`` on stderr; the usage exit status, 2."""
    sys.stderr.write("error: %s\n" % msg)
    return 2


def bounded_float(name: str, lo: float, hi: float, unit: str = "") -> Callable[[str], float]:
    """A converter for a finite number in [lo, hi] (``unit`` for the message): bounds
    every timeout and wait a user can type."""
    u = (" " + unit) if unit else ""

    def conv(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError("%s must be a number%s, got %r" % (name, u, text))
        if not math.isfinite(v) or not lo <= v <= hi:
            raise argparse.ArgumentTypeError("%s must be in [%s, %s]%s, got %r" % (name, lo, hi, u, text))
        return v
    return conv


def bounded_int(name: str, lo: int, hi: int, unit: str = "") -> Callable[[str], int]:
    """A converter for a whole number in [lo, hi] (refuses thousands of digits at once)."""
    u = (" " + unit) if unit else ""

    def conv(text: str) -> int:
        t = text.strip()
        if len(t) > 20:
            raise argparse.ArgumentTypeError("%s must be in [%s, %s]%s, got a %d-character number"
                                             % (name, lo, hi, u, len(t)))
        try:
            v = int(t, 0) if t.lower().startswith(("0x", "-0x")) else int(t)
        except ValueError:
            raise argparse.ArgumentTypeError("%s must be a whole number%s, got %r" % (name, u, text))
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError("%s must be in [%s, %s]%s, got %d" % (name, lo, hi, u, v))
        return v
    return conv


def out_place_problem(path: str) -> str | None:
    """Why ``path`` cannot be an output folder (None if it can): checked before anything
    is computed, so that no work is lost to a file in the way or a read-only place."""
    import os

    if not path:
        return "is empty; give a folder"
    if os.path.exists(path):
        if not os.path.isdir(path):
            return "%s is a file, not a folder; give a folder (or remove the file)" % path
        return None if _writable(path) else "%s is not writable; choose a folder you can write to" % path
    parent = os.path.dirname(os.path.abspath(path))
    while not os.path.exists(parent):
        parent = os.path.dirname(parent)
    if not os.path.isdir(parent):
        return "%s cannot be made: %s is a file; choose another place" % (path, parent)
    if not _writable(parent):
        return "%s cannot be made: %s is not writable; choose a folder you can write to" % (path, parent)
    return None


def _writable(folder: str) -> bool:
    """True if a file can be made in ``folder`` (tried, not guessed from mode bits: root
    passes every permission check yet cannot write to /proc or a read-only mount)."""
    import os
    import tempfile

    try:
        fd, name = tempfile.mkstemp(prefix=".robbit-probe-", dir=folder)
    except OSError:
        return False
    os.close(fd)
    os.unlink(name)
    return True


class _OldSpelling(argparse.Action):
    """A former spelling of an option: still accepted, storing into the new option's
    ``dest``, with a one-line note on stderr naming the new spelling; kept out of
    ``--help`` and the usage line (``help=argparse.SUPPRESS``)."""

    def __init__(self, option_strings: list[str], dest: str, new: str = "", **kwargs: Any) -> None:
        self.new = new
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        sys.stderr.write("%s: note: %s is now called %s; the old name still works for a while\n"
                         % (parser.prog, option_string, self.new))
        setattr(namespace, self.dest, values)


# what the hidden former spelling shares with the option it aliases
_ALIAS_KEYS = ("type", "nargs", "choices", "metavar")


def add_renamed(parser: argparse.ArgumentParser, new: str, old: str, **kwargs: Any) -> argparse.Action:
    """``parser.add_argument(new, **kwargs)``, with ``old`` (the option's former name)
    as a hidden alias: same ``dest`` and value conversion, absent from ``--help``, and
    a deprecation note on stderr when used. Returns the new option's action. Not for
    flags (``action="store_true"``) nor required options (the alias would not satisfy
    ``required``)."""
    action = parser.add_argument(new, **kwargs)
    shared = {k: kwargs[k] for k in _ALIAS_KEYS if k in kwargs}
    parser.add_argument(old, dest=action.dest, default=argparse.SUPPRESS, help=argparse.SUPPRESS,
                        action=_OldSpelling, new=new, **shared)
    return action
