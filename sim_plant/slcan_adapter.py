"""The emulator's side of a USB-CAN adapter: LAWICEL (slcan) served on a pty.

``SlcanAdapter()`` opens a pseudo-terminal; ``path`` is the slave device that
python-can opens exactly like a real adapter::

    can.Bus(interface="slcan", channel=adapter.path, bitrate=1000000, sleep_after_open=0)

On the other side it has the emulator transport interface (``recv_frames()`` returns
the frames the host transmitted, ``send_frame(can_id, data)`` delivers a frame from
the bus to the host), so ``sim_plant.epos2_emulator.pump`` drives it in lock-step and
``RealTimeRunner`` in real time. Commands answered: O, L, C, S0-S8, s, V, v, N, F, Z,
t/T/r/R (transmit, acknowledged with z/Z like LAWICEL adapters); anything else gets
BEL. Only standard data frames (t) reach the bus side.
"""

from __future__ import annotations

import fcntl
import os
import struct
import termios
import tty
from typing import Any

_OK = b"\r"
_ERR = b"\a"


class SlcanAdapter:
    """A LAWICEL adapter on a fresh pty (see module docstring).

    ``ack_transmit`` sends LAWICEL's ``z\\r`` after each transmitted frame.
    Counters: ``bad_commands`` (BEL answers), ``dropped`` (host not reading, pty full).
    """

    def __init__(self, ack_transmit: bool = True) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no CR->LF: a tty that carries bytes
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)
        self.ack_transmit = ack_transmit
        self.is_open = False
        self.listen_only = False
        self.bitrate_code: str | None = None
        self.bad_commands = 0
        self.dropped = 0
        self._buf = bytearray()
        self._closed = False

    # -- host -> bus -------------------------------------------------------------------
    def recv_frames(self) -> list[tuple[int, bytes]]:
        """Standard data frames the host sent since the last call, as (id, bytes)."""
        frames: list[tuple[int, bytes]] = []
        while True:
            try:
                # read only what is there: a read of an empty tty waits for its flush
                # worker (host.ports.can_port.tty_input_probe); ftrace counted 161 such
                # waits of the plant loop in a loaded 5 s run, none with this check
                if not struct.unpack("i", fcntl.ioctl(self._master, termios.FIONREAD, b"\0\0\0\0"))[0]:
                    break
                chunk = os.read(self._master, 4096)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # slave side closed
                break
            if not chunk:
                break
            self._buf += chunk
        while True:
            end = self._buf.find(b"\r")
            if end < 0:
                if len(self._buf) > 64:  # no command is that long: resynchronise
                    self._buf.clear()
                    self.bad_commands += 1
                break
            line = bytes(self._buf[:end])
            del self._buf[: end + 1]
            self._command(line.lstrip(b"\n"), frames)
        return frames

    def _command(self, line: bytes, frames: list[tuple[int, bytes]]) -> None:
        if not line:
            self._reply(_OK)
            return
        c = line[:1]
        if c == b"O" or c == b"L":
            self.is_open = True
            self.listen_only = c == b"L"
            self._reply(_OK)
        elif c == b"C":
            self.is_open = False
            self._reply(_OK)
        elif c == b"S" and len(line) == 2 and b"0" <= line[1:2] <= b"8":
            self.bitrate_code = line[1:2].decode()
            self._reply(_OK)
        elif c in (b"s", b"Z", b"W", b"M", b"m"):
            self._reply(_OK)
        elif c == b"V":
            self._reply(b"V1013\r")
        elif c == b"v":
            self._reply(b"v1013\r")
        elif c == b"N":
            self._reply(b"NRBT1\r")
        elif c == b"F":
            self._reply(b"F00\r")
        elif c in (b"t", b"T", b"r", b"R"):
            frame = self._parse_frame(line)
            if frame is None or not self.is_open or self.listen_only:
                self.bad_commands += 1
                self._reply(_ERR)
                return
            if c == b"t":
                frames.append(frame)
            if self.ack_transmit:
                self._reply(b"z\r" if c in (b"t", b"r") else b"Z\r")
        else:
            self.bad_commands += 1
            self._reply(_ERR)

    @staticmethod
    def _parse_frame(line: bytes) -> tuple[int, bytes] | None:
        ext = line[:1] in (b"T", b"R")
        remote = line[:1] in (b"r", b"R")
        n_id = 8 if ext else 3
        digits = line[1 : 1 + n_id]
        # hex digits only (int(.., 16) would take "-7F" and "0x1"), within 11 or 29 bits:
        # a LAWICEL adapter answers anything else with BEL
        if len(digits) != n_id or digits.strip(b"0123456789abcdefABCDEF"):
            return None
        try:
            can_id = int(digits, 16)
            dlc = int(line[1 + n_id : 2 + n_id], 16)
            if dlc > 8 or can_id > (0x1FFFFFFF if ext else 0x7FF):
                return None
            hexdata = line[2 + n_id :]
            if remote:
                return (can_id, b"") if not hexdata else None
            if len(hexdata) != 2 * dlc:
                return None
            return can_id, bytes.fromhex(hexdata.decode("ascii"))
        except (ValueError, UnicodeDecodeError):
            return None

    # -- bus -> host -------------------------------------------------------------------
    def send_frame(self, can_id: int, data: bytes | bytearray) -> None:
        """Deliver a standard frame to the host (dropped while the channel is closed)."""
        if not self.is_open:
            return
        self._reply(b"t%03X%d%s\r" % (can_id & 0x7FF, len(data), bytes(data).hex().upper().encode()))

    def _reply(self, payload: bytes) -> None:
        try:
            os.write(self._master, payload)
        except (BlockingIOError, OSError):
            self.dropped += 1

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            os.close(self._master)
            os.close(self._slave)

    def __enter__(self) -> SlcanAdapter:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
