"""The one MicroPython release Robbit runs everywhere, and the check that it is so.

The release is named here and nowhere else: the WebAssembly interpreter the firmware
tests run in (npm, ``tools/micropython/package.json`` and its lock), the ``mpy-cross``
that compiles the deployed ``.mpy`` files and the ``mpremote`` that copies them (PyPI,
``pyproject.toml``) must all be this release; ``check()`` (run by ``scripts/setup``
and ``tests/test_micropython_version.py``) compares each manifest pin and each
installed tool with it. ``robbit deploy`` refuses a board that runs another release or
another ``.mpy`` format and names the board firmware to install.

``python -m host.micropython_version`` prints the figures and exits 1 on a mismatch.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

RELEASE = (1, 29)  # major, minor: any 1.29.x patch release is the same language and .mpy format
MPY_VERSION = 6  # .mpy format of 1.29 (header byte 1); sys.implementation._mpy & 0xff
MPY_SUB_VERSION = 3  # (sys.implementation._mpy >> 8) & 3: bytecode sub-version
NPM_PACKAGE = "@micropython/micropython-webassembly-pyscript"
# Where a board's firmware comes from (the pyboard is the board of this project).
BOARD_FIRMWARE_URL = "https://micropython.org/download/PYBV11/"

REPO_ROOT = Path(__file__).resolve().parent.parent
PACKAGE_JSON = REPO_ROOT / "tools" / "micropython" / "package.json"
PACKAGE_LOCK = REPO_ROOT / "tools" / "micropython" / "package-lock.json"
PYPROJECT = REPO_ROOT / "pyproject.toml"


class VersionMismatch(RuntimeError):
    """A pin or an installed tool is not the release named here."""


def release_text() -> str:
    return "%d.%d" % RELEASE


def parse_version(text: str | None) -> tuple[int, int, int] | None:
    """(major, minor, patch) from text such as 'MicroPython v1.29.0-6.gc763859f35' or
    '1.29.0.post2'; None when there is no version in it."""
    m = re.search(r"(\d+)\.(\d+)(?:\.(\d+))?", text or "")
    if not m:
        return None
    return int(m.group(1)), int(m.group(2)), int(m.group(3) or 0)


def same_release(version: Sequence[int] | None) -> bool:
    """True when ``version`` (a tuple from parse_version) is of RELEASE."""
    return version is not None and tuple(version[:2]) == RELEASE


def board_firmware_hint() -> str:
    """What to install on a board that runs something else (one sentence)."""
    return ("install MicroPython %s.x on the board (pyboard: PYBV11 firmware v%s.x from %s, "
            "flashed over DFU; other boards: their v%s.x build)" % (
                release_text(), release_text(), BOARD_FIRMWARE_URL, release_text()))


def mpy_abi_text(mpy: int | None = None) -> str:
    """'v6.3' for a sys.implementation._mpy value (default: the pinned format)."""
    if mpy is None:
        return "v%d.%d" % (MPY_VERSION, MPY_SUB_VERSION)
    return "v%d.%d" % (mpy & 0xFF, (mpy >> 8) & 3)


# -- the manifests -------------------------------------------------------------------------
def manifest_pins() -> dict[str, str]:
    """{'npm': ..., 'npm-lock': ..., 'mpy-cross': ..., 'mpremote': ...}: the version
    strings (or specifiers) each manifest pins."""
    import tomllib

    pkg = json.loads(PACKAGE_JSON.read_text())
    lock = json.loads(PACKAGE_LOCK.read_text())
    pins = {"npm": pkg["dependencies"][NPM_PACKAGE],
            "npm-lock": lock["packages"]["node_modules/" + NPM_PACKAGE]["version"]}
    project = tomllib.loads(PYPROJECT.read_text())
    extras = project["project"]["optional-dependencies"]
    for name in ("mpy-cross", "mpremote"):
        spec = [d for group in extras.values() for d in group if re.match(re.escape(name) + r"\b", d)]
        pins[name] = spec[0][len(name):].strip() if spec else ""
    return pins


def check_pins(pins: dict[str, str] | None = None) -> list[str]:
    """List of problems (empty when every manifest pins RELEASE exactly: '==1.29.*' for
    PyPI, an exact 1.29.x version for npm)."""
    pins = manifest_pins() if pins is None else pins
    problems = []
    for name, spec in sorted(pins.items()):
        if name.startswith("npm"):
            ok = re.fullmatch(r"\d+\.\d+\.\d+(-[0-9A-Za-z.]+)?", spec or "") and same_release(parse_version(spec))
        else:
            ok = spec == "==%s.*" % release_text()
        if not ok:
            problems.append("%s pins %r; it must pin MicroPython %s (%s)" % (
                name, spec, release_text(), "==%s.*" % release_text() if not name.startswith("npm") else "1.29.x"))
    return problems


# -- the installed tools -------------------------------------------------------------------
def interpreter_version() -> tuple[tuple[int, int, int], int]:
    """(version tuple, _mpy) of the installed WebAssembly interpreter."""
    from host import micropython_runtime as mp

    r = mp.run_script("import sys\nprint(sys.implementation.version[0], sys.implementation.version[1],"
                      " sys.implementation.version[2], sys.implementation._mpy)\n", timeout_s=60.0, check=True)
    major, minor, patch, mpy = [int(v) for v in r.stdout.split()]
    return (major, minor, patch), mpy


def tool_version(argv: Sequence[str]) -> str:
    """The version a command-line tool prints (``argv``: e.g. [mpy-cross, --version])."""
    r = subprocess.run(argv, capture_output=True, text=True, timeout=60)
    return (r.stdout + r.stderr).strip()


def check_installed() -> tuple[dict[str, str], list[str]]:
    """(figures, problems): what each installed tool reports and what is wrong."""
    from host import deploy as D
    from host import micropython_runtime as mp

    figures: dict[str, str] = {}
    problems: list[str] = []
    try:
        version, mpy = interpreter_version()
        figures["webassembly interpreter"] = "%d.%d.%d, .mpy %s" % (version + (mpy_abi_text(mpy),))
        if not same_release(version) or mpy != MPY_VERSION | (MPY_SUB_VERSION << 8):
            problems.append("the WebAssembly interpreter is MicroPython %d.%d.%d (.mpy %s); run `npm ci` in %s"
                            % (version + (mpy_abi_text(mpy), mp.TOOL_DIR)))
    except (mp.MicroPythonError, mp.MicroPythonUnavailable, ValueError) as e:
        problems.append("the WebAssembly interpreter cannot run: %s" % str(e).splitlines()[0])
    for name, finder, argv_tail in (("mpy-cross", D.find_mpy_cross, ["--version"]),
                                    ("mpremote", D.find_mpremote, ["version"])):
        try:
            text = tool_version([finder()] + argv_tail)
        except (D.DeployError, OSError, subprocess.TimeoutExpired) as e:
            problems.append("%s: %s" % (name, e))
            continue
        figures[name] = text.splitlines()[0] if text else "(no output)"
        if not same_release(parse_version(text)):
            problems.append("%s reports %r, not MicroPython %s; `.venv/bin/pip install '%s==%s.*'`"
                            % (name, text, release_text(), name, release_text()))
        if name == "mpy-cross" and "mpy v%d.%d" % (MPY_VERSION, MPY_SUB_VERSION) not in text:
            problems.append("mpy-cross emits %r, not .mpy %s" % (text, mpy_abi_text()))
    return figures, problems


def check() -> list[str]:
    """Every problem with the pins and the installed tools (empty: all are RELEASE)."""
    problems = check_pins()
    problems += check_installed()[1]
    return problems


def main(argv: Sequence[str] | None = None) -> int:
    """Print the pinned release and what each tool reports; 1 when anything differs."""
    figures, problems = check_installed()
    problems = check_pins() + problems
    print("MicroPython release pinned: %s (.mpy %s)" % (release_text(), mpy_abi_text()))
    for name, text in figures.items():
        print("  %-26s %s" % (name, text))
    for p in problems:
        print("micropython-version: %s" % p, file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
