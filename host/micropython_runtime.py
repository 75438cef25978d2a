"""Run firmware inside a real MicroPython (the WebAssembly port under Node).

``tools/micropython/run.mjs`` loads the pinned interpreter, copies the repository's
``firmware/`` tree (and any other mounted ``.py`` trees) into its in-memory file system
and runs a script, or serves a line protocol on stdin/stdout. This module is the
CPython side:

- ``run_script(path_or_source, timeout_s)``: one interpreter per run;
- ``MicroPythonSession``: one interpreter kept alive, code executed and functions
  called over pipes with a short text line per call;
- ``ControllerRelay``: ``step(now_us, meas) -> record`` like ``HopController``, but the
  controller runs inside MicroPython (measurement and record fields cross as integers).

Long module: the Node process, its in-memory file system and the relays that run firmware
in it are one session object and its two users.
"""

from __future__ import annotations

import json
import logging
import os
import select
import shutil
import subprocess
import sys
import tempfile
import time
from collections import namedtuple
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

if TYPE_CHECKING:
    from firmware.config import ControllerConfig
    from firmware.controller import TickRecord
    from firmware.measurement import Measurement

REPO_ROOT = Path(__file__).resolve().parent.parent
TOOL_DIR = REPO_ROOT / "tools" / "micropython"
RUN_MJS = TOOL_DIR / "run.mjs"
PACKAGE_MJS = TOOL_DIR / "node_modules" / "@micropython" / "micropython-webassembly-pyscript" / "micropython.mjs"
INSTALL_HINT = "install Node >= 18 and run `npm ci` in %s" % TOOL_DIR

DEFAULT_HEAP_BYTES = 1 << 20
DEFAULT_MOUNTS = (("firmware", "/firmware"),)
INT32_LIMIT = 1 << 31  # integers crossing the JS bridge as arguments must be int32

log = logging.getLogger(__name__)


class MicroPythonUnavailable(RuntimeError):
    """Node or the pinned MicroPython package is missing; the message says how to install."""


class MicroPythonError(RuntimeError):
    """A Python exception inside MicroPython, or the interpreter died.

    ``text`` holds the MicroPython traceback (or the interpreter's stderr)."""

    def __init__(self, message: str, text: str = "") -> None:
        RuntimeError.__init__(self, message if not text else "%s\n%s" % (message, text.rstrip()))
        self.text = text


class MicroPythonTimeout(MicroPythonError):
    """The interpreter did not answer within the timeout; it has been killed."""


class ControllerRelayMismatch(MicroPythonError):
    """The two runtimes derived different integers from the same configuration."""


ScriptResult = namedtuple("ScriptResult", "stdout stderr returncode elapsed_s")


def find_node() -> str:
    """Path of the ``node`` executable ($ROBBIT_NODE, else PATH); MicroPythonUnavailable if none."""
    node = os.environ.get("ROBBIT_NODE") or shutil.which("node")
    if not node or not os.path.exists(node):
        raise MicroPythonUnavailable("node not found on PATH (or $ROBBIT_NODE); " + INSTALL_HINT)
    return node


def find_runtime() -> tuple[str, str]:
    """(node, run.mjs) ready to use; MicroPythonUnavailable naming what is missing."""
    node = find_node()
    if not PACKAGE_MJS.is_file():
        raise MicroPythonUnavailable("MicroPython package missing (%s); %s" % (PACKAGE_MJS, INSTALL_HINT))
    if not RUN_MJS.is_file():
        raise MicroPythonUnavailable("runner missing: %s" % RUN_MJS)
    return node, str(RUN_MJS)


def available() -> bool:
    """True when node and the MicroPython package are installed."""
    try:
        find_runtime()
    except MicroPythonUnavailable:
        return False
    return True


def _command(heap_bytes, mounts):
    node, run_mjs = find_runtime()
    if not isinstance(heap_bytes, int) or heap_bytes < 16384:
        raise ValueError("heap_bytes must be an int >= 16384, got %r" % (heap_bytes,))
    cmd = [node, run_mjs, "--root", str(REPO_ROOT), "--heapsize", str(heap_bytes)]
    for src, dest in mounts:
        if not (REPO_ROOT / src).is_dir():
            raise ValueError("mount source %r is not a directory under %s" % (src, REPO_ROOT))
        if not dest.startswith("/"):
            raise ValueError("mount destination %r must be absolute" % (dest,))
        cmd += ["--mount", "%s=%s" % (src, dest)]
    return cmd


def _is_path(path_or_source):
    # a one-word "*.py" string is a file name (FileNotFoundError if missing), not code
    if isinstance(path_or_source, Path):
        return True
    text = path_or_source.strip()
    return text.endswith(".py") and not any(c in text for c in " \n;()=")


def _text(data):
    if isinstance(data, bytes):
        return data.decode("utf8", "replace")
    return data or ""


def run_script(path_or_source: str | Path, timeout_s: float = 60.0, heap_bytes: int = DEFAULT_HEAP_BYTES,
               mounts: Sequence[tuple[str, str]] = DEFAULT_MOUNTS, args: Sequence = (),
               check: bool = False) -> ScriptResult:
    """Run a file (a ``Path`` or an existing ``*.py`` path) or a source string in a fresh
    MicroPython; returns ``ScriptResult(stdout, stderr, returncode, elapsed_s)``.

    ``mounts`` are (repository-relative dir, interpreter dir) pairs copied in before the
    run. ``check=True`` raises MicroPythonError on a non-zero exit status. A run longer
    than ``timeout_s`` seconds is killed and raises MicroPythonTimeout.
    """
    cmd = _command(heap_bytes, mounts)
    if isinstance(path_or_source, str) and not _is_path(path_or_source):
        cmd.append("-")
        source = path_or_source
    else:
        path = Path(path_or_source)
        if not path.is_file():
            raise FileNotFoundError("no such script: %s" % path)
        cmd.append(str(path))
        source = ""  # the script is read from its file; stdin stays empty
    cmd += [str(a) for a in args]
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, input=source, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired as e:
        raise MicroPythonTimeout("MicroPython run exceeded %.1f s: %s" % (timeout_s, " ".join(cmd[2:])),
                                 _text(e.stderr)) from None
    elapsed = time.perf_counter() - t0
    if proc.returncode == 2 and proc.stderr.startswith("run.mjs:"):
        raise ValueError(proc.stderr.strip())
    result = ScriptResult(proc.stdout, proc.stderr, proc.returncode, elapsed)
    if check and proc.returncode != 0:
        raise MicroPythonError("MicroPython exited with status %d" % proc.returncode, proc.stderr)
    return result


class MicroPythonSession:
    """One MicroPython interpreter kept alive; code and calls go over pipes.

    ``exec(code) -> printed text``; ``call(name, text) -> str`` calls the function
    ``name`` defined in the interpreter's ``__main__`` with one string argument and
    returns the one-line string it returns; ``call_ints(name, ints) -> list`` passes
    int32 arguments instead and parses the space-separated ints of the reply. Text
    printed during calls collects in ``self.printed`` (chunks; ``take_printed()``
    empties it); ``exec`` returns its own. Requests that do not answer within
    ``timeout_s`` seconds kill the interpreter (MicroPythonTimeout). Usable as a context
    manager; ``close()`` stops the interpreter. Not thread-safe: one caller at a time.
    """

    def __init__(self, heap_bytes: int = DEFAULT_HEAP_BYTES, mounts: Sequence[tuple[str, str]] = DEFAULT_MOUNTS,
                 timeout_s: float = 10.0) -> None:
        self.timeout_s = timeout_s
        self.printed: list[str] = []
        self._buf = b""
        self._stderr = tempfile.TemporaryFile()
        t0 = time.perf_counter()
        self._proc = subprocess.Popen(
            _command(heap_bytes, mounts) + ["--session"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._stderr, bufsize=0,
        )
        stdin, stdout = self._proc.stdin, self._proc.stdout
        assert stdin is not None and stdout is not None  # both are PIPEs
        self._in = stdin.fileno()
        self._out = stdout.fileno()
        ready = self._readline()
        if not ready.startswith("READY "):
            self.close()
            raise MicroPythonError("unexpected start-up line from the interpreter: %r" % ready)
        self.version = ready.split()[1]
        self.startup_s = time.perf_counter() - t0

    # --- transport --------------------------------------------------------------------
    def _died(self, what):
        rc = self._proc.poll()
        self._stderr.seek(0)
        err = self._stderr.read().decode("utf8", "replace")
        self._kill()
        return MicroPythonError("MicroPython session %s (exit status %s)" % (what, rc), err)

    def _kill(self):
        if self._proc.poll() is None:
            self._proc.kill()
        self._proc.wait()

    def _readline(self):
        buf = self._buf
        deadline = None
        while True:
            nl = buf.find(b"\n")
            if nl >= 0:
                self._buf = buf[nl + 1:]
                return buf[:nl].decode("utf8")
            if deadline is None:
                deadline = time.monotonic() + self.timeout_s
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self._out], [], [], left)[0]:
                self._kill()
                raise MicroPythonTimeout("MicroPython session gave no answer within %.1f s; killed" % self.timeout_s)
            chunk = os.read(self._out, 65536)
            if not chunk:
                self._buf = buf
                raise self._died("ended")
            buf += chunk

    def request(self, line: str) -> str:
        """Send one protocol line (``E``/``C``/``I`` request, with its newline) and return
        the reply line (``K``, ``R <text>``); text printed meanwhile goes to ``printed``.
        For a caller that builds its own line per tick (a relay's ``I`` step) and so
        skips the checks of ``call_ints``; MicroPythonError for an exception inside."""
        if self._proc.poll() is not None:
            raise self._died("is not running")
        data = line.encode("utf8")
        try:
            while data:
                data = data[os.write(self._in, data):]
        except OSError:
            raise self._died("closed its input") from None
        while True:
            reply = self._readline()
            kind = reply[:1]
            if kind == "O":
                self.printed.append(json.loads(reply[2:]))
                continue
            if kind == "X":
                text = json.loads(reply[2:])
                last = text.strip().splitlines()[-1] if text.strip() else "error"
                raise MicroPythonError("MicroPython: %s" % last, text)
            return reply

    # --- API ------------------------------------------------------------------------------
    def exec(self, code: str) -> str:
        """Execute ``code`` in the interpreter's ``__main__``; returns what it printed."""
        mark = len(self.printed)
        reply = self.request("E %s\n" % json.dumps(code))
        if reply != "K":
            raise MicroPythonError("unexpected reply to exec: %r" % reply)
        out = "".join(self.printed[mark:])
        del self.printed[mark:]
        return out

    def call(self, name: str, text: str = "") -> str:
        """``name(text)`` in the interpreter; returns its str result ('' for None)."""
        if "\n" in text or " " in name or "\n" in name:
            raise ValueError("call name and text must be single-line (name without spaces)")
        reply = self.request("C %s %s\n" % (name, text))
        if reply[:1] != "R":
            raise MicroPythonError("unexpected reply to call: %r" % reply)
        return reply[2:]

    def call_ints(self, name: str, ints: Sequence[int]) -> list[int]:
        """``name(i0, i1, ...)`` in the interpreter (int arguments, converted by the JS
        side: no parsing in MicroPython); returns the ints of its space-separated str."""
        for v in ints:
            if not -INT32_LIMIT <= v < INT32_LIMIT:
                raise ValueError("call_ints argument %r is outside int32 (the JS bridge keeps 32 bits)" % (v,))
        reply = self.request("I %s %s\n" % (name, " ".join(["%d" % v for v in ints])))
        if reply[:1] != "R":
            raise MicroPythonError("unexpected reply to call: %r" % reply)
        return [int(v) for v in reply[2:].split()]

    def take_printed(self) -> str:
        """Text printed during calls since the last take, and forget it."""
        out = "".join(self.printed)
        del self.printed[:]
        return out

    def close(self) -> None:
        """Stop the interpreter (idempotent)."""
        proc = getattr(self, "_proc", None)
        if proc is None:
            return
        if proc.poll() is None:
            try:
                os.write(self._in, b"Q\n")
                proc.wait(timeout=2.0)
            except (OSError, subprocess.TimeoutExpired) as e:  # killed below
                log.debug("MicroPython session did not quit: %s", e)
        self._kill()
        for f in (proc.stdin, proc.stdout, self._stderr):
            try:
                f.close()
            except OSError as e:
                log.debug("closing a MicroPython session pipe failed: %s", e)
        del self._proc  # closed: a second close() (or __del__) finds no process

    def __enter__(self) -> MicroPythonSession:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:  # at interpreter shutdown even logging may be gone: nothing to tell
            pass


# Measurement fields sent each tick, and record fields read back, in wire order; the
# step's reply carries the controller's hops and fault detail after the record.
MEAS_FIELDS = ("stamp_us", "valid", "velocity_rpm", "position_counts", "statusword", "current_mA",
               "drive_fault", "brake_fault", "brake_engaged", "brake_in_place", "brake_engage_in_count")
RECORD_FIELDS = ("t_us", "state", "velocity_rpm", "statusword", "motor_torque_uNm", "current_mA", "brake",
                 "impulse_uNms", "fault")
# measurement fields a stand-in measurement may lack: sent as 0
MEAS_OPTIONAL = ("current_mA", "brake_in_place", "brake_engage_in_count")
# Derived integers the tick works with: must agree between the runtimes.
DERIVED_FIELDS = ("motor_torque_uNm", "current_mA", "impulse_num", "impulse_shift", "impulse_limit_uNms",
                  "flight_pause_us", "brake_hold_us", "brake_latency_us", "tick_period_us",
                  "stale_after_us", "speed_bound_rpm", "overspeed_rpm", "brake_release_rpm",
                  "rate_window_ticks", "motor_direction", "brake_stop_us", "brake_stop_rpm")

_RELAY_CODE = """
from firmware.config import ControllerConfig as _CC
from firmware.controller import HopController as _HC
from firmware.measurement import Measurement as _M
def _mk():
    cfg = _CC(**%(kwargs)s)
    ctl = _HC(cfg)
    m = _M()
    out = ctl.out
    def step(now_us, %(meas_args)s):
        %(meas_set)s
        ctl.step(now_us, m)
        return '%(reply_format)s' %% (%(record_values)s, ctl.hops, ctl.fault_detail)
    def event(line):
        v = line.split()
        if v[0] == 'start':
            r = ctl.start()
        elif v[0] == 'stop':
            r = ctl.stop()
        elif v[0] == 'reset':
            r = ctl.reset()
        elif v[0] == 'find_pins':
            r = ctl.find_pins()
        else:
            r = ctl.fault(int(v[1]), int(v[2]))
        return '%%d %%d %%d %%d %%d' %% (1 if r else 0, ctl.state, ctl.fault_code, ctl.hops, ctl.fault_detail)
    def derived(line):
        return ' '.join(['%%d' %% getattr(cfg, n) for n in line.split()])
    return step, event, derived
%(name)s_step, %(name)s_event, %(name)s_derived = _mk()
del _mk
"""
# the step's wire order in the relay's MicroPython code, from the tables above
_RELAY_WIRE = {"meas_args": ", ".join(MEAS_FIELDS),
               "meas_set": "; ".join("m.%s = %s" % (f, f) for f in MEAS_FIELDS),
               "reply_format": " ".join(["%d"] * (len(RECORD_FIELDS) + 2)),
               "record_values": ", ".join("out." + f for f in RECORD_FIELDS)}


def check_derived(session: MicroPythonSession, function: str, config: ControllerConfig) -> None:
    """Compare the DERIVED_FIELDS of ``config`` (a firmware.config.ControllerConfig
    built here) with what ``function`` (a ``derived`` function defined in the session)
    answers for the same fields; ControllerRelayMismatch naming every difference."""
    theirs = [int(v) for v in session.call(function, " ".join(DERIVED_FIELDS)).split()]
    ours = [getattr(config, n) for n in DERIVED_FIELDS]
    if theirs != ours:
        diff = ["%s: CPython %d, MicroPython %d" % (n, a, b) for n, a, b in zip(DERIVED_FIELDS, ours, theirs) if a != b]
        raise ControllerRelayMismatch("derived config differs between runtimes: " + "; ".join(diff))


class ControllerRelay:
    """A ``HopController`` running inside a MicroPython session, driven from CPython.

    ``step(now_us, meas)`` sends ``now_us`` and the ``Measurement`` fields (ints) and
    returns one reused ``firmware.controller.TickRecord`` filled from the reply, like the
    controller itself; ``state``, ``fault_code``, ``fault_detail``, ``hops`` and ``cfg``
    mirror the controller's, so a ``firmware.loop.ControlLoop`` can drive a relay.
    ``start/stop/reset/fault`` are relayed. The config is built from
    the same keyword arguments on both sides and its derived integers are checked equal
    (ControllerRelayMismatch otherwise).
    """

    _count = 0

    def __init__(self, session: MicroPythonSession, **config_kwargs: int | float) -> None:
        from firmware.config import ControllerConfig
        from firmware.controller import TickRecord

        for k, v in config_kwargs.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError("config value %s=%r must be an int or float to cross to MicroPython" % (k, v))
        self.config = ControllerConfig(**config_kwargs)  # refuses bad values here, with the same ConfigError
        ControllerRelay._count += 1
        self.name = "_relay%d" % ControllerRelay._count
        self.session = session
        session.exec(_RELAY_CODE % dict(_RELAY_WIRE, kwargs=repr(dict(config_kwargs)), name=self.name))
        self._step = self.name + "_step"
        self._event = self.name + "_event"
        check_derived(session, self.name + "_derived", self.config)
        self.cfg = self.config  # the name HopController and ControlLoop use
        self.out = TickRecord()
        self.state = 0
        self.fault_code = 0
        self.fault_detail = 0
        self.hops = 0

    def step(self, now_us: int, meas: Measurement) -> TickRecord:
        """One tick inside MicroPython; returns the reused TickRecord."""
        ints = [now_us] + [getattr(meas, f, 0) if f in MEAS_OPTIONAL else getattr(meas, f) for f in MEAS_FIELDS]
        reply = self.session.request("I %s %s\n" % (self._step, " ".join(["%d" % v for v in ints])))
        v = reply[2:].split()
        if reply[:2] != "R " or len(v) != len(RECORD_FIELDS) + 2:
            raise MicroPythonError("unexpected reply to a relay step: %r" % reply)
        out = self.out
        for name, text in zip(RECORD_FIELDS, v):
            setattr(out, name, int(text))
        self.state = out.state
        self.fault_code = out.fault
        self.hops = int(v[-2])
        self.fault_detail = int(v[-1])
        return out

    def _relay(self, text: str) -> bool:
        v = [int(x) for x in self.session.call(self._event, text).split()]
        ok, self.state, self.fault_code, self.hops, self.fault_detail = v
        return bool(ok)

    def start(self) -> bool:
        """IDLE -> CHARGE (or FLIGHT after an earlier brake); False elsewhere."""
        return self._relay("start")

    def stop(self) -> None:
        """Operator stop."""
        self._relay("stop")

    def find_pins(self) -> bool:
        """IDLE -> the speed hold's pin probe; False elsewhere."""
        return self._relay("find_pins")

    def reset(self) -> bool:
        """FAULT or STOP -> IDLE; False elsewhere."""
        return self._relay("reset")

    def fault(self, code: int, detail: int = 0) -> None:
        """Latch FAULT for an external cause."""
        self._relay("fault %d %d" % (code, detail))


def measure_round_trip(n_calls: int = 1000, heap_bytes: int = DEFAULT_HEAP_BYTES) -> dict[str, float]:
    """Timing figures in seconds / microseconds: cold start of a script run (median of 5,
    process spawn to exit, firmware copied in), start-up of a session, and median and p99
    round trips over ``n_calls`` of an echo call and of a ControllerRelay tick
    (``python -m host.micropython_runtime``)."""
    from firmware.measurement import Measurement

    colds = []
    for _ in range(5):
        t0 = time.perf_counter()
        run_script("pass\n", timeout_s=30.0, heap_bytes=heap_bytes, check=True)
        colds.append(time.perf_counter() - t0)
    colds.sort()
    cold_script_s = colds[2]
    with MicroPythonSession(heap_bytes=heap_bytes) as s:
        s.exec("def _echo(line):\n    return line\n")
        noop = []
        for i in range(n_calls):
            t = time.perf_counter()
            s.call("_echo", "%d" % i)
            noop.append(time.perf_counter() - t)
        relay = ControllerRelay(s)
        relay.start()
        m = Measurement()
        ticks = []
        now = 0
        for i in range(n_calls):
            now += 1000
            m.set_drive(now, i % 900, i, 0x0237)
            t = time.perf_counter()
            relay.step(now, m)
            ticks.append(time.perf_counter() - t)
        startup_s = s.startup_s
    noop.sort()
    ticks.sort()
    return {
        "cold_start_script_s": cold_script_s,
        "cold_start_session_s": startup_s,
        "call_median_us": noop[n_calls // 2] * 1e6,
        "call_p99_us": noop[(n_calls * 99) // 100] * 1e6,
        "relay_step_median_us": ticks[n_calls // 2] * 1e6,
        "relay_step_p99_us": ticks[(n_calls * 99) // 100] * 1e6,
    }


TEST_MOUNTS = (("firmware", "/firmware"), ("tests/firmware", "/tests/firmware"))


def cli(argv: list[str]) -> int:
    """``run FILE [ARG ...]`` | ``test [MODULE ...]`` | ``bench [N]``; returns an exit status.

    run: a file in MicroPython with firmware/ mounted; test: tests/firmware/ inside
    MicroPython; bench: the figures of ``measure_round_trip``."""
    if not argv or argv[0] not in ("run", "test", "bench"):
        sys.stderr.write("usage: micropython {run FILE [ARG ...] | test [MODULE ...] | bench [N]}\n")
        return 2
    try:
        if argv[0] == "bench":
            n = int(argv[1]) if len(argv) > 1 else 1000
            for key, value in measure_round_trip(n).items():
                print(("%-24s %10.4f" if key.endswith("_s") else "%-24s %10.1f") % (key, value))
            return 0
        if argv[0] == "run":
            if len(argv) < 2:
                sys.stderr.write("usage: micropython run FILE [ARG ...]\n")
                return 2
            res = run_script(Path(argv[1]), timeout_s=600.0, args=argv[2:])
        else:
            res = run_script(REPO_ROOT / "tests" / "firmware" / "mp_runner.py", timeout_s=600.0,
                             mounts=TEST_MOUNTS, args=argv[1:])
    except (MicroPythonUnavailable, MicroPythonError, FileNotFoundError, ValueError) as e:
        sys.stderr.write("micropython: %s\n" % e)
        return 1
    sys.stdout.write(res.stdout)
    sys.stderr.write(res.stderr)
    return res.returncode


if __name__ == "__main__":
    sys.exit(cli(sys.argv[1:] or ["bench"]))
