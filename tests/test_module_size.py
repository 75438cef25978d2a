"""Small modules with one job each: a module of more than 400 lines says why in its
opening docstring, in a line starting 'Long module:'."""

import os
import subprocess

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LIMIT_LINES = 400


def _python_files():
    out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard", "*.py"], cwd=ROOT,
                         capture_output=True, text=True, check=True).stdout
    return [p for p in out.split() if os.path.isfile(os.path.join(ROOT, p))]


def test_every_long_module_states_why():
    unexplained = []
    for rel in _python_files():
        with open(os.path.join(ROOT, rel), encoding="utf-8") as f:
            lines = f.readlines()
        if len(lines) > LIMIT_LINES and not any(ln.startswith("Long module:") for ln in lines[:60]):
            unexplained.append("%s (%d lines)" % (rel, len(lines)))
    assert not unexplained, "split these, or say why in the opening docstring ('Long module: ...'): %s" % unexplained
