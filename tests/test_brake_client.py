"""BrakeClient against the emulated Arduino in lock-step (virtual time, no threads)."""

import pytest

from firmware.brake import codes
from firmware.brake import protocol as P
from firmware.brake.client import BrakeClient, BrakeConfig, wait_ready
from firmware.clock import VirtualClock
from firmware.ticks import ticks_add, ticks_diff
from sim_plant.brake_emulator import BrakeEmulator, EmulatorBytePort, ServoParams
from tests.support.brake import TICK_US, Meas, Rig, frame_types


def test_ready_only_after_boot_delay_with_version():
    rig = Rig(boot_delay_us=250000)
    rig.tick(200)
    assert not rig.client.ready and rig.meas.brake_fault == 0
    waited = rig.until(lambda: rig.client.ready)
    # the boot, the sketch's setup, and READY's 12 bytes on the line (1.04 ms)
    assert 251000 <= 200000 + waited <= 253000
    assert rig.client.board_version == 1 and rig.client.fault == 0


def test_engage_is_acked_at_next_pulse_and_in_place_after_modelled_travel():
    servo = ServoParams(released_deg=30, engaged_deg=100, engage_travel_deg=25, us_per_deg=2000)
    rig = Rig(servo).ready()
    c, emu = rig.client, rig.emu
    rig.tick(7)
    c.command(rig.now, True)
    rig.until(lambda: c.in_place)
    assert rig.meas.brake_engaged == 1 and rig.meas.brake_fault == 0
    # ACK carries the first pulse with the new angle: a 20 ms boundary after READY
    ready_board_us = 0 + rig.emu.boot_delay_us + rig.emu.setup_us  # board time counts from the reset
    assert (c.ack_board_us - ready_board_us) % servo.pulse_period_us == 0
    assert ticks_diff(c.in_place_board_us, c.ack_board_us) == 25 * 2000
    assert emu.block_inserted
    # the plant sees the block exactly when the board says so
    assert emu.core.inserted(emu.core.position_mdeg(c.in_place_board_us))
    assert not emu.core.inserted(emu.core.position_mdeg(c.in_place_board_us - 1))


def test_release_clears_block_and_reports_in_place():
    rig = Rig().ready()
    c = rig.client
    c.command(rig.now, True)
    rig.until(lambda: c.in_place)
    rig.tick(300)  # let the horn reach the engaged angle
    c.command(rig.now, False)
    assert c.in_place == 0
    rig.until(lambda: c.in_place)
    assert rig.meas.brake_engaged == 0 and not rig.emu.block_inserted
    # from fully engaged (60 deg) the block clears after 60 - 40 deg (+1 mdeg)
    s = rig.emu.servo
    travel_mdeg = (s.engaged_deg - s.released_deg - s.engage_travel_deg) * 1000 + 1
    assert ticks_diff(c.in_place_board_us, c.ack_board_us) == -(-travel_mdeg * s.us_per_deg // 1000)


def test_command_sent_only_on_change():
    rig = Rig().ready()
    for _ in range(50):
        rig.client.command(rig.now, True)
        rig.tick()
    rig.client.command(rig.now, False)
    rig.client.command(rig.now, False)
    rig.tick(100)
    assert [t for t, _ in rig.port.sent() if t != P.T_PING] == [P.T_ENGAGE, P.T_RELEASE]
    assert rig.client.retries == 0


def test_command_before_ready_goes_out_after_ready():
    rig = Rig(boot_delay_us=100000)
    rig.client.command(rig.now, True)
    rig.tick(50)
    assert rig.port.sent(P.T_ENGAGE) == []
    rig.until(lambda: rig.client.in_place)
    assert rig.meas.brake_engaged == 1 and len(rig.port.sent(P.T_ENGAGE)) == 1


def test_never_acknowledging_board_gets_bounded_retries_with_same_seq_then_named_fault():
    rig = Rig(ack_timeout_us=30000, max_retries=3, engage_deadline_us=500000).ready()
    rig.emu.never_ack = True
    rig.client.command(rig.now, True)
    rig.until(lambda: rig.meas.brake_fault != 0, limit_us=400000)
    assert rig.meas.brake_fault == codes.FAULT_NO_ACK
    assert codes.fault_name(rig.meas.brake_fault) == "brake never acknowledged"
    engages = rig.port.sent(P.T_ENGAGE)
    assert len(engages) == 1 + 3 and len({s for _, s in engages}) == 1
    assert rig.client.retries == 3 and rig.meas.brake_engaged == 0
    rig.tick(200)
    assert len(rig.port.sent(P.T_ENGAGE)) == 4  # bounded: no more after the fault


def test_lost_ack_is_retried_and_board_deduplicates():
    rig = Rig(ack_timeout_us=40000).ready()
    writes_before = len(rig.emu.core.servo_writes)
    rig.port.drop_rx = True
    rig.client.command(rig.now, True)
    rig.tick(41)  # the first ACK is lost on the way back
    rig.port.drop_rx = False
    rig.until(lambda: rig.client.in_place)
    assert rig.client.retries >= 1 and rig.meas.brake_fault == 0
    assert len(rig.emu.core.servo_writes) == writes_before + 1  # actuated once


def test_stalled_servo_is_missed_deadline_fault():
    rig = Rig(engage_deadline_us=150000).ready()
    rig.emu.stall_servo()
    rig.client.command(rig.now, True)
    waited = rig.until(lambda: rig.meas.brake_fault != 0)
    assert rig.meas.brake_fault == codes.FAULT_DEADLINE
    assert rig.client.fault_name() == "missed brake deadline"
    assert 150000 <= waited <= 151000
    assert rig.meas.brake_engaged == 1  # acknowledged, but never in place


def test_vanishing_port_is_link_fault():
    rig = Rig().ready()
    rig.emu.vanish()
    rig.tick()
    assert rig.meas.brake_fault == codes.FAULT_LINK
    rig.client.command(rig.now, True)  # best effort, must not raise
    rig.tick(5)
    assert rig.meas.brake_fault == codes.FAULT_LINK


def test_hung_board_is_heartbeat_fault():
    rig = Rig(heartbeat_period_us=50000, heartbeat_timeout_us=200000).ready()
    rig.tick(500)
    assert rig.meas.brake_fault == 0  # heartbeats keep the link alive
    rig.emu.hung = True
    waited = rig.until(lambda: rig.meas.brake_fault != 0)
    assert rig.meas.brake_fault == codes.FAULT_HEARTBEAT
    assert 150000 <= waited <= 200000


def test_garbage_and_truncated_frames_between_replies_are_survived():
    rig = Rig().ready()
    rig.emu.inject_garbage(b"\x00\xa5\x07\x99garbage\xa5\xa5")
    rig.emu.inject_garbage(P.encode(P.T_HEARTBEAT, 1, bytes(7))[:5])  # truncated
    rig.client.command(rig.now, True)
    rig.until(lambda: rig.client.in_place)
    assert rig.meas.brake_fault == 0 and rig.meas.brake_engaged == 1
    assert rig.client.parser.errors >= 2 and rig.client.parser.skipped_bytes > 0


def test_reply_with_wrong_sequence_is_ignored_and_counted():
    rig = Rig().ready()
    rig.client.command(rig.now, True)
    seq = rig.port.sent(P.T_ENGAGE)[0][1]
    rig.emu.inject_garbage(P.encode(P.T_ACK, (seq + 7) & 0xFF, bytes([P.T_ENGAGE, 0, 0, 0, 0])))
    rig.emu.inject_garbage(P.encode(P.T_ACK, seq, bytes([P.T_RELEASE, 0, 0, 0, 0])))  # wrong command
    rig.tick(3)  # 22 bytes on the line: 1.9 ms; the real ACK comes with the next pulse, ~18 ms on
    assert rig.client.seq_errors == 2 and rig.meas.brake_engaged == 0
    rig.until(lambda: rig.client.in_place)
    assert rig.meas.brake_engaged == 1


def test_reply_with_wrong_checksum_is_dropped_and_counted():
    rig = Rig().ready()
    rig.client.command(rig.now, True)
    seq = rig.port.sent(P.T_ENGAGE)[0][1]
    bad = bytearray(P.encode(P.T_ACK, seq, bytes([P.T_ENGAGE, 1, 2, 3, 4])))
    bad[-1] ^= 0x40
    rig.emu.inject_garbage(bad)
    rig.tick()
    assert rig.client.parser.crc_errors == 1 and rig.meas.brake_engaged == 0
    rig.until(lambda: rig.client.in_place)
    assert rig.meas.brake_engaged == 1 and rig.client.ack_board_us != 0x04030201 & 0x3FFFFFFF


def test_reply_with_wrong_length_or_foreign_type_is_counted():
    rig = Rig().ready()
    rig.emu.inject_garbage(P.encode(P.T_HEARTBEAT, 1, bytes(3)))
    rig.emu.inject_garbage(P.encode(P.T_ENGAGE, 2))
    rig.tick(2)  # 15 bytes on the line: 1.3 ms
    assert rig.client.bad_replies == 2 and rig.meas.brake_fault == 0


def test_nak_for_pending_command_is_named_fault():
    rig = Rig().ready()
    rig.client.command(rig.now, True)
    seq = rig.port.sent(P.T_ENGAGE)[0][1]
    rig.emu.inject_garbage(P.encode(P.T_NAK, seq, bytes([codes.NAK_BUSY, P.T_ENGAGE])))
    rig.tick()
    assert rig.meas.brake_fault == codes.FAULT_NAK and rig.client.last_nak_reason == codes.NAK_BUSY


def test_board_reset_mid_run_is_fault_and_clear_fault_recovers():
    rig = Rig(boot_delay_us=50000).ready()
    c = rig.client
    c.command(rig.now, True)
    rig.until(lambda: c.in_place)
    rig.emu.reset()
    rig.until(lambda: rig.meas.brake_fault != 0)
    assert rig.meas.brake_fault == codes.FAULT_BOARD_RESET and rig.meas.brake_engaged == 0
    c.clear_fault(rig.now)
    rig.until(lambda: c.in_place)
    assert rig.meas.brake_engaged == 1 and rig.meas.brake_fault == 0 and rig.emu.block_inserted


def test_silent_board_is_not_ready_fault_after_pinging():
    rig = Rig(ready_timeout_us=600000, ready_ping_after_us=300000, heartbeat_period_us=100000)
    rig.emu.hung = True
    waited = rig.until(lambda: rig.client.fault != 0)
    assert rig.meas.brake_fault == codes.FAULT_NOT_READY and 599000 <= waited <= 601000
    assert len(rig.port.sent(P.T_PING)) == 4  # at 300, 400, 500, 600 ms: none in the bootloader window


def test_board_that_was_not_reset_is_found_by_ping():
    rig = Rig(boot_delay_us=0, ready_ping_after_us=100000)
    rig.clock.advance_us(3000)
    rig.emu.advance(rig.now)
    rig.emu.drain()  # the READY went out before we listened (DTR held, no reset)
    waited = rig.until(lambda: rig.client.ready)
    assert 100000 <= 3000 + waited <= 102000 and rig.client.board_version == 0


def test_wait_ready_helper_in_lock_step():
    clock = VirtualClock()
    emu = BrakeEmulator(boot_delay_us=120000)
    client = BrakeClient(EmulatorBytePort(emu), BrakeConfig())
    meas = Meas()

    def idle():
        emu.advance(clock.advance_us(TICK_US))

    assert wait_ready(client, clock, meas, idle=idle)
    assert 120000 <= clock.ticks_us() <= 122000 and meas.brake_fault == 0


def test_wait_ready_times_out_with_not_ready_fault():
    clock = VirtualClock()
    emu = BrakeEmulator(boot_delay_us=10000000)
    client = BrakeClient(EmulatorBytePort(emu), BrakeConfig())
    meas = Meas()
    assert not wait_ready(client, clock, meas, idle=lambda: emu.advance(clock.advance_us(5000)),
                          timeout_us=50000)
    assert meas.brake_fault == codes.FAULT_NOT_READY


def test_timers_work_across_the_ticks_wrap():
    start = ticks_add(0, -400000)  # the tick counter wraps 0.4 s into the run
    rig = Rig(start_us=start, boot_delay_us=100000).ready()
    rig.client.command(rig.now, True)
    rig.until(lambda: rig.client.in_place)
    assert rig.meas.brake_fault == 0
    rig.tick(400)
    assert rig.now < start  # wrapped
    rig.client.command(rig.now, False)
    rig.until(lambda: rig.client.in_place)
    assert rig.meas.brake_fault == 0 and rig.meas.brake_engaged == 0


@pytest.mark.parametrize("kw", [dict(ack_timeout_us=0), dict(max_retries=-1), dict(heartbeat_period_us=1.5),
                                dict(engage_deadline_us=1 << 29)])
def test_bad_config_is_named_error(kw):
    with pytest.raises(ValueError, match="BrakeConfig"):
        BrakeConfig(**kw)


def test_emulator_rejects_bad_servo_params_and_backwards_time():
    with pytest.raises(ValueError, match="engage_travel_deg"):
        ServoParams(released_deg=90, engaged_deg=100, engage_travel_deg=20)
    emu = BrakeEmulator()
    emu.advance(1000)
    with pytest.raises(ValueError, match="backwards"):
        emu.advance(500)


def test_client_sets_only_the_brake_fields_of_the_real_measurement():
    from firmware.measurement import Measurement

    rig = Rig().ready()
    meas = Measurement()
    meas.velocity_rpm, meas.statusword, meas.drive_fault = 1234, 0x0237, 0
    before = {k: v for k, v in vars(meas).items() if not k.startswith("brake_")}
    rig.client.command(rig.now, True)
    for _ in range(200):
        now = rig.clock.advance_us(TICK_US)
        rig.emu.advance(now)
        rig.client.poll(now, meas)
    assert meas.brake_engaged == 1 and meas.brake_fault == 0
    assert {k: v for k, v in vars(meas).items() if not k.startswith("brake_")} == before


@pytest.mark.parametrize("reset_after_us", [-1, 0, 1, 5000])
def test_a_reset_drops_what_the_board_had_not_delivered(reset_after_us):
    """The port opened (DTR reset) just as the power-up boot finished: the host must see
    one READY, the new boot's, not the old one and then a second that looks like a
    spurious board reset (a real-time pre-flight failed that way)."""
    emu = BrakeEmulator(boot_delay_us=200000, start_us=0)
    emu.advance(200000 + reset_after_us)  # the power-up READY is out, or just about to be
    emu.reset()
    emu.advance(200000 + reset_after_us + 250000)
    assert frame_types(emu.drain()) == [P.T_READY]
    assert emu.resets == 2


def test_a_client_that_opens_as_the_first_boot_ends_sees_no_reset_fault():
    """The same race end to end: the client begins (port open, board reset) at the very
    instant the power-up boot ends; it gets READY once and no fault."""
    rig = Rig(boot_delay_us=200000)
    rig.clock.advance_us(200000)
    rig.emu.advance(rig.now)  # the power-up READY is waiting, unread
    rig.emu.reset()
    rig.client.begin(rig.now)
    meas = Meas()
    for _ in range(400):
        rig.clock.advance_us(TICK_US)
        rig.emu.advance(rig.now)
        rig.client.poll(rig.now, meas)
    assert rig.client.ready and meas.brake_fault == codes.FAULT_NONE


def _engage_acked_then_release(rig):
    """ENGAGE acknowledged, the block not yet in place, then a RELEASE: returns the
    ENGAGE's sequence number (issue 28.6: a hop whose speed collapsed first)."""
    c = rig.client
    c.command(rig.now, True)
    rig.until(lambda: c.engaged)
    assert not c.in_place and c.engage_in_count == 0
    seq = rig.port.sent(P.T_ENGAGE)[0][1]
    c.command(rig.now, False)
    return seq


def test_a_late_in_place_of_the_superseded_engage_is_counted_once():
    rig = Rig().ready()
    c = rig.client
    seq = _engage_acked_then_release(rig)
    late = P.encode(P.T_IN_PLACE, seq, bytes([P.T_ENGAGE, 0, 0, 0, 0]))
    rig.emu.inject_garbage(late)
    rig.tick(2)  # 12 bytes: 1 ms on the line; the RELEASE's ACK comes with the next pulse
    assert c.engage_in_count == 1 and rig.meas.brake_engage_in_count == 1
    assert c.seq_errors == 0 and c.in_place == 0 and rig.meas.brake_engaged == 1
    rig.emu.inject_garbage(late)  # a repeat is no second engagement
    rig.tick(2)
    assert c.engage_in_count == 1 and c.seq_errors == 1
    rig.until(lambda: c.in_place)
    assert rig.meas.brake_engaged == 0 and c.engage_in_count == 1


def test_an_in_place_after_the_release_ack_is_not_counted():
    rig = Rig().ready()
    c = rig.client
    seq = _engage_acked_then_release(rig)
    rig.until(lambda: not c.engaged)  # the RELEASE acknowledged: nothing of the ENGAGE is due
    rig.emu.inject_garbage(P.encode(P.T_IN_PLACE, seq, bytes([P.T_ENGAGE, 0, 0, 0, 0])))
    rig.tick(2)
    assert c.engage_in_count == 0 and c.seq_errors == 1


def test_every_engagement_in_window_is_counted():
    rig = Rig().ready()
    c = rig.client
    for n in (1, 2):
        c.command(rig.now, True)
        rig.until(lambda: c.in_place)
        assert c.engage_in_count == n and rig.meas.brake_engage_in_count == n
        c.command(rig.now, False)
        rig.until(lambda: c.in_place)
        assert c.engage_in_count == n
