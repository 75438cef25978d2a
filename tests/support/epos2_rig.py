"""The EPOS2 tests' rig: the firmware client and the emulator in lock-step over a
python-can ``virtual`` bus (or slcan on a pty), in virtual time."""

from __future__ import annotations

import itertools
import select

import can

from firmware.clock import VirtualClock
from firmware.epos2.client import DONE, Epos2Client, Epos2Config, commission
from firmware.measurement import Measurement
from host.ports.can_port import CanBusPort
from sim_plant.epos2_emulator import BusTransport, EmulatorConfig, Epos2Emulator, pump

_channels = itertools.count()
START_US = (1 << 30) - 150000  # ticks wrap 150 ms into every run
POWERUP_FAULT = 0x8120  # the EMCY an EPOS2 may raise at power-up (a spurious CAN error)


class Rig:
    """Client + emulator; ``tick(current_mA)`` is one 1 ms control period. ``transport``
    "virtual" or "slcan"; ``with`` closes it."""

    def __init__(self, client_config: Epos2Config | None = None, emu_config: EmulatorConfig | None = None,
                 transport: str = "virtual", recorder=None, shaft=None) -> None:
        self.kind = transport
        if transport == "virtual":
            channel = "epos2-rig-%d" % next(_channels)
            self.client_bus = can.Bus(interface="virtual", channel=channel)
            self.emu_bus = can.Bus(interface="virtual", channel=channel)
            self.transport = BusTransport(self.emu_bus)
        else:
            from sim_plant.slcan_adapter import SlcanAdapter

            self.transport = SlcanAdapter()
            self.client_bus = can.Bus(interface="slcan", channel=self.transport.path, bitrate=1000000, sleep_after_open=0)
            self.emu_bus = None
        self.emu = Epos2Emulator(shaft=shaft, config=emu_config or EmulatorConfig())
        self.port = CanBusPort(self.client_bus, recorder=recorder)
        self.clock = VirtualClock(START_US)
        self.elapsed_us = 0
        self.client = Epos2Client(self.port, client_config or Epos2Config())
        self.meas = Measurement()

    def advance(self, dt_us: int) -> None:
        self.clock.advance_us(dt_us)
        self.elapsed_us += dt_us

    def pump(self) -> None:
        if self.kind == "slcan":
            # a pty delivers through the tty layer a little later: wait for the bytes
            select.select([self.transport._master], [], [], 0.02)
        pump(self.emu, self.transport, self.elapsed_us * 1e-6)
        if self.kind == "slcan":
            select.select([self.client_bus.fileno()], [], [], 0.002)

    def commission(self) -> int:
        """The client's start-up to its end, in 100 us steps: DONE or FAILED."""

        def poll(now_us):
            self.advance(100)
            self.pump()

        return commission(self.client, self.clock, self.meas, poll)

    def tick(self, current_mA: int = 0, dt_us: int = 1000) -> int:
        self.advance(dt_us)
        now = self.clock.ticks_us()
        self.client.read(now, self.meas)
        status = self.client.write(now, current_mA)
        self.pump()
        return status

    def run(self, n: int, current_mA: int = 0) -> None:
        for _ in range(n):
            self.tick(current_mA)

    def close(self) -> None:
        self.port.close()
        if self.emu_bus is not None:
            self.emu_bus.shutdown()
        if self.kind == "slcan":
            self.transport.close()

    def __enter__(self) -> Rig:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def started_rig(**kw) -> Rig:
    """A Rig(**kw) whose client has commissioned the drive (asserted)."""
    rig = Rig(**kw)
    assert rig.commission() == DONE, rig.client.error_text()
    return rig
