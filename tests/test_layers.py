"""The floor plan as a contract: import-linter's layers, forbidden and acyclic contracts
(pyproject.toml, [tool.importlinter]) hold for the tree, and each one fails on a tree
that breaks it, so a wrong arrow fails CI."""

import os
import re
import shutil
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LINT = os.path.join(os.path.dirname(sys.executable), "lint-imports")
PACKAGES = ("firmware", "host", "sim_plant", "analysis", "hil", "robbit", "atomic_io")


def _lint(cwd, env=None):
    if not os.path.exists(LINT):
        pytest.fail("lint-imports is not installed in this venv (pip install -e '.[test]')")
    return subprocess.run([LINT, "--no-cache"], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


def test_the_tree_keeps_every_contract():
    r = _lint(ROOT)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert re.search(r"Contracts: (\d+) kept, 0 broken", r.stdout)
    assert int(re.search(r"Contracts: (\d+) kept", r.stdout).group(1)) >= 5


@pytest.fixture
def toy_tree(tmp_path):
    """The six top-level packages, empty, under the project's own contracts."""
    for pkg in PACKAGES:
        (tmp_path / pkg).mkdir()
        (tmp_path / pkg / "__init__.py").write_text("")
    for sub in ("sim_plant/physics", "sim_plant/epos2_emulator", "sim_plant/brake", "firmware/epos2",
                "firmware/brake", "firmware/board"):
        (tmp_path / sub).mkdir(parents=True, exist_ok=True)
        (tmp_path / sub / "__init__.py").write_text("")
    # the modules the forbidden contracts name must exist
    for mod in ("sim_plant/brake_emulator", "sim_plant/slcan_adapter", "sim_plant/accel", "firmware/controller",
                "firmware/loop", "firmware/config", "firmware/brake/client", "firmware/epos2/client"):
        (tmp_path / (mod + ".py")).write_text("")
    shutil.copy(os.path.join(ROOT, "pyproject.toml"), tmp_path / "pyproject.toml")
    env = dict(os.environ, PYTHONPATH=str(tmp_path))
    return tmp_path, env


def test_the_toy_tree_passes(toy_tree):
    tree, env = toy_tree
    r = _lint(tree, env)
    assert r.returncode == 0, r.stdout[-2000:]


@pytest.mark.parametrize("module, line, contract", [
    ("firmware/controller.py", "import host\n", "Layers"),
    ("host/lab.py", "import sim_plant\n", "Layers"),
    ("sim_plant/plant.py", "import host\n", "Layers"),
    ("sim_plant/physics/kernel.py", "import analysis\n", "Layers"),
    ("hil/rig.py", "import robbit\n", "Layers"),
    ("atomic_io/files.py", "import host\n", "Layers"),
    ("analysis/fit.py", "import sim_plant.epos2_emulator\n", "The analysis uses the physics"),
    ("firmware/loop.py", "import numpy\n", "The firmware imports only the MicroPython subset"),
    ("firmware/states.py", "from dataclasses import dataclass\n", "The firmware imports only the MicroPython subset"),
    ("sim_plant/epos2_emulator/dictionary.py", "from firmware.epos2 import client\n",
     "The simulated devices take only protocol constants"),
])
def test_a_wrong_arrow_breaks_its_contract(toy_tree, module, line, contract):
    tree, env = toy_tree
    path = tree / module
    path.write_text(line)
    r = _lint(tree, env)
    assert r.returncode != 0
    broken = [ln for ln in r.stdout.splitlines() if ln.rstrip().endswith("BROKEN")]
    assert any(ln.startswith(contract) for ln in broken), r.stdout[-2000:]


def test_an_import_cycle_inside_a_package_breaks_the_acyclic_contract(toy_tree):
    tree, env = toy_tree
    (tree / "analysis/runner.py").write_text("from analysis import backend\n")
    (tree / "analysis/backend.py").write_text("def run():\n    from analysis import runner\n")
    r = _lint(tree, env)
    assert r.returncode != 0
    assert any(ln.startswith("No import cycles") and ln.rstrip().endswith("BROKEN") for ln in r.stdout.splitlines())
