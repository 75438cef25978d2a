"""The brake link over a real pseudo-terminal with pyserial, and SerialBytePort itself."""

import time

import pytest

from firmware.brake import codes
from firmware.brake import protocol as P
from firmware.brake.client import BrakeClient, BrakeConfig
from firmware.ports import ERR_LINK
from firmware.ticks import ticks_us
from host.ports.serial_port import BrakeLinkError, RecordingBytePort, SerialBytePort, connect_brake
from tests.support.brake import pty_brake


class Meas:
    brake_engaged = 0
    brake_fault = 0


def run_until(client, meas, cond, limit_s=2.0):
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > limit_s:
            raise AssertionError("not reached within %.1f s" % limit_s)
        client.poll(ticks_us(), meas)
        time.sleep(0.0005)
    return time.monotonic() - t0


@pytest.fixture
def pty():
    with pty_brake(boot_delay_us=80000) as emu:
        yield emu


def test_client_over_pty_engage_release_and_reset_on_open(pty):
    port, client = connect_brake(pty.path, BrakeConfig())
    try:
        assert client.ready and pty.opens == 1 and pty.emu.resets >= 2  # construction + open
        meas = Meas()
        client.command(ticks_us(), True)
        run_until(client, meas, lambda: client.in_place)
        assert meas.brake_engaged == 1 and meas.brake_fault == 0 and pty.emu.block_inserted
        s = pty.emu.servo
        assert client.in_place_board_us - client.ack_board_us == s.engage_travel_deg * s.us_per_deg
        client.command(ticks_us(), False)
        run_until(client, meas, lambda: client.in_place)
        assert meas.brake_engaged == 0 and meas.brake_fault == 0
    finally:
        port.close()
    # opening the device again reboots the board: READY comes again (the emulator
    # notices a close within its poll period; a real Uno sees DTR at once)
    t0 = time.monotonic()
    while pty.host_open and time.monotonic() - t0 < 1.0:
        time.sleep(0.001)
    port2 = SerialBytePort(pty.path)
    try:
        client2 = BrakeClient(port2, BrakeConfig())
        meas = Meas()
        run_until(client2, meas, lambda: client2.ready)
        assert pty.opens == 2 and client2.board_version == 1
    finally:
        port2.close()


def test_vanishing_pty_becomes_err_link_and_link_fault(pty):
    port, client = connect_brake(pty.path, BrakeConfig())
    meas = Meas()
    try:
        pty.vanish()
        buf = bytearray(16)
        assert port.readinto(buf) == ERR_LINK
        assert port.write(b"\xa5", 1) == ERR_LINK
        assert port.last_error
        client.poll(ticks_us(), meas)
        assert meas.brake_fault == codes.FAULT_LINK
    finally:
        port.close()


def test_connect_to_missing_device_is_named_error():
    with pytest.raises(BrakeLinkError, match="cannot open brake port"):
        connect_brake("/dev/does-not-exist-brake")
    with pytest.raises(ValueError):
        SerialBytePort("")


def test_connect_to_silent_port_is_not_ready_error():
    cfg = BrakeConfig(ready_timeout_us=100000, ready_ping_after_us=20000)
    with pytest.raises(BrakeLinkError, match="not ready"):
        connect_brake("loop://", cfg)  # our own PINGs echo back: never a board reply


def test_loop_url_is_non_blocking_and_closed_port_is_err_link():
    port = SerialBytePort("loop://")
    buf = bytearray(8)
    assert port.readinto(buf) == 0  # nothing pending: returns at once
    assert port.write(b"hello", 5) == 5
    assert port.readinto(buf) == 5 and bytes(buf[:5]) == b"hello"
    port.close()
    assert port.readinto(buf) == ERR_LINK and port.write(b"x", 1) == ERR_LINK


def test_spy_url_and_recording_wrapper(pty, tmp_path):
    log = tmp_path / "spy.txt"
    rec = RecordingBytePort(SerialBytePort("spy://%s?file=%s" % (pty.path, log)))
    client = BrakeClient(rec, BrakeConfig())
    meas = Meas()
    run_until(client, meas, lambda: client.ready)
    ping = P.encode(P.T_PING, 7)
    assert rec.write(ping, len(ping)) == len(ping)
    # the board's bytes come in pieces as their line time passes: look at the stream
    beat = bytes([P.START, P.LEN_HEARTBEAT, P.T_HEARTBEAT, 7])
    run_until(client, meas, lambda: client.board_rx_errors == 0
              and beat in b"".join(data for _, d, data in rec.records if d == "rx"))
    assert ("tx", ping) in [(d, data) for _, d, data in rec.records]
    # READY first; its bytes may come in pieces, as their line time passes
    assert rec.records[0][1] == "rx" and b"".join(data for _, d, data in rec.records if d == "rx")[2] == P.T_READY
    out = tmp_path / "brake.log"
    rec.dump(str(out))
    first = out.read_text().split("\n")[0].split()
    assert first[1] == "rx" and bytes.fromhex(first[2]) == rec.records[0][2]
    rec.port.close()
    assert "a5" in log.read_text().lower()  # pyserial's own spy log was written
