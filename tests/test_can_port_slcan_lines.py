"""CanBusPort over python-can's real ``slcan`` interface on a pty: a line the adapter
garbles (a non-UTF-8 byte, a short line, bad hex, data shorter than its DLC) is dropped
and counted, ``recv_into`` never raises, and the frames after it still arrive.

Issue 16, defect 2: before the fix one 0xFF byte wedged the receive path for good
(python-can keeps the undecodable line in its buffer) and ``t12\\r`` raised IndexError.
"""

import os
import time
import tty

import can
import pytest

from host.ports.can_port import CanBusPort


@pytest.fixture
def slcan_pty():
    master, slave = os.openpty()
    tty.setraw(slave)
    bus = can.Bus(interface="slcan", channel=os.ttyname(slave), bitrate=1000000, sleep_after_open=0)
    port = CanBusPort(bus)
    try:
        yield master, port
    finally:
        try:
            bus.shutdown()
        except can.CanError:  # the gone-link test closed the port already
            pass
        os.close(master)
        os.close(slave)


def _frames(port, n, timeout_s=1.0):
    """Up to ``n`` frames received through the port as (id, bytes), polling like the loop."""
    got = []
    msg = [0, 0, bytearray(8)]
    deadline = time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < deadline:
        if port.recv_into(msg):
            got.append((msg[0], bytes(msg[2][:msg[1]])))
        else:
            time.sleep(0.001)
    return got


def test_a_non_utf8_byte_costs_one_line_not_the_bus(slcan_pty):
    master, port = slcan_pty
    os.write(master, b"t1811\xff\rt1812ABCD\r")
    assert _frames(port, 1) == [(0x181, b"\xab\xcd")]
    assert port.rx_bad_lines == 1
    # and it keeps receiving afterwards
    os.write(master, b"t701105\r")
    assert _frames(port, 1) == [(0x701, b"\x05")]


@pytest.mark.parametrize("line", [b"t12", b"t", b"T1234", b"r1", b"R12", b"d12", b"D1", b"b1", b"B1",
                                  b"tXYZ1AA", b"t1232AA", b"t123Z", b"T1234567"])
def test_short_or_malformed_lines_are_dropped_and_counted(slcan_pty, line):
    master, port = slcan_pty
    os.write(master, line + b"\rt2810\r")
    assert _frames(port, 1) == [(0x281, b"")]  # never raised; the next frame came through
    assert port.rx_bad_lines == 1


@pytest.mark.parametrize("line", [b"tFFF0", b"t-7F0", b"t8001AA"])
def test_a_standard_id_beyond_11_bits_is_a_bad_line(slcan_pty, line):
    """Regression (issue 28, item 7): python-can parses ``tFFF`` as id 0xFFF and
    ``t-7F`` as -127; the firmware must never see such an id."""
    master, port = slcan_pty
    os.write(master, line + b"\rt2810\r")
    assert _frames(port, 2) == [(0x281, b"")]
    assert port.rx_bad_lines == 1


def test_an_out_of_range_id_from_any_interface_is_dropped():
    bus = can.Bus(interface="virtual", channel="fix28-bad-id", receive_own_messages=True)
    port = CanBusPort(bus)
    try:
        bus.send(can.Message(arbitration_id=0xFFF, data=b"\x01", is_extended_id=False, check=False))
        bus.send(can.Message(arbitration_id=0x181, data=b"\x02", is_extended_id=False))
        assert _frames(port, 2, 0.2) == [(0x181, b"\x02")] and port.rx_bad_lines == 1
    finally:
        bus.shutdown()


def test_bytes_without_a_line_end_do_not_grow_forever(slcan_pty):
    master, port = slcan_pty
    os.write(master, b"7" * 3000)
    msg = [0, 0, bytearray(8)]
    deadline = time.monotonic() + 1.0
    while port.rx_bad_lines == 0 and time.monotonic() < deadline:
        assert not port.recv_into(msg)
    assert port.rx_bad_lines >= 1
    assert len(port.bus._buffer) <= 200
    os.write(master, b"\rt181101\r")
    assert (0x181, b"\x01") in _frames(port, 2)


def test_a_gone_link_is_still_no_frame_with_its_error(slcan_pty):
    master, port = slcan_pty
    port.bus.serialPortOrig.close()  # the adapter unplugged under us
    assert port.recv_into([0, 0, bytearray(8)]) is False
    assert isinstance(port.last_error, can.CanError)
    assert port.rx_bad_lines == 0
