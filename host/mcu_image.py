"""Where the emulated board comes from: QEMU, the MicroPython images and the firmware
files loaded beside them (issue 27).

The images are the MicroPython ``qemu`` port built for ``mps2-an385`` (Cortex-M3) and
``mps2-an500`` (Cortex-M7), read from ``shared/mcu/`` beside the checkout (or beside
the main checkout for a git worktree, or ``$ROBBIT_MCU_IMAGES``); that folder's README
says how to build them from MicroPython's source. ``FirmwareFiles`` packs the
repository's ``firmware/`` tree, compiled to ``.mpy`` as ``robbit deploy`` stages it,
into one blob that QEMU loads into the board's unused PSRAM.
"""

from __future__ import annotations

import logging
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Sequence

from host.micropython_runtime import MicroPythonError, MicroPythonUnavailable

REPO_ROOT = Path(__file__).resolve().parent.parent
MACHINES = ("mps2-an385", "mps2-an500")
DEFAULT_MACHINE = "mps2-an385"
QEMU_HINT = "install it with `apt-get install qemu-system-arm` (scripts/setup does, as root)"

log = logging.getLogger(__name__)


class McuUnavailable(MicroPythonUnavailable):
    """qemu-system-arm or the MicroPython image is missing; the message says where."""


def main_checkout(repo: str | Path = REPO_ROOT) -> Path:
    """The main checkout of ``repo``: itself, or for a ``git worktree`` (whose ``.git``
    is a file ``gitdir: MAIN/.git/worktrees/NAME``) the checkout that holds it."""
    repo = Path(repo).resolve()
    dot_git = repo / ".git"
    if dot_git.is_file():
        text = dot_git.read_text(encoding="utf8", errors="replace").strip()
        if text.startswith("gitdir:"):
            gitdir = Path(text[len("gitdir:"):].strip())
            if gitdir.parent.name == "worktrees":
                return gitdir.parent.parent.parent
    return repo


def image_dir(repo: str | Path = REPO_ROOT) -> Path:
    """``shared/mcu`` beside the checkout ``repo`` ($ROBBIT_MCU_IMAGES if set); for a
    git worktree, beside its main checkout when the worktree has none beside it."""
    override = os.environ.get("ROBBIT_MCU_IMAGES")
    if override:
        return Path(override)
    here = Path(repo).resolve().parent / "shared" / "mcu"
    if here.is_dir():
        return here
    return main_checkout(repo).parent / "shared" / "mcu"


def find_image(machine: str = DEFAULT_MACHINE, repo: str | Path = REPO_ROOT) -> Path:
    """The MicroPython image for QEMU ``machine``; McuUnavailable naming the path."""
    if machine not in MACHINES:
        raise ValueError("machine must be one of %s, got %r" % (", ".join(MACHINES), machine))
    path = image_dir(repo) / ("micropython-qemu-%s.elf" % machine)
    if not path.is_file():
        raise McuUnavailable("no MicroPython image for %s at %s (build it as %s/README.md says)"
                             % (machine, path, image_dir(repo)))
    return path


def find_qemu() -> str:
    """Path of ``qemu-system-arm`` ($ROBBIT_QEMU, else PATH); McuUnavailable if none."""
    qemu = os.environ.get("ROBBIT_QEMU") or shutil.which("qemu-system-arm")
    if not qemu or not os.path.exists(qemu):
        raise McuUnavailable("qemu-system-arm not found on PATH (or $ROBBIT_QEMU); " + QEMU_HINT)
    return qemu


def missing(machine: str = DEFAULT_MACHINE) -> str:
    """Why an McuSession on ``machine`` cannot start here ('' when it can)."""
    try:
        find_qemu()
        find_image(machine)
    except McuUnavailable as e:
        return str(e)
    return ""


def qemu_command(machine: str, image: Path) -> list[str]:
    """The QEMU command line: the UART on a pty, instruction-counting virtual clock."""
    return [find_qemu(), "-machine", machine, "-nographic", "-monitor", "null", "-semihosting",
            "-icount", "shift=0", "-serial", "pty", "-kernel", str(image)]


class FirmwareFiles:
    """The files the guest's VFS serves: every ``.py`` under the mounted trees of the
    repository, compiled to ``.mpy`` (``mpy-cross``, as ``robbit deploy`` stages them)
    or, without ``mpy-cross``, the sources; packed one after another into ``blob``,
    which QEMU loads into the board's unused PSRAM at ``PSRAM[machine]`` before it
    starts (``-device loader``), so that the guest reads them from memory instead of
    over the slow emulated UART. ``index``: guest path (``/firmware/board/main.mpy``) ->
    (offset, size) in the blob; ``dirs``: the guest directories."""

    def __init__(self, trees: Sequence[str] = ("firmware",), compile: bool = True) -> None:
        from host.deploy import DeployError, find_mpy_cross

        mpy_cross = None
        if compile:
            try:
                mpy_cross = find_mpy_cross()
            except DeployError as e:
                log.warning("no mpy-cross: the emulated board compiles the sources itself (%s)", e)
        self.suffix = ".mpy" if mpy_cross else ".py"
        self.index = {}
        self.dirs = set()
        parts = []
        offset = 0
        self._tmp = tempfile.TemporaryDirectory(prefix="robbit-mcu-")
        for tree in trees:
            for src in sorted((REPO_ROOT / tree).rglob("*.py")):
                if "__pycache__" in src.parts:
                    continue
                rel = src.relative_to(REPO_ROOT).with_suffix(self.suffix)
                data = self._compile(mpy_cross, src, rel) if mpy_cross else src.read_bytes()
                self.index["/" + rel.as_posix()] = (offset, len(data))
                parts.append(data)
                offset += len(data)
                for parent in rel.parents:
                    if parent.as_posix() != ".":
                        self.dirs.add("/" + parent.as_posix())
        self.blob = b"".join(parts)
        self.path = Path(self._tmp.name) / "firmware.blob"
        self.path.write_bytes(self.blob)

    def _compile(self, mpy_cross: str, src: Path, rel: Path) -> bytes:
        out = Path(self._tmp.name) / rel.as_posix().replace("/", "__")
        proc = subprocess.run([mpy_cross, "-o", str(out), str(src)], capture_output=True, text=True)
        if proc.returncode != 0:
            raise MicroPythonError("mpy-cross failed on %s" % src, proc.stderr)
        return out.read_bytes()

    def close(self) -> None:
        self._tmp.cleanup()


# Unused RAM of each machine (QEMU's mps2 memory map: PSRAM, 16 MB) for the file blob.
PSRAM = {"mps2-an385": 0x21000000, "mps2-an500": 0x60000000}
