"""The firmware EPOS2 client commissions and runs the emulated drive in lock-step over
python-can's virtual bus; faults of the drive and of the link reach the Measurement."""

import math

import pytest

from firmware.epos2 import cia402, emcy
from firmware.epos2.client import DONE, ERR_BOOTUP_TIMEOUT, ERR_SDO, FAILED, RUNNING, Epos2Config
from firmware.epos2.sdo import ABORT_VALUE_TOO_HIGH, ABORT_NO_OBJECT
from sim_plant.epos2_emulator import EMCY_OVERCURRENT
from sim_plant.epos2_emulator import OPERATIONAL
from tests.support.epos2_rig import Rig, started_rig


def test_commissioning_clears_powerup_fault_and_enables_current_mode(rig):
    emu = rig.emu
    assert 0x8120 in emu.emcy_sent  # the spurious power-up error was raised ...
    rig.run(3)
    assert emu.fault_code == 0  # ... and cleared by the fault reset
    assert emu.nmt_state == OPERATIONAL
    assert emu.mode == cia402.MODE_CURRENT
    assert emu.state == cia402.OPERATION_ENABLED
    assert rig.meas.statusword == 0x0137
    assert rig.client.phase == RUNNING and rig.meas.drive_fault == 0
    # the PDO layout the firmware asked for is what the drive now holds
    assert emu.dictionary.mapping(0x1600) == [(0x6040, 0, 16), (0x2030, 0, 16)]
    assert emu.dictionary.mapping(0x1A00) == [(0x6041, 0, 16), (0x606C, 0, 32)]
    assert emu.dictionary.mapping(0x1A01) == [(0x6064, 0, 32), (0x6078, 0, 16)]
    assert emu.dictionary.value(0x1800, 2) == 1 and emu.dictionary.value(0x1801, 2) == 1 and emu.dictionary.value(0x1400, 2) == 255


def test_current_setpoint_spins_the_shaft_and_tpdo_reports_it(rig):
    current = rig.client.motor_torque_to_current_mA(66667)  # 0.16 Nm at the flywheel = 0.0667 Nm motor torque
    assert current == round(0.16 / (2.4 * 0.0534) * 1000)
    n = 200
    rig.run(n, current)
    emu, meas = rig.emu, rig.meas
    assert abs(emu.current_mA - current) < 2
    # 0.16 Nm on 1.5e-3 kg m^2 for ~0.2 s
    assert emu.shaft.rel_speed_rad_s == pytest.approx(0.16 / 1.5e-3 * n * 1e-3, rel=0.05)
    motor_rpm = emu.shaft.rel_speed_rad_s * 2.4 * 60 / (2 * math.pi)
    cpr = 4 * emu.cfg.encoder_lines
    quantum_rpm = 60.0 / (cpr * emu.cfg.velocity_sample_s)
    assert abs(meas.velocity_rpm - motor_rpm) <= 2 * quantum_rpm + motor_rpm * 0.01
    assert meas.position_counts == pytest.approx(2.4 * emu.shaft.rel_angle_rad * cpr / (2 * math.pi), abs=cpr * 0.02)
    assert meas.current_mA == pytest.approx(current, abs=3)
    # every tick got a fresh sample, stamped with the tick of reception (wraps included)
    assert rig.client.tpdo_count >= n - 1
    assert meas.stamp_us == rig.clock.ticks_us()
    assert meas.valid == 1 and meas.drive_fault == 0


def test_setpoint_is_clamped_to_the_configured_limit():
    r = started_rig(client_config=Epos2Config(current_limit_mA=1500))
    try:
        r.run(20, 30000)
        assert r.emu.setpoint_mA == 1500
        r.run(20, -30000)
        assert r.emu.setpoint_mA == -1500
        assert r.client.motor_torque_to_current_mA(10 ** 7) == 1500
        assert r.client.motor_torque_to_current_mA(-(10 ** 7)) == -1500
    finally:
        r.close()


def test_safe_disables_the_drive_at_once(rig):
    rig.run(20, 1000)
    rig.advance(1000)
    rig.client.safe(rig.clock.ticks_us())
    rig.pump()
    assert rig.emu.state == cia402.SWITCH_ON_DISABLED
    assert rig.emu.setpoint_mA == 0 and rig.emu.current_mA == 0


def test_silent_drive_faults_within_the_heartbeat_bound(rig):
    rig.run(10)
    rig.emu.power_off()
    bound_us = rig.client.config.heartbeat_timeout_us
    for k in range(1, 200):
        rig.tick(500)
        if rig.meas.drive_fault:
            break
    assert rig.meas.drive_fault == emcy.DRIVE_SILENT
    # TPDO silence (20 ms) or heartbeat loss (35 ms), whichever comes first
    assert k * 1000 <= bound_us + 1000
    assert rig.client.phase != RUNNING
    # from now on the client only sends the safe frames
    rig.emu.cfg.powerup_fault = 0
    rig.emu.power_on(rig.elapsed_us * 1e-6)
    rig.emu.nmt_state = OPERATIONAL
    rig.emu.state_machine.state = cia402.OPERATION_ENABLED
    rig.tick(500)
    assert rig.emu.state == cia402.SWITCH_ON_DISABLED


def test_heartbeat_only_supervision_catches_silence():
    r = started_rig(client_config=Epos2Config(tpdo_timeout_us=0, heartbeat_ms=5, heartbeat_timeout_us=15000))
    try:
        r.run(10)
        r.emu.power_off()
        for k in range(1, 100):
            r.tick()
            if r.meas.drive_fault:
                break
        assert r.meas.drive_fault == emcy.DRIVE_SILENT
        assert 10 <= k <= 16  # the last heartbeat is up to 5 ms old when the drive dies
    finally:
        r.close()


def test_reboot_mid_run_is_a_fault(rig):
    rig.run(10)
    rig.emu.reboot(rig.elapsed_us * 1e-6)
    rig.run(2)
    assert rig.meas.drive_fault == emcy.DRIVE_REBOOTED
    assert rig.client.fault == emcy.DRIVE_REBOOTED


def test_injected_emcy_is_reported_by_code(rig):
    rig.run(5)
    rig.emu.inject_fault(0x4210)
    rig.run(2)
    assert rig.meas.drive_fault == 0x4210
    assert emcy.fault_name(rig.meas.drive_fault) == "OVERTEMPERATURE"
    assert rig.meas.statusword & cia402.SW_FAULT


def test_overcurrent_above_output_limit_faults_the_drive():
    r = started_rig(
        client_config=Epos2Config(current_limit_mA=8000, continuous_current_mA=2000, output_current_mA=3000)
    )
    try:
        r.run(10, 2900)
        assert r.meas.drive_fault == 0
        r.run(10, 6000)
        assert r.emu.fault_code == EMCY_OVERCURRENT
        assert r.meas.drive_fault == EMCY_OVERCURRENT
        assert emcy.fault_name(r.meas.drive_fault) == "OVERCURRENT"
    finally:
        r.close()


def test_commissioning_restarts_after_a_fault(rig):
    rig.emu.inject_fault(0x2310)
    rig.run(3)
    assert rig.meas.drive_fault == 0x2310
    assert rig.commission() == DONE
    rig.run(3)
    assert rig.meas.drive_fault == 0 and rig.emu.state == cia402.OPERATION_ENABLED


def test_refused_configuration_fails_with_the_named_abort():
    # 0x6410:02 above the EPOS2 70/10's 25000 mA limit (its dictionary)
    r = Rig(client_config=Epos2Config(continuous_current_mA=4000, output_current_mA=26000))
    try:
        assert r.commission() == FAILED
        assert r.client.error == ERR_SDO
        assert r.client.sdo.abort_code == ABORT_VALUE_TOO_HIGH
        assert "VALUE_TOO_HIGH" in r.client.error_text() and "0x6410:02" in r.client.error_text()
    finally:
        r.close()


def test_no_drive_on_the_bus_is_a_bootup_timeout():
    r = Rig(client_config=Epos2Config(bootup_timeout_us=50000))
    r.emu.power_off()
    try:
        assert r.commission() == FAILED
        assert r.client.error == ERR_BOOTUP_TIMEOUT
        assert "BOOTUP_TIMEOUT" in r.client.error_text()
    finally:
        r.close()


def test_unknown_and_malformed_frames_are_counted_not_fatal(rig):
    rig.run(3)
    before = (rig.meas.velocity_rpm, rig.meas.position_counts, rig.meas.statusword)
    nid = rig.client.node_id
    for can_id, data in (
        (0x123, b"\x01\x02"),  # unknown COB-ID
        (0x181 + 5, b""),  # another node's TPDO: unknown here
        (0x180 + nid, b"\x37\x01"),  # short TPDO1
        (0x280 + nid, b"\x00" * 8),  # TPDO2 of the wrong length
        (0x080 + nid, b"\x10"),  # one-byte EMCY
        (0x700 + nid, b""),  # empty heartbeat
    ):
        rig.emu_bus.send(__import__("can").Message(arbitration_id=can_id, data=data, is_extended_id=False))
    rig.advance(1000)
    rig.client.read(rig.clock.ticks_us(), rig.meas)
    assert rig.client.unknown_frames == 2
    assert rig.client.bad_frames == 4
    assert rig.meas.drive_fault == 0 and rig.client.phase == RUNNING
    assert (rig.meas.velocity_rpm, rig.meas.position_counts, rig.meas.statusword) == before


def test_drive_consumes_the_master_heartbeat():
    cfg = Epos2Config(master_heartbeat_ms=10, master_heartbeat_timeout_ms=30)
    r = started_rig(client_config=cfg)
    try:
        r.run(100)
        assert r.emu.fault_code == 0
        # the master stops producing (loop hung): the drive faults on its own
        for _ in range(50):
            r.advance(1000)
            r.pump()
        assert r.emu.fault_code == 0x8130
        r.run(3)
        assert r.meas.drive_fault == 0x8130
    finally:
        r.close()


def test_sdo_abort_names_over_the_bus(rig):
    # a read of an object the drive does not have, through the firmware SDO client
    r = rig
    s = r.client.sdo
    r.advance(100)
    s.upload(r.clock.ticks_us(), 0x5FFF, 0)
    r.pump()
    for _ in range(3):
        r.advance(100)
        r.client.read(r.clock.ticks_us(), r.meas)
        if s.poll(r.clock.ticks_us()) != 1:
            break
    assert s.abort_code == ABORT_NO_OBJECT
    assert "OBJECT_DOES_NOT_EXIST" in s.describe()


def test_averaged_velocity_can_be_mapped_instead():
    from firmware.epos2.pdo import VELOCITY_AVERAGED

    r = started_rig(client_config=Epos2Config(velocity_index=VELOCITY_AVERAGED))
    try:
        assert r.emu.dictionary.mapping(0x1A00)[1] == (0x2028, 0, 32)
        r.run(100, 1200)
        r.advance(1000)
        r.client.read(r.clock.ticks_us(), r.meas)  # the TPDO answering the last SYNC
        assert r.meas.velocity_rpm == r.emu.dictionary.on_read(0x2028, 0, None)
        # the average lags the true speed while the flywheel accelerates. Not checked
        # against 0x606C: one encoder count in its 1 ms window is 30 rpm, so the sampled
        # value sits up to 30 rpm either side of the true one depending on the window's
        # phase (a heartbeat during commissioning shifts it)
        true_rpm = r.emu.shaft.rel_speed_rad_s * r.emu.cfg.gear * 60 / (2 * math.pi)
        assert 0 < r.meas.velocity_rpm < true_rpm - 5
    finally:
        r.close()


def test_tpdo_supervision_starts_with_the_first_sync():
    r = started_rig()
    try:
        # commissioning done, loop not started yet: 30 ms without SYNC is not a fault
        for _ in range(30):
            r.advance(1000)
            r.pump()
            r.client.read(r.clock.ticks_us(), r.meas)
        assert r.meas.drive_fault == 0
        r.run(5)
        assert r.meas.drive_fault == 0 and r.client.tpdo_count >= 4
    finally:
        r.close()
