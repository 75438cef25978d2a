"""python-can Bus -> firmware CAN port (``send(can_id, data, n)`` / ``recv_into(msg)``).

Any python-can interface works (socketcan, pcan, kvaser, slcan, virtual, ...): open it
with ``open_can_port(interface=..., channel=..., bitrate=...)`` or wrap a bus you made.
An optional ``recorder`` (any ``can.Listener``, e.g. ``can.Logger("run.asc")``) gets
every frame sent and received, so a session can be replayed with ``can.LogReader``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Literal

import can

from firmware.ports import ERR_ARG, ERR_FULL, ERR_LINK, OK


_LONGEST_LINE = 1 + 8 + 1 + 2 * 64 + 1


def tty_input_probe(bus: can.BusABC) -> Callable[[], bool] | None:
    """``has_input()`` for a bus that reads a tty (python-can's slcan), None otherwise.

    Reading or polling a tty whose line discipline holds nothing waits inside the
    kernel for the tty's flush worker (n_tty_read and n_tty_poll call
    tty_buffer_flush_work), an ordinary-priority kworker: under CPU load that held a
    SCHED_FIFO process for up to 28.6 ms (ftrace, issue 16), in the lab's USB serial
    adapters as on a pty. TIOCINQ (pyserial's ``in_waiting``) does not wait on it, so
    the bus is read only once bytes are there; bytes the worker has not passed on yet
    are read at a later poll instead of in a blocked one."""
    ser = getattr(bus, "serialPortOrig", None)
    if ser is None or not hasattr(type(ser), "in_waiting"):
        return None
    queue = getattr(bus, "_queue", None)  # lines python-can put aside while awaiting a reply

    def has_input() -> bool:
        try:
            return bool(ser.in_waiting) or bool(queue is not None and queue.qsize())
        except Exception:  # a port gone: the read reports it
            return True

    return has_input


class CanBusPort:
    """Firmware CAN port over a python-can bus. Never raises into the loop.

    ``recv_into`` skips frames the firmware cannot use (error, remote, extended, FD).
    Some interfaces (slcan) return an empty read for an acknowledgement line between two
    frames: on a tty (``tty_input_probe``) the drain goes on while bytes are waiting,
    elsewhere it allows ``reads_per_poll`` empty reads.

    A line the interface cannot parse is dropped and counted in ``rx_bad_lines``, and
    reading goes on: python-can's slcan (seen in 4.6.1) raises IndexError out of
    ``recv`` for a short line (``t12``), ValueError for bad hex, and after a non-UTF-8
    byte keeps the undecodable line in its buffer, so that every later read fails on it
    (docs/upstream/python-can-slcan.md). A frame whose data is shorter than its DLC is
    a bad line too, and so is one whose standard id is outside 0..0x7FF: python-can's
    slcan parser takes ``tFFF`` as id 0xFFF and ``t-7F`` as -127 (``int(.., 16)``).
    """

    def __init__(self, bus: can.BusABC, recorder: can.Listener | None = None, reads_per_poll: int = 2,
                 has_input: Callable[[], bool] | Literal["auto"] | None = "auto") -> None:
        """``has_input``: "auto" (tty_input_probe of the bus), a probe, or None (always read)."""
        self.bus = bus
        self.recorder = recorder
        self.reads_per_poll = reads_per_poll
        # False only when no recv could return anything: the bus is not read then
        # (tty_input_probe; "auto": the bus's own, None: always read)
        self.has_input = tty_input_probe(bus) if has_input == "auto" else has_input
        self.rx_skipped = 0
        self.rx_bad_lines = 0
        self.link_errors_in_row = 0  # link failures since the last successful call
        self.last_error: BaseException | None = None  # the exception behind the last negative status

    def send(self, can_id: int, data: bytes | bytearray, n: int) -> int:
        """Send the first ``n`` bytes of ``data`` as a standard frame: OK or a negative
        status of firmware.ports (ERR_ARG, ERR_FULL, ERR_LINK)."""
        if not 0 <= n <= 8 or not 0 <= can_id <= 0x7FF:
            return ERR_ARG
        # a fresh bytearray: the firmware reuses its buffer, python-can keeps this one as is
        # (a slice of the firmware's bytearray already is one)
        chunk = data[:n]
        msg = can.Message(arbitration_id=can_id, data=chunk if type(chunk) is bytearray else bytearray(chunk),
                          is_extended_id=False)
        try:
            self.bus.send(msg, timeout=0)
        except can.CanOperationError as exc:
            self.last_error = exc
            # a full transmit buffer is transient; anything else means the link is gone
            text = ("%s %s" % (exc, exc.__cause__)).lower()
            transient = ("buffer" in text or "full" in text or "timeout" in text or "timed out" in text)
            if transient:
                return ERR_FULL
            self.link_errors_in_row += 1
            return ERR_LINK
        except (can.CanError, OSError, ValueError) as exc:
            self.last_error = exc
            self.link_errors_in_row += 1
            return ERR_LINK
        self.link_errors_in_row = 0
        if self.recorder is not None:
            msg.timestamp = _now()
            msg.is_rx = False
            self.recorder(msg)
        return OK

    def recv_into(self, msg: list[Any]) -> bool:
        """Fill ``msg`` ([can_id, length, bytearray(8)]) with the next usable frame: True,
        or False when none is waiting or the link failed."""
        empty = 0
        skipped = 0
        probe = self.has_input
        # with a probe, an empty read (slcan's acknowledgement line) ends the drain only
        # once no bytes are left: ``reads_per_poll`` empty reads in a row would stop at
        # the acks in front of a backlog, read one tick's worth per tick and never catch
        # up (issue 16: TPDOs 11 ms old); without one, empty reads are all it has
        while skipped < 64 and (probe is not None or empty < self.reads_per_poll):
            if probe is not None and not probe():
                return False
            try:
                m = self.bus.recv(timeout=0)
            except Exception as exc:  # never into the loop (a stop is a BaseException)
                self.last_error = exc
                if not self._drop_bad_line(exc):
                    self.link_errors_in_row += 1
                    return False
                skipped += 1
                continue
            self.link_errors_in_row = 0
            if m is None:
                empty += 1
                if probe is not None:
                    skipped += 1  # bounds the call's work as the other skipped lines do
                pending = getattr(self.bus, "_buffer", None)
                if isinstance(pending, bytearray) and len(pending) > _LONGEST_LINE:
                    # bytes without a line end: no slcan line is this long (``D``, 8 id
                    # digits, the DLC, 64 data bytes in hex); drop them, or they grow forever
                    pending.clear()
                    self.rx_bad_lines += 1
                continue
            if m.is_error_frame or m.is_remote_frame or m.is_extended_id or m.is_fd:
                self.rx_skipped += 1
                skipped += 1
                continue
            n = len(m.data)
            # a truncated line parsed into a short frame, or an id no 11-bit frame has
            if n != m.dlc or n > 8 or not 0 <= m.arbitration_id <= 0x7FF:
                self.rx_bad_lines += 1
                skipped += 1
                continue
            msg[0] = m.arbitration_id
            msg[1] = n
            buf = msg[2]
            buf[:n] = m.data
            if self.recorder is not None:
                if not m.timestamp:
                    m.timestamp = _now()
                m.is_rx = True
                self.recorder(m)
            return True
        return False

    def _drop_bad_line(self, exc: BaseException) -> bool:
        """True when ``exc`` is a line the interface failed to parse (then dropped and
        counted); False when it is the link itself (port gone, bus off)."""
        cause = exc.__cause__ if isinstance(exc, can.CanError) else exc
        if isinstance(cause, UnicodeDecodeError):
            # python-can's slcan leaves the undecodable line in its line buffer and fails
            # on it at every later read: drop that one line (what follows is still
            # unread in the serial port)
            pending = getattr(self.bus, "_buffer", None)
            if isinstance(pending, bytearray):
                pending.clear()
        elif not isinstance(cause, (IndexError, ValueError, KeyError)):
            return False
        self.rx_bad_lines += 1
        return True

    def close(self) -> None:
        """Shut the bus down and stop the recorder (flushes a log file)."""
        try:
            self.bus.shutdown()
        finally:
            if self.recorder is not None:
                self.recorder.stop()


def _now() -> float:
    import time

    return time.time()


def open_can_port(interface: str, channel: str, bitrate: int = 1000000, log_path: str | None = None,
                  **kwargs: Any) -> CanBusPort:
    """Open a python-can bus from configuration and wrap it as a firmware CAN port.

    ``log_path`` (.asc, .log, .blf, .csv, .trc ...) records the session with
    ``can.Logger``. Extra keyword arguments go to ``can.Bus`` (e.g.
    ``sleep_after_open=0`` for slcan, ``receive_own_messages``).
    """
    bus = can.Bus(interface=interface, channel=channel, bitrate=bitrate, **kwargs)
    recorder = can.Logger(log_path) if log_path else None
    return CanBusPort(bus, recorder=recorder)
