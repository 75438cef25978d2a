"""The emulated EPOS2 as the lab's CANopen tools see it: running in real time (its
RealTimeRunner thread) on a python-can ``virtual`` bus, canopen's RemoteNode on that bus,
and a fake CAN port for the firmware client's own tests."""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import os
from collections.abc import Iterator

import can
import canopen

from sim_plant.epos2_emulator import EDS_PATH, BusTransport, EmulatorConfig, Epos2Emulator, RealTimeRunner

_channels = itertools.count()


@dataclasses.dataclass(frozen=True)
class DriveOptions:
    """How a drive is built: the emulator's configuration (its setup, "studio" or
    "factory", among it) and the SCHED_FIFO priority of its pump thread (0: none)."""

    config: EmulatorConfig = dataclasses.field(default_factory=EmulatorConfig)
    rt_priority: int = 0


@dataclasses.dataclass(frozen=True)
class Drive:
    """An emulated EPOS2 running in real time: the virtual CAN ``channel`` to open,
    the emulator ``emu`` (its free flywheel, its dictionary) and its ``setup``."""

    channel: str
    emu: Epos2Emulator
    setup: str


@dataclasses.dataclass(frozen=True)
class CanopenNode:
    """canopen's RemoteNode for node 1 (our EDS) on a drive's bus, and its network."""

    drive: Drive
    remote: canopen.RemoteNode
    network: canopen.Network


@contextlib.contextmanager
def running_drive(options: DriveOptions | None = None) -> Iterator[Drive]:
    """A drive on a channel of its own (unique in this process), pumped every 0.2 ms
    until the block ends; an error of the pump thread is raised when it stops."""
    options = options or DriveOptions()
    channel = "drive-%d-%d" % (os.getpid(), next(_channels))
    bus = can.Bus(interface="virtual", channel=channel)
    emu = Epos2Emulator(config=options.config)
    runner = RealTimeRunner(emu, BusTransport(bus), rt_priority=options.rt_priority).start()
    try:
        yield Drive(channel, emu, options.config.setup)
    finally:
        runner.stop()
        bus.shutdown()


@contextlib.contextmanager
def canopen_node(drive: Drive) -> Iterator[CanopenNode]:
    """canopen connected to ``drive``'s channel, disconnected when the block ends."""
    network = canopen.Network()
    network.NOTIFIER_CYCLE = 0.02  # fast disconnect
    network.connect(interface="virtual", channel=drive.channel)
    try:
        yield CanopenNode(drive, network.add_node(1, EDS_PATH), network)
    finally:
        network.disconnect()


class FakeCanPort:
    """A CAN port (firmware/ports.py) that records what is sent, as (can_id, bytes), and
    hands out the (can_id, data) frames queued in ``rx``; ``send`` returns ``status``."""

    def __init__(self, status: int = 0) -> None:
        self.sent: list[tuple[int, bytes]] = []
        self.rx: list = []
        self.status = status

    def send(self, can_id: int, data, n: int) -> int:
        self.sent.append((can_id, bytes(data[:n])))
        return self.status

    def recv_into(self, msg: list) -> bool:
        if not self.rx:
            return False
        can_id, data = self.rx.pop(0)
        msg[0] = can_id
        msg[1] = len(data)
        msg[2][: len(data)] = data
        return True
