"""Small modules with one job each: a module of more than 400 lines says why in its
opening docstring, in a line starting 'Long module:'. Only the files git tracks count:
a virtual environment or other files of the user's own inside the checkout do not."""

from __future__ import annotations

import os
import subprocess

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LIMIT_LINES = 400


def _git_env() -> dict[str, str]:
    """The environment without GIT_DIR, GIT_INDEX_FILE and the like (a hook sets them):
    git finds the repository from its working directory."""
    return {k: v for k, v in os.environ.items() if not k.startswith("GIT_")}


def tracked_python_files(root: str) -> list[str]:
    """The .py files git tracks (or has staged) under ``root``, relative to it, that exist."""
    out = subprocess.run(["git", "ls-files", "-z", "--cached", "--", "*.py"], cwd=root, env=_git_env(),
                         capture_output=True, text=True, check=True).stdout
    return [p for p in out.split("\0") if p and os.path.isfile(os.path.join(root, p))]


def unexplained_long_modules(root: str) -> list[str]:
    """"path (n lines)" of each tracked module over LIMIT_LINES lines without a line
    starting 'Long module:' in its first 60."""
    unexplained = []
    for rel in tracked_python_files(root):
        with open(os.path.join(root, rel), encoding="utf-8") as f:
            lines = f.readlines()
        if len(lines) > LIMIT_LINES and not any(ln.startswith("Long module:") for ln in lines[:60]):
            unexplained.append("%s (%d lines)" % (rel, len(lines)))
    return unexplained


def test_every_long_module_states_why():
    unexplained = unexplained_long_modules(ROOT)
    assert not unexplained, "split these, or say why in the opening docstring ('Long module: ...'): %s" % unexplained


def test_only_tracked_files_are_read(tmp_path):
    """A long module git does not track (a venv/ or env/ of the user's) is not reported;
    a tracked one is, and so is one staged but not committed yet."""
    long_text = '"""A module."""\n' + "x = 1\n" * (LIMIT_LINES + 1)
    for rel in ("venv/lib/site.py", "env/big.py", "pkg/tracked.py", "pkg/staged.py", "pkg/said_why.py"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(long_text)
    (tmp_path / "pkg" / "said_why.py").write_text('"""A module.\n\nLong module: a test of the rule.\n"""\n'
                                                   + "x = 1\n" * (LIMIT_LINES + 1))
    git = ["git", "-c", "user.name=t", "-c", "user.email=t@t", "-c", "commit.gpgsign=false"]
    for argv in (["init", "-q"], ["add", "pkg/tracked.py", "pkg/said_why.py"], ["commit", "-q", "-m", "two modules"],
                 ["add", "pkg/staged.py"]):
        subprocess.run(git + argv, cwd=tmp_path, env=_git_env(), check=True)
    assert sorted(unexplained_long_modules(str(tmp_path))) == ["pkg/staged.py (402 lines)",
                                                               "pkg/tracked.py (402 lines)"]
