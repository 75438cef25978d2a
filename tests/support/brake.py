"""The brake board as the tests meet it: the Python emulator behind a pseudo-terminal
(as ``robbit run`` opens it), the frames of a byte stream read back, the brake client
against the emulator in lock-step (virtual time, no threads), and the sketch's AVR
image on simavr in lock-step."""

from __future__ import annotations

from firmware.brake import protocol as P
from firmware.brake.client import BrakeClient, BrakeConfig
from firmware.clock import VirtualClock
from firmware.ticks import ticks_diff
from sim_plant.avr_board import AvrBoard
from sim_plant.brake_emulator import BrakeEmulator, EmulatorBytePort, PtyBrakeEmulator, ServoParams

BOOT_DELAY_US = 50000  # a short boot: the pre-flight's wait for READY stays short
TICK_US = 1000


def pty_brake(boot_delay_us: int = BOOT_DELAY_US) -> PtyBrakeEmulator:
    """The emulated board behind a pty (its ``path``), served by its thread until closed
    (``with`` closes it)."""
    return PtyBrakeEmulator(BrakeEmulator(boot_delay_us=boot_delay_us))


def frames_of(data: bytes, msg_type: int | None = None) -> list[tuple[int, int, bytes]]:
    """(type, seq, payload) of each whole frame in ``data``, of ``msg_type`` only if given."""
    p = P.FrameParser()
    out = []
    for b in data:
        p.push(b)
        while p.next_frame():
            if msg_type is None or p.msg_type == msg_type:
                out.append((p.msg_type, p.seq, bytes(p.payload[:p.length])))
    return out


def frame_types(data: bytes) -> list[int]:
    """The type of each whole frame in ``data``, in order."""
    return [t for t, _, _ in frames_of(data)]


class Meas:
    """Stand-in for firmware.measurement.Measurement: only the two brake fields."""

    brake_engaged = -1
    brake_fault = -1


class TapPort:
    """Test seam around a byte port: records host->board frames, can drop replies."""

    def __init__(self, port) -> None:
        self.port = port
        self.tx = bytearray()
        self.drop_rx = False

    def write(self, buf, n: int) -> int:
        self.tx += bytes(buf[:n])
        return self.port.write(buf, n)

    def readinto(self, buf) -> int:
        n = self.port.readinto(buf)
        return 0 if (self.drop_rx and n > 0) else n

    def sent(self, msg_type: int | None = None) -> list[tuple[int, int]]:
        """(type, seq) of the frames the host wrote, of ``msg_type`` only if given."""
        return [(t, seq) for t, seq, _ in frames_of(self.tx, msg_type)]


class Rig:
    """The brake client on the emulated board in lock-step; ``tick(n)`` is n control
    periods of 1 ms (TICK_US); ``cfg`` goes to BrakeConfig."""

    def __init__(self, servo: ServoParams | None = None, boot_delay_us: int = 300000, start_us: int = 0,
                 **cfg) -> None:
        self.clock = VirtualClock(start_us)
        self.emu = BrakeEmulator(servo or ServoParams(), boot_delay_us=boot_delay_us, start_us=start_us)
        self.port = TapPort(EmulatorBytePort(self.emu))
        self.client = BrakeClient(self.port, BrakeConfig(**cfg))
        self.meas = Meas()
        self.client.begin(self.clock.ticks_us())

    @property
    def now(self) -> int:
        return self.clock.ticks_us()

    def tick(self, n: int = 1) -> None:
        for _ in range(n):
            now = self.clock.advance_us(TICK_US)
            self.emu.advance(now)
            self.client.poll(now, self.meas)

    def until(self, cond, limit_us: int = 2000000) -> int:
        """Ticks until ``cond()``; the us it took (AssertionError past ``limit_us``)."""
        start = self.now
        while not cond():
            if ticks_diff(self.now, start) > limit_us:
                raise AssertionError("condition not met within %d us" % limit_us)
            self.tick()
        return ticks_diff(self.now, start)

    def ready(self) -> Rig:
        self.until(lambda: self.client.ready)
        return self


class Bench:
    """The AVR board (the image ``elf`` on simavr) on the lock-step API, in 100 us
    steps; ``rx`` the bytes it sent, as the host gets them."""

    def __init__(self, elf, boot_delay_us: int = 0) -> None:
        self.board = AvrBoard(image=elf, boot_delay_us=boot_delay_us)
        self.clock = VirtualClock(0)
        self.rx = bytearray()

    def run_us(self, us: int, step: int = 100) -> None:
        for _ in range(max(1, us // step)):
            self.board.advance(self.clock.advance_us(step))
            self.rx += self.board.drain()

    def send(self, data: bytes) -> None:
        self.board.feed(data)

    def frames(self) -> list[tuple[int, int, bytes]]:
        return frames_of(self.rx)

    def close(self) -> None:
        self.board.close()
