"""The command line answers quickly: ``robbit --help`` lists every command without
importing one (their modules pull in canopen, numpy, numba, the firmware), a command
imports only its own module, and the listed help is each module's own."""

import argparse
import importlib
import json
import os
import subprocess
import sys

from robbit import cli

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HEAVY = ("canopen", "can", "numpy", "numba", "matplotlib", "scipy", "importlib.metadata")


def _modules_after(words):
    code = ("import sys, json\nfrom robbit import cli\ntry:\n    cli.main(%r)\nexcept SystemExit:\n    pass\n"
            "print(json.dumps(sorted(sys.modules)))" % (words,))
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120,
                       env=dict(os.environ, PYTHONPATH=ROOT))
    return set(json.loads(p.stdout.strip().splitlines()[-1]))


def test_help_and_a_mistyped_command_import_no_command_module():
    for words in (["--help"], ["hlp"]):
        loaded = _modules_after(words)
        assert not {m for m in loaded if m.startswith("robbit.commands.") and m != "robbit.commands.exits"}
        assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))


def test_a_command_imports_only_its_own_module():
    loaded = _modules_after(["accel", "--help"])
    assert "robbit.commands.accel" in loaded and "robbit.commands.epos2" not in loaded
    assert "canopen" not in loaded


def test_the_listed_help_is_each_commands_own():
    full = argparse.ArgumentParser()
    sub = full.add_subparsers()
    for _, module, _ in cli.COMMANDS:
        importlib.import_module(module).add_parsers(sub)
    own = {a.dest: a.help for a in sub._choices_actions}
    assert own == {name: text for name, _, text in cli.COMMANDS}
    listed = cli.build_parser(["--help"])._subparsers._group_actions[0]
    assert [a.dest for a in listed._choices_actions] == [name for name, _, _ in cli.COMMANDS]
