"""The type hints of the CPython packages: mypy passes over them (pyproject.toml,
[tool.mypy]), and the public functions and methods of the modules in COVERED are
annotated throughout, so mypy checks their bodies and their callers.

The firmware is plain MicroPython (no typing module) and is not covered."""

import ast
import hashlib
import os
import subprocess
import sys
import tempfile

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGES = ("host", "hil", "sim_plant", "analysis", "robbit")

# Modules whose public functions and methods are annotated (paths from the repository
# root; a folder covers every module under it). Extend as modules get annotated.
COVERED = [
    "analysis",
    "hil",
    "host/__init__.py",
    "host/board_probe.py",
    "host/board_relay.py",
    "host/brake_build.py",
    "host/deploy.py",
    "host/drive_setup.py",
    "host/drive_supervision.py",
    "host/fault_event.py",
    "host/keep_alive.py",
    "host/lab.py",
    "host/lab_config.py",
    "host/lab_run.py",
    "host/mcu_guest.py",
    "host/mcu_image.py",
    "host/mcu_runtime.py",
    "host/micropython_runtime.py",
    "host/micropython_version.py",
    "host/pacing.py",
    "host/ports",
    "host/realtime.py",
    "host/recording.py",
    "host/sched.py",
    "sim_plant/__init__.py",
    "sim_plant/avr_board",
    "sim_plant/brake",
    "sim_plant/brake_emulator.py",
    "sim_plant/epos2_emulator",
    "sim_plant/physics",
    "sim_plant/serial_line.py",
    "sim_plant/slcan_adapter.py",
    "robbit/__init__.py",
    "robbit/__main__.py",
    "robbit/cli.py",
    "robbit/commands/__init__.py",
    "robbit/commands/accel.py",
    "robbit/commands/args.py",
    "robbit/commands/brake.py",
    "robbit/commands/deploy.py",
    "robbit/commands/epos2.py",
    "robbit/commands/exits.py",
    "robbit/commands/figures.py",
    "robbit/commands/fixed_points.py",
    "robbit/commands/hil.py",
    "robbit/commands/next_step.py",
    "robbit/commands/report.py",
    "robbit/commands/rig.py",
    "robbit/commands/run.py",
    "robbit/commands/simulate.py",
    "robbit/commands/stability.py",
    "robbit/commands/sweep.py",
]


def _mypy(*args):
    # one cache per checkout: two checkouts' modules share names but not sources
    cache = os.path.join(tempfile.gettempdir(), "robbit-mypy-cache-" + hashlib.sha1(ROOT.encode()).hexdigest()[:12])
    env = dict(os.environ, PYTHONPATH=ROOT)
    return subprocess.run([sys.executable, "-m", "mypy", "--cache-dir", cache, *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)


def test_mypy_passes_over_the_cpython_packages():
    r = _mypy()  # files and settings: pyproject.toml [tool.mypy]
    if "No module named mypy" in r.stderr:
        pytest.fail("mypy is not installed in this venv (pip install -e '.[test]')")
    assert r.returncode == 0, r.stdout[-6000:] + r.stderr[-2000:]
    assert "Success: no issues found" in r.stdout


def test_mypy_reports_a_wrong_type(tmp_path):
    """The check is live: a call with the wrong type in an annotated module fails it."""
    bad = tmp_path / "bad_call.py"
    bad.write_text("from sim_plant.serial_line import SerialLine\n"
                   "SerialLine(byte_ns='fast')\n")
    r = _mypy("--config-file", os.path.join(ROOT, "pyproject.toml"), str(bad))
    assert r.returncode == 1, r.stdout
    assert "bad_call.py:2: error" in r.stdout and "arg-type" in r.stdout


def _modules(entry):
    path = os.path.join(ROOT, entry)
    if path.endswith(".py"):
        return [path]
    return sorted(os.path.join(d, f) for d, _, files in os.walk(path) for f in files if f.endswith(".py"))


def _public(node):
    return not node.name.startswith("_") or node.name == "__init__"


def unannotated(source):
    """[(line, "name: what is missing")] for the public functions and methods (module
    level and in classes, also nested classes) of ``source`` that lack a parameter
    annotation (self and cls of methods excepted) or a return annotation."""
    out = []

    def visit(node, in_class):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.ClassDef):
                visit(child, True)
            elif isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)) and _public(child):
                a = child.args
                params = a.posonlyargs + a.args + a.kwonlyargs + [p for p in (a.vararg, a.kwarg) if p]
                if in_class and params and params[0].arg in ("self", "cls") and "staticmethod" not in [
                        getattr(d, "id", None) for d in child.decorator_list]:
                    params = params[1:]
                missing = [p.arg for p in params if p.annotation is None]
                if child.returns is None:
                    missing.append("return")
                if missing:
                    out.append((child.lineno, "%s: %s" % (child.name, ", ".join(missing))))

    visit(ast.parse(source), False)
    return out


def test_unannotated_finds_what_is_missing():
    src = ("def f(a, b: int): pass\n"
           "def _private(a): pass\n"
           "class C:\n"
           "    def __init__(self, x): pass\n"
           "    def m(self) -> int: return 1\n"
           "    @classmethod\n"
           "    def k(cls, y: int) -> None: pass\n"
           "    def __repr__(self): return ''\n")
    assert unannotated(src) == [(1, "f: a, return"), (4, "__init__: x, return")]


def test_every_covered_module_exists():
    for entry in COVERED:
        assert entry.split("/")[0] in PACKAGES and os.path.exists(os.path.join(ROOT, entry)), entry


@pytest.mark.parametrize("entry", COVERED)
def test_public_functions_of_covered_modules_are_annotated(entry):
    gaps = []
    for path in _modules(entry):
        with open(path, encoding="utf-8") as f:
            gaps += ["%s:%d %s" % (os.path.relpath(path, ROOT), line, what) for line, what in unannotated(f.read())]
    assert not gaps, "unannotated public functions:\n" + "\n".join(gaps)


def _stub_attributes(path, class_name):
    """{name: annotation text} of the annotated attributes of ``class_name`` in a stub."""
    with open(path, encoding="utf-8") as f:
        tree = ast.parse(f.read())
    cls = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == class_name)
    return {n.target.id: ast.unparse(n.annotation) for n in cls.body
            if isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name)}


@pytest.mark.parametrize("speed_hold", [0, 1])
def test_controller_config_stub_lists_every_attribute(speed_hold):
    """firmware/config.pyi declares what ControllerConfig sets with setattr from FIELDS
    and what derive() computes: the same names, each with the type it has at run time."""
    from firmware.config import FIELDS, ControllerConfig
    declared = _stub_attributes(os.path.join(ROOT, "firmware", "config.pyi"), "ControllerConfig")
    actual = {n: type(v).__name__ for n, v in vars(ControllerConfig(speed_hold=speed_hold)).items()
              if not n.startswith("_")}
    assert declared == actual
    assert all(declared[r[0]] == {"f": "float", "i": "int"}[r[2]] for r in FIELDS)
