"""``robbit ... | head``: a reader that goes away ends the command quietly with 141
(128 + SIGPIPE), never a BrokenPipeError traceback (issue 28, item 12). The pipe's
read end is closed before the command starts, so that its first write fails: the
test does not depend on timing."""

import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _run_into_a_closed_pipe(*argv):
    r, w = os.pipe()
    os.close(r)
    try:
        env = dict(os.environ, PYTHONPATH=ROOT)
        p = subprocess.run([sys.executable, "-m", "robbit", *argv], stdout=w, stderr=subprocess.PIPE,
                           cwd=ROOT, env=env, timeout=120)
    finally:
        os.close(w)
    return p.returncode, p.stderr.decode(errors="replace")


@pytest.mark.parametrize("argv", [["run", "--config", "lab.example.toml", "--check"], ["--help"]])
def test_a_reader_gone_ends_the_command_quietly(argv):
    rc, err = _run_into_a_closed_pipe(*argv)
    assert "Traceback" not in err and "BrokenPipeError" not in err, err
    assert rc in (0, 141)
    if argv[0] == "run":
        assert rc == 141


def test_main_returns_141_when_stdout_breaks(monkeypatch, tmp_path):
    """In this process: stdout whose reader is gone (writes raise EPIPE)."""
    from robbit import cli

    class GonePipe:
        def __init__(self):
            self._fd = os.open(tmp_path / "out", os.O_WRONLY | os.O_CREAT)

        def write(self, text):
            raise BrokenPipeError(32, "Broken pipe")

        def flush(self):
            pass

        def fileno(self):
            return self._fd

    monkeypatch.setattr(sys, "stdout", GonePipe())
    assert cli.main(["run", "--config", os.path.join(ROOT, "lab.example.toml"), "--check"]) == 141
