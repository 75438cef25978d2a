"""The brake board's firmware as built for the Uno, run instruction by instruction.

The image comes from host/brake_build.py (avr-gcc, the Arduino AVR core); simavr runs
it inside build/avr_board_runner (sim_plant/avr_board/). Without the toolchain or the
runner these tests skip with the reason, except under CI=true, where they fail: CI
installs both through scripts/setup.
"""

import json
import os
import pathlib
import shutil
import subprocess

import pytest

from firmware.brake import codes
from firmware.brake import protocol as P
from firmware.brake.client import BrakeClient, BrakeConfig
from firmware.clock import VirtualClock
from host import brake_build
from sim_plant.avr_board import AvrBoard, AvrBoardError
from sim_plant.avr_board.board import CYCLES_PER_US
from sim_plant.brake_emulator import EmulatorBytePort
from tests.support.brake import Bench, frames_of
from tests.support.need import need_avr

ROOT = pathlib.Path(__file__).resolve().parent.parent
VECTORS = json.loads((ROOT / "tests" / "vectors" / "brake_frames.json").read_text())
PERIOD_CYCLES = 20000 * CYCLES_PER_US


# -- the image ------------------------------------------------------------------------

def test_image_builds_within_the_uno_and_hex_is_valid(image):
    assert image.elf.exists() and image.hex.exists()
    assert 0 < image.flash_bytes <= brake_build.FLASH_BYTES_UNO
    assert 0 < image.ram_bytes <= brake_build.RAM_BYTES - 256
    assert "flash %d bytes of 32768" % image.flash_bytes in image.report()
    total = 0
    for line in image.hex.read_text().splitlines():  # Intel HEX: every record checksums to 0
        raw = bytes.fromhex(line[1:])
        assert line[0] == ":" and sum(raw) & 0xFF == 0, line
        if raw[3] == 0:
            total += raw[0]
    assert total == image.flash_bytes  # .text + .data is what avrdude writes


def test_warnings_in_our_sources_are_errors(tmp_path):
    need_avr()
    sk = tmp_path / "arduino_brake"
    shutil.copytree(brake_build.SKETCH_DIR, sk)
    (sk / "extra.cpp").write_text("int unused_here() { int x; return 0; }\n")
    with pytest.raises(brake_build.BrakeBuildError, match="unused variable"):
        brake_build.build(sketch_dir=sk, out_dir=tmp_path / "out")


def test_flash_command_is_avrdude_through_the_bootloader():
    cmd = brake_build.flash_command("/dev/ttyACM0", "/x/arduino_brake.hex")
    assert cmd == ["avrdude", "-p", "atmega328p", "-c", "arduino", "-P", "/dev/ttyACM0", "-b", "115200", "-D",
                   "-U", "flash:w:/x/arduino_brake.hex:i"]


# -- bad input to the runner ---------------------------------------------------------

def test_missing_image_is_a_clear_error(tmp_path):
    need_avr()
    with pytest.raises(AvrBoardError, match="cannot read the firmware image .*robbit brake build"):
        AvrBoard(image=tmp_path / "nope.elf")


def test_image_for_another_machine_or_mcu_is_refused(tmp_path):
    need_avr()
    with pytest.raises(AvrBoardError, match="not an AVR"):
        AvrBoard(image=shutil.which("true") and pathlib.Path(os.path.realpath(shutil.which("true"))))
    (tmp_path / "m.c").write_text("int main(void) { for (;;) {} }\n")
    elf = tmp_path / "mega.elf"
    subprocess.run(["avr-gcc", "-mmcu=atmega2560", "-Os", "-o", str(elf), str(tmp_path / "m.c")], check=True)
    with pytest.raises(AvrBoardError, match="avr6.*ATmega328P"):
        AvrBoard(image=elf)


def test_firmware_that_stops_is_a_named_error(tmp_path):
    need_avr()
    (tmp_path / "s.c").write_text("#include <avr/interrupt.h>\n#include <avr/sleep.h>\n"
                                  "int main(void) { cli(); sleep_enable(); sleep_cpu(); for (;;) {} }\n")
    elf = tmp_path / "stop.elf"
    subprocess.run(["avr-gcc", "-mmcu=atmega328p", "-Os", "-o", str(elf), str(tmp_path / "s.c")], check=True)
    b = AvrBoard(image=elf, boot_delay_us=0)
    with pytest.raises(AvrBoardError, match="firmware stopped"):
        b.advance(1000)
    b.close()


# -- the protocol through the image ----------------------------------------------------

def _scenario_image(v, image, tmp_path_factory):
    c = v["config"]
    if (c["released_deg"], c["engaged_deg"], c["engage_travel_deg"]) == (90, 150, 40):
        return image.elf
    out = tmp_path_factory.mktemp("avr_cfg") / "arduino_brake"
    return brake_build.build(out_dir=out, defines=(
        "BRAKE_RELEASED_DEG=%d" % c["released_deg"], "BRAKE_ENGAGED_DEG=%d" % c["engaged_deg"],
        "BRAKE_ENGAGE_TRAVEL_DEG=%d" % c["engage_travel_deg"])).elf


TIMED = (P.T_ACK, P.T_IN_PLACE)


@pytest.mark.parametrize("v", VECTORS["boards"], ids=lambda v: v["name"])
def test_shared_board_vectors_round_trip_through_the_avr_image(v, image, tmp_path_factory):
    """The same inputs at the same times (from READY) give the same frames as the Python
    board: types, sequence numbers, payloads; ACK / IN_PLACE times (from READY's) exact,
    HEARTBEAT times within the bytes' travel and the loop. A 0 payload byte of
    rx errors or state must match too. Board times wrap at 2**32 as in the vector."""
    if any(st.get("receive_first") for st in v["steps"]):
        pytest.skip("its steps meet a due reply unsent: the image's loop sends it on its own clock first")
    elf = _scenario_image(v, image, tmp_path_factory)
    bench = Bench(elf)
    bench.run_us(2000)
    ready = bench.frames()
    assert [f[0] for f in ready] == [P.T_READY] and ready[0][2][:2] == bytes([1, 2])
    r0 = int.from_bytes(ready[0][2][2:6], "little")
    boot = v["boot_us"]
    # host time since READY by the board's clock (micros() starts a little after reset)
    t_host = bench.clock.now - r0
    for st in v["steps"]:
        rel = (st["t_us"] - boot) & 0xFFFFFFFF
        bench.run_us(rel - t_host) if rel > t_host else None
        t_host = max(t_host, rel)
        bench.send(bytes.fromhex(st["rx_hex"]))
    bench.run_us(100000)
    got = bench.frames()[1:]
    want = frames_of(bytes.fromhex(v["expected_hex"]))[1:]
    bench.close()
    assert [(t, s) for t, s, _ in got] == [(t, s) for t, s, _ in want]
    for (t, s, pg), (_, _, pw) in zip(got, want):
        if t in TIMED:
            assert pg[0] == pw[0]
            dg = (int.from_bytes(pg[1:5], "little") - r0) & 0xFFFFFFFF
            dw = (int.from_bytes(pw[1:5], "little") - boot) & 0xFFFFFFFF
            assert dg == dw, (t, s, dg, dw)
        elif t in (P.T_HEARTBEAT, P.T_SYNCED):  # board_us first, as the frame was handled
            dg = (int.from_bytes(pg[0:4], "little") - r0) & 0xFFFFFFFF
            dw = (int.from_bytes(pw[0:4], "little") - boot) & 0xFFFFFFFF
            assert 0 <= dg - dw <= 2000, (s, dg, dw)
            assert pg[4:] == pw[4:], (s, pg.hex(), pw.hex())
        else:
            assert pg == pw


def test_servo_pulse_widths_and_their_timing_measured_in_cycles(image):
    bench = Bench(image.elf)
    bench.run_us(5000)
    pulses = bench.board.model.pulses
    # 1500 us high: 90 deg, released (written before Timer1 runs; simavr reports it
    # once the timer does)
    assert [w for _, w in pulses] == [3000]
    first = pulses[0][0]
    sent = bench.board._cycle(bench.board.t_us)
    bench.send(P.encode(P.T_ENGAGE, 1))
    bench.run_us(100000)
    bench.send(P.encode(P.T_RELEASE, 2))
    bench.run_us(300000)
    (c1, w1), (c2, w2) = bench.board.model.pulses[1:]
    assert w1 == 4000 and w2 == 3000  # 2000 us: 150 deg = 750 + 1500 * 150 / 180
    assert 0 < c1 - sent <= PERIOD_CYCLES + 10000  # the next period's pulse after the frame's bytes
    assert (c1 - first) % PERIOD_CYCLES == 0 and (c2 - c1) % PERIOD_CYCLES == 0  # Timer1's 20 ms grid
    f = bench.frames()
    acks = [int.from_bytes(p[1:5], "little") for t, _, p in f if t == P.T_ACK]
    # the ACKs carry those pulses' times by the board's micros() (4 us resolution)
    assert abs((acks[1] - acks[0]) - (c2 - c1) // CYCLES_PER_US) <= 8
    assert not bench.board.block_inserted
    bench.close()


def test_burst_of_requests_never_loses_in_place_or_a_refusal(image):
    """Pings back to back for 300 ms with an ENGAGE and a CONFIG (refused: busy) inside:
    heartbeats come back more slowly than pings arrive, the output buffer fills, and the
    ACK, IN_PLACE and NAK that fall due meanwhile must still all arrive."""
    bench = Bench(image.elf)
    bench.run_us(2000)
    burst = bytearray()
    for i in range(1, 501):
        burst += P.encode(P.T_PING, (i - 1) % 255 + 1)
        if i == 30:
            burst += P.encode(P.T_ENGAGE, 7)
        if i == 200:
            burst += P.encode(P.T_CONFIG, 8, bytes([90, 150, 40]))
    bench.send(bytes(burst))
    bench.run_us(700000)
    f = bench.frames()
    kinds = [(t, s) for t, s, _ in f]
    assert (P.T_ACK, 7) in kinds and (P.T_IN_PLACE, 7) in kinds
    assert (P.T_NAK, 8) in kinds and next(p for t, s, p in f if t == P.T_NAK)[0] == codes.NAK_BUSY
    beats = sum(1 for t, _, _ in f if t == P.T_HEARTBEAT)
    assert beats < 500  # the buffer really was full: heartbeats were dropped
    bench.close()


def test_board_watchdog_releases_when_the_host_falls_silent(image):
    bench = Bench(image.elf)
    bench.run_us(2000)
    bench.send(P.encode(P.T_ENGAGE, 1))
    bench.run_us(300000)
    assert bench.board.block_inserted
    bench.run_us(400000)  # 700 ms without a frame
    assert bench.board.release_commanded and not bench.board.block_inserted
    bench.send(P.encode(P.T_PING, 1))
    bench.run_us(5000)
    beat = [p for t, _, p in bench.frames() if t == P.T_HEARTBEAT][-1]
    assert beat[6] & P.STATE_HOST_LOST and not beat[6] & P.STATE_ENGAGED
    bench.close()


def test_client_against_the_avr_image_engages_releases_and_catches_a_forged_engage(image):
    clock = VirtualClock(0)
    board = AvrBoard(image=image.elf, boot_delay_us=300000)
    client = BrakeClient(EmulatorBytePort(board), BrakeConfig())

    class M:
        brake_engaged = brake_fault = 0

    m = M()
    client.begin(clock.now)

    def run(ms):
        for _ in range(ms):
            now = clock.advance_us(1000)
            board.advance(now)
            client.poll(now, m)

    run(400)
    assert client.ready and client.board_version == 2
    client.command(clock.now, True)
    run(250)
    assert client.in_place and m.brake_engaged == 1 and board.block_inserted
    client.command(clock.now, False)
    run(300)
    assert client.in_place and m.brake_engaged == 0 and not board.block_inserted
    board.feed(P.encode(P.T_ENGAGE, 2))  # a replay of the first ENGAGE: refused
    run(150)
    assert m.brake_fault == 0 and not board.block_inserted
    board.feed(P.encode(P.T_ENGAGE, 40))  # forged, ahead of the window: the heartbeat shows it
    run(150)
    assert m.brake_fault == codes.FAULT_DESYNC
    client.safe(clock.now)
    run(300)
    assert board.release_commanded and not board.block_inserted
    board.close()


def test_client_over_a_pty_against_the_image_in_real_time(image):
    """runner.c --pty: the image paced to the wall clock behind a pseudo-terminal, opened
    by pyserial exactly as the Uno's USB serial port (generous bounds: a loaded host)."""
    import time

    from firmware.clock import MonotonicClock
    from host.ports.serial_port import connect_brake
    from sim_plant.avr_board import PtyAvrBoard

    with PtyAvrBoard(image=image.elf) as board:
        # the board's timing is the simulator's: on a loaded host it runs slower than the
        # wall clock, so the deadlines here are wide; the lock-step tests check timing
        port, client = connect_brake(board.path, BrakeConfig(ack_timeout_us=500000, engage_deadline_us=2000000,
                                                             release_deadline_us=2000000,
                                                             heartbeat_timeout_us=2000000))
        try:
            assert client.ready and client.board_version == 2  # READY after the reset the open caused
            assert board.resets == 1
            clock = MonotonicClock()

            class M:
                brake_engaged = brake_fault = 0

            m = M()
            for engage in (True, False):
                client.command(clock.ticks_us(), engage)
                t0 = time.monotonic()
                while not client.in_place and time.monotonic() - t0 < 3.0:
                    client.poll(clock.ticks_us(), m)
                    time.sleep(0.001)
                assert client.in_place and m.brake_fault == 0 and m.brake_engaged == int(engage)
            deadline = time.monotonic() + 2.0
            while len(board.pulses) < 3 and time.monotonic() < deadline:
                time.sleep(0.01)
            assert [w for _, w in board.pulses][-3:] == [2999, 3999, 2999]  # OCR1A: 1500, 2000, 1500 us
        finally:
            port.close()
