"""Deploying the firmware to a MicroPython board: compile, stage, copy, reset.

``stage`` compiles every deployable ``firmware/`` module with ``mpy-cross`` into a
staging folder that mirrors the board's file system (``firmware/...mpy``), adds the
tiny board entry ``main.py`` (it imports the compiled ``firmware.board.main``) and,
when given, the validated configuration file ``robbit.json``; all relative to the
board's working directory at boot. ``mpremote_commands``
turns the staged entries into the ``mpremote`` invocations a deploy runs: remove the
old ``firmware`` tree (a stale ``x.py`` would shadow a new ``x.mpy``), ``fs mkdir``,
``fs cp`` per folder, then a reset. ``deploy`` runs them.

Not deployed: non-Python files (.eds, the Arduino sketch, docs), tests, and modules
that say so in their first lines with ``# robbit: no-deploy`` (test seams such as
``firmware/board/relay.py``) or ``# robbit: cpython-only``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

REPO_ROOT = Path(__file__).resolve().parent.parent
FIRMWARE_DIR = REPO_ROOT / "firmware"
MARKERS = ("robbit: no-deploy", "robbit: cpython-only")
MARKER_LINES = 5  # a marker counts only near the top of a file
BOARD_MAIN_SOURCE = (
    "# Robbit board entry, written by `robbit deploy`: runs the compiled controller.\n"
    "from firmware.board.main import main\n"
    "main()\n"
)
# Board paths are relative to the board's working directory at boot, where main.py
# lives: "/" on most ports, "/flash" on a pyboard (its "/" is a read-only VFS root).
BOARD_MAIN_TARGET = "main.py"
CONFIG_TARGET = "robbit.json"
MPY_CROSS_HINT = "install it with `.venv/bin/pip install mpy-cross` (the project's `test` extra)"
MPREMOTE_HINT = "install it with `.venv/bin/pip install mpremote` (the project's `lab` extra)"
RESETS = ("soft", "hard", "none")

# Removes a file or a folder tree on the board; silent when it does not exist.
CLEAN_CODE = (
    "import os\n"
    "def _rm(p):\n"
    " try:\n"
    "  m = os.stat(p)[0]\n"
    " except OSError:\n"
    "  return\n"
    " if m & 0x4000:\n"
    "  for n in os.listdir(p):\n"
    "   _rm(p + '/' + n)\n"
    "  os.rmdir(p)\n"
    " else:\n"
    "  os.remove(p)\n"
    "_rm('firmware')\n"
)


class Entry(NamedTuple):
    """One file to write: ``source`` (local path), ``target`` (board path,
    relative to its working directory), ``size`` (bytes of ``source``), ``kind`` ('mpy', 'py', 'entry' or 'config'),
    ``origin`` (the repository file it comes from)."""

    source: Path
    target: str
    size: int
    kind: str
    origin: Path | None


class DeployError(RuntimeError):
    """A deploy step that cannot go on; the message says what to do."""


def find_tool(name: str, env_var: str, hint: str, search_path: str | None = None,
              fallback_dirs: Sequence[str] | None = None) -> str:
    """Path of the executable ``name``: ``$env_var`` if set (must exist), else on
    ``search_path`` (default $PATH), else beside the running Python (the venv's bin);
    DeployError with ``hint`` if none."""
    override = os.environ.get(env_var)
    if override:
        if not (os.path.isfile(override) and os.access(override, os.X_OK)):
            raise DeployError("%s=%s is not an executable file; %s" % (env_var, override, hint))
        return override
    found = shutil.which(name, path=search_path)
    if found:
        return found
    dirs = fallback_dirs if fallback_dirs is not None else [os.path.dirname(sys.executable)]
    for d in dirs:
        candidate = os.path.join(d, name)
        if os.path.isfile(candidate) and os.access(candidate, os.X_OK):
            return candidate
    raise DeployError("%s not found (looked at $%s, PATH and %s); %s" % (name, env_var, ", ".join(dirs) or "-", hint))


def command_text(tool: str) -> str:
    """How a user types the found ``tool`` in a shell: its bare name when PATH finds
    that very file, else its path (relative to the working directory when inside it,
    e.g. ``.venv/bin/mpremote``: the README runs the venv's tools without activating it)."""
    name = os.path.basename(tool)
    found = shutil.which(name)
    if found and os.path.realpath(found) == os.path.realpath(tool):
        return name
    rel = os.path.relpath(tool)
    return rel if not rel.startswith("..") else tool


def find_mpy_cross(**kw: Any) -> str:
    """The ``mpy-cross`` compiler ($ROBBIT_MPY_CROSS, PATH, the venv)."""
    return find_tool("mpy-cross", "ROBBIT_MPY_CROSS", MPY_CROSS_HINT, **kw)


def find_mpremote(**kw: Any) -> str:
    """The ``mpremote`` tool ($ROBBIT_MPREMOTE, PATH, the venv)."""
    return find_tool("mpremote", "ROBBIT_MPREMOTE", MPREMOTE_HINT, **kw)


def _has_marker(path):
    with open(path, encoding="utf8", errors="replace") as f:
        for _ in range(MARKER_LINES):
            line = f.readline()
            if not line:
                break
            if any(m in line for m in MARKERS):
                return True
    return False


def firmware_sources(firmware_dir: str | Path = FIRMWARE_DIR) -> list[Path]:
    """The deployable ``.py`` files under ``firmware_dir``, sorted (see module docstring)."""
    firmware_dir = Path(firmware_dir)
    if not (firmware_dir / "__init__.py").is_file():
        raise DeployError("%s is not the firmware package (no __init__.py)" % firmware_dir)
    out = []
    for dirpath, dirnames, filenames in os.walk(firmware_dir):
        dirnames[:] = sorted(
            d for d in dirnames
            if not d.startswith((".", "_")) and d not in ("tests", "test")
            and os.path.isfile(os.path.join(dirpath, d, "__init__.py"))
        )
        for name in sorted(filenames):
            if not name.endswith(".py") or name.startswith(("test_", ".")):
                continue
            path = Path(dirpath) / name
            if not _has_marker(path):
                out.append(path)
    return out


def board_target(path: str | Path, firmware_dir: str | Path = FIRMWARE_DIR, suffix: str = ".mpy") -> str:
    """Board path of a firmware source: firmware/epos2/sdo.py -> firmware/epos2/sdo.mpy."""
    return Path(path).relative_to(Path(firmware_dir).parent).with_suffix(suffix).as_posix()


def mpy_cross_version(mpy_cross: str | None = None) -> str:
    """``mpy-cross --version`` (the .mpy format must match the board's MicroPython)."""
    exe = mpy_cross or find_mpy_cross()
    r = subprocess.run([exe, "--version"], capture_output=True, text=True, timeout=30)
    return (r.stdout or r.stderr).strip()


def stage(staging_dir: str | Path, compile: bool = True, config: str | Path | None = None,
          mpy_cross: str | None = None, firmware_dir: str | Path = FIRMWARE_DIR) -> list[Entry]:
    """Write the board's files into ``staging_dir``; returns the Entries, in copy order.

    ``compile``: .mpy via mpy-cross (else the .py sources); ``config``: a JSON file,
    validated with ``firmware.board.board_config`` (DeployError naming the key if not).
    """
    staging_dir = Path(staging_dir)
    firmware_dir = Path(firmware_dir)
    sources = firmware_sources(firmware_dir)
    config_text = None
    if config is not None:
        config_text = check_config(config)
    exe = find_mpy_cross() if compile and mpy_cross is None else mpy_cross
    entries: list[Entry] = []
    for src in sources:
        target = board_target(src, firmware_dir, ".mpy" if compile else ".py")
        dest = staging_dir / target
        dest.parent.mkdir(parents=True, exist_ok=True)
        if compile:
            assert exe is not None  # found above when not given
            rel = src.relative_to(firmware_dir.parent).as_posix()
            r = subprocess.run([exe, "-o", str(dest), "-s", rel, str(src)], capture_output=True, text=True,
                               timeout=60)
            if r.returncode != 0 or not dest.is_file():
                raise DeployError("mpy-cross failed on %s (status %d): %s" % (rel, r.returncode,
                                                                             (r.stderr or r.stdout).strip()))
        else:
            shutil.copyfile(src, dest)
        entries.append(Entry(dest, target, dest.stat().st_size, "mpy" if compile else "py", src))
    entry = staging_dir / BOARD_MAIN_TARGET
    entry.write_text(BOARD_MAIN_SOURCE)
    entries.append(Entry(entry, BOARD_MAIN_TARGET, entry.stat().st_size, "entry", None))
    if config is not None and config_text is not None:
        dest = staging_dir / CONFIG_TARGET
        dest.write_text(config_text)
        entries.append(Entry(dest, CONFIG_TARGET, dest.stat().st_size, "config", Path(config)))
    return entries


def check_config(path: str | Path) -> str:
    """Read and validate a board configuration file; returns its text."""
    from firmware.board import board_config
    from firmware.config import ConfigError

    try:
        text = Path(path).read_text()
    except OSError as e:
        raise DeployError("cannot read the configuration %s: %s" % (path, e)) from None
    try:
        board_config.loads(text)
    except ConfigError as e:
        raise DeployError("configuration %s refused: %s" % (path, e)) from None
    return text


def board_dirs(entries: Sequence[Entry]) -> list[str]:
    """Folders to create on the board, parents first (the working directory exists)."""
    dirs = set()
    for e in entries:
        parts = e.target.split("/")[:-1]
        for k in range(1, len(parts) + 1):
            dirs.add("/".join(parts[:k]))
    return sorted(dirs, key=lambda d: (d.count("/"), d))


def mpremote_commands(port: str, entries: Sequence[Entry], mpremote: str = "mpremote",
                      reset: str = "soft") -> list[list[str]]:
    """The mpremote invocations (argv lists) that write ``entries`` to the board on
    ``port``: clean, mkdir, one ``fs cp`` per folder, then the reset."""
    if not port:
        raise DeployError("no board port given (e.g. --port /dev/ttyACM0)")
    if reset not in RESETS:
        raise DeployError("reset must be one of %s, got %r" % (", ".join(RESETS), reset))
    base = [mpremote, "connect", port]
    cmds = [base + ["exec", CLEAN_CODE]]
    dirs = board_dirs(entries)
    if dirs:
        cmds.append(base + ["fs", "mkdir"] + [":" + d for d in dirs])
    by_dir: dict[str, list[str]] = {}
    for e in entries:
        if "/" not in e.target:  # top level: an explicit name, no directory semantics
            cmds.append(base + ["fs", "cp", str(e.source), ":" + e.target])
            continue
        folder, name = e.target.rsplit("/", 1)
        if Path(e.source).name != name:
            raise DeployError("staged file %s does not carry its board name %s" % (e.source, name))
        by_dir.setdefault(folder, []).append(str(e.source))
    for folder in sorted(by_dir, key=lambda d: (d.count("/"), d)):
        cmds.append(base + ["fs", "cp"] + by_dir[folder] + [":" + folder + "/"])
    if reset == "soft":
        cmds.append(base + ["soft-reset"])
    elif reset == "hard":
        cmds.append(base + ["reset"])
    return cmds


def deploy(port: str, entries: Sequence[Entry], mpremote: str | None = None, reset: str = "soft",
           runner: Callable[..., subprocess.CompletedProcess[Any]] = subprocess.run, timeout_s: float = 120.0,
           echo: Callable[[list[str]], object] | None = None) -> None:
    """Run the mpremote commands; DeployError naming the failing step. ``echo(argv)``
    is told each command before it runs."""
    exe = mpremote or find_mpremote()
    for argv in mpremote_commands(port, entries, exe, reset):
        if echo is not None:
            echo(argv)
        try:
            r = runner(argv, capture_output=True, text=True, timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise DeployError("mpremote %s timed out after %.0f s (is the board on %s?)"
                              % (argv[3], timeout_s, port)) from None
        except OSError as e:
            raise DeployError("cannot run %s: %s; %s" % (exe, e, MPREMOTE_HINT)) from None
        if r.returncode != 0:
            raise DeployError("mpremote %s failed (status %d): %s" % (
                " ".join(argv[3:5]), r.returncode, (r.stderr or r.stdout).strip()))


def format_plan(entries: Sequence[Entry]) -> str:
    """The dry-run table: source, target on the board, size."""
    width = max([len(_shown(e)) for e in entries] + [6])
    lines = ["%-*s  %-34s %8s" % (width, "source", "target (board working dir)", "bytes")]
    for e in entries:
        lines.append("%-*s  %-34s %8d" % (width, _shown(e), e.target, e.size))
    lines.append("%d files, %d bytes" % (len(entries), sum(e.size for e in entries)))
    return "\n".join(lines)


def _shown(e):
    if e.kind == "entry":
        return "(board entry: imports firmware.board.main)"
    origin = Path(e.origin)
    try:
        return origin.resolve().relative_to(REPO_ROOT).as_posix()
    except ValueError:
        return str(origin)
