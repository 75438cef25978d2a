"""Every option of every robbit subcommand, read from the parser tree (issue 28, items
15 and 18): each default is said once in ``--help``; a physical quantity carries its
unit in its name (``--duration-s``, ``--impulse-limit-Nms``), as the JSON keys do; an
option's former spelling still works, with a one-line note naming the new one, and is
kept out of ``--help``."""

from __future__ import annotations

import argparse
import re

import pytest

from robbit.cli import build_parser

# the last word of an option's name that says its unit
UNITS = {"s", "ms", "us", "Nm", "Nms", "m", "mA", "rpm", "rad", "J", "ds", "Hz"}

# number-valued options whose name has no unit, and why that is right
NO_UNIT = {
    "--mu": "a friction coefficient, dimensionless",
    "--seed": "a random seed, a count",
    "--grid": "points per axis",
    "--sub": "points per axis",
    "--sweep-grid": "points per axis",
    "--fig12-grid": "points per axis",
    "--cycles": "a count of cycles",
    "--brake-lines": "a count of lines",
    "--fig11-run": "a run number of the campaign",
    "--chunk-size": "a count of controls",
    "--workers": "a count of processes",
    "--threads": "a count of threads",
    "--node-id": "a CANopen node id",
    "--bitrate": "bit/s: the name is the unit (can.bitrate in the lab file)",
    "--baud": "baud: the name is the unit",
    "--pole-pairs": "a count",
    "--encoder-pulses": "pulses per turn, a count",
    "--motor-type": "a code (1 DC, 10 EC sinus, 11 EC block)",
    "--sensor-type": "a code (1 encoder with index, 2 without, 3 hall)",
}

# (subcommand words, old spelling, new spelling, a value)
RENAMED = [
    (["hil"], "--duration", "--duration-s", "1.5"),
    (["hil"], "--impulse-limit", "--impulse-limit-Nms", "0.05"),
    (["simulate"], "--duration", "--duration-s", "2"),
    (["simulate"], "--impulse-limit", "--impulse-limit-Nms", "0.05"),
    (["simulate"], "--pause", "--pause-s", "0.2"),
    (["simulate"], "--dt", "--dt-s", "1e-4"),
    (["simulate"], "--resume", "--resume-mode", "pause"),
    (["sweep", "--out", "/tmp/x"], "--duration", "--duration-s", "2"),
    (["sweep", "--out", "/tmp/x"], "--dt", "--dt-s", "1e-4"),
    (["sweep", "--out", "/tmp/x"], "--pause", "--pause-s", "0.2"),
    (["figures", "--out", "/tmp/x"], "--duration", "--duration-s", "2"),
    (["run", "--config", "lab.toml"], "--duration", "--duration-s", "2"),
    (["epos2", "info"], "--sdo-timeout", "--sdo-timeout-s", "0.2"),
    (["epos2", "scan"], "--wait", "--wait-s", "0.2"),
    (["fixed-points", "--out", "/tmp/x"], "--phi-range", "--phi-range-rad", ["-1.2", "-0.3"]),
    (["fixed-points", "--out", "/tmp/x"], "--energy-range", "--energy-range-J", ["0.1", "0.5"]),
]


def _parsers(parser: argparse.ArgumentParser, words: tuple[str, ...] = ("robbit",)):
    """(words, parser) of the command line and every subcommand below it."""
    yield words, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, words + (name,))


def _options():
    """(command words, parser, action) of every option shown in some --help."""
    for words, parser in _parsers(build_parser()):
        for action in parser._actions:
            if action.option_strings and action.help is not argparse.SUPPRESS and action.dest != "help":
                yield " ".join(words), parser, action


def _help_text(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    """The option's text as its --help prints it, joined on one line."""
    return " ".join(parser._get_formatter()._expand_help(action).split())


NUMBER = re.compile(r"(?<![\w.])[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?(?![\w.])")


def _doubled_default(text: str, default: object) -> str | None:
    """Why ``text`` says ``default`` more than once, or None."""
    if len(re.findall(r"\bdefault\b", text, re.I)) > 1:
        return "'default' said twice"
    if isinstance(default, (int, float)) and not isinstance(default, bool):
        same = [n for n in NUMBER.findall(text) if float(n) == float(default)]
        if len(same) > 1:
            return "the default %r appears %d times" % (default, len(same))
    elif isinstance(default, str) and re.search(r"\bdefault\b", text, re.I) and "(%s)" % default in text:
        return "the default %r appears in parentheses beside the default clause" % default
    return None


def test_every_default_appears_once_in_help():
    doubled = []
    for command, parser, action in _options():
        if action.default in (None, argparse.SUPPRESS) or action.nargs == 0:
            continue
        why = _doubled_default(_help_text(parser, action), action.default)
        if why:
            doubled.append("%s %s: %s: %s" % (command, action.option_strings[0], why, _help_text(parser, action)))
    assert not doubled, "\n".join(doubled)


def test_the_check_finds_the_doubled_defaults_of_before():
    assert _doubled_default("impulse limit dzeta_lim [Nms] (0.059) (default: 0.059)", 0.059)
    assert _doubled_default("hopping time from rest [s] (6) (default: 6.0)", 6.0)
    assert _doubled_default("integration step [s], default 2e-4 (default: 0.0002)", 2e-4)
    assert _doubled_default("the twin (python) (default: python)", "python")
    assert _doubled_default("after copying: soft (default), hard or none (default: soft)", "soft")
    assert _doubled_default("impulse limit dzeta_lim [Nms] (default: 0.059)", 0.059) is None


def test_hil_help_prints_the_impulse_limit_default_once(capsys):
    with pytest.raises(SystemExit):
        build_parser(["hil"]).parse_args(["hil", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "(0.059) (default: 0.059)" not in out and "(default: 0.059)" in out


def test_every_quantity_option_names_its_unit():
    missing = []
    for command, _, action in _options():
        if action.type is None or action.choices or action.nargs == 0:
            continue  # text, a choice or a flag: no quantity
        for name in action.option_strings:
            if name.rsplit("-", 1)[-1] not in UNITS and name not in NO_UNIT:
                missing.append("%s %s (%s)" % (command, name, action.help))
    assert not missing, "options for a quantity without its unit in the name:\n" + "\n".join(missing)


def _parse(words: list[str], capsys) -> tuple[argparse.Namespace, str]:
    args = build_parser(words).parse_args(words)
    return args, capsys.readouterr().err


@pytest.mark.parametrize("before, old, new, value", RENAMED, ids=["%s %s" % (r[0][0], r[1]) for r in RENAMED])
def test_the_old_spelling_works_and_says_the_new_one(before, old, new, value, capsys):
    values = value if isinstance(value, list) else [value]
    with_new, err = _parse(before + [new] + values, capsys)
    assert err == ""
    with_old, err = _parse(before + [old] + values, capsys)
    assert vars(with_old) == vars(with_new)
    lines = err.splitlines()
    assert len(lines) == 1 and old in lines[0] and new in lines[0], err


@pytest.mark.parametrize("before, old, new, value", RENAMED, ids=["%s %s" % (r[0][0], r[1]) for r in RENAMED])
def test_help_shows_the_new_spelling_only(before, old, new, value, capsys):
    words = [w for w in before if not w.startswith("/") and not w.startswith("-") and "." not in w]
    with pytest.raises(SystemExit):
        build_parser(words).parse_args(words + ["--help"])
    out = capsys.readouterr().out
    assert re.search(r"(?<![\w-])%s(?![\w-])" % re.escape(new), out), out
    assert not re.search(r"(?<![\w-])%s(?![\w-])" % re.escape(old), out), out
