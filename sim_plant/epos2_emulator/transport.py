# cython: annotation_typing=False
"""Couplings of an emulated EPOS2 to the world: a python-can bus transport, the
lock-step ``pump`` and the wall-clock ``RealTimeRunner``.

A transport is any object with ``recv_frames()`` (the frames that reached the drive,
as ``(can_id, data)``) and ``send_frame(can_id, data)``.

(``annotation_typing=False``: see dictionary.py.)
"""

from __future__ import annotations

import os
import threading
import time
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sim_plant.epos2_emulator.drive import Epos2Emulator


class BusTransport:
    """The emulator's side of a python-can bus (any interface, e.g. ``virtual``)."""

    def __init__(self, bus: Any) -> None:
        self.bus = bus

    def recv_frames(self) -> list[tuple[int, bytes]]:
        """The standard data frames waiting on the bus, as ``(can_id, data)``."""
        out: list[tuple[int, bytes]] = []
        while True:
            msg = self.bus.recv(timeout=0)
            if msg is None:
                return out
            if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id or msg.is_fd:
                continue
            out.append((msg.arbitration_id, bytes(msg.data)))

    def send_frame(self, can_id: int, data: bytes) -> None:
        """Send one standard data frame."""
        import can

        self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))


def pump(emu: Epos2Emulator, transport: Any, now_s: float) -> None:
    """One lock-step exchange: frames in at ``now_s``, advance, frames out."""
    for can_id, data in transport.recv_frames():
        emu.notify(can_id, data, now_s)
    emu.advance(now_s)
    for _, can_id, data in emu.take_frames():
        transport.send_frame(can_id, data)


class RealTimeRunner:
    """Pumps an emulator from a thread with wall-clock time (for canopen's blocking
    SDO client, the CLI, or real-time HIL). ``with RealTimeRunner(emu, t): ...``"""

    def __init__(self, emu: Epos2Emulator, transport: Any, period_s: float = 2e-4, rt_priority: int = 0) -> None:
        self.emu = emu
        self.transport = transport
        self.period_s = period_s
        # SCHED_FIFO for the pump thread (0: the caller's policy): a controller in the
        # same process that runs real-time would otherwise starve the drive it talks to
        self.rt_priority = rt_priority
        self.error = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="epos2-emulator", daemon=True)
        self._t0 = time.monotonic() - emu.now_s

    def _run(self):
        if self.rt_priority:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rt_priority))
            except (OSError, AttributeError):  # not granted: the pump runs as it was started
                pass
        try:
            while not self._stop.is_set():
                pump(self.emu, self.transport, time.monotonic() - self._t0)
                time.sleep(self.period_s)
        except Exception as exc:  # surfaced by stop()
            self.error = exc

    def start(self) -> RealTimeRunner:
        """Start pumping (a daemon thread); returns self."""
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop pumping; re-raises what the pump thread failed with."""
        self._stop.set()
        self._thread.join(5)
        if self.error is not None:
            raise self.error

    def __enter__(self) -> RealTimeRunner:
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()
