"""A real terminal for the tests that use robbit as a person would (tmux): windows with
bash, keys typed, the screen read. ``term``: the fixture, one tmux server per test."""

import os
import re
import shutil
import subprocess
import time

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


class Tmux:
    def __init__(self, tmp_path):
        if shutil.which("tmux") is None:
            pytest.fail("tmux is not installed; scripts/setup installs it (apt-get install tmux)")
        # one server per test: the last test's kill-server may still be ending under the
        # same name (tmux: "server exited unexpectedly")
        self.socket = "robbit-test-%d-%s" % (os.getpid(), os.path.basename(str(tmp_path)))
        self.cwd = str(tmp_path)

    def tmux(self, *args):
        return subprocess.run(["tmux", "-L", self.socket] + list(args), capture_output=True, text=True,
                              timeout=20)

    def shell(self, name):
        """A new terminal window with bash in it, at its prompt."""
        r = self.tmux("new-session", "-d", "-s", name, "-x", "220", "-y", "60", "-c", self.cwd,
                      "bash --norc --noprofile")
        assert r.returncode == 0, r.stderr

    def start(self, name, command):
        self.shell(name)
        self.keys(name, command, "Enter")

    def tty(self, name):
        """The pty of ``name``'s window (/dev/pts/N)."""
        return self.tmux("display", "-p", "-t", name, "#{pane_tty}").stdout.strip()

    def keys(self, name, *keys):
        self.tmux("send-keys", "-t", name, *keys)

    def screen(self, name):
        return self.tmux("capture-pane", "-p", "-J", "-S", "-200", "-t", name).stdout

    def wait_for(self, name, pattern, timeout_s):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            text = self.screen(name)
            m = re.search(pattern, text)
            if m:
                return m, text
            time.sleep(0.3)
        raise AssertionError("%r not on the %s screen within %.0f s:\n%s" % (pattern, name, timeout_s, text))

    def clear(self, name, timeout_s=10.0):
        """Clears ``name``'s window, history too, and waits until only the prompt is left:
        a pattern waited for next is then the next command's, never the last one's
        (``clear`` typed is not yet run when the screen is read)."""
        self.keys(name, "clear", "Enter")
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.tmux("clear-history", "-t", name)
            lines = [line for line in self.screen(name).splitlines() if line.strip()]
            if len(lines) == 1 and lines[0].rstrip().endswith(("#", "$")):
                return
            time.sleep(0.1)
        raise AssertionError("the %s window did not clear within %.0f s:\n%s" % (name, timeout_s, self.screen(name)))

    def clear_history(self, name):
        """Forget what ``name``'s window scrolled out of sight (the screen stays)."""
        self.tmux("clear-history", "-t", name)

    def close(self):
        self.tmux("kill-server")


@pytest.fixture
def term(tmp_path):
    t = Tmux(tmp_path)
    yield t
    t.close()


