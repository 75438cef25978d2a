"""A pair of python-can buses joined in-process for lock-step runs.

Like python-can's ``virtual`` interface but without its threads-safe queues, message
copies and timestamp rewriting: a frame sent on one end is appended to the other end's
queue at once and received in order. Everything above ``can.BusABC`` (filters,
``recv``, ``send``, listeners, loggers) is python-can's own.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import can


class LockstepBus(can.BusABC):
    """One end of a lock-step pair; make pairs with ``lockstep_pair``."""

    def __init__(self, channel: str = "lockstep", can_filters: Any = None, **kwargs: Any) -> None:
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)
        self.channel_info = "lockstep %s" % channel
        self._rx = deque()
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
            if self._filters is None or self._matches_filters(msg):
                return msg
        return None

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._rx:
            msg = self._rx.popleft()
            if self.off:
                self._rx.clear()
                return None, False
            return msg, False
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


def lockstep_pair(channel: str = "lockstep") -> tuple[LockstepBus, LockstepBus]:
    """Two LockstepBus ends, each receiving what the other sends."""
    a = LockstepBus(channel)
    b = LockstepBus(channel)
    a.peer, b.peer = b, a
    return a, b
