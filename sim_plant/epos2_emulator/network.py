"""The emulated EPOS2's side of canopen: a ``Network`` with no bus (what the library
sends goes to the drive's outbox) and the gate in front of its SDO server."""

from __future__ import annotations

import struct
from collections.abc import Callable

import canopen


class _NoTask:
    """What canopen's PDO maps use of a periodic task (``stop``, ``update``), doing nothing."""

    def stop(self) -> None:
        pass

    def update(self, data: bytes) -> None:
        pass


class LockstepNetwork(canopen.Network):
    """A canopen Network with no bus: sent frames go to ``emit(can_id, data)``."""

    def __init__(self, emit: Callable[[int, bytes], None]) -> None:
        super().__init__(None)
        self._emit = emit

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        self._emit(can_id, bytes(data))

    # canopen types the task as the PeriodicMessageTask it starts on a bus; with no bus
    # there is none, and canopen only calls stop() and update() on what it gets back
    def send_periodic(self, can_id: int, data: bytes, period: float,  # type: ignore[override]
                      remote: bool = False) -> _NoTask:
        return _NoTask()  # the heartbeat is produced by the emulator's Heartbeat part


def serve_sdo_request(node: canopen.LocalNode, emit: Callable[[int, bytes], None], can_id: int, data: bytes,
                      t_s: float) -> None:
    """Hand an 8-byte SDO request to ``node``'s server, answering what canopen's
    server cannot (a segment with no transfer open) as the drive does."""
    server = node.sdo
    if data[0] & 0xE0 in (0x00, 0x60) and server._buffer is None:
        # a segment with no transfer open: canopen's server would fail to build its
        # abort (no index yet); the drive answers "invalid command specifier"
        index = server._index if server._index is not None else 0
        sub = server._subindex if server._subindex is not None else 0
        node_id = node.id
        assert node_id is not None  # the drive's node is made with its id
        emit(0x580 + node_id, struct.pack("<BHBL", 0x80, index, sub, 0x05040001))
        return
    if server._index is None:  # canopen builds every abort from the last index
        server._index = data[1] | (data[2] << 8)
        server._subindex = data[3]
    server.on_request(can_id, data, t_s)
