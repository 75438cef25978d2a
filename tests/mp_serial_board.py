"""A MicroPython board on a pseudo-terminal for the real ``mpremote``: the pinned
MicroPython (WebAssembly under Node, ``MicroPythonSession``) behind the raw REPL
protocol, so that ``robbit deploy`` runs the real mpremote against a real interpreter.

The raw REPL as mpremote speaks it: Ctrl-C interrupts; Ctrl-A enters the raw REPL
("raw REPL; CTRL-B to exit\\r\\n>"); Ctrl-D on an empty line is a soft reset ("soft
reboot\\r\\n" and the banner again); Ctrl-E A Ctrl-A asks for raw-paste mode, answered
"R\\x00" (not supported: mpremote falls back to the plain raw REPL); code then Ctrl-D
runs it: "OK", its output, Ctrl-D, the error text, Ctrl-D, ">"; Ctrl-B leaves to the
friendly REPL. Differences from a board, on purpose: a soft reset keeps the Python
state (the interpreter's in-memory file system is the board's flash here, and it must
outlive the resets mpremote does on every connection), there is no friendly REPL, and
the WebAssembly port's OSError numbers (WASI errno: ENOENT is 44) are shown as a
board shows them ("[Errno 2] ENOENT"), which is what mpremote's file commands parse.
A test seam, never deployed.
"""

import re

import os
import pty
import select
import threading
import tty

from host.micropython_runtime import MicroPythonError, MicroPythonSession

BANNER = b"raw REPL; CTRL-B to exit\r\n>"
# WASI errno -> (MicroPython errno, name) for what file commands meet
WASI_ERRNO = {44: (2, "ENOENT"), 20: (17, "EEXIST"), 54: (20, "ENOTDIR"), 31: (21, "EISDIR"), 55: (39, "ENOTEMPTY")}


def board_errno(text):
    """The last line "OSError: 44" as a board prints it: "OSError: [Errno 2] ENOENT"."""
    def sub(m):
        code = int(m.group(1))
        if code in WASI_ERRNO:
            return "OSError: [Errno %d] %s" % WASI_ERRNO[code]
        return m.group(0)
    return re.sub(r"OSError: (\d+)\s*$", sub, text)


class SerialBoard:
    """``port``: the pty device to give mpremote. ``close()`` stops it."""

    def __init__(self, empty_dir):
        self.session = MicroPythonSession(mounts=((str(empty_dir), "/_empty"),), timeout_s=60.0)
        self.session.exec("import os\nos.chdir('/')\n")
        self._master, self._slave = pty.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self._stop = False
        self.executed = []  # the code blocks run, in order
        self.soft_resets = 0
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _write(self, data):
        while data:
            data = data[os.write(self._master, data):]

    def _run(self, code):
        self.executed.append(code)
        try:
            out = self.session.exec(code)
            return out.replace("\n", "\r\n").encode(), b""
        except MicroPythonError as e:
            out = self.session.take_printed()
            return out.encode(), board_errno(e.text or str(e)).replace("\n", "\r\n").encode()

    def _serve(self):
        raw = False
        buf = bytearray()
        while not self._stop:
            r, _, _ = select.select([self._master], [], [], 0.1)
            if not r:
                continue
            try:
                data = os.read(self._master, 4096)
            except OSError:
                return
            for b in data:
                if b == 0x03:  # Ctrl-C
                    buf = bytearray()
                elif b == 0x01:  # Ctrl-A: raw REPL
                    raw = True
                    buf = bytearray()
                    self._write(b"\r\n" + BANNER)
                elif b == 0x02:  # Ctrl-B: friendly REPL
                    raw = False
                    self._write(b"\r\nMicroPython (robbit test board)\r\n>>> ")
                elif raw and b == 0x05:
                    buf.append(b)
                elif raw and b == 0x04:
                    if buf[:3] == b"\x05A\x01":
                        buf = buf[3:]
                    if not buf.strip():
                        self.soft_resets += 1
                        self._write(b"soft reboot\r\n" + BANNER[:-1])
                        self._write(b">")
                    else:
                        out, err = self._run(bytes(buf).decode("utf8", "replace"))
                        self._write(b"OK" + out + b"\x04" + err + b"\x04>")
                    buf = bytearray()
                elif raw:
                    buf.append(b)
                    if bytes(buf) == b"\x05A\x01":  # raw-paste request: not supported
                        buf = bytearray()
                        self._write(b"R\x00")

    def close(self):
        self._stop = True
        self._thread.join(timeout=2.0)
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
        self.session.close()
