"""Firmware client of the Arduino servo brake on a byte port.

Per tick the loop calls ``poll(now_us, meas)`` (read and parse pending bytes, run the
timers, fill ``meas.brake_engaged`` / ``meas.brake_fault``) and, when the controller
wants the brake in another state, ``command(now_us, engage)``. Both are
allocation-free and bounded: one ``readinto`` of at most RX_CHUNK bytes per poll.

Timing rules (all via ``ticks_diff``, all in BrakeConfig):
- an ENGAGE/RELEASE is sent once per change; without ACK within ``ack_timeout_us``
  it is re-sent with the same sequence number (the board de-duplicates) up to
  ``max_retries`` times, then FAULT_NO_ACK;
- IN_PLACE must arrive within ``engage_deadline_us`` / ``release_deadline_us`` of
  the first send, else FAULT_DEADLINE ("missed brake deadline");
- a PING goes out every ``heartbeat_period_us``; no valid frame from the board for
  ``heartbeat_timeout_us`` is FAULT_HEARTBEAT;
- before READY (or a heartbeat reply) nothing is commanded; no sign of the board
  within ``ready_timeout_us`` of ``begin`` is FAULT_NOT_READY;
- every HEARTBEAT that answers a PING sent while no command was in flight carries the
  board's commanded state: one that differs from what the board acknowledged is
  FAULT_DESYNC (a replayed or forged ENGAGE, a release the host never asked for);
- replies are taken only inside the sequence window: ACK / IN_PLACE / NAK of the
  command in flight, HEARTBEATs of the last PING_WINDOW pings; the rest is counted in
  ``seq_errors`` and refreshes nothing. One exception, for the speed hold's servo
  travel: the IN_PLACE of an ENGAGE that a RELEASE superseded, arriving before that
  RELEASE's ACK (the board sent it before it saw the RELEASE), counts in
  ``engage_in_count`` and refreshes nothing else.
The first fault is kept (sticky) until ``clear_fault``; commands are still sent
best-effort while faulted so that the safe state can release the brake.
``clear_fault`` resynchronises the link: a RESYNC (re-sent like a command, SYNCED
within ``ack_timeout_us``) makes the board release, take its built-in geometry back
and start its sequence windows over, so that a forged frame that moved the board's
window ahead cannot refuse our commands for good; the wanted command then goes out
anew. A board without RESYNC (NAK unknown type) gets the old re-send of the command.

Long module: one link's state machine (commands, pings, resync and their timers) and
its configuration, which split apart would share every field.
"""

from firmware.brake import codes
from firmware.brake import protocol as P
from firmware.compat import const
from firmware.ports import ERR_LINK
from firmware.ticks import ticks_diff

RX_CHUNK = const(64)  # bytes read per poll: > 5 ms of 115200 baud
PING_WINDOW = const(8)  # heartbeats of this many latest pings count (> timeout / period)


class BrakeConfig:
    """Timeouts of the brake link, microseconds; retries as a count."""

    def __init__(
        self,
        ack_timeout_us=40000,
        max_retries=2,
        engage_deadline_us=200000,
        release_deadline_us=300000,
        heartbeat_period_us=100000,
        heartbeat_timeout_us=500000,
        ready_timeout_us=4000000,
        ready_ping_after_us=2000000,
    ):
        self.ack_timeout_us = _positive("ack_timeout_us", ack_timeout_us)
        self.max_retries = _non_negative("max_retries", max_retries)
        self.engage_deadline_us = _positive("engage_deadline_us", engage_deadline_us)
        self.release_deadline_us = _positive("release_deadline_us", release_deadline_us)
        self.heartbeat_period_us = _positive("heartbeat_period_us", heartbeat_period_us)
        self.heartbeat_timeout_us = _positive("heartbeat_timeout_us", heartbeat_timeout_us)
        self.ready_timeout_us = _positive("ready_timeout_us", ready_timeout_us)
        # a board that was not reset (DTR held) never sends READY: ping it, but only
        # after the bootloader window so that our bytes do not confuse the bootloader
        self.ready_ping_after_us = _non_negative("ready_ping_after_us", ready_ping_after_us)
        longest = 1 << 28  # ticks_diff is only valid below 2**29
        for name in ("ack_timeout_us", "engage_deadline_us", "release_deadline_us",
                     "heartbeat_period_us", "heartbeat_timeout_us", "ready_timeout_us"):
            if getattr(self, name) > longest:
                raise ValueError("BrakeConfig.%s too long: %d us > %d us" % (name, getattr(self, name), longest))


def _positive(name, value):
    if not isinstance(value, int) or value <= 0:
        raise ValueError("BrakeConfig.%s must be a positive int, got %r" % (name, value))
    return value


def _non_negative(name, value):
    if not isinstance(value, int) or value < 0:
        raise ValueError("BrakeConfig.%s must be an int >= 0, got %r" % (name, value))
    return value


class BrakeClient:
    """Engage/release the servo brake over ``port`` with acknowledgement and timeouts.

    Public state (read-only for callers): ``ready``, ``fault`` (codes.FAULT_*),
    ``engaged`` (0/1 as acknowledged by the board), ``in_place`` (1 once the board
    reported the block where the last command wants it), ``engage_in_count`` (ENGAGE
    IN_PLACE reports taken, modulo 256: one per engagement, also one that arrives late,
    after the RELEASE went out), ``retries`` (total re-sends),
    ``seq_errors`` (replies with an unexpected sequence number or type),
    ``bad_replies`` (good CRC but wrong length or a type the board never sends), ``naks``,
    ``board_rx_errors`` (from the last heartbeat), ``board_version``,
    ``ack_board_us`` / ``in_place_board_us`` (board times, modulo 2**30, of the last
    actuation and in-place), ``parser`` (its counters: crc_errors, skipped_bytes ...).
    """

    def __init__(self, port, config):
        self.port = port
        self.config = config
        self.parser = P.FrameParser()
        self._rx = bytearray(RX_CHUNK)
        self._tx = bytearray(P.MAX_FRAME)
        self._seq = 0  # commands' sequence space
        self._ping_seq = 0  # pings' own space (0: none sent yet)
        self._ping_expect = -1  # board state bit0 the last ping must report (-1: no check)
        self._safe_sent = False  # safe() has started a RELEASE since the last command
        self._started = False
        self._begin_us = 0
        self._last_rx_us = 0
        self._last_ping_us = 0
        self._pinged = False
        self._sync_seq = 0  # RESYNC's own space
        self._syncing = False  # a RESYNC waits for its SYNCED: no command goes out
        self._sync_sent_us = 0
        self._sync_attempts = 0
        # the one command transaction in flight (or the last one)
        self._cmd_type = 0  # 0: none yet, else T_ENGAGE / T_RELEASE
        self._cmd_seq = 0
        self._cmd_first_us = 0
        self._cmd_sent_us = 0
        self._cmd_attempts = 0
        self._cmd_acked = False
        self._want = -1  # -1: the controller has not asked for anything yet
        self._late_seq = 0  # a superseded ENGAGE whose IN_PLACE may still come (0: none)
        self.ready = False
        self.fault = codes.FAULT_NONE
        self.engaged = 0
        self.in_place = 0
        self.engage_in_count = 0
        self.retries = 0
        self.seq_errors = 0
        self.bad_replies = 0
        self.naks = 0
        self.last_nak_reason = 0
        self.board_rx_errors = 0
        self.board_state = 0
        self.board_version = 0
        self.ack_board_us = 0
        self.in_place_board_us = 0
        self.resyncs = 0  # SYNCED answers taken

    # -- public API -----------------------------------------------------------------

    def begin(self, now_us):
        """Start the ready timeout now (e.g. right after opening the port)."""
        self._started = True
        self._begin_us = now_us
        self._last_rx_us = now_us
        self._last_ping_us = now_us
        self._pinged = False

    def command(self, now_us, engage):
        """Ask for the brake engaged (truthy) or released; sends only on change."""
        want = 1 if engage else 0
        if want == self._want:
            return
        self._want = want
        self._safe_sent = False
        if self.ready and not self._syncing:
            self._start_command(now_us)

    def safe(self, now_us):
        """The brake's safe state: released. Always commands it, whatever the client
        believes: a new RELEASE goes out on the first call after a command or a state
        mismatch; later calls (every tick in FAULT) let that one's retries run."""
        self._want = 0
        if self._safe_sent and self._cmd_type == P.T_RELEASE:
            return
        self._safe_sent = True
        if self.ready and not self._syncing:  # (a RESYNC releases by itself)
            self._start_command(now_us)

    def poll(self, now_us, meas):
        """Read pending bytes, handle replies and timers, update ``meas`` in place."""
        if not self._started:
            self.begin(now_us)
        n = self.port.readinto(self._rx)
        if n < 0:
            self._set_fault(codes.FAULT_LINK)  # any negative status: the link is gone
        else:
            parser = self.parser
            rx = self._rx
            i = 0
            while i < n:
                parser.push(rx[i])
                while parser.next_frame():
                    self._handle(now_us)
                i += 1
        self._timers(now_us)
        meas.brake_engaged = self.engaged
        meas.brake_in_place = self.in_place
        meas.brake_engage_in_count = self.engage_in_count
        meas.brake_fault = self.fault

    def clear_fault(self, now_us):
        """Forget the fault and restart the link timers. The board's state is unknown:
        once ready, the link is resynchronised (RESYNC), then the wanted command is sent."""
        self.fault = codes.FAULT_NONE
        self._last_rx_us = now_us
        self._last_ping_us = now_us
        if self.ready:
            self._sync_seq = self._sync_seq + 1 if self._sync_seq < 255 else 1
            self._syncing = True
            self._sync_attempts = 0
            self._ping_expect = -1
            self._late_seq = 0  # the board starts its windows over: nothing late counts
            self._send_resync(now_us)

    def fault_name(self):
        return codes.fault_name(self.fault)

    # -- internals ------------------------------------------------------------------

    def _set_fault(self, code):
        if self.fault == codes.FAULT_NONE:
            self.fault = code

    def _next_seq(self):
        # 0 is reserved for READY. Commands count in their own space, one step per new
        # command, so each is always just ahead of the board's window; a retry keeps it
        self._seq = self._seq + 1 if self._seq < 255 else 1
        return self._seq

    def _ping(self, now_us):
        self._last_ping_us = now_us
        self._ping_seq = self._ping_seq + 1 if self._ping_seq < 255 else 1
        # what this ping's heartbeat must report: the acknowledged state once no command
        # is in flight (a later command clears it: it may overtake the ping)
        if self._cmd_type == 0:
            self._ping_expect = 0
        elif self._cmd_acked:
            self._ping_expect = 1 if self._cmd_type == P.T_ENGAGE else 0
        else:
            self._ping_expect = -1
        self._write(P.T_PING, self._ping_seq)

    def _write(self, msg_type, seq):
        n = P.encode_into(self._tx, msg_type, seq, None, 0)
        r = self.port.write(self._tx, n)
        if r == ERR_LINK:
            self._set_fault(codes.FAULT_LINK)
        # a full queue or short write loses the frame: the ack timeout re-sends it

    def _start_command(self, now_us):
        # a PING still on its way may be overtaken by this command (a reordering link):
        # its heartbeat could carry the new state, so it is checked against nothing
        self._ping_expect = -1
        # an acknowledged ENGAGE superseded before its IN_PLACE: the board may have sent
        # it already (after a RESYNC or a reboot nothing is acknowledged: none counts)
        late = self._cmd_type == P.T_ENGAGE and self._cmd_acked and not self.in_place
        self._late_seq = self._cmd_seq if late else 0
        self._cmd_type = P.T_ENGAGE if self._want else P.T_RELEASE
        self._cmd_seq = self._next_seq()
        self._cmd_first_us = now_us
        self._cmd_attempts = 0
        self._cmd_acked = False
        self.in_place = 0
        self._send_command(now_us, False)

    def _send_resync(self, now_us):
        self._sync_attempts += 1
        self._sync_sent_us = now_us
        self._write(P.T_RESYNC, self._sync_seq)

    def _synced(self, now_us, pl):
        """SYNCED: the board is released with new windows; the wanted command anew."""
        self._syncing = False
        self.resyncs += 1
        self.board_state = pl[4]
        self.engaged = 1 if pl[4] & P.STATE_ENGAGED else 0
        self._cmd_acked = False
        if self._want >= 0:
            self._start_command(now_us)

    def _no_resync(self, now_us):
        """A board without RESYNC refused it: re-send the command in flight as before
        (same sequence number: the board de-duplicates if it already has it)."""
        self._syncing = False
        if self._cmd_type and not self.in_place:
            self._cmd_first_us = now_us
            self._cmd_attempts = 0
            self._cmd_acked = False
            self._send_command(now_us, True)
        elif self._want >= 0 and self._cmd_type == 0:
            self._start_command(now_us)

    def _send_command(self, now_us, retry):
        if retry:
            self.retries += 1
        self._cmd_attempts += 1
        self._cmd_sent_us = now_us
        self._write(self._cmd_type, self._cmd_seq)

    def _on_ready_sign(self, now_us):
        self.ready = True
        if self._want >= 0:
            self._start_command(now_us)

    def _handle(self, now_us):
        """Act on the complete frame in the parser, received at ``now_us`` (ticks, µs).
        A frame of the wrong length, or of a host->board type, is a bad reply; one that
        answers nothing of ours is a sequence error and does not count as heard from
        the board (the last-received time stays as it was)."""
        parser = self.parser
        t = parser.msg_type
        if parser.length != P.expected_length(t):
            self.bad_replies += 1
            return
        last_rx = self._last_rx_us
        self._last_rx_us = now_us
        pl = parser.payload
        if t == P.T_READY:
            ok = self._on_ready_frame(now_us, pl)
        elif t == P.T_HEARTBEAT:
            ok = self._on_heartbeat(now_us, pl)
        elif t == P.T_ACK or t == P.T_IN_PLACE:
            ok = self._on_command_reply(t, pl)
        elif t == P.T_SYNCED:
            ok = self._on_synced_frame(now_us, pl)
        elif t == P.T_NAK:
            ok = self._on_nak(now_us, pl)
        else:
            self.bad_replies += 1  # a host->board type echoed back: not for us
            ok = True
        if not ok:
            self._last_rx_us = last_rx

    def _on_ready_frame(self, now_us, pl):
        """READY (payload ``pl``, at ``now_us`` ticks µs): the board's first sign, or,
        once ready, its reboot (a fault). Returns True (always accepted)."""
        self.board_version = pl[1]
        if self.ready:
            # the board rebooted behind our back: it is released and knows nothing
            self.engaged = 0
            self.in_place = 0
            self._cmd_acked = False
            self._set_fault(codes.FAULT_BOARD_RESET)
        else:
            self._on_ready_sign(now_us)
        return True

    def _on_heartbeat(self, now_us, pl):
        """HEARTBEAT (payload ``pl``, at ``now_us`` ticks µs) answering one of our
        pings: the board's error count and state; a state other than the one it
        acknowledged is a DESYNC fault. Returns False (a sequence error) when it
        answers no ping of ours."""
        parser = self.parser
        if self._ping_seq == 0 or P.seq_ahead(self._ping_seq, parser.seq) >= PING_WINDOW:
            self.seq_errors += 1  # answers no ping of ours: replayed or foreign
            return False
        self.board_rx_errors = P.get_u16(pl, 4)
        self.board_state = pl[6]
        if not self.ready:
            self._on_ready_sign(now_us)
        elif parser.seq == self._ping_seq and self._ping_expect >= 0:
            if (pl[6] & P.STATE_ENGAGED) != self._ping_expect:
                # the board holds another state than it acknowledged: fault, and
                # let the next safe() command the release again
                self._set_fault(codes.FAULT_DESYNC)
                self._safe_sent = False
            self._ping_expect = -1
        return True

    def _on_command_reply(self, t, pl):
        """ACK or IN_PLACE (type ``t``, payload ``pl``) to the command in flight: the
        command's state and the board's times (µs, board clock). Returns False (a
        sequence error) when it answers no command in flight."""
        if self.parser.seq != self._cmd_seq or pl[0] != self._cmd_type or self._cmd_type == 0:
            if not self._late_in_place(t, pl):
                self.seq_errors += 1  # stale (superseded) or foreign reply
            return False
        if not self._cmd_acked:
            self._cmd_acked = True
            self.engaged = 1 if self._cmd_type == P.T_ENGAGE else 0
            if t == P.T_ACK:
                self.ack_board_us = P.get_u30(pl, 1)
        if t == P.T_IN_PLACE:
            if not self.in_place and self._cmd_type == P.T_ENGAGE:
                self.engage_in_count = (self.engage_in_count + 1) & 0xFF
            self.in_place = 1
            self.in_place_board_us = P.get_u30(pl, 1)
        return True

    def _late_in_place(self, t, pl):
        """IN_PLACE (type ``t``, payload ``pl``) of the ENGAGE that the RELEASE in flight
        superseded, before that RELEASE's ACK: the board had the block in the gap before
        it saw the RELEASE. Counted in ``engage_in_count`` (the speed hold learns the
        servo travel from it, ``firmware/speed_hold.py``), once; True if taken. It
        answers no command in flight: the link's liveness is not refreshed by it."""
        if (t != P.T_IN_PLACE or self._late_seq == 0 or self.parser.seq != self._late_seq
                or pl[0] != P.T_ENGAGE or self._cmd_acked):
            return False
        self._late_seq = 0
        self.engage_in_count = (self.engage_in_count + 1) & 0xFF
        return True

    def _on_synced_frame(self, now_us, pl):
        """SYNCED (payload ``pl``, at ``now_us`` ticks µs) answering the RESYNC in
        flight. Returns False (a sequence error) when no RESYNC of ours is in flight."""
        if not self._syncing or self.parser.seq != self._sync_seq:
            self.seq_errors += 1  # answers no RESYNC in flight: replayed or foreign
            return False
        self._synced(now_us, pl)
        return True

    def _on_nak(self, now_us, pl):
        """NAK (payload ``pl``, at ``now_us`` ticks µs): counted; it refuses the RESYNC
        in flight, or faults the command in flight. Returns True (always accepted)."""
        seq = self.parser.seq
        self.naks += 1
        self.last_nak_reason = pl[0]
        if self._syncing and pl[1] == P.T_RESYNC and seq == self._sync_seq:
            self._no_resync(now_us)
        elif seq == self._cmd_seq and pl[1] == self._cmd_type and not self._cmd_acked:
            self._set_fault(codes.FAULT_NAK)
        return True

    def _timers(self, now_us):
        cfg = self.config
        if not self.ready:
            since = ticks_diff(now_us, self._begin_us)
            if since >= cfg.ready_timeout_us:
                self._set_fault(codes.FAULT_NOT_READY)
            if since >= cfg.ready_ping_after_us and (
                not self._pinged or ticks_diff(now_us, self._last_ping_us) >= cfg.heartbeat_period_us
            ):
                self._pinged = True
                self._ping(now_us)
            return
        if ticks_diff(now_us, self._last_ping_us) >= cfg.heartbeat_period_us:
            self._ping(now_us)
        if ticks_diff(now_us, self._last_rx_us) >= cfg.heartbeat_timeout_us:
            self._set_fault(codes.FAULT_HEARTBEAT)
        if self._syncing:
            if ticks_diff(now_us, self._sync_sent_us) >= cfg.ack_timeout_us:
                if self._sync_attempts > cfg.max_retries:
                    self._set_fault(codes.FAULT_NO_ACK)  # and keep offering it: it releases
                self._send_resync(now_us)
            return
        if self._cmd_type == 0 or self.in_place:
            return
        if not self._cmd_acked and ticks_diff(now_us, self._cmd_sent_us) >= cfg.ack_timeout_us:
            if self._cmd_attempts <= cfg.max_retries:
                self._send_command(now_us, True)
            else:
                self._set_fault(codes.FAULT_NO_ACK)
                if self._cmd_type == P.T_RELEASE:
                    # best effort while faulted: a dropped RELEASE would leave the block
                    # in the gap for good; keep offering it (same sequence) until acked
                    self._send_command(now_us, True)
        deadline = cfg.engage_deadline_us if self._cmd_type == P.T_ENGAGE else cfg.release_deadline_us
        if ticks_diff(now_us, self._cmd_first_us) >= deadline:
            self._set_fault(codes.FAULT_DEADLINE)


def wait_ready(client, clock, meas, idle=None, timeout_us=None):
    """Start-up helper: poll until the board is ready or a fault; returns ``client.ready``.

    ``idle()`` is called between polls (host: a short sleep; lock-step: advance the
    emulator). Uses the client's ready timeout unless ``timeout_us`` is given.
    """
    client.begin(clock.ticks_us())
    limit = client.config.ready_timeout_us if timeout_us is None else timeout_us
    start = clock.ticks_us()
    while True:
        now = clock.ticks_us()
        client.poll(now, meas)
        if client.ready or client.fault:
            return client.ready
        if ticks_diff(now, start) >= limit:
            client._set_fault(codes.FAULT_NOT_READY)
            meas.brake_fault = client.fault
            return False
        if idle is not None:
            idle()
