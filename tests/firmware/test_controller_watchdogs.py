"""Speed plausibility watchdogs: an encoder stuck under torque, a speed that jumps."""

from firmware.clock import VirtualClock
from firmware.config import ControllerConfig
from firmware.controller import HopController
from firmware.measurement import Measurement
from firmware.states import CHARGE, FAULT, FAULT_SENSOR


def _ticks(cfg, speeds):
    """Run the controller through the given per-tick speeds; returns the records' states
    and the fault code at the end."""
    ctl = HopController(cfg)
    clock = VirtualClock(0)
    m = Measurement()
    m.set_drive(clock.now, 0, 0, 0x0237)
    ctl.start()
    states = []
    for rpm in speeds:
        clock.advance_us(cfg.tick_period_us)
        m.set_drive(clock.now, rpm, 0, 0x0237)
        states.append(ctl.step(clock.now, m).state)
    return states, ctl.fault_code


def test_stuck_encoder_under_torque_faults_at_the_stall_check():
    cfg = ControllerConfig()
    assert cfg.stall_check_us == 150000 and cfg.stall_min_rise_rpm > 0
    states, code = _ticks(cfg, [0] * 400)
    assert code == FAULT_SENSOR
    first_fault = states.index(FAULT)
    # the check fires 150 ms after the first CHARGE tick
    assert first_fault == 150
    assert all(s == CHARGE for s in states[:first_fault])


def test_a_rising_speed_passes_the_stall_check():
    cfg = ControllerConfig()
    per_tick = cfg.stall_min_rise_rpm // 150 + 1
    states, code = _ticks(cfg, [k * per_tick for k in range(400)])
    assert FAULT not in states and code == 0


def test_a_rise_just_short_of_the_minimum_faults():
    cfg = ControllerConfig()
    ramp = [0] * 151
    ramp[-1] = cfg.stall_min_rise_rpm - 1  # the 150 ms sample, one rpm short
    _, code = _ticks(cfg, ramp)
    assert code == FAULT_SENSOR


def test_speed_jump_is_a_sensor_fault_but_a_collapse_is_not():
    cfg = ControllerConfig(stall_check_ms=0.0)
    states, code = _ticks(cfg, [100, 100 + cfg.speed_jump_rpm])
    assert states[-1] != FAULT and code == 0  # exactly the bound: accepted
    states, code = _ticks(cfg, [100, 101 + cfg.speed_jump_rpm])
    assert states[-1] == FAULT and code == FAULT_SENSOR
    states, code = _ticks(cfg, [1000, 0])  # the brake stops the flywheel at once
    assert code == 0
