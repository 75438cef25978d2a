"""The Python brake twin's timing, as the sketch's AVR image has it (issue 13): every
byte takes its 8N1 line time both ways, replies leave when they are due (plus the
sketch's reply latency), and the 20 ms pulse phase starts at the sketch's setup time.
Without these the twin and the image caught different pulses and their gaits parted
(tests/test_brake_avr_hil.py compares the two runs)."""

import pytest

from firmware.brake import protocol as P
from sim_plant.serial_line import BYTE_NS, SerialLine
from sim_plant.brake_emulator import REPLY_US, SETUP_US, BrakeEmulator
from tests.support.brake import frame_types

PERIOD_US = 20000


def test_byte_time_is_ten_bits_at_115200_baud():
    assert BYTE_NS == 86805  # 10 / 115200 s


def test_a_line_sends_bytes_back_to_back_and_queues_behind_a_busy_line():
    line = SerialLine(1000)
    line.send(0, b"ab")
    line.send(500, b"c")  # the line is busy until 2000 ns: c starts then
    assert line.take(999) == b"" and line.take(1000) == b"a"
    assert line.next_ns() == 2000 and line.take(2999) == b"b" and line.take(3000) == b"c"
    assert line.next_ns() is None
    with pytest.raises(ValueError, match="byte_ns"):
        SerialLine(-1)


def _boot(boot_us=0):
    emu = BrakeEmulator(boot_delay_us=boot_us)
    got = []
    for t in range(100, 5001, 100):
        emu.advance(t)
        d = emu.drain()
        if d:
            got.append((t, d))
    return emu, got


def test_ready_arrives_byte_by_byte_after_setup_and_its_line_time():
    emu, got = _boot()
    data = b"".join(d for _, d in got)
    assert len(data) == P.OVERHEAD + P.LEN_READY and data[2] == P.T_READY
    first_us = (SETUP_US + REPLY_US) + BYTE_NS / 1000.0
    last_us = (SETUP_US + REPLY_US) + 12 * BYTE_NS / 1000.0
    assert first_us <= got[0][0] < first_us + 100  # the first byte, not the whole frame
    assert last_us <= got[-1][0] < last_us + 100
    assert len(got) > 1


def _ack_pulse(send_before_boundary_us):
    """Send an ENGAGE that far before a pulse boundary; returns (pulse the ACK reports,
    the boundary, host time the ACK was complete)."""
    emu, _ = _boot()
    boundary_host = SETUP_US + 10 * PERIOD_US  # the pulse phase starts at setup
    t = boundary_host - send_before_boundary_us
    emu.advance(t)
    emu.feed(P.encode(P.T_ENGAGE, 1, b""))
    rx = bytearray()
    done = None
    while done is None:
        t += 10
        emu.advance(t)
        rx += emu.drain()
        if len(rx) >= P.OVERHEAD + P.LEN_ACK:
            done = t
    assert rx[2] == P.T_ACK
    t_act_board = int.from_bytes(rx[5:9], "little")  # ACK: command type, then its pulse u32
    boundary_board = emu.boot_delay_us + emu.setup_us + 10 * PERIOD_US  # board time counts from the reset
    return t_act_board, boundary_board, done


def test_a_command_catches_a_pulse_only_if_its_last_byte_is_in_before_it():
    # 6 bytes = 0.52 ms on the line: sent 0.6 ms before the boundary it catches it, sent
    # 0.4 ms before it is still on the line and takes the next one (20 ms later)
    t_act, boundary, _ = _ack_pulse(600)
    assert t_act == boundary
    t_act, boundary, _ = _ack_pulse(400)
    assert t_act == boundary + PERIOD_US


def test_the_ack_reaches_the_host_its_reply_latency_and_line_time_after_the_pulse():
    t_act, boundary, done = _ack_pulse(600)
    pulse_host = SETUP_US + 10 * PERIOD_US
    arrive = pulse_host + REPLY_US + 11 * BYTE_NS / 1000.0
    assert arrive <= done < arrive + 10  # at its own time, not at a host tick


def test_garbage_from_the_board_does_not_split_its_frames():
    emu, _ = _boot()
    t = SETUP_US + 10 * PERIOD_US - 600
    emu.advance(t)
    emu.feed(P.encode(P.T_ENGAGE, 1, b""))
    rx = bytearray()
    for _ in range(300):
        t += 100
        emu.advance(t)
        emu.inject_garbage(b"\x00\xff")
        rx += emu.drain()
    assert P.T_ACK in frame_types(rx)  # whole, between the garbage
