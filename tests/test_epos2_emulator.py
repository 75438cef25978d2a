"""The emulated EPOS2 on its own: NMT gating, boot-up and heartbeat, CiA 402
transitions with EPOS2 statuswords, the current loop, encoder and velocity averaging."""

import math

import pytest

from firmware.epos2 import cia402
from sim_plant.epos2_emulator import (
    PRE_OPERATIONAL,
    STOPPED,
    EmulatorConfig,
    Epos2Emulator,
)


def _sdo_read(emu, index, sub, t):
    emu.notify(0x601, bytes([0x40, index & 0xFF, index >> 8, sub, 0, 0, 0, 0]), t)
    replies = [d for _, i, d in emu.take_frames() if i == 0x581]
    return replies[-1] if replies else None


def _sdo_write(emu, index, sub, value, size, t):
    cmd = 0x23 | ((4 - size) << 2)
    emu.notify(0x601, bytes([cmd, index & 0xFF, index >> 8, sub]) + (value & ((1 << 8 * size) - 1)).to_bytes(4, "little"), t)
    replies = [d for _, i, d in emu.take_frames() if i == 0x581]
    return replies[-1]


def _operational_current_mode(emu, t=0.001):
    _sdo_write(emu, 0x6060, 0, -3, 1, t)
    for cw in (0x06, 0x07, 0x0F):
        _sdo_write(emu, 0x6040, 0, cw, 2, t)
    emu.notify(0, b"\x01\x01", t)
    assert emu.state == cia402.OPERATION_ENABLED


def test_boot_up_then_heartbeat_at_the_configured_period():
    emu = Epos2Emulator(config=EmulatorConfig(boot_delay_s=0.01))
    assert emu.take_frames() == []
    emu.advance(0.02)
    assert [(i, d) for _, i, d in emu.take_frames()] == [(0x701, b"\x00")]
    assert emu.nmt_state == PRE_OPERATIONAL
    assert _sdo_write(emu, 0x1017, 0, 10, 2, 0.02)[0] == 0x60
    emu.advance(0.0705)
    beats = [(t, d) for t, i, d in emu.take_frames() if i == 0x701]
    assert [d for _, d in beats] == [b"\x7f"] * 5
    assert [round(t, 4) for t, _ in beats] == [0.03, 0.04, 0.05, 0.06, 0.07]


def test_stopped_answers_no_sdo_and_pdos_need_operational():
    emu = Epos2Emulator()
    emu.take_frames()
    assert _sdo_read(emu, 0x6041, 0, 0.001)[4:6] == b"\x40\x01"  # 0x0140 switch-on disabled
    emu.notify(0x080, b"", 0.002)  # SYNC in pre-operational: no TPDO
    assert emu.take_frames() == []
    emu.notify(0, b"\x02\x00", 0.003)  # stop all nodes
    emu.deliver()
    assert emu.nmt_state == STOPPED
    assert _sdo_read(emu, 0x6041, 0, 0.004) is None
    emu.notify(0, b"\x01\x01", 0.005)
    emu.notify(0x080, b"", 0.006)  # default TPDO1 is event-driven (255), not on SYNC
    emu.advance(0.007)
    out = [(i, d) for _, i, d in emu.take_frames()]
    # of the factory TPDO1-4 ([6041], [6041 6061], [6041 6064], [6041 606C]) only TPDO1 is
    # valid on the EPOS2 (TPDO2-4 0xC0000280/380/480 + node): event-driven, it is sent once
    # on entering operational
    assert out == [(0x181, b"\x40\x01")]
    emu.notify(0x201, b"\x06\x00", 0.008)  # default RPDO1 [6040], type 255: applies at once
    emu.advance(0.009)
    assert emu.state == cia402.READY_TO_SWITCH_ON
    assert [(i, d) for _, i, d in emu.take_frames() if i == 0x181] == [(0x181, b"\x21\x01")]


def test_cia402_transitions_use_epos2_statuswords():
    emu = Epos2Emulator()
    seen = []
    for cw in (0x06, 0x07, 0x0F, 0x07, 0x0F, 0x02, 0x00, 0x06, 0x0F):
        emu.state_machine.apply_controlword(cw)
        seen.append(emu.statusword)
    assert seen == [0x0121, 0x0123, 0x0137, 0x0123, 0x0137, 0x0117, 0x0140, 0x0121, 0x0137]
    emu.raise_fault(0x3220)
    assert emu.statusword == 0x011F
    emu.advance(0.001)
    assert emu.statusword == 0x0108
    emu.state_machine.apply_controlword(0x0F)
    assert emu.state == cia402.FAULT  # only a fault reset leaves FAULT
    emu.state_machine.apply_controlword(0x80)
    assert emu.statusword == 0x0140 and emu.fault_code == 0
    emu.state_machine.apply_controlword(0x80)  # no edge, nothing happens
    assert emu.statusword == 0x0140


def test_current_loop_is_first_order_with_the_configured_time_constant():
    tau = 0.5e-3
    emu = Epos2Emulator(config=EmulatorConfig(current_tau_s=tau, substep_s=1e-5))
    _operational_current_mode(emu)
    emu.motor.setpoint_mA = 1000
    t0 = emu.now_s
    emu.advance(t0 + tau)
    assert emu.current_mA == pytest.approx(1000 * (1 - math.exp(-1)), rel=0.01)
    emu.advance(t0 + 10 * tau)
    assert emu.current_mA == pytest.approx(1000, abs=1)
    assert emu.shaft.motor_torque_Nm == pytest.approx(0.0534, rel=1e-3)
    assert emu.shaft.flywheel_torque_Nm == pytest.approx(2.4 * 0.0534, rel=1e-3)


class _HeldShaft:
    rel_angle_rad = 0.0
    rel_speed_rad_s = 0.0


def test_encoder_quantisation_and_velocity_averaging():
    lines = 256
    shaft = _HeldShaft()  # no advance(): the harness owns the physics
    emu = Epos2Emulator(shaft=shaft, config=EmulatorConfig(encoder_lines=lines, velocity_average_n=8))
    w = 20.0  # rad/s at the flywheel, constant
    cpr = 4 * lines
    t = 0.0
    for _ in range(40):
        t += 1e-3
        shaft.rel_speed_rad_s = w
        shaft.rel_angle_rad = w * t
        emu.advance(t)
    motor_rpm = w * 2.4 * 60 / (2 * math.pi)
    quantum = 60.0 / (cpr * 1e-3)
    v = emu.dictionary.on_read(0x606C, 0, None)
    v_avg = emu.dictionary.on_read(0x2028, 0, None)
    assert abs(v - motor_rpm) <= quantum  # one-period difference of whole counts
    assert any(v == round(k * quantum) for k in range(1, 20))  # whole counts per period
    assert abs(v_avg - motor_rpm) < quantum / 2  # the average resolves below a count
    assert emu.dictionary.on_read(0x6064, 0, None) == math.floor(2.4 * w * t * cpr / (2 * math.pi))


def test_sync_tpdo_carries_the_sample_of_that_instant():
    emu = Epos2Emulator()
    for step in ((0x1800, 1, 0x80000181, 4), (0x1A00, 0, 0, 1), (0x1A00, 1, 0x60410010, 4),
                 (0x1A00, 2, 0x60780010, 4), (0x1A00, 0, 2, 1), (0x1800, 2, 2, 1), (0x1800, 1, 0x181, 4)):
        assert _sdo_write(emu, *step, 0.0)[0] == 0x60, step
    _operational_current_mode(emu)
    emu.take_frames()
    emu.motor.setpoint_mA = -400
    out = []
    for k in range(1, 5):
        emu.notify(0x080, b"", 0.01 * k)
        out += [d for _, i, d in emu.take_frames() if i == 0x181]
    assert len(out) == 2  # transmission type 2: every second SYNC
    assert all(d[:2] == b"\x37\x01" and int.from_bytes(d[2:4], "little", signed=True) == -400 for d in out)


def test_a_repeated_controlword_after_a_fault_reset_is_applied_again():
    """RPDO1 repeats the controlword every cycle. In FAULT only bit 7 counts, so 0x86
    resets the fault (-> switch-on disabled) and its repeat shuts down (-> ready to
    switch on); skipping a repeat is right only after a word that changed nothing."""
    emu = Epos2Emulator()
    emu.notify(0, b"\x01\x01", 0.001)  # default RPDO1 [6040], type 255: applies at once
    states = []
    t = 0.002
    for cw in (0x06, 0x07, 0x0F, 0x0F, None, 0x86, 0x86, 0x86, 0x8F, 0x8F, 0x0F):
        t += 0.001
        if cw is None:
            emu.inject_fault(0x2310)
            emu.advance(t + 0.01)
            t += 0.01
            states.append(emu.state)
            continue
        emu.notify(0x201, cw.to_bytes(2, "little"), t)
        emu.deliver()
        states.append(emu.state)
    S = cia402
    assert states == [S.READY_TO_SWITCH_ON, S.SWITCHED_ON, S.OPERATION_ENABLED, S.OPERATION_ENABLED, S.FAULT,
                      S.SWITCH_ON_DISABLED, S.READY_TO_SWITCH_ON, S.READY_TO_SWITCH_ON, S.OPERATION_ENABLED,
                      S.OPERATION_ENABLED, S.OPERATION_ENABLED]
    assert emu.internal_errors == 0
