"""python-can Bus -> firmware CAN port (``send(can_id, data, n)`` / ``recv_into(msg)``).

Any python-can interface works (socketcan, pcan, kvaser, slcan, virtual, ...): open it
with ``open_can_port(interface=..., channel=..., bitrate=...)`` or wrap a bus you made.
An optional ``recorder`` (any ``can.Listener``, e.g. ``can.Logger("run.asc")``) gets
every frame sent and received, so a session can be replayed with ``can.LogReader``.
"""

import can

from firmware.ports import ERR_ARG, ERR_FULL, ERR_LINK, OK


_LONGEST_LINE = 1 + 8 + 1 + 2 * 64 + 1


class CanBusPort:
    """Firmware CAN port over a python-can bus. Never raises into the loop.

    ``recv_into`` skips frames the firmware cannot use (error, remote, extended, FD)
    and allows ``reads_per_poll`` empty reads, because some interfaces (slcan) return an empty
    read for an acknowledgement line that sits between two frames.

    A line the interface cannot parse is dropped and counted in ``rx_bad_lines``, and
    reading goes on: python-can's slcan (seen in 4.6.1) raises IndexError out of
    ``recv`` for a short line (``t12``), ValueError for bad hex, and after a non-UTF-8
    byte keeps the undecodable line in its buffer, so that every later read fails on it
    (docs/upstream/python-can-slcan.md). A frame whose data is shorter than its DLC is
    a bad line too.
    """

    def __init__(self, bus, recorder=None, reads_per_poll=2):
        self.bus = bus
        self.recorder = recorder
        self.reads_per_poll = reads_per_poll
        self.rx_skipped = 0
        self.rx_bad_lines = 0
        self.link_errors_in_row = 0  # link failures since the last successful call
        self.last_error = None  # the exception behind the last negative status

    def send(self, can_id, data, n):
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

    def recv_into(self, msg):
        empty = 0
        skipped = 0
        while empty < self.reads_per_poll and skipped < 64:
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
            if n != m.dlc or n > 8:  # a truncated line parsed into a short frame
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

    def _drop_bad_line(self, exc):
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

    def close(self):
        """Shut the bus down and stop the recorder (flushes a log file)."""
        try:
            self.bus.shutdown()
        finally:
            if self.recorder is not None:
                self.recorder.stop()


def _now():
    import time

    return time.time()


def open_can_port(interface, channel, bitrate=1000000, log_path=None, **kwargs):
    """Open a python-can bus from configuration and wrap it as a firmware CAN port.

    ``log_path`` (.asc, .log, .blf, .csv, .trc ...) records the session with
    ``can.Logger``. Extra keyword arguments go to ``can.Bus`` (e.g.
    ``sleep_after_open=0`` for slcan, ``receive_own_messages``).
    """
    bus = can.Bus(interface=interface, channel=channel, bitrate=bitrate, **kwargs)
    recorder = can.Logger(log_path) if log_path else None
    return CanBusPort(bus, recorder=recorder)
