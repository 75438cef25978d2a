"""The high-rate text logs of a run, formatted and written off the simulation loop.

The harness appends raw records (tuples) to a sink's ``records`` list and calls
``flush()`` at its own pace. ``ProcessLogWriter`` pickles each flush down a pipe to a
second Python process (this file, run as a script), which formats the lines and
appends them to the files; ``InlineLogWriter`` does the same in place. The text is
the same either way. On a 2-core machine the process writer takes the formatting
(about 3 us per control tick) off the lock-step loop's core.

Kinds of sink:
  "candump"  (t_s, can_id, data, from_controller) -> python-can's CanutilsLogWriter
             line ``(t) <channel> ID#DATA T|R``; ``arg`` is the channel;
  "rows"     a tuple -> ``arg % tuple`` (``arg`` a %-format ending in a newline);
  "csv"      a tuple -> ``str()`` of each value joined by commas.

Crash safety: the main process creates each file and writes its header itself, so a
bad path fails at once. If the main process dies, the writer still reads its pipe to
the end, writes everything flushed so far and closes the files; if the writer dies,
the next ``flush()`` raises ``LogWriterError`` with what it printed.
"""

from __future__ import annotations

import os
import pickle
import signal
import subprocess
import sys
from collections.abc import Iterable
from typing import Any

KINDS = ("candump", "rows", "csv")


class LogWriterError(RuntimeError):
    """The log writer process failed (its stderr is in the message)."""


def format_lines(kind: str, arg: Any, records: Iterable[tuple[Any, ...]]) -> str:
    """The text of ``records`` for a sink of ``kind`` (see the module docstring)."""
    if kind == "candump":
        line = {True: "(%%.6f) %s %%03X#%%s T\n" % arg, False: "(%%.6f) %s %%03X#%%s R\n" % arg}
        return "".join([line[d] % (t, i, b.hex().upper()) for t, i, b, d in records])
    if kind == "rows":
        return "".join([arg % r for r in records])
    if kind == "csv":
        return "".join([",".join(map(str, r)) + "\n" for r in records])
    raise ValueError("unknown log sink kind %r (one of %s)" % (kind, ", ".join(KINDS)))


class Sink:
    """One log file: append records to ``records``; the writer empties it on flush."""

    def __init__(self, sid: int, path: str, kind: str, arg: Any) -> None:
        self.sid = sid
        self.path = path
        self.kind = kind
        self.arg = arg
        self.records: list[tuple[Any, ...]] = []
        self.count = 0  # records handed to the writer so far (the pending ones excluded)


def _create(path, header):
    with open(path, "w", encoding="utf-8", newline="\n") as f:
        f.write(header)


class _LogWriter:
    """What both writers share: the sinks, created and checked here."""

    def __init__(self) -> None:
        self.sinks: list[Sink] = []
        self.closed = False

    def _open(self, s: Sink) -> None:
        raise NotImplementedError  # each writer opens its sinks its own way

    def sink(self, path: str, kind: str, arg: Any = None, header: str = "") -> Sink:
        """A new sink writing ``path`` (created now, with ``header``)."""
        if kind not in KINDS:
            raise ValueError("unknown log sink kind %r (one of %s)" % (kind, ", ".join(KINDS)))
        path = os.path.abspath(path)  # the writer process must open this file whatever our cwd later
        _create(path, header)
        s = Sink(len(self.sinks), path, kind, arg)
        self.sinks.append(s)
        self._open(s)
        return s


class InlineLogWriter(_LogWriter):
    """Formats and writes in the calling process (no second process)."""

    def __init__(self) -> None:
        super().__init__()
        self._files: list[Any] = []

    def _open(self, s: Sink) -> None:
        self._files.append(open(s.path, "a", encoding="utf-8", newline="\n"))

    def flush(self) -> None:
        if self.closed:
            return
        for s, f in zip(self.sinks, self._files):
            if s.records:
                f.write(format_lines(s.kind, s.arg, s.records))
                s.count += len(s.records)
                s.records.clear()
            f.flush()

    def close(self) -> None:
        if self.closed:
            return
        try:
            self.flush()
        finally:
            self.closed = True
            for f in self._files:
                f.flush()
                os.fsync(f.fileno())
                f.close()


class ProcessLogWriter(_LogWriter):
    """Formats and writes in a second process fed through a pipe."""

    def __init__(self) -> None:
        super().__init__()
        self._proc = subprocess.Popen([sys.executable, os.path.abspath(__file__)], stdin=subprocess.PIPE,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, close_fds=True)

    def _open(self, s: Sink) -> None:
        self._send(("open", s.sid, s.path, s.kind, s.arg))

    def flush(self) -> None:
        if self.closed:
            return
        batch = [(s.sid, s.records) for s in self.sinks if s.records]
        if batch:
            self._send(("write", batch))
            for s in self.sinks:  # the same lists stay: callers may hold their append
                s.count += len(s.records)
                s.records.clear()

    def close(self) -> None:
        """Hand over what is pending, let the writer finish and wait for it."""
        if self.closed:
            return
        try:
            self.flush()
            self._send(("close",))
        finally:
            self.closed = True
            code, err = self._reap()
        if code != 0:
            raise LogWriterError("log writer exited with %d: %s" % (code, err.strip()[-2000:]))

    def _reap(self):
        """Close the pipes, wait for the writer; (exit code, what it printed)."""
        proc = self._proc
        try:
            proc.stdin.close()
        except OSError:
            pass  # a broken pipe with data still buffered
        err = ""
        if not proc.stderr.closed:
            err = proc.stderr.read().decode("utf-8", "replace")
            proc.stderr.close()
        return proc.wait(), err

    def _send(self, msg):
        # a Ctrl-C in the middle of a pickle would leave the writer a torn message and
        # lose the rest of the run's logs: SIGINT waits until the message is whole
        masked = _mask_sigint()
        try:
            pickle.dump(msg, self._proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
            self._proc.stdin.flush()
        except (BrokenPipeError, OSError) as exc:
            self.closed = True
            code, err = self._reap()
            raise LogWriterError("log writer gone (exit %s): %s" % (code, err.strip()[-2000:] or exc)) from exc
        finally:
            if masked:
                signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def _mask_sigint():
    """Block SIGINT in this thread if it is not blocked already; True if it was blocked now."""
    if not hasattr(signal, "pthread_sigmask"):
        return False
    return signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})


LogWriter = InlineLogWriter | ProcessLogWriter


def usable_cpus() -> int:
    """CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def make_log_writer(mode: str = "auto") -> LogWriter:
    """``"process"`` (a second process), ``"inline"`` (this one) or ``"auto"``: a second
    process where this one may use two CPUs or more (on one, it would only take turns
    with the simulation)."""
    if mode == "auto":
        mode = "process" if usable_cpus() >= 2 else "inline"
    if mode == "process":
        return ProcessLogWriter()
    if mode == "inline":
        return InlineLogWriter()
    raise ValueError("log writer mode must be 'auto', 'process' or 'inline', got %r" % (mode,))


def _serve(inp):
    """The writer process: read messages until "close" or the end of the pipe."""
    # a Ctrl-C in the terminal reaches the whole process group: the harness handles
    # it and closes the pipe, and this process must not die before writing all it got
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    files = {}
    try:
        while True:
            try:
                msg = pickle.load(inp)
            except EOFError:  # the harness died: keep what it sent
                break
            if msg[0] == "write":
                for sid, records in msg[1]:
                    f, kind, arg = files[sid]
                    f.write(format_lines(kind, arg, records))
                for f, _, _ in files.values():
                    f.flush()
            elif msg[0] == "open":
                _, sid, path, kind, arg = msg
                files[sid] = (open(path, "a", encoding="utf-8", newline="\n"), kind, arg)
            elif msg[0] == "close":
                break
            else:
                raise ValueError("log writer: unknown message %r" % (msg[0],))
    finally:
        for f, _, _ in files.values():
            f.flush()
            os.fsync(f.fileno())
            f.close()


if __name__ == "__main__":
    _serve(sys.stdin.buffer)
