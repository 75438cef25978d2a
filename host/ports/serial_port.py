"""pyserial as a firmware byte port (firmware/ports.py) for the brake link.

``SerialBytePort(url_or_path)`` opens a device path (/dev/ttyACM0, a pty slave) or any
pyserial URL (loop://, socket://host:port, spy://...). ``write``/``readinto`` never
block and never raise: pyserial and OS errors become ERR_LINK (device gone) or
ERR_FULL (would block), as the control loop expects.

Opening an Uno's port toggles DTR and reboots it; the bootloader then runs for
about a second before the sketch sends READY. ``connect_brake`` opens the port and
waits for that READY (or a heartbeat reply from a board that was not reset).
"""

from __future__ import annotations

import os
import time
from typing import IO, Any, Protocol

import serial

from atomic_io import atomic_write
from firmware.brake.client import BrakeClient, BrakeConfig, wait_ready
from firmware.brake.codes import fault_name
from firmware.clock import MonotonicClock
from firmware.ports import ERR_FULL, ERR_LINK


class BrakeLinkError(Exception):
    """The brake board could not be reached or did not come up."""


class BytePort(Protocol):
    """A firmware byte port (firmware/ports.py): counts or negative statuses, never raises."""

    def write(self, buf: bytes | bytearray, n: int) -> int: ...

    def readinto(self, buf: bytearray) -> int: ...


class MicrosecondClock(Protocol):
    """A firmware clock (firmware/clock.py)."""

    def ticks_us(self) -> int: ...


class SerialBytePort:
    """Non-blocking byte port on a pyserial port; errors are statuses, not exceptions.

    ``last_error`` keeps the text of the exception that ended the link (for reports).
    """

    def __init__(self, url_or_path: str, baudrate: int = 115200, dtr: bool | None = None) -> None:
        if not isinstance(url_or_path, str) or not url_or_path:
            raise ValueError("serial port: a device path or pyserial URL is required, got %r" % (url_or_path,))
        self.url = url_or_path
        self.last_error: str | None = None
        self.closed = False
        try:
            ser = serial.serial_for_url(url_or_path, baudrate=baudrate, timeout=0, do_not_open=True)
            # a tty (and spy:// on one) writes non-blocking with 0; the URL handlers
            # (loop://, socket://) misread 0 as "already expired" and are quick anyway
            ser.write_timeout = 0 if isinstance(ser, serial.Serial) else None
            if dtr is not None:
                ser.dtr = dtr  # False keeps an Uno from resetting on open (if the adapter obeys)
            ser.open()
        except (serial.SerialException, OSError, ValueError) as e:
            raise BrakeLinkError("cannot open brake port %s: %s" % (url_or_path, e)) from e
        self._ser = ser
        # the posix Serial retries EAGAIN in a busy loop even with write_timeout=0, so
        # write its non-blocking fd directly (wrappers such as spy:// keep their write)
        self._fd = ser.fd if type(ser) is serial.Serial and isinstance(getattr(ser, "fd", None), int) else None

    def _gone(self, e: BaseException) -> int:
        self.last_error = "%s: %s" % (type(e).__name__, e)
        return ERR_LINK

    def write(self, buf: bytes | bytearray, n: int) -> int:
        """Write ``buf[:n]``; returns the count accepted, ERR_FULL or ERR_LINK."""
        if self.closed:
            return ERR_LINK
        try:
            data = bytes(buf[:n])
            if self._fd is not None:
                return os.write(self._fd, data)
            return self._ser.write(data)
        except BlockingIOError:
            return ERR_FULL
        except serial.SerialTimeoutException:
            return ERR_FULL
        except (serial.SerialException, OSError, AttributeError, TypeError) as e:
            return self._gone(e)

    def readinto(self, buf: bytearray) -> int:
        """Read what is pending (at most len(buf)); 0 when nothing, ERR_LINK when gone."""
        if self.closed:
            return ERR_LINK
        try:
            # nothing waiting: no read, which on a tty would wait for its flush worker
            # (host.ports.can_port.tty_input_probe)
            if not self._ser.in_waiting:
                return 0
            data = self._ser.read(len(buf))
        except (serial.SerialException, OSError, AttributeError, TypeError) as e:
            return self._gone(e)
        k = len(data)
        if k:
            buf[:k] = data
        return k

    def reset_board(self, low_s: float = 0.05) -> bool:
        """Pulse DTR low as the IDE does to reboot an Uno; False if the port cannot."""
        try:
            self._ser.dtr = False
            time.sleep(low_s)
            self._ser.dtr = True
            self._ser.reset_input_buffer()
            return True
        except (serial.SerialException, OSError, AttributeError) as e:
            self.last_error = "%s: %s" % (type(e).__name__, e)
            return False

    def close(self) -> None:
        self.closed = True
        try:
            self._ser.close()
        except (serial.SerialException, OSError):
            pass

    def __enter__(self) -> SerialBytePort:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class RecordingBytePort:
    """Wraps any byte port and records its traffic: ``records`` of (t_us, 'tx'|'rx', bytes).

    ``max_records`` bounds memory; ``dump(path)`` writes one "t_us dir hex" line each.
    ``stream``, an open text file, gets the same line at once (crash-safe recording).
    """

    def __init__(self, port: BytePort, clock: MicrosecondClock | None = None, max_records: int = 100000,
                 stream: IO[str] | None = None) -> None:
        self.port = port
        self.clock = clock or MonotonicClock()
        self.max_records = max_records
        self.records: list[tuple[int, str, bytes]] = []
        self.dropped = 0
        self.stream = stream

    def _record(self, direction: str, data: bytes | bytearray) -> None:
        if self.stream is not None:
            self.stream.write("%d %s %s\n" % (self.clock.ticks_us(), direction, bytes(data).hex()))
        if len(self.records) < self.max_records:
            self.records.append((self.clock.ticks_us(), direction, bytes(data)))
        else:
            self.dropped += 1

    def write(self, buf: bytes | bytearray, n: int) -> int:
        r = self.port.write(buf, n)
        if r > 0:
            self._record("tx", buf[:r])
        return r

    def readinto(self, buf: bytearray) -> int:
        r = self.port.readinto(buf)
        if r > 0:
            self._record("rx", buf[:r])
        return r

    def dump(self, path: str) -> None:
        with atomic_write(path, "w") as f:
            for t, d, data in self.records:
                f.write("%d %s %s\n" % (t, d, data.hex()))


class _Meas:
    brake_engaged = 0
    brake_fault = 0


def connect_brake(url_or_path: str, config: BrakeConfig | None = None, baudrate: int = 115200,
                  dtr: bool | None = None, poll_s: float = 0.001) -> tuple[SerialBytePort, BrakeClient]:
    """Open the brake port and wait for the board to be ready.

    Returns ``(port, client)`` with ``client.ready`` True; raises BrakeLinkError
    (port closed again) when it cannot be opened or the board does not come up within
    ``config.ready_timeout_us``. For the command line / lab runner, not the tick.
    """
    config = config or BrakeConfig()
    port = SerialBytePort(url_or_path, baudrate=baudrate, dtr=dtr)
    client = BrakeClient(port, config)
    if not wait_ready(client, MonotonicClock(), _Meas(), idle=lambda: time.sleep(poll_s)):
        port.close()
        raise BrakeLinkError("brake board on %s not ready: %s%s" % (
            url_or_path, fault_name(client.fault), " (%s)" % port.last_error if port.last_error else ""))
    return port, client
