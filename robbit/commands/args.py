"""Argument converters shared by the commands: each names the quantity, its unit and range."""

import argparse
import math
import sys

def positive_float(name, hi=None):
    def conv(text):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError("%s must be a number, got %r" % (name, text))
        if not math.isfinite(v) or v <= 0.0 or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError("%s must be in (0, %s], got %r" % (name, hi if hi else "inf", text))
        return v
    return conv


def grid_int(text):
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError("grid must be an integer, got %r" % text)
    if not 2 <= v <= 1000:
        raise argparse.ArgumentTypeError("grid must be in [2, 1000] points per axis, got %d" % v)
    return v


def number(text):
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError("expected a number, got %r" % text)


def grid_or_zero(text):
    if text.strip() == "0":
        return 0
    return grid_int(text)


def jsonable(d):
    out = {}
    for k, v in d.items():
        if hasattr(v, "tolist"):
            v = v.tolist()
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        out[k] = v
    return out


def fail(msg):
    sys.stderr.write("error: %s\n" % msg)
    return 2
