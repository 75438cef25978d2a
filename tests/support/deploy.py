"""``robbit deploy`` as its tests run it: in this process with its output captured, its
dry-run table read back, and a fake ``mpremote`` on PATH (the deploy tests' seam: it
records each call and keeps the files in a folder standing for the board)."""

from __future__ import annotations

import argparse
import io
import json
import os
import pathlib
import stat
import sys
from typing import NamedTuple

from host import deploy as D
from robbit.commands import deploy as cmd

FIRMWARE = D.FIRMWARE_DIR


def parse(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="robbit")
    cmd.add_parsers(p.add_subparsers(dest="command"))
    return p.parse_args(argv)


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    """(exit status, stdout, stderr) of ``robbit deploy ...`` (``argv`` starts with "deploy")."""
    out, err = io.StringIO(), io.StringIO()
    status = cmd.cmd_deploy(parse(argv), out, err)
    return status, out.getvalue(), err.getvalue()


def plan_rows(text: str) -> list[tuple[str, str, int]]:
    """(source, target, size) rows of the dry-run table."""
    rows = []
    for line in text.splitlines():
        parts = line.split()
        if len(parts) >= 3 and parts[-1].isdigit():
            rows.append((" ".join(parts[:-2]), parts[-2], int(parts[-1])))
    return rows


FAKE_MPREMOTE = r'''#!%(python)s
"""Fake mpremote: logs argv, keeps the board's files under $FAKE_BOARD_ROOT."""
import json, os, shutil, sys
argv = sys.argv[1:]
with open(os.environ["FAKE_MPREMOTE_LOG"], "a") as f:
    f.write(json.dumps(argv) + "\n")
root = os.environ["FAKE_BOARD_ROOT"]
if argv[:1] != ["connect"] or len(argv) < 3:
    sys.exit("fake mpremote: expected connect PORT ...")
cmd = argv[2:]
if os.environ.get("FAKE_MPREMOTE_NO_BOARD"):
    sys.exit("mpremote: failed to access %%s (it may be in use by another program)" %% argv[1])
def board(path):
    assert path.startswith(":") and not path.startswith(":/"), path  # relative to the working dir
    return os.path.join(root, path[1:])
if cmd[0] == "exec" and "ROBBIT-PROBE" in cmd[1]:
    print(os.environ.get("FAKE_BOARD_PROBE",
                         "ROBBIT-PROBE micropython 1 29 0 774 1048576 1000000 2000000 512 0 big_board 1300000000"))
elif cmd[0] == "exec":
    if "_rm('firmware')" in cmd[1]:
        shutil.rmtree(os.path.join(root, "firmware"), ignore_errors=True)
elif cmd[:2] == ["fs", "mkdir"]:
    for p in cmd[2:]:
        if os.path.exists(board(p)):
            sys.exit("mkdir: %%s: File exists" %% p)
        os.mkdir(board(p))
elif cmd[:2] == ["fs", "cp"]:
    dest = cmd[-1]
    if os.environ.get("FAKE_MPREMOTE_FAIL_CP"):
        sys.exit("cp: device busy")
    if dest.endswith("/"):
        if not os.path.isdir(board(dest)):
            sys.exit("cp: destination is not a directory")
        for src in cmd[2:-1]:
            shutil.copyfile(src, os.path.join(board(dest), os.path.basename(src)))
    elif len(cmd) == 4:
        shutil.copyfile(cmd[2], board(dest))
    else:
        sys.exit("cp: destination is not a directory")
elif cmd[0] in ("soft-reset", "reset"):
    pass
else:
    sys.exit("fake mpremote: unknown command %%r" %% cmd)
'''


class FakeMpremote(NamedTuple):
    """The fake's board (a folder: the board's file system) and its log (one JSON argv a call)."""

    board: pathlib.Path
    log: pathlib.Path


def install_fake_mpremote(tmp_path: pathlib.Path, monkeypatch) -> FakeMpremote:
    """The fake first on PATH (and $ROBBIT_MPREMOTE unset), its board holding a stale
    firmware/controller.py as an older --no-compile deploy left it."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    exe = bin_dir / "mpremote"
    exe.write_text(FAKE_MPREMOTE % {"python": sys.executable})
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    board = tmp_path / "board"
    board.mkdir()
    (board / "firmware").mkdir()
    (board / "firmware" / "controller.py").write_text("stale = True\n")  # an older --no-compile deploy
    log = tmp_path / "mpremote.log"
    monkeypatch.setenv("PATH", str(bin_dir) + os.pathsep + os.environ.get("PATH", ""))
    monkeypatch.delenv("ROBBIT_MPREMOTE", raising=False)
    monkeypatch.setenv("FAKE_MPREMOTE_LOG", str(log))
    monkeypatch.setenv("FAKE_BOARD_ROOT", str(board))
    return FakeMpremote(board, log)


def calls(log: pathlib.Path) -> list[list[str]]:
    """The argv of each call the fake got, in order."""
    return [json.loads(line) for line in log.read_text().splitlines()]


def board_files(board: pathlib.Path) -> list[str]:
    """The files on the fake's board, relative, sorted."""
    return sorted(p.relative_to(board).as_posix() for p in board.rglob("*") if p.is_file())
