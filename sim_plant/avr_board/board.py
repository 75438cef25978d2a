"""The brake board as its real AVR image, simulated by simavr, in lock-step.

``AvrBoard`` has the lock-step face of ``sim_plant.brake_emulator.BrakeEmulator``
(``advance``, ``feed``, ``drain``, ``reset``, ``block_inserted``, the fault switches) so
that the harness can put either board in the loop, but nothing of the Python board's
logic runs: the bytes go to the firmware's UART0 inside ``build/avr_board_runner``
(runner.c) at their simulated arrival times, what the firmware writes to UDR0 comes
back with its cycle, and the pulse widths it writes to Timer1 drive ``ServoModel``.

Time: host microseconds (ticks, as the harness's clock) map to AVR cycles at 16 per us
from the moment the bootloader hands over (``boot_delay_us`` after a reset; bytes sent
during boot are lost, as on an Uno). A byte written to UDR0 at cycle c reaches the host
one byte time later.

Long module: the board's lock-step face (time, bytes, fault switches) and the runner's
pipe share one cycle count and its bookkeeping.
"""

from __future__ import annotations

import os
import pathlib
import select
import subprocess
import tempfile
from typing import NoReturn

from firmware.brake import protocol as P
from firmware.ticks import ticks_diff
from sim_plant.avr_board.servo import ServoModel
from sim_plant.brake_emulator import ServoParams

ROOT = pathlib.Path(__file__).resolve().parents[2]
RUNNER = ROOT / "build" / "avr_board_runner"
IMAGE = ROOT / "build" / "arduino_brake" / "arduino_brake.elf"
F_CPU = 16000000
CYCLES_PER_US = F_CPU // 1000000
EM_AVR = 83
AVR5 = 5  # e_flags architecture of the ATmega328P family
REPLY_TIMEOUT_S = 30.0  # one R command; the runner is far faster unless it hangs


class AvrBoardError(RuntimeError):
    """The simulated board cannot run: no runner, a bad image, a crashed simulation."""


def missing_runner() -> str | None:
    """Why the runner cannot be used here (a sentence), or None."""
    if not RUNNER.exists():
        return ("%s is not built (scripts/setup builds it: it needs Debian's simavr libsimavr-dev "
                "libsimavrparts1 libelf-dev)" % RUNNER)
    return None


def check_image(path: str | os.PathLike[str]) -> pathlib.Path:
    """Refuse anything but an AVR ELF for the ATmega328P family, with the reason."""
    path = pathlib.Path(path)
    try:
        head = path.read_bytes()[:52]
    except OSError as e:
        raise AvrBoardError("cannot read the firmware image %s: %s (build it: robbit brake build)"
                            % (path, e.strerror)) from None
    if len(head) < 52 or head[:4] != b"\x7fELF":
        raise AvrBoardError("%s is not an ELF image" % path)
    machine = int.from_bytes(head[18:20], "little")
    if machine != EM_AVR:
        raise AvrBoardError("%s is built for ELF machine %d, not an AVR (%d)" % (path, machine, EM_AVR))
    arch = int.from_bytes(head[36:40], "little") & 0x7F
    if arch != AVR5:
        raise AvrBoardError("%s is built for AVR architecture avr%d; the board is an ATmega328P (avr5): "
                            "build with -mmcu=atmega328p" % (path, arch))
    return path


class _Runner:
    """One simavr process from reset; speaks the line protocol of runner.c."""

    def __init__(self, runner: str | os.PathLike[str], image: str | os.PathLike[str]) -> None:
        # simavr's own messages go to stderr: a file, so that they can never block it
        self._err = tempfile.TemporaryFile()
        try:
            self.proc = subprocess.Popen([str(runner), str(image)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                         stderr=self._err, bufsize=0)
        except OSError as e:
            self._err.close()
            raise AvrBoardError("cannot start %s: %s" % (runner, e.strerror)) from None
        stdin, stdout = self.proc.stdin, self.proc.stdout
        assert stdin is not None and stdout is not None  # both are PIPEs
        self._stdin, self._stdout = stdin, stdout
        self._buf = b""
        self._err_text = ""
        while True:
            line = self._line()
            if line.startswith(b"READY "):
                self.cycles_per_byte = int(line.split()[1])
                break  # simavr prints a "Loaded ..." line of its own before
        self.cycle = 0

    def _line(self) -> bytes:
        while b"\n" not in self._buf:
            r, _, _ = select.select([self._stdout], [], [], REPLY_TIMEOUT_S)
            chunk = os.read(self._stdout.fileno(), 65536) if r else b""
            if not chunk:
                self._failed("no answer" if not r else "it ended")
            self._buf += chunk
        line, self._buf = self._buf.split(b"\n", 1)
        if line.startswith(b"E "):
            self._failed(line[2:].decode("ascii", "replace"))
        return line

    def _failed(self, what: str) -> NoReturn:
        self.close()
        err = self._err_text
        raise AvrBoardError("the simulated brake board failed (%s)%s" % (what, ": " + err if err else ""))

    def send(self, cycle: int, data: bytes) -> None:
        """``data`` into UART0, arriving from ``cycle`` on."""
        self._write(b"I %d %s\n" % (cycle, data.hex().encode()))

    def _write(self, b: bytes) -> None:
        try:
            self._stdin.write(b)
        except (BrokenPipeError, ValueError):
            self._failed("its input closed")

    def run(self, cycle: int) -> tuple[list[tuple[int, int]], list[tuple[int, int, int]]]:
        """Run to ``cycle``; returns (uart bytes [(cycle, byte)], pwm [(cycle, ocr, start)])."""
        self._write(b"R %d\n" % cycle)
        uart: list[tuple[int, int]] = []
        pwm: list[tuple[int, int, int]] = []
        while True:
            line = self._line()
            k = line[:1]
            if k == b"D":
                self.cycle = int(line[2:])
                return uart, pwm
            f = line.split()
            if k == b"O":
                uart.append((int(f[1]), int(f[2], 16)))
            elif k == b"P":
                pwm.append((int(f[1]), int(f[2]), int(f[3])))

    def close(self) -> None:
        """End the simulator (Q, then a kill if it lingers) and keep its error lines."""
        if self.proc.poll() is None:
            try:
                self._stdin.write(b"Q\n")
                self._stdin.close()
            except (BrokenPipeError, ValueError, OSError):
                pass
            try:
                self.proc.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if not self._stdout.closed:
            self._stdout.close()
        if not self._err.closed:
            self._err.seek(0)
            lines = self._err.read().decode("utf-8", "replace").strip().splitlines()
            self._err_text = " / ".join(ln for ln in lines if ln.startswith("avr_board_runner:"))
            self._err.close()


class AvrBoard:
    """The Uno with the real brake image, driven in host microseconds (lock-step API).

    Fault switches as on ``BrakeEmulator``: ``stop_acknowledging()``, ``stall_servo()``
    (the horn stops; the firmware cannot know and still reports IN_PLACE),
    ``inject_garbage(data)``, ``hung`` (nothing reaches the host), ``cut_host_link()``
    (nothing from the host reaches the board, which still sends), ``vanish()``.
    """

    # the sketch's host watchdog (BrakeConfig::host_timeout_us in brake_protocol.h; a
    # test reads it there): engaged and no frame for this long, it releases on its own
    host_timeout_us = 500000

    # the state of one boot, set by reset() (and _boot() once the bootloader is done)
    booting: bool
    _run_t: int  # host us at which the bootloader hands over
    _cycle_at_run: int  # the runner's cycle when cycles_run was last counted
    _in_frame: int | None  # see _frame_byte
    _garbage: bytearray
    ocr_writes: list[int]
    model: ServoModel

    def __init__(self, image: str | os.PathLike[str] = IMAGE, servo: ServoParams | None = None,
                 boot_delay_us: int = 1000000, start_us: int = 0, runner: str | os.PathLike[str] = RUNNER) -> None:
        if not isinstance(boot_delay_us, int) or boot_delay_us < 0:
            raise ValueError("boot_delay_us must be an int >= 0, got %r" % (boot_delay_us,))
        if not pathlib.Path(runner).exists():
            raise AvrBoardError(missing_runner() or "no runner at %s" % runner)
        self.image = check_image(image)
        self.runner_path = runner
        self.servo = servo or ServoParams()
        self.boot_delay_us = boot_delay_us
        self._ticks = start_us
        self.t_us = 0  # unwrapped host time since construction
        self._out = bytearray()  # delivered to the host, not yet drained
        self._flight: list[tuple[int, int]] = []  # (host delivery us, byte) on the wire towards the host
        self._filter = P.FrameParser()
        self.vanished = False
        self.hung = False
        self.never_ack = False
        self.host_silent = False
        self.resets = 0
        self.bytes_lost_in_boot = 0
        self.cycles_run = 0  # simulated cycles over all boots
        self.uart_log: list[tuple[int, int]] = []  # (cycle, byte) of this boot, for measurements
        self.rx_log: list[tuple[int, bytes]] = []  # (cycle, bytes) given to the board's UART in this boot
        self.cycles_per_byte = 0  # one 8N1 byte on the line, from the runner
        self._proc: _Runner | None = None
        self.reset()

    # -- time ------------------------------------------------------------------------

    def _cycle(self, t_us: int) -> int:
        return (t_us - self._run_t) * CYCLES_PER_US

    def advance(self, now_us: int) -> None:
        """Run the board up to host time ``now_us`` (ticks; never backwards)."""
        d = ticks_diff(now_us, self._ticks)
        if d < 0:
            raise ValueError("AvrBoard: time went backwards by %d us" % -d)
        self._ticks = now_us
        self.t_us += d
        if self.booting and self.t_us >= self._run_t:
            self._boot()
        if self._proc is not None and not self.booting:
            target = self._cycle(self.t_us)
            if target > self._proc.cycle:
                uart, pwm = self._proc.run(target)
                self.cycles_run += self._proc.cycle - self._cycle_at_run
                self._cycle_at_run = self._proc.cycle
                self.uart_log.extend(uart)
                cpb = self._proc.cycles_per_byte
                for c, b in uart:
                    self._flight.append((self._run_t + -(-(c + cpb) // CYCLES_PER_US), b))
                for c, ocr, start in pwm:
                    self.ocr_writes.append(c)
                    self.model.pulse(start if start >= 0 else 0, ocr + 1)
        if self._flight:
            k = 0
            while k < len(self._flight) and self._flight[k][0] <= self.t_us:
                k += 1
            if k:
                if not self.hung:
                    for _, b in self._flight[:k]:
                        self._out.append(b)
                        self._frame_byte(b)
                del self._flight[:k]

    def _frame_byte(self, b: int) -> None:
        # where the board's own stream is: between frames (None), at the length byte
        # (-1) or inside a frame (bytes left); injected garbage waits for a boundary
        r = self._in_frame
        if r is None:
            self._in_frame = -1 if b == P.START else None
        elif r == -1:
            self._in_frame = b + P.OVERHEAD - 2
        else:
            self._in_frame = r - 1 if r > 1 else None
        if self._in_frame is None and self._garbage:
            self._out += self._garbage
            self._garbage.clear()

    def _boot(self) -> None:
        self.booting = False
        self._proc = _Runner(self.runner_path, self.image)
        self.cycles_per_byte = self._proc.cycles_per_byte
        self._cycle_at_run = 0

    def feed(self, data: bytes) -> None:
        """Bytes from the host, arriving now (at the last ``advance`` time)."""
        if self.vanished or self.host_silent or not data:
            return
        if self.booting or self._proc is None:
            self.bytes_lost_in_boot += len(data)
            return
        data = bytes(data)
        if self.never_ack:
            data = self._drop_commands(data)
        if data:
            c = self._cycle(self.t_us)
            self.rx_log.append((c, data))
            self._proc.send(c, data)

    def _drop_commands(self, data: bytes) -> bytes:
        # whole frames only: the filter sees the host's stream frame by frame
        kept = bytearray()
        p = self._filter
        for b in data:
            p.push(b)
            while p.next_frame():
                if p.msg_type not in (P.T_ENGAGE, P.T_RELEASE):
                    kept += P.encode(p.msg_type, p.seq, bytes(p.payload[:p.length]))
        return bytes(kept)

    def drain(self) -> bytes:
        """Bytes that have reached the host since the last drain."""
        out = bytes(self._out)
        self._out.clear()
        return out

    # -- reset and faults ------------------------------------------------------------

    def reset(self) -> None:
        """DTR toggle / power-up: the AVR restarts from its reset vector after the boot
        delay; what it had not delivered is lost."""
        self.resets += 1
        if self._proc is not None:
            self._proc.close()
            self._proc = None
        self._run_t = self.t_us + self.boot_delay_us
        self.booting = True
        self._out.clear()
        self._flight = []
        self._in_frame = None
        self._garbage = bytearray()  # injected, waiting for the end of the frame on the line
        self._filter = P.FrameParser()
        self.uart_log = []
        self.rx_log = []
        self.ocr_writes = []  # cycles of the firmware's OCR1A writes in this boot
        self.model = ServoModel(self.servo, CYCLES_PER_US)
        if self.boot_delay_us == 0:
            self._boot()

    def stop_acknowledging(self, on: bool = True) -> None:
        """Fault injection: ENGAGE/RELEASE frames lost before the board (pings pass)."""
        self.never_ack = on

    def resume_acknowledging(self) -> None:
        self.stop_acknowledging(False)

    def cut_host_link(self) -> None:
        """Fault injection: nothing from the host reaches the board any more."""
        self.host_silent = True

    def stall_servo(self) -> None:
        self.model.stall(self._cycle(self.t_us))

    def unstall_servo(self) -> None:
        self.model.unstall(self._cycle(self.t_us))

    def inject_garbage(self, data: bytes) -> None:
        """Garbage on the line between the board's frames (as the Python twin's lands):
        bytes that split a frame would be a corrupted frame, another fault."""
        if self._in_frame is None:
            self._out += bytes(data)
        else:
            self._garbage += bytes(data)

    def vanish(self) -> None:
        self.vanished = True

    def close(self) -> None:
        """End the simulator of this boot, if one runs."""
        if self._proc is not None:
            self._proc.close()
            self._proc = None

    # -- what the plant sees ---------------------------------------------------------

    @property
    def servo_angle_deg(self) -> float:
        return self.model.position_mdeg(self._cycle(self.t_us)) / 1000.0

    @property
    def block_inserted(self) -> bool:
        if self.booting:
            return False
        return self.model.inserted(self._cycle(self.t_us))

    @property
    def release_commanded(self) -> bool:
        """True while the latest pulse width asks for the released angle."""
        return self.model.target == self.servo.released_deg * 1000


class PtyAvrBoard:
    """The image in real time behind a pseudo-terminal (runner.c --pty): ``path`` opens
    like /dev/ttyACM0 (115200 8N1); each open resets the board, which sends READY after
    ``boot_ms`` in its bootloader. ``pulses`` collects (cycle, OCR1A) of the servo writes
    as the runner reports them, ``resets`` counts the opens it saw."""

    def __init__(self, image: str | os.PathLike[str] = IMAGE, runner: str | os.PathLike[str] = RUNNER,
                 boot_ms: int = 200) -> None:
        import threading

        if not pathlib.Path(runner).exists():
            raise AvrBoardError(missing_runner() or "no runner at %s" % runner)
        check_image(image)
        self.proc = subprocess.Popen([str(runner), str(image), "--pty", "--boot-ms", str(int(boot_ms))],
                                     stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        stdin, stdout = self.proc.stdin, self.proc.stdout
        assert stdin is not None and stdout is not None  # both are PIPEs
        self._stdin, self._stdout = stdin, stdout
        self.path: str | None = None
        for line in stdout:
            if line.startswith("PTY "):
                self.path = line.split()[1]
                break
        if self.path is None:
            self.close()
            raise AvrBoardError("the simavr runner gave no pty (exit %s)" % self.proc.poll())
        self.pulses: list[tuple[int, int]] = []
        self.resets = 0
        self._thread = threading.Thread(target=self._read, name="avr-pty-pwm", daemon=True)
        self._thread.start()

    def _read(self) -> None:
        for line in self._stdout:
            f = line.split()
            if f and f[0] == "P":
                self.pulses.append((int(f[1]), int(f[2])))
            elif f and f[0] == "RESET":
                self.resets += 1

    def close(self) -> None:
        """End the runner (EOF on its input, a kill if it lingers)."""
        if self.proc.poll() is None:
            try:
                self._stdin.close()  # EOF ends the runner
                self.proc.wait(timeout=2.0)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()

    def __enter__(self) -> PtyAvrBoard:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
