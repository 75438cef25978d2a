"""`robbit accel status`: one line per module, every state in one column whatever the
longest module name, and what to do next."""

import os
import re
import subprocess
import sys

from robbit.commands.accel import status_table

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _state_columns(text):
    return {len(m.group(1)) for m in re.finditer(r"^(\S+\s+)(compiled|source|off)$", text, re.M)}


def test_the_states_line_up_under_the_longest_name():
    text = status_table({"a": "compiled", "sim_plant.epos2_emulator.state_machine": "source", "bb": "off"})
    lines = text.splitlines()
    assert len(lines) == 3 and len(_state_columns(text)) == 1
    assert lines[1] == "sim_plant.epos2_emulator.state_machine  source"  # two spaces after the longest


def test_the_command_prints_one_column_and_its_next_step():
    for env in ({}, {"ROBBIT_ACCEL": "0"}):
        r = subprocess.run([sys.executable, "-m", "robbit", "accel", "status"], cwd=ROOT, capture_output=True,
                           text=True, timeout=120, env=dict(os.environ, **env))
        assert r.returncode == 0, r.stderr
        body = [ln for ln in r.stdout.splitlines() if not ln.startswith("next: ")]
        assert len(body) >= 10 and len(_state_columns(r.stdout)) == 1, r.stdout
        assert r.stdout.splitlines()[-1].startswith("next: ")
        if env:
            assert all(ln.endswith(" off") for ln in body) and "ROBBIT_ACCEL" in r.stdout.splitlines()[-1]
