"""Run firmware inside MicroPython on an emulated Cortex-M (QEMU), over its UART.

QEMU runs with ``-icount shift=0``: the guest's virtual clock advances 1 ns per executed
instruction, so ``time.ticks_us()`` differences inside the guest are instruction counts
/ 1000, whatever the host's load. The images and the firmware files: host/mcu_image.py.

``McuSession(machine)`` boots one image, finds the pseudo-terminal QEMU prints for the
emulated UART and talks to MicroPython's raw REPL on it (Ctrl-A, code, Ctrl-D, ``OK``,
output, ``\\x04``, error, ``\\x04``, ``>``: the protocol ``mpremote`` uses). The board
has no file system: the repository's ``firmware/`` tree (``.mpy``, as ``robbit deploy``
stages it) is loaded by QEMU into the board's unused PSRAM and mounted as a MicroPython
VFS that reads from there, so the heap holds the imported code, not the files. It
offers the interface of ``host.micropython_runtime.MicroPythonSession`` that
``host.board_relay.MicroPythonBoard`` uses (``exec``, ``call``, ``call_ints``,
``request``, ``close``): calls go through a loop running in the guest that reads and
answers one line per call on two host FIFOs through semihosting (the emulated UART
costs ~0.13 ms of wall time per byte sent to the guest), and each call's cost in the
guest (virtual microseconds, i.e. thousands of instructions) is kept in
``request_cost_us``. QEMU is stopped on every way out (context manager, ``close``).
"""

from __future__ import annotations

import json
import logging
import os
import re
import select
import subprocess
import termios
import time
import tty
from pathlib import Path
from typing import Any, Sequence

from host.mcu_image import (DEFAULT_MACHINE, MACHINES, PSRAM, FirmwareFiles, McuUnavailable, find_image,
                            find_qemu, missing, qemu_command)
from host.mcu_guest import GUEST_CODE
from host.micropython_runtime import MicroPythonError, MicroPythonTimeout

__all__ = ["DEFAULT_MACHINE", "INSTRUCTIONS_PER_US", "MACHINES", "McuSession", "McuUnavailable", "find_image",
           "find_qemu", "missing"]
INSTRUCTIONS_PER_US = 1000  # -icount shift=0: 1 ns of virtual time per instruction
MARK = b"\x1e"  # starts every protocol line the guest's call loop sends (reply, error, quit)

log = logging.getLogger(__name__)


class McuSession:
    """MicroPython on an emulated Cortex-M, driven over its UART's raw REPL.

    ``machine``: 'mps2-an385' (Cortex-M3) or 'mps2-an500' (Cortex-M7); ``timeout_s``:
    seconds a request may go without an answer (MicroPythonTimeout then, QEMU killed).
    ``heap_free_at_boot`` is ``gc.mem_free()`` after a collection, before anything is
    loaded (bytes). ``exec(code) -> printed text``; ``call``/``call_ints``/``request``
    as MicroPythonSession's; ``request_cost_us`` lists each call's time in the guest
    (virtual us = 1000 instructions), from the call's parse to its reply's formatting.
    """

    runtime = "mcu"  # the run's label (hil/board_run.BoardHarness.runtime_label)

    def __init__(self, machine: str = DEFAULT_MACHINE, timeout_s: float = 30.0,
                 trees: Sequence[str] = ("firmware",), compile: bool = True) -> None:
        self.machine = machine
        self.timeout_s = timeout_s
        self.printed: list[str] = []
        self.request_cost_us: list[int] = []
        self._buf = b""
        self._serving = False
        self._fd = -1  # the UART's pty; -1: closed
        self._rfd = -1  # the call loop's FIFOs
        self._wfd = -1
        self._rbuf = b""
        image = find_image(machine)
        self.files = FirmwareFiles(trees, compile)
        addr = PSRAM[machine]
        cmd = qemu_command(machine, image) + [
            "-device", "loader,file=%s,addr=0x%x,force-raw=on" % (self.files.path, addr)]
        t0 = time.perf_counter()
        self._proc: Any = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                      stderr=subprocess.STDOUT)
        try:
            self._fd = self._open_pty()
            self._enter_raw_repl()
            self.heap_free_at_boot = int(self.exec("import gc\ngc.collect()\nprint(gc.mem_free())\n"))
            self.version = self.exec("import sys\nprint('%d.%d.%d' % sys.implementation.version[:3])\n").strip()
            self._set_up()
        except BaseException:
            self.close()
            raise
        self.startup_s = time.perf_counter() - t0

    def _set_up(self) -> None:
        """The guest's call loop and the firmware files' VFS (after boot and each reset)."""
        self.exec(GUEST_CODE)
        self.exec("vfs.mount(_HostFS(%r, %r, 0x%x, %d), '/fw')\nsys.path.insert(0, '/fw')\n"
                  % (sorted(self.files.dirs), self.files.index, PSRAM[self.machine], len(self.files.blob)))

    def soft_reset(self) -> None:
        """A board's reset: MicroPython's soft reboot (the heap cleared, every module
        and object gone), then the call loop and the files' VFS set up again."""
        self._stop_serving()
        for name in ("_rfd", "_wfd"):
            fd = getattr(self, name)
            if fd >= 0:
                os.close(fd)
                setattr(self, name, -1)
        self._rbuf = b""
        self._write(b"\x04")  # Ctrl-D at the raw REPL's prompt: soft reboot, back in the raw REPL
        self._read_until(b"soft reboot")
        self._read_until(b"raw REPL; CTRL-B to exit\r\n>")
        self._set_up()

    # --- transport --------------------------------------------------------------------
    def _open_pty(self) -> int:
        """Read QEMU's 'char device redirected to /dev/pts/N' and open that pty raw."""
        line = b""
        deadline = time.monotonic() + 10.0
        assert self._proc.stdout is not None
        out = self._proc.stdout.fileno()
        while b"\n" not in line:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([out], [], [], left)[0]:
                raise MicroPythonTimeout("QEMU printed no pty within 10 s")
            chunk = os.read(out, 4096)
            if not chunk:
                raise MicroPythonError("QEMU ended at start (exit status %s)" % self._proc.wait(), line.decode())
            line += chunk
        m = re.search(rb"(/dev/pts/\d+)", line)
        if not m:
            raise MicroPythonError("QEMU did not name its pty", line.decode("utf8", "replace"))
        fd = os.open(m.group(1).decode(), os.O_RDWR | os.O_NOCTTY)
        tty.setraw(fd, termios.TCSANOW)
        return fd

    def _write(self, data: bytes) -> None:
        while data:
            data = data[os.write(self._fd, data):]

    def _read_some(self, deadline: float) -> bytes:
        left = deadline - time.monotonic()
        if left <= 0 or not select.select([self._fd], [], [], left)[0]:
            self._kill()
            raise MicroPythonTimeout("emulated board gave no answer within %.1f s; QEMU killed" % self.timeout_s)
        try:
            chunk = os.read(self._fd, 65536)
        except OSError:
            chunk = b""
        if not chunk:
            raise MicroPythonError("QEMU ended (exit status %s)" % self._proc.poll())
        return chunk

    def _read_until(self, ending: bytes) -> bytes:
        """Bytes up to and including ``ending``; MicroPythonTimeout after ``timeout_s``."""
        deadline = time.monotonic() + self.timeout_s
        buf = self._buf
        while True:
            j = buf.find(ending)
            if j >= 0:
                self._buf = buf[j + len(ending):]
                return buf[:j + len(ending)]
            buf += self._read_some(deadline)

    def _enter_raw_repl(self) -> None:
        self._write(b"\r\x03\x03")
        time.sleep(0.05)
        self._write(b"\r\x01")
        self._read_until(b"raw REPL; CTRL-B to exit\r\n>")

    def _stop_serving(self) -> None:
        if self._serving:
            self._serving = False
            os.write(self._wfd, b"Q\n")
            self._finish_exec(accepted=True)

    def _finish_exec(self, accepted: bool = False) -> None:
        """The end of a raw-REPL run: 'OK' (unless ``accepted`` already), output,
        \\x04, error, \\x04, '>'."""
        if not accepted:
            self._read_until(b"OK")
        self.printed.append(self._read_until(b"\x04")[:-1].decode("utf8", "replace"))
        err = self._read_until(b"\x04")[:-1]
        self._read_until(b">")
        if err:
            raise MicroPythonError("MicroPython: a raw REPL run failed", err.decode("utf8", "replace"))

    def _kill(self) -> None:
        if self._proc.poll() is None:
            self._proc.kill()
        self._proc.wait()

    # --- API ------------------------------------------------------------------------------
    def exec(self, code: str) -> str:
        """Run ``code`` through the raw REPL; returns what it printed ('\\r\\n' as '\\n');
        MicroPythonError with the traceback for an exception inside."""
        self._stop_serving()
        self._write(code.encode("utf8") + b"\x04")
        ok = self._read_until(b"OK")
        if not ok.endswith(b"OK") or len(ok) > 2:
            raise MicroPythonError("raw REPL did not accept the code: %r" % ok[:200])
        out = self._read_until(b"\x04")[:-1]
        err = self._read_until(b"\x04")[:-1]
        self._read_until(b">")
        text = err.decode("utf8", "replace").replace("\r\n", "\n")
        if text:
            last = text.strip().splitlines()[-1] if text.strip() else "error"
            raise MicroPythonError("MicroPython: %s" % last, text)
        return out.decode("utf8", "replace").replace("\r\n", "\n")

    def _open_fifos(self) -> None:
        """The call loop's two host FIFOs, opened by the guest through semihosting: the
        UART costs ~0.13 ms of wall time per byte to the guest, a FIFO nothing."""
        d = Path(self.files._tmp.name)
        to_guest, from_guest = d / "to_guest", d / "from_guest"
        for fifo in (to_guest, from_guest):
            if fifo.exists():  # a reset's: the guest's old handles go with it
                fifo.unlink()
            os.mkfifo(fifo)
        self._rfd = os.open(from_guest, os.O_RDONLY | os.O_NONBLOCK)
        self._write(("_hin = _open_host(%r, 0)\n_hout = _open_host(%r, 4)\n\x04"
                     % (str(to_guest).encode(), str(from_guest).encode())).encode())
        deadline = time.monotonic() + self.timeout_s
        while self._wfd < 0:
            try:
                self._wfd = os.open(to_guest, os.O_WRONLY | os.O_NONBLOCK)
            except OSError:  # ENXIO until the guest opens its end
                if time.monotonic() > deadline or self._proc.poll() is not None:
                    raise MicroPythonTimeout("the emulated board did not open the call FIFO") from None
                time.sleep(0.005)
        os.set_blocking(self._wfd, True)
        self._finish_exec()

    def _reply_line(self) -> bytes:
        """One line from the call loop; text the guest prints meanwhile (UART) goes to
        ``printed``; MicroPythonError if the loop ended (its traceback)."""
        deadline = time.monotonic() + self.timeout_s
        buf = self._rbuf
        while True:
            nl = buf.find(b"\n")
            if nl >= 0:
                self._rbuf = buf[nl + 1:]
                return buf[:nl]
            left = deadline - time.monotonic()
            ready = select.select([self._rfd, self._fd], [], [], max(left, 0))[0] if left > 0 else []
            if not ready:
                self._kill()
                raise MicroPythonTimeout("emulated board gave no answer within %.1f s; QEMU killed" % self.timeout_s)
            if self._fd in ready:
                self._buf += self._read_some(deadline)
                if b"\x04" in self._buf:
                    self._serving = False
                    self.printed.append(self._read_until(b"\x04")[:-1].decode("utf8", "replace"))
                    err = self._read_until(b"\x04")[:-1].decode("utf8", "replace")
                    self._read_until(b">")
                    raise MicroPythonError("MicroPython: the call loop ended", err)
                self.printed.append(self._buf.decode("utf8", "replace"))
                self._buf = b""
            if self._rfd in ready:
                try:
                    chunk = os.read(self._rfd, 65536)
                except BlockingIOError:
                    chunk = None
                if chunk == b"":
                    raise MicroPythonError("the emulated board closed its call FIFO (QEMU status %s)"
                                           % self._proc.poll())
                buf += chunk or b""

    def request(self, line: str) -> str:
        """One call line (``C name text`` or ``I name ints``, with its newline) through
        the guest's call loop; returns ``R <text>`` (the run.mjs reply format)."""
        if self._proc is None or self._proc.poll() is not None:
            raise MicroPythonError("QEMU is not running")
        if self._wfd < 0:
            self._open_fifos()
        if not self._serving:
            self._write(b"_serve(_hin, _hout)\x04")
            self._read_until(b"OK")
            self._serving = True
        data = line.encode("utf8")
        while data:
            data = data[os.write(self._wfd, data):]
        got = self._reply_line()
        kind, body = got[:1], got[1:].decode("utf8")
        if kind == b"X":
            text = json.loads(body)
            last = text.strip().splitlines()[-1] if text.strip() else "error"
            raise MicroPythonError("MicroPython: %s" % last, text)
        if kind != b"R":
            raise MicroPythonError("unexpected reply from the emulated board: %r" % got[:200])
        cost, _, rest = body.partition(" ")
        self.request_cost_us.append(int(cost))
        return "R " + rest

    def call(self, name: str, text: str = "") -> str:
        """``name(text)`` in the guest's ``__main__``; its str result ('' for None)."""
        if "\n" in text or " " in name or "\n" in name:
            raise ValueError("call name and text must be single-line (name without spaces)")
        return self.request("C %s %s\n" % (name, text))[2:]

    def call_ints(self, name: str, ints: Sequence[int]) -> list[int]:
        """``name(i0, i1, ...)`` with int arguments; the ints of its space-separated str."""
        reply = self.request("I %s %s\n" % (name, " ".join(["%d" % v for v in ints])))
        return [int(v) for v in reply[2:].split()]

    def heap_in_use(self) -> int:
        """The live heap [bytes]: ``gc.mem_alloc()`` after a collection (between calls)."""
        return int(self.exec("import gc\ngc.collect()\nprint(gc.mem_alloc())\n"))

    def take_printed(self) -> str:
        """Text printed during calls since the last take, and forget it."""
        out = "".join(self.printed)
        del self.printed[:]
        return out

    def close(self) -> None:
        """Stop QEMU (idempotent)."""
        proc = getattr(self, "_proc", None)
        if proc is None:
            return
        self._kill()
        for name in ("_fd", "_rfd", "_wfd"):
            fd = getattr(self, name, -1)
            if fd >= 0:
                os.close(fd)
                setattr(self, name, -1)
        if proc.stdout is not None:
            proc.stdout.close()
        files = getattr(self, "files", None)
        if files is not None:
            files.close()
        self._proc = None

    def __enter__(self) -> McuSession:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:  # at interpreter shutdown even logging may be gone: nothing to tell
            pass
