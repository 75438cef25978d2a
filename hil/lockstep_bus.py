"""A pair of python-can buses joined in-process for lock-step runs.

Like python-can's ``virtual`` interface but without its threads-safe queues, message
copies and timestamp rewriting: a frame sent on one end is appended to the other end's
queue at once and received in order. Everything above ``can.BusABC`` (filters,
``recv``, ``send``, listeners, loggers) is python-can's own.

The lock-step rig moves its frames without python-can messages (issue 29: building
one cost more than the rest of the frame's trip): ``send_raw`` / ``recv_raw`` carry
``(can_id, bytes)`` and ``LockstepCanPort`` is the controller's firmware CAN port on
them. A frame sent one way and read the other becomes what the reader expects: a
python-can message for ``recv``, the id and data for ``recv_raw``.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import can

from firmware.ports import ERR_ARG, ERR_LINK, OK
from host.ports.can_port import CanBusPort


class LockstepBus(can.BusABC):
    """One end of a lock-step pair; make pairs with ``lockstep_pair``."""

    def __init__(self, channel: str = "lockstep", can_filters: Any = None, **kwargs: Any) -> None:
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)
        self.channel_info = "lockstep %s" % channel
        self._rx: deque[Any] = deque()  # can.Message or (can_id, bytes)
        self.peer: LockstepBus | None = None
        self.sent = 0
        self.off = False  # bus-off: sends fail, nothing is heard (fault injection)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Append ``msg`` to the peer's queue (CanOperationError without a peer or bus-off)."""
        if self.peer is None:
            raise can.CanOperationError("lockstep bus %s has no peer" % self.channel_info)
        if self.off:
            raise can.CanOperationError("lockstep bus %s is bus-off" % self.channel_info)
        self.peer._rx.append(msg)
        self.sent += 1

    def send_raw(self, can_id: int, data: bytes) -> None:
        """Send the standard data frame ``(can_id, data)`` without a can.Message
        (``data``: bytes, the bus's from now on). Raises as ``send`` does."""
        peer = self.peer
        if peer is None:
            raise can.CanOperationError("lockstep bus %s has no peer" % self.channel_info)
        if self.off:
            raise can.CanOperationError("lockstep bus %s is bus-off" % self.channel_info)
        peer._rx.append((can_id, data))
        self.sent += 1

    def recv_raw(self) -> tuple[int, bytes | bytearray] | None:
        """The oldest pending frame as ``(can_id, data)``, or None (a python-can message
        sent with ``send`` comes as its id and data; the harness never used its flags)."""
        if self._filters is not None:
            msg = self.recv()
            return None if msg is None else (msg.arbitration_id, msg.data)
        rx = self._rx
        if not rx:
            return None
        if self.off:
            rx.clear()
            return None
        msg = rx.popleft()
        if type(msg) is tuple:
            return msg
        return msg.arbitration_id, msg.data

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The oldest pending frame that passes the filters, or None. Nothing can arrive
        while a lock-step caller waits, so any timeout (even None) ends an empty read.
        (BusABC.recv's timing and logging cost more than the rest of a lock-step frame.)"""
        rx = self._rx
        while rx:
            msg = rx.popleft()
            if self.off:
                rx.clear()
                return None
            if type(msg) is tuple:
                msg = _message(msg)
            if self._filters is None or self._matches_filters(msg):
                return msg
        return None

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._rx:
            msg = self._rx.popleft()
            if self.off:
                self._rx.clear()
                return None, False
            return (_message(msg) if type(msg) is tuple else msg), False
        return None, False

    def take_off(self) -> None:
        """Bus-off (fault injection): sends fail and nothing is heard until ``put_on``."""
        self.off = True

    def put_on(self) -> None:
        """Back on the bus after ``take_off``."""
        self.off = False

    def pending(self) -> int:
        """Frames waiting to be received."""
        return len(self._rx)


def _message(frame: tuple[int, bytes]) -> can.Message:
    """The python-can message of a frame sent with ``send_raw``."""
    return can.Message(arbitration_id=frame[0], data=bytearray(frame[1]), is_extended_id=False)


def lockstep_pair(channel: str = "lockstep") -> tuple[LockstepBus, LockstepBus]:
    """Two LockstepBus ends, each receiving what the other sends."""
    a = LockstepBus(channel)
    b = LockstepBus(channel)
    a.peer, b.peer = b, a
    return a, b


class LockstepCanPort:
    """The firmware CAN port (``send(can_id, data, n)`` / ``recv_into(msg)``) straight on
    a LockstepBus end: frames move as ``(can_id, bytes)``, no can.Message. Statuses and
    counters are those of host.ports.can_port.CanBusPort on that bus (reads_per_poll=1);
    a python-can message someone ``send``s to this end (tests), or a filtered bus, goes
    through a CanBusPort's own rules."""

    def __init__(self, bus: LockstepBus) -> None:
        self.bus = bus
        self.recorder = None
        self.rx_skipped = 0
        self.rx_bad_lines = 0
        self.link_errors_in_row = 0  # link failures since the last successful call
        self.last_error: BaseException | None = None
        self._fallback: CanBusPort | None = None

    def send(self, can_id: int, data: bytes | bytearray, n: int) -> int:
        """Send the first ``n`` bytes of ``data``: OK, ERR_ARG or ERR_LINK (no peer,
        bus-off: CanBusPort's status for those errors)."""
        if not 0 <= n <= 8 or not 0 <= can_id <= 0x7FF:
            return ERR_ARG
        try:
            self.bus.send_raw(can_id, bytes(data[:n]))
        except can.CanOperationError as exc:
            self.last_error = exc
            self.link_errors_in_row += 1
            return ERR_LINK
        self.link_errors_in_row = 0
        return OK

    def recv_into(self, msg: list[Any]) -> bool:
        """Fill ``msg`` ([can_id, length, bytearray(8)]) with the next frame: True, or
        False when none is waiting (bus-off: nothing is heard)."""
        bus = self.bus
        rx = bus._rx
        if bus._filters is not None or (rx and type(rx[0]) is not tuple):
            return self._recv_message(msg)
        self.link_errors_in_row = 0
        if not rx:
            return False
        if bus.off:
            rx.clear()
            return False
        can_id, data = rx.popleft()
        n = len(data)
        msg[0] = can_id
        msg[1] = n
        msg[2][:n] = data
        return True

    def _recv_message(self, msg: list[Any]) -> bool:
        if self._fallback is None:
            self._fallback = CanBusPort(self.bus, reads_per_poll=1, has_input=None)
        fb = self._fallback
        fb.rx_skipped, fb.rx_bad_lines = self.rx_skipped, self.rx_bad_lines
        ok = fb.recv_into(msg)
        self.rx_skipped, self.rx_bad_lines = fb.rx_skipped, fb.rx_bad_lines
        self.link_errors_in_row, self.last_error = fb.link_errors_in_row, fb.last_error or self.last_error
        return ok
