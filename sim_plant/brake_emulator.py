"""Emulated Arduino servo brake: the board's protocol behaviour plus a servo model.

``BoardCore`` is the Python twin of ``firmware/arduino_brake/brake_protocol.cpp``
(class BrakeBoard): the same frames for the same inputs at the same board times
(checked by the shared scenario vectors in tests/vectors/brake_frames.json).
``BrakeEmulator`` adds the Uno around it: reset with a boot delay (bytes sent
during boot are lost, READY afterwards), host-time to board-time mapping and fault
injection. Two transports:

- lock-step, no threads: ``feed(bytes)``, ``advance(now_us)``, ``drain() -> bytes``
  (``EmulatorBytePort`` wraps that as a firmware byte port);
- ``PtyBrakeEmulator``: a pseudo-terminal served by a thread; pyserial opens its
  ``path`` like /dev/ttyACM0, and each open of the slave resets the board (DTR).

Servo model (integers, as on the board): the new angle takes effect at the next
pulse (period ``pulse_period_us``); the horn then moves at ``us_per_deg`` (0.19 s
per 60 degrees unloaded -> 3167 us/deg) in a straight line. The block is in the gap
once the horn is ``engage_travel_deg`` or more from the released angle towards the
engaged angle. Positions are in millidegrees (mdeg).

Long module: the board's protocol state machine, its output queue, the servo model and
the pty and in-process ports of one device.
"""

from __future__ import annotations

import logging
import os
import select
import threading
import time
from typing import Any, Iterable

from firmware.brake import protocol as P
from firmware.brake.codes import NAK_BAD_LENGTH, NAK_BAD_VALUE, NAK_BUSY, NAK_STALE, NAK_UNKNOWN_TYPE
from firmware.ports import ERR_LINK
from firmware.ticks import ticks_diff
from sim_plant.serial_line import BYTE_NS, SerialLine

log = logging.getLogger(__name__)

FW_VERSION = 1
_U32 = 0xFFFFFFFF
# The sketch's own timing, measured on its AVR image under simavr (tests/test_brake_avr_hil.py
# checks them): Timer1, the pulse phase, starts SETUP_US after the reset vector (Arduino's
# init(), Serial.begin), and a reply leaves about REPLY_US after it is due (the loop, CRC).
SETUP_US = 402
REPLY_US = 150  # 110 before the RESYNC frame (issue 28.5) lengthened the loop; 150 measured


def seq_is_newer(seq: int, ref: int) -> bool:
    """True when ``seq`` is 1..SEQ_WINDOW ahead of ``ref`` in the cyclic space 1..255
    (or nothing was accepted yet, ``ref`` < 0); 0 is READY's and never new."""
    if seq == 0:
        return False
    if ref < 0:
        return True
    return 1 <= (seq - ref) % 255 <= P.SEQ_WINDOW


def _u32_diff(a: int, b: int) -> int:
    """Signed a - b of two u32 board times (as int32_t(a - b) in C)."""
    d = (a - b) & _U32
    return d - (1 << 32) if d >= (1 << 31) else d


class ServoParams:
    """Brake servo geometry and speed: angles in degrees (0..180), times in us."""

    def __init__(self, released_deg: int = 90, engaged_deg: int = 150, engage_travel_deg: int = 40,
                 us_per_deg: int = 3167, pulse_period_us: int = 20000) -> None:
        for name, v, lo, hi in (("released_deg", released_deg, 0, 180),
                                ("engaged_deg", engaged_deg, 0, 180),
                                ("engage_travel_deg", engage_travel_deg, 1, 180),
                                ("us_per_deg", us_per_deg, 1, 1000000),
                                ("pulse_period_us", pulse_period_us, 1000, 1000000)):
            if not isinstance(v, int) or not lo <= v <= hi:
                raise ValueError("ServoParams.%s must be an int in [%d, %d], got %r" % (name, lo, hi, v))
        if released_deg == engaged_deg or engage_travel_deg > abs(engaged_deg - released_deg):
            raise ValueError("ServoParams: engage_travel_deg %d must be <= |engaged_deg - released_deg| = %d"
                             % (engage_travel_deg, abs(engaged_deg - released_deg)))
        self.released_deg = released_deg
        self.engaged_deg = engaged_deg
        self.engage_travel_deg = engage_travel_deg
        self.us_per_deg = us_per_deg
        self.pulse_period_us = pulse_period_us


class BoardCore:
    """The sketch's logic on u32 board microseconds; output frames accumulate in ``out``."""

    def __init__(self, servo: ServoParams | None = None, fw_version: int = FW_VERSION,
                 host_timeout_us: int = 500000) -> None:
        s = servo or ServoParams()
        self.host_timeout_us = host_timeout_us  # silent host while engaged: release (0: never)
        self.released_deg = s.released_deg
        self.engaged_deg = s.engaged_deg
        self.travel_deg = s.engage_travel_deg
        self._built_in = (s.released_deg, s.engaged_deg, s.engage_travel_deg)  # what RESYNC restores
        self.us_per_deg = s.us_per_deg
        self.period_us = s.pulse_period_us
        self.fw_version = fw_version
        self.out = bytearray()
        self.parser = P.FrameParser()
        self.stalled = False
        self.stale_frames = 0  # frames rejected by the sequence window
        self.drop_commands = False  # fault injection: ENGAGE/RELEASE ignored
        writes: list[tuple[int, int]] = []  # (board_us, angle_deg) as given to Servo.write
        self.servo_writes = writes  # (a compiled extension type: its slots take no annotation)
        self._init_state(0)

    # -- the sketch's entry points ---------------------------------------------------

    def begin(self, now: int) -> None:
        """setup(): servo attached at the released angle, READY sent."""
        self._init_state(now)
        self.servo_writes.append((now, self.released_deg))
        pl = bytearray(P.LEN_READY)
        pl[0] = P.PROTOCOL_VERSION
        pl[1] = self.fw_version
        P.put_u32(pl, 2, now)
        self._emit(P.T_READY, 0, pl)

    def _init_state(self, now: int) -> None:
        self.t_ref = now  # a pulse starts at t_ref + k * period
        self.p0 = self.released_deg * 1000
        self.t0 = now
        self.target = self.p0
        self.commanded = 0
        self.last_seq = -1  # last applied command, for retries (-1: none)
        self.cmd_ref = -1  # the command window: last applied command (-1: none)
        self.ping_seq = -1  # the PING window: last answered PING (-1: none)
        self.last_type = 0
        self.t_act = 0
        self.t_ip = 0
        self.ack_due = False
        self.ip_due = False
        self.ack_sent = False
        self.ip_sent = False
        self.last_rx = now
        self.host_lost = False
        self.parser = P.FrameParser()

    def receive(self, data: Iterable[int], now: int) -> None:
        """Bytes from the host at board time ``now`` [us]; each whole frame is handled."""
        for b in data:
            self.parser.push(b)
            while self.parser.next_frame():
                self._handle(now)

    def update(self, now: int) -> None:
        """loop(): re-base the pulse phase, send ACK / IN_PLACE that are due."""
        elapsed = (now - self.t_ref) & _U32
        if elapsed < (1 << 31):
            self.t_ref = (self.t_ref + (elapsed // self.period_us) * self.period_us) & _U32
        if self.host_timeout_us and _u32_diff(now, self.last_rx) > self.host_timeout_us:
            if self.commanded:
                # the host fell silent (crashed, unplugged): release the flywheel on our own
                self.commanded = 0
                self.host_lost = True
                self.last_seq, self.last_type = -1, 0
                self.ack_due = self.ip_due = self.ack_sent = self.ip_sent = False
                self.servo_writes.append((now, self.released_deg))
                self._start_move(self.released_deg, now)
            # a host that comes back (or a new one) may count from anywhere
            self.cmd_ref = self.ping_seq = -1
        self._flush_due(now)

    def _flush_due(self, now: int) -> None:
        """Send the ACK and then the IN_PLACE that are due at board time ``now`` [us]
        (the sketch's flush_due; its output is bounded, this one is not)."""
        if self.ack_due and _u32_diff(now, self.t_act) >= 0:
            self.ack_due = False
            self.ack_sent = True
            self._emit_time(P.T_ACK, self.last_seq, self.last_type, self.t_act)
        if self.ip_due and self.ack_sent and not self.stalled and _u32_diff(now, self.t_ip) >= 0:
            self.ip_due = False
            self.ip_sent = True
            self._emit_time(P.T_IN_PLACE, self.last_seq, self.last_type, self.t_ip)

    # -- servo model -------------------------------------------------------------------

    def position_mdeg(self, now: int) -> int:
        """The horn's angle at board time ``now`` [us], in millidegrees."""
        if self.stalled:
            return self._stall_pos
        dt = _u32_diff(now, self.t0)
        if dt <= 0:
            return self.p0
        dist = abs(self.target - self.p0)
        moved = min(dt * 1000 // self.us_per_deg, dist)
        return self.p0 + moved if self.target >= self.p0 else self.p0 - moved

    def inserted(self, pos_mdeg: int) -> bool:
        """Whether the block is in the gap with the horn at ``pos_mdeg``."""
        sgn = 1 if self.engaged_deg > self.released_deg else -1
        return (pos_mdeg - self.released_deg * 1000) * sgn >= self.travel_deg * 1000

    def stall(self, now: int) -> None:
        """Fault injection: the horn stops where it is and never reports in place."""
        self._stall_pos = self.position_mdeg(now)
        self.stalled = True

    # -- frames ----------------------------------------------------------------------

    def _emit(self, msg_type: int, seq: int, payload: bytes | bytearray) -> None:
        self.out += P.encode(msg_type, seq, bytes(payload))

    def _emit_time(self, msg_type: int, seq: int, cmd: int, t: int) -> None:
        pl = bytearray(5)
        pl[0] = cmd
        P.put_u32(pl, 1, t)
        self._emit(msg_type, seq, pl)

    def _nak(self, seq: int, reason: int, msg_type: int) -> None:
        self._emit(P.T_NAK, seq, bytes((reason, msg_type)))

    def _start_move(self, angle: int, now: int) -> int:
        """Servo towards ``angle``: the new width goes out with the next pulse."""
        elapsed = (now - self.t_ref) & _U32
        t_act = (self.t_ref + (elapsed // self.period_us + 1) * self.period_us) & _U32
        self.p0, self.t0, self.target = self.position_mdeg(t_act), t_act, angle * 1000
        return t_act

    def _handle(self, now: int) -> None:
        """The frame the parser holds, received at board time ``now`` [us]: answered,
        refused or applied as the sketch's BrakeBoard::handle does."""
        pr = self.parser
        t, seq, n = pr.msg_type, pr.seq, pr.length
        if t not in (P.T_ENGAGE, P.T_RELEASE, P.T_PING, P.T_CONFIG, P.T_RESYNC):
            self._nak(seq, NAK_UNKNOWN_TYPE, t)
        elif n != P.expected_length(t):
            self._nak(seq, NAK_BAD_LENGTH, t)
        elif t == P.T_PING:
            self._answer_ping(seq, now)
        elif t == P.T_RESYNC:
            self._resync(seq, now)
        elif self.drop_commands and t != P.T_CONFIG:
            pass  # fault injection: the command is lost unanswered
        elif seq == self.last_seq and t == self.last_type:
            self._repeat_answers(seq, t, now)
        elif not seq_is_newer(seq, self.cmd_ref):
            self._refuse_stale(seq, t, now)
        else:
            self._apply(seq, t, now)

    def _answer_ping(self, seq: int, now: int) -> None:
        """HEARTBEAT: board time, parser errors, engaged / inserted / moving / host lost."""
        if not seq_is_newer(seq, self.ping_seq):
            self.stale_frames += 1  # replayed or delayed: no answer
            return
        self.ping_seq = seq
        self.last_rx = now
        pl = bytearray(P.LEN_HEARTBEAT)
        P.put_u32(pl, 0, now)
        P.put_u16(pl, 4, min(self.parser.errors, 0xFFFF))
        pl[6] = self._state_bits(now)
        self._emit(P.T_HEARTBEAT, seq, pl)

    def _state_bits(self, now: int) -> int:
        """HEARTBEAT's state byte at board time ``now`` [us]."""
        pos = self.position_mdeg(now)
        state = P.STATE_ENGAGED if self.commanded else 0
        if self.inserted(pos):
            state |= P.STATE_INSERTED
        if pos != self.target:
            state |= P.STATE_MOVING
        if self.host_lost:
            state |= P.STATE_HOST_LOST
        return state

    def _resync(self, seq: int, now: int) -> None:
        """RESYNC, taken in any state: as a reset of the link, the brake released and
        the built-in geometry back (a forged CONFIG undone), both sequence windows
        start over; SYNCED answers with the state and the last command's SEQ before."""
        self.last_rx = now
        before = self.cmd_ref if self.cmd_ref > 0 else 0
        moved = (self.released_deg, self.engaged_deg, self.travel_deg) != self._built_in
        self.released_deg, self.engaged_deg, self.travel_deg = self._built_in
        if self.commanded or moved:
            self.commanded = 0
            self.servo_writes.append((now, self.released_deg))
            self._start_move(self.released_deg, now)
        self.last_seq, self.last_type = -1, 0
        self.ack_due = self.ip_due = self.ack_sent = self.ip_sent = False
        self.cmd_ref = self.ping_seq = -1
        pl = bytearray(P.LEN_SYNCED)
        P.put_u32(pl, 0, now)
        pl[4] = self._state_bits(now)
        pl[5] = before
        self._emit(P.T_SYNCED, seq, pl)

    def _repeat_answers(self, seq: int, t: int, now: int) -> None:
        """A retry of what we already have: repeat the answers, do not re-actuate. As
        the sketch does, the answers are made due again and flushed with what else is
        due now, in one order: ACK, then IN_PLACE (a due IN_PLACE goes out here, before
        any later frame, and not at the next update)."""
        self.last_rx = now
        if self.ack_sent:
            self.ack_due = True
        if self.ip_sent:
            self.ip_due = True
        self._flush_due(now)

    def _refuse_stale(self, seq: int, t: int, now: int) -> None:
        """Replayed, delayed or forged: refused. Releasing is the safe direction, so a
        stale RELEASE still releases (without moving the window or answering ACK)."""
        self.stale_frames += 1
        self._nak(seq, NAK_STALE, t)
        if t == P.T_RELEASE and self.commanded:
            self.commanded = 0
            self.ack_due = self.ip_due = False
            self.servo_writes.append((now, self.released_deg))
            self._start_move(self.released_deg, now)

    def _apply(self, seq: int, t: int, now: int) -> None:
        """A new ENGAGE, RELEASE or CONFIG: the servo's new angle from the next pulse,
        ACK due then, IN_PLACE (not for CONFIG) once the block has crossed the gap's edge."""
        self.last_rx = now
        if t == P.T_CONFIG:
            angle = self._configure(seq, now)
            if angle is None:
                return
        else:
            self.commanded = 1 if t == P.T_ENGAGE else 0
            angle = self.engaged_deg if self.commanded else self.released_deg
        self.last_seq, self.last_type = seq, t
        self.cmd_ref = seq
        self.ack_sent = self.ip_sent = False
        self.host_lost = False
        self.servo_writes.append((now, angle))
        t_act = self._start_move(angle, now)
        self.t_act = t_act
        self.ack_due = True
        self.ip_due = t != P.T_CONFIG
        if self.ip_due:
            self.t_ip = self._in_place_time(t, t_act, self.p0)

    def _configure(self, seq: int, now: int) -> int | None:
        """CONFIG's geometry (released, engaged, travel [deg]) taken while the servo is
        released and still; returns the released angle, or None after a NAK."""
        payload = self.parser.payload
        rel, eng, trav = payload[0], payload[1], payload[2]
        if rel > 180 or eng > 180 or rel == eng or trav == 0 or trav > abs(eng - rel):
            self._nak(seq, NAK_BAD_VALUE, P.T_CONFIG)
            return None
        if self.commanded or self.position_mdeg(now) != self.target:
            self._nak(seq, NAK_BUSY, P.T_CONFIG)
            return None
        self.released_deg, self.engaged_deg, self.travel_deg = rel, eng, trav
        return rel

    def _in_place_time(self, t: int, t_act: int, p_act: int) -> int:
        """Board time [us, u32] at which the horn, leaving ``p_act`` [mdeg] at ``t_act``,
        has the block in the gap (ENGAGE) or out of it (RELEASE)."""
        sgn = 1 if self.engaged_deg > self.released_deg else -1
        into = (p_act - self.released_deg * 1000) * sgn - self.travel_deg * 1000
        if t == P.T_ENGAGE:
            dist = -into if into < 0 else 0
        else:
            dist = into + 1 if into >= 0 else 0
        return (t_act + (dist * self.us_per_deg + 999) // 1000) & _U32


class BrakeEmulator:
    """The Uno with the brake sketch, driven in host microseconds (lock-step API).

    ``boot_delay_us``: time from reset (DTR) to READY; input during boot is lost.
    Fault injection: ``never_ack`` (commands silently dropped, pings answered),
    ``stall_servo()``, ``inject_garbage(data)``, ``hung`` (no answers at all, the
    servo keeps its last pulse), ``host_silent`` (nothing from the host reaches the
    board, which still sends: its host watchdog's case), ``vanish()`` (the port
    reports ERR_LINK).
    """

    def __init__(self, servo: ServoParams | None = None, boot_delay_us: int = 1000000, start_us: int = 0,
                 fw_version: int = FW_VERSION, byte_ns: int = BYTE_NS, setup_us: int = SETUP_US,
                 reply_us: int = REPLY_US) -> None:
        if not isinstance(boot_delay_us, int) or boot_delay_us < 0:
            raise ValueError("boot_delay_us must be an int >= 0, got %r" % (boot_delay_us,))
        for name, v in (("setup_us", setup_us), ("reply_us", reply_us)):
            if not isinstance(v, int) or not 0 <= v <= 100000:
                raise ValueError("%s must be an int in [0, 100000], got %r" % (name, v))
        self.servo = servo or ServoParams()
        self.boot_delay_us = boot_delay_us
        self.setup_us = setup_us
        self.reply_ns = reply_us * 1000
        self.core = BoardCore(self.servo, fw_version)
        self._ticks = start_us
        self.t_us = 0  # unwrapped host time since construction
        self._t_ns = 0  # the board has run to here (unwrapped host ns)
        self._rx = SerialLine(byte_ns)  # host -> board, each byte with its line time
        self._tx = SerialLine(byte_ns)  # board -> host
        self._out = bytearray()  # arrived at the host, not yet drained
        self.vanished = False
        self.hung = False  # fault injection: the sketch hangs (no answers at all)
        self.host_silent = False  # fault injection: the host -> board direction is cut
        self.resets = 0
        self.bytes_lost_in_boot = 0
        self.reset()

    # -- host time -----------------------------------------------------------------

    def _board_us(self, t_us: int) -> int:
        return (t_us - self._reset_t) & _U32

    def advance(self, now_us: int) -> None:
        """Run the board up to host time ``now_us`` (ticks or plain us; never backwards).

        Inside the step the board runs event by event, as the sketch's loop does: each
        byte when its last bit has arrived, each reply at the time it is due (not at
        the host's next tick), and what it sends reaches the host a line time later."""
        d = ticks_diff(now_us, self._ticks)
        if d < 0:
            raise ValueError("BrakeEmulator: time went backwards by %d us" % -d)
        self._ticks = now_us
        end_ns = (self.t_us + d) * 1000
        if self._idle_until(end_ns):
            return
        while True:
            t_rx = self._rx.next_ns()
            t_due = self._due_ns()
            if t_rx is not None and t_rx <= end_ns and (t_due is None or t_rx <= t_due):
                t, b = self._rx.pop()
                self._run_to(t)
                if self.hung:
                    continue
                if self.booting:
                    self.bytes_lost_in_boot += 1
                else:
                    self.core.receive((b,), self._board_us(t // 1000))
                    self._send()
            elif t_due is not None and t_due <= end_ns:
                self._run_to(t_due)
            else:
                break
        self._run_to(end_ns)
        self.t_us += d
        self._out += self._tx.take(end_ns)

    def _idle_until(self, end_ns: int) -> bool:
        """Run to ``end_ns`` [host ns] at once when nothing can happen before it: no byte
        on either line, no ACK or IN_PLACE pending, no host watchdog armed, not booting
        or hung; True then. Skipping the sketch's loop() there changes nothing: its only
        work when idle is re-basing the pulse phase (and forgetting a silent host's
        windows), which the next loop() that runs, before any byte is handled, does to
        the same result as long as the phase is less than 2**30 us behind."""
        c = self.core
        if (self.booting or self.hung or c.ack_due or c.ip_due or (c.host_timeout_us and c.commanded)
                or self._rx.next_ns() is not None or self._tx.next_ns() is not None
                or (self._board_us(end_ns // 1000) - c.t_ref) & _U32 >= 1 << 30):
            return False
        if end_ns > self._t_ns:
            self._t_ns = end_ns
        self.t_us = end_ns // 1000
        return True

    def _due_ns(self) -> int | None:
        """When the board next has something to do on its own (READY, a reply that is
        due, the host watchdog's release), in host ns after now; None if nothing."""
        if self.booting:
            return self._ready_ns
        c = self.core
        now_b = self._board_us(self._t_ns // 1000)
        due = None
        if c.ack_due:
            due = _u32_diff(c.t_act, now_b)
        elif c.ip_due and c.ack_sent and not c.stalled:
            due = _u32_diff(c.t_ip, now_b)
        if c.host_timeout_us and c.commanded:
            lost = _u32_diff((c.last_rx + c.host_timeout_us + 1) & _U32, now_b)
            due = lost if due is None or lost < due else due
        if due is None or due <= 0:
            return None  # (what is due now, the last update has done)
        return (self._t_ns // 1000 + due) * 1000

    def _run_to(self, t_ns: int) -> None:
        # reset() sets booting, called from __init__: mypy cannot order the two
        if self.booting and t_ns >= self._ready_ns:  # type: ignore[has-type]
            self.booting = False
            self.core.begin(self._board_us(self._ready_ns // 1000))
            self._t_ns = self._ready_ns
            self._send()
        if t_ns > self._t_ns:
            self._t_ns = t_ns
        if self.hung:
            self.core.out.clear()
            return
        if not self.booting:
            self.core.update(self._board_us(self._t_ns // 1000))
            self._send()

    def _send(self) -> None:
        if self.core.out:
            if not self.hung:
                self._tx.send(self._t_ns + self.reply_ns, self.core.out)
            self.core.out.clear()

    def feed(self, data: bytes) -> None:
        """Bytes from the host, sent now (at the last ``advance`` time); each reaches
        the board one byte time after the one before."""
        if not self.vanished and not self.host_silent and data:
            self._rx.send(self.t_us * 1000, data)

    def drain(self) -> bytes:
        """Bytes that have reached the host since the last drain."""
        out = bytes(self._out)
        self._out.clear()
        return out

    # -- reset and faults ----------------------------------------------------------

    def reset(self) -> None:
        """DTR toggle / power-up: everything lost, the sketch's setup() after
        ``boot_delay_us`` (the bootloader) and ``setup_us``, READY then.

        What the board had sent but the host had not read dies with it too: a port
        opened just as an earlier boot finished must see one READY, this boot's, and
        not that earlier one followed by a second that looks like a spurious reset."""
        self.resets += 1
        self._reset_t = self.t_us
        self._ready_ns = (self.t_us + self.boot_delay_us + self.setup_us) * 1000
        self.booting = True
        self._rx.clear()
        self._tx.clear()
        self._out.clear()
        self.core.out.clear()
        self._run_to(self.t_us * 1000)

    @property
    def never_ack(self) -> bool:
        return self.core.drop_commands

    @never_ack.setter
    def never_ack(self, value: bool) -> None:
        self.core.drop_commands = bool(value)

    def stop_acknowledging(self) -> None:
        """Fault injection: ENGAGE/RELEASE are dropped unanswered (pings still are)."""
        self.never_ack = True

    def resume_acknowledging(self) -> None:
        self.never_ack = False

    def cut_host_link(self) -> None:
        """Fault injection: nothing from the host reaches the board any more."""
        self.host_silent = True

    def stall_servo(self) -> None:
        self.core.stall(self._board_us(self.t_us))

    def unstall_servo(self) -> None:
        self.core.stalled = False

    def inject_garbage(self, data: bytes) -> None:
        """Garbage from the board's side: it takes its line time, between the board's
        frames (the UART sends whole bytes in order)."""
        self._tx.send(self._t_ns, bytes(data))

    def vanish(self) -> None:
        self.vanished = True

    @property
    def host_timeout_us(self) -> int:
        """The board's host watchdog (us; 0: none)."""
        return self.core.host_timeout_us

    def close(self) -> None:
        """Nothing to release (the AVR board closes its simulator here)."""

    # -- what the plant sees ---------------------------------------------------------

    @property
    def servo_angle_deg(self) -> float:
        return self.core.position_mdeg(self._board_us(self.t_us)) / 1000.0

    @property
    def release_commanded(self) -> bool:
        """True while the servo's target is the released angle."""
        return self.core.target == self.core.released_deg * 1000

    @property
    def block_inserted(self) -> bool:
        """True while the block is in the gap (the plant stops the pins then)."""
        if self.booting:
            return False
        return self.core.inserted(self.core.position_mdeg(self._board_us(self.t_us)))


class EmulatorBytePort:
    """Firmware byte port on a lock-step BrakeEmulator (the in-process pipe)."""

    def __init__(self, emulator: BrakeEmulator) -> None:
        self.emu = emulator
        self._pending = bytearray()

    def write(self, buf: bytes | bytearray | memoryview, n: int) -> int:
        if self.emu.vanished:
            return ERR_LINK
        self.emu.feed(bytes(buf[:n]))
        return n

    def readinto(self, buf: bytearray | memoryview) -> int:
        if self.emu.vanished:
            return ERR_LINK
        if not self._pending and not self.emu._out:
            return 0  # the usual tick: nothing from the board
        self._pending += self.emu.drain()
        k = min(len(buf), len(self._pending))
        buf[:k] = self._pending[:k]
        del self._pending[:k]
        return k


class PtyBrakeEmulator:
    """A BrakeEmulator behind a pseudo-terminal, served by a thread in real time.

    ``path`` is the slave device for pyserial. Opening it resets the board (as DTR
    does on an Uno; a close is noticed within ``tick_s``, so an immediate reopen may be
    missed); ``reset()`` does so explicitly; ``vanish()`` closes the pty, and so does
    the board's own ``vanished`` (the fault, set under the lock): the host's port then
    fails as an unplugged USB device's does. Touch ``emu`` (fault injection,
    ``block_inserted``) only while holding ``lock``; ``block_inserted`` here is the
    board's, as of the thread's latest step, to read without the lock (a plant loop
    must not wait out a board that takes long to step, as simavr may). An exception
    of the board's (a simulator that died) ends the service: the pty closes and
    ``error`` keeps it.
    """

    def __init__(self, emulator: Any = None, tick_s: float = 0.0005) -> None:
        import tty

        self.emu = emulator or BrakeEmulator()
        self.tick_s = tick_s
        self._master, slave = os.openpty()
        tty.setraw(slave)
        self.path = os.ttyname(slave)
        os.close(slave)  # so that the master sees when the host opens / closes it
        os.set_blocking(self._master, False)
        self.lock = threading.Lock()
        self.host_open = False
        self.opens = 0
        self._stop = threading.Event()
        self._closed = False
        self.error: Exception | None = None  # what ended the service early (the board's exception)
        self.block_inserted = False
        self._t0 = time.monotonic_ns()
        self._thread = threading.Thread(target=self._serve_until_gone, name="brake-pty", daemon=True)
        self._thread.start()

    def _now_us(self) -> int:
        return (time.monotonic_ns() - self._t0) // 1000

    def _serve_until_gone(self) -> None:
        try:
            self._serve()
        except Exception as e:  # noqa: BLE001 -- kept for the owner; the host sees the port go
            log.debug("brake pty service ended by the board's error", exc_info=True)
            self.error = e
        finally:
            with self.lock:
                self._close_master()

    def _close_master(self) -> None:
        if not self._closed:
            self._closed = True
            os.close(self._master)

    def _serve(self) -> None:
        while not self._stop.is_set() and not getattr(self.emu, "vanished", False):
            data = b""
            try:
                data = os.read(self._master, 4096)
                is_open = True
            except BlockingIOError:
                is_open = True
            except OSError:  # EIO: no process has the slave open
                is_open = False
            with self.lock:
                now = self._now_us()
                if is_open and not self.host_open:
                    self.opens += 1
                    self.emu.advance(now)
                    self.emu.reset()
                self.host_open = is_open
                if data:
                    self.emu.feed(data)
                self.emu.advance(now)
                out = self.emu.drain()
                self.block_inserted = self.emu.block_inserted
            if out and is_open:
                try:
                    os.write(self._master, out)
                except OSError as e:  # the host closed its end meanwhile: the bytes are lost, as on a USB port
                    log.debug("brake pty: %d bytes to the host lost: %s", len(out), e)
            if is_open:
                select.select([self._master], [], [], self.tick_s)
            else:
                time.sleep(self.tick_s)

    def reset(self) -> None:
        """Reset the board now (as a DTR toggle does)."""
        with self.lock:
            self.emu.advance(self._now_us())
            self.emu.reset()

    def vanish(self) -> None:
        """The board disappears: the pty is closed under the host's feet."""
        self.close()

    def close(self) -> None:
        """Stop the service thread, close the pty and the board (idempotent)."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=2.0)
        with self.lock:
            self._close_master()
        if hasattr(self.emu, "close"):
            self.emu.close()

    def __enter__(self) -> PtyBrakeEmulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
