"""Switching the drive's consumer of the PC heartbeat off at an orderly end
(host/drive_supervision.py): what goes on the bus, and what a dead link gives."""

import time

from firmware.clock import MonotonicClock
from firmware.epos2.client import Epos2Client, Epos2Config
from firmware.measurement import Measurement
from firmware.ticks import ticks_add
from host.drive_supervision import disarm_consumer
from tests.support.drive import FakeCanPort

SDO_RX = 0x601
MASTER_HB = 0x77F


def test_a_drive_that_does_not_answer_times_out_with_our_heartbeat_still_going():
    port = FakeCanPort()
    client = Epos2Client(port, Epos2Config(sdo_timeout_us=60000))
    clock = MonotonicClock()
    client._last_master_hb_us = ticks_add(clock.ticks_us(), -10000)  # as commissioning leaves it
    error = disarm_consumer(client, clock, Measurement())
    assert "0x1016:01 = 0" in error and "TIMEOUT" in error
    request = [d for i, d in port.sent if i == SDO_RX][0]
    assert request == bytes([0x23, 0x16, 0x10, 0x01, 0, 0, 0, 0])  # 4-byte expedited write of 0
    # the consumer kept hearing us while the answer was awaited (10 ms heartbeat, 60 ms)
    assert sum(1 for i, _ in port.sent if i == MASTER_HB) >= 5
    assert all(d[:2] == b"\x00\x00" for i, d in port.sent if i == 0x201)  # disable word, zero current


def test_a_dead_link_fails_at_once_and_leaves_the_drive_to_its_consumer():
    client = Epos2Client(FakeCanPort(status=-1), Epos2Config())
    error = disarm_consumer(client, MonotonicClock(), Measurement())
    assert "SEND_FAILED" in error


def test_the_drive_confirms_the_write(drive, node):
    import can

    from host.ports.can_port import CanBusPort

    bus = can.Bus(interface="virtual", channel=drive.channel)
    try:
        node.remote.sdo[0x1016][1].raw = (0x7F << 16) | 50
        client = Epos2Client(CanBusPort(bus), Epos2Config())
        assert disarm_consumer(client, MonotonicClock(), Measurement()) is None
        deadline = time.monotonic() + 1.0  # the emulator's pump thread applies it
        while drive.emu.dictionary.value(0x1016, 1) != 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert drive.emu.dictionary.value(0x1016, 1) == 0
    finally:
        bus.shutdown()
