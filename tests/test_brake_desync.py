"""Issue 16, defect 1 (brake desync, safety): a replayed, delayed or forged frame on the
brake link must never leave the board engaged while the client believes it released.

The board twin (BoardCore) and the C++ core (the shared vector "stale_and_replayed_rejected",
run by tests/test_brake_cpp.py) reject frames outside the sequence window; the client
checks every heartbeat's state against what the board acknowledged and its ``safe()``
always commands the release.
"""

from firmware.brake import codes
from firmware.brake import protocol as P
from firmware.ticks import ticks_diff
from sim_plant.brake_emulator import BoardCore
from tests.support.brake import Rig, frames_of


def last_seq(rig, msg_type):
    return frames_of(rig.port.tx, msg_type)[-1][1]


def engage_then_release(rig):
    rig.client.command(rig.now, True)
    rig.until(lambda: rig.client.in_place)
    rig.client.command(rig.now, False)
    rig.until(lambda: rig.client.in_place)
    assert not rig.emu.core.commanded


def test_replayed_engage_is_refused_by_the_board_and_the_client_stays_right():
    rig = Rig().ready()
    engage_then_release(rig)
    replay = [f for f in frames_of(rig.port.tx, P.T_ENGAGE)][0]
    rig.emu.feed(P.encode(P.T_ENGAGE, replay[1]))  # the old ENGAGE arrives again
    rig.tick(300)
    assert not rig.emu.core.commanded and not rig.emu.block_inserted
    assert rig.emu.core.stale_frames == 1
    assert rig.meas.brake_fault == 0 and rig.meas.brake_engaged == 0


def test_forged_engage_is_caught_by_the_next_heartbeat_and_safe_releases():
    """A frame ahead of the window cannot be told from a real one (a CRC is no
    signature): the board engages, and the client must notice it from the heartbeat."""
    rig = Rig(heartbeat_period_us=100000).ready()
    engage_then_release(rig)
    rig.emu.feed(P.encode(P.T_ENGAGE, (last_seq(rig, P.T_RELEASE) + 5) % 255 or 1))
    waited = rig.until(lambda: rig.meas.brake_fault != 0, limit_us=250000)
    assert rig.meas.brake_fault == codes.FAULT_DESYNC
    assert rig.client.fault_name() == "brake state mismatch"
    assert waited <= 100000 + 2000  # the next heartbeat
    assert rig.emu.core.commanded  # the board really is engaged
    sent = len(frames_of(rig.port.tx, P.T_RELEASE))
    rig.client.safe(rig.now)
    rig.tick(5)
    assert len(frames_of(rig.port.tx, P.T_RELEASE)) == sent + 1
    rig.until(lambda: not rig.emu.core.commanded and not rig.emu.block_inserted, limit_us=400000)


def test_safe_commands_release_even_when_the_client_believes_released():
    rig = Rig().ready()
    engage_then_release(rig)
    sent = len(frames_of(rig.port.tx, P.T_RELEASE))
    rig.client.safe(rig.now)
    rig.tick()
    assert len(frames_of(rig.port.tx, P.T_RELEASE)) == sent + 1
    for _ in range(50):  # every tick in FAULT: the one release runs, no flood
        rig.client.safe(rig.now)
        rig.tick()
    assert len(frames_of(rig.port.tx, P.T_RELEASE)) == sent + 1
    assert rig.client.in_place and rig.meas.brake_fault == 0


def test_board_releasing_behind_the_clients_back_is_a_fault():
    rig = Rig().ready()
    rig.client.command(rig.now, True)
    rig.until(lambda: rig.client.in_place)
    rig.emu.feed(P.encode(P.T_RELEASE, (last_seq(rig, P.T_ENGAGE) + 3) % 255 or 1))
    rig.until(lambda: rig.meas.brake_fault != 0, limit_us=250000)
    assert rig.meas.brake_fault == codes.FAULT_DESYNC


def test_replayed_heartbeat_does_not_keep_a_dead_board_alive():
    rig = Rig(heartbeat_period_us=50000, heartbeat_timeout_us=200000).ready()
    rig.tick(120)
    rig.emu.hung = True
    stale = P.encode(P.T_HEARTBEAT, (last_seq(rig, P.T_PING) + 100) % 255 or 1, bytes(7))
    for _ in range(30):  # an echo of old heartbeats every 10 ms
        rig.emu.inject_garbage(stale)
        rig.tick(10)
        if rig.meas.brake_fault:
            break
    assert rig.meas.brake_fault == codes.FAULT_HEARTBEAT
    assert rig.client.seq_errors >= 1


def test_delayed_engage_after_a_newer_release_is_refused_by_the_twin():
    core = BoardCore()
    core.begin(0)
    core.receive(P.encode(P.T_ENGAGE, 7), 10000)
    core.update(200000)
    core.receive(P.encode(P.T_RELEASE, 8), 210000)
    core.out.clear()
    core.receive(P.encode(P.T_ENGAGE, 7), 220000)  # the first one, late
    assert core.commanded == 0
    assert frames_of(core.out) == [(P.T_NAK, 7, bytes([codes.NAK_STALE, P.T_ENGAGE]))]
    # a replayed PING gets no answer, the next one does
    core.receive(P.encode(P.T_PING, 4), 230000)
    core.receive(P.encode(P.T_PING, 4), 231000)
    assert len(frames_of(core.out, P.T_HEARTBEAT)) == 1


def host_frames(parser, buf, n):
    """(type, whole frame) of each frame the host's bytes ``buf[:n]`` complete in
    ``parser``: what a test link re-sends, holds back or drops."""
    for b in bytes(buf[:n]):
        parser.push(b)
        while parser.next_frame():
            yield parser.msg_type, P.encode(parser.msg_type, parser.seq, bytes(parser.payload[:parser.length]))


class FaultyChannel:
    """Host -> board bytes through a channel that replays old frames, delays frames past
    newer ones and drops some (seeded): the audit's channel faults."""

    def __init__(self, rig, rng):
        self.rig, self.rng = rig, rng
        self.port = rig.port.port  # the EmulatorBytePort under the TapPort
        self.history = []
        self.delayed = []  # (release at us, frame)
        self.parser = P.FrameParser()

    def write(self, buf, n):
        for _, frame in host_frames(self.parser, buf, n):
            self.history.append(frame)
            r = self.rng.random()
            if r < 0.05:
                continue  # lost
            if r < 0.15:
                self.delayed.append((self.rig.now + self.rng.randrange(5000, 300000), frame))
                continue
            self.port.write(frame, len(frame))
        return n

    def readinto(self, buf):
        return self.port.readinto(buf)

    def tick(self):
        now = self.rig.now
        due = [f for t, f in self.delayed if t <= now]
        self.delayed = [(t, f) for t, f in self.delayed if t > now]
        for f in due:
            self.port.write(f, len(f))
        if self.history and self.rng.random() < 0.01:  # an old frame, replayed
            f = self.rng.choice(self.history)
            self.port.write(f, len(f))


def test_random_channel_faults_never_leave_the_board_engaged_behind_a_quiet_client():
    """200 seeded runs: commands toggle for 1.5 s through a lossy, delaying, replaying
    channel, then the brake is released. Whenever the client ends up reporting released,
    in place and no fault, the board must be released too (before the fix: not so)."""
    import random

    silent = []
    for seed in range(200):
        rng = random.Random(seed)
        rig = Rig(boot_delay_us=0).ready()
        chan = FaultyChannel(rig, rng)
        rig.client.port = chan
        want = False
        for k in range(1500):
            if k % 150 == 0:
                want = not want
                rig.client.command(rig.now, want)
            chan.tick()
            rig.tick()
        rig.client.command(rig.now, False)
        for _ in range(1000):
            if rig.meas.brake_fault:
                rig.client.safe(rig.now)  # what the loop does in FAULT
            chan.tick()
            rig.tick()
        quiet = rig.client.in_place and rig.meas.brake_fault == 0 and rig.meas.brake_engaged == 0
        if quiet and rig.emu.core.commanded:
            silent.append(seed)
    assert silent == []


class PingsHeldBack:
    """Host -> board link that holds each PING back ``delay_us`` and lets the other
    frames pass at once: a command sent after a PING overtakes it (reordering)."""

    def __init__(self, rig, delay_us):
        self.rig, self.delay_us = rig, delay_us
        self.port = rig.port
        self.held = []  # (due us, frame)
        self.parser = P.FrameParser()

    def write(self, buf, n):
        for msg_type, frame in host_frames(self.parser, buf, n):
            if msg_type == P.T_PING:
                self.held.append((self.rig.now + self.delay_us, frame))
            else:
                self.port.write(frame, len(frame))
        return n

    def readinto(self, buf):
        due = [f for t, f in self.held if ticks_diff(self.rig.now, t) >= 0]
        self.held = [(t, f) for t, f in self.held if ticks_diff(self.rig.now, t) < 0]
        for f in due:
            self.port.write(f, len(f))
        return self.port.readinto(buf)


def test_a_ping_overtaken_by_the_next_command_is_no_desync():
    """Issue 28.4: a PING sent while engaged (nothing in flight), then a RELEASE that
    overtakes it: the heartbeat reports the new state, which is no mismatch."""
    rig = Rig(heartbeat_period_us=100000).ready()
    rig.client.command(rig.now, True)
    rig.until(lambda: rig.client.in_place)
    link = PingsHeldBack(rig, 5000)
    rig.client.port = link
    rig.until(lambda: link.held, limit_us=200000)  # a ping goes out, held back
    rig.client.command(rig.now, False)  # overtakes it
    rig.until(lambda: not link.held, limit_us=20000)
    rig.until(lambda: rig.client.in_place, limit_us=400000)
    rig.tick(20)
    assert not rig.emu.core.commanded
    assert rig.meas.brake_fault == 0, rig.client.fault_name()
    assert rig.meas.brake_engaged == 0


def _forged_engage_ahead(rig, ahead=100):
    seq = (last_seq(rig, P.T_RELEASE) + ahead) % 255 or 1
    rig.emu.feed(P.encode(P.T_ENGAGE, seq))
    rig.until(lambda: rig.meas.brake_fault != 0, limit_us=250000)
    assert rig.meas.brake_fault == codes.FAULT_DESYNC


def test_a_forged_in_window_command_no_longer_locks_the_host_out():
    """Issue 28.5: a forged ENGAGE far ahead moved the board's window; the host's later
    commands were all stale (NAK 5) even after safe() and a fault reset. The fault
    reset now resynchronises the link (RESYNC / SYNCED) and commands work again."""
    rig = Rig(heartbeat_period_us=100000).ready()
    engage_then_release(rig)
    _forged_engage_ahead(rig)
    rig.client.safe(rig.now)
    rig.tick(300)
    assert not rig.emu.core.commanded  # a stale RELEASE still releases
    rig.client.clear_fault(rig.now)
    rig.tick(60)
    assert rig.client.resyncs == 1 and rig.meas.brake_fault == 0
    for want in (True, False, True, False):
        rig.client.command(rig.now, want)
        rig.until(lambda: rig.client.in_place, limit_us=400000)
        assert rig.meas.brake_fault == 0, rig.client.fault_name()
        assert rig.emu.core.commanded == int(want) and rig.meas.brake_engaged == int(want)
    assert P.T_RESYNC in [t for t, _ in rig.port.sent()]


def test_a_fault_reset_while_engaged_releases_then_commands_what_is_wanted():
    rig = Rig().ready()
    rig.client.command(rig.now, True)
    rig.until(lambda: rig.client.in_place)
    rig.client.clear_fault(rig.now)  # the board's RESYNC releases, the ENGAGE goes out anew
    rig.until(lambda: rig.client.resyncs == 1, limit_us=100000)
    rig.until(lambda: rig.client.in_place, limit_us=400000)
    assert rig.emu.core.commanded and rig.meas.brake_engaged == 1 and rig.meas.brake_fault == 0
    assert rig.port.sent(P.T_ENGAGE)[-1][1] == rig.port.sent(P.T_ENGAGE)[0][1] + 1


def test_a_forged_config_is_undone_by_the_resync():
    rig = Rig().ready()
    rig.tick(50)
    rig.emu.feed(P.encode(P.T_CONFIG, 77, bytes([30, 60, 10])))  # in window: taken
    rig.tick(100)
    assert rig.emu.core.released_deg == 30
    rig.client.clear_fault(rig.now)
    rig.tick(100)
    assert rig.client.resyncs == 1
    assert (rig.emu.core.released_deg, rig.emu.core.engaged_deg) == (90, 150)
    rig.tick(300)
    assert rig.emu.servo_angle_deg == 90.0


def test_a_lost_resync_is_sent_again_and_commands_wait_for_its_answer():
    rig = Rig().ready()
    rig.port.drop_rx = True
    rig.client.clear_fault(rig.now)
    rig.client.command(rig.now, True)
    rig.tick(45)
    assert rig.port.sent(P.T_ENGAGE) == [] and len(rig.port.sent(P.T_RESYNC)) == 2
    rig.port.drop_rx = False
    rig.until(lambda: rig.client.in_place, limit_us=400000)
    assert rig.emu.core.commanded and rig.meas.brake_fault == 0


def test_a_board_without_resync_gets_the_command_re_sent():
    rig = Rig().ready()
    rig.client.command(rig.now, True)
    rig.tick(2)
    real = rig.emu.core._handle

    def old_board(now):  # the version-1 sketch: RESYNC is an unknown type
        if rig.emu.core.parser.msg_type == P.T_RESYNC:
            rig.emu.core._nak(rig.emu.core.parser.seq, codes.NAK_UNKNOWN_TYPE, P.T_RESYNC)
        else:
            real(now)
    rig.emu.core._handle = old_board
    rig.client.clear_fault(rig.now)
    rig.until(lambda: rig.client.in_place, limit_us=400000)
    assert rig.emu.core.commanded and rig.meas.brake_fault == 0 and rig.client.resyncs == 0
