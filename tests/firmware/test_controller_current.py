"""The current-runaway check ("motor current beyond command"): each drive sample is
judged once, against the command in force when it was taken.

Issue 16: on a loaded host the check raised a false alarm. The tick-counted check
re-judged one old sample -- taken while charging, at the charge current -- on every
tick after the command fell to zero, and ticks that catch up after a stall come closer
than a period: ten such ticks within the staleness bound latched the fault though the
drive obeyed. A drive that really keeps its current up is still caught.
"""

from firmware.clock import VirtualClock
from firmware.config import ControllerConfig
from firmware.controller import HopController
from firmware.measurement import Measurement
from firmware.states import BRAKE, CHARGE, FAULT, FAULT_CURRENT


def _to_brake(cfg):
    """A controller charged up to its first BRAKE tick; the drive obeys the command."""
    ctl = HopController(cfg)
    clock = VirtualClock(0)
    m = Measurement()
    m.set_drive(clock.now, 0, 0, 0x0237)
    ctl.start()
    rpm = 0
    out = None
    for _ in range(5000):
        clock.advance_us(cfg.tick_period_us)
        rpm += 10
        m.set_drive(clock.now, rpm, 0, 0x0237)
        m.current_mA = cfg.current_mA if out is None or out.state == CHARGE else 0
        out = ctl.step(clock.now, m)
        if out.state == BRAKE:
            return ctl, clock, m
    raise AssertionError("never braked")


def test_one_old_sample_reread_by_catch_up_ticks_is_no_runaway():
    cfg = ControllerConfig(stall_check_ms=0.0)
    ctl, clock, m = _to_brake(cfg)
    assert cfg.current_mA > cfg.current_margin_mA
    m.current_mA = cfg.current_mA  # the sample still shows the charge current ...
    for _ in range(3 * cfg.current_fault_ticks):  # ... and no newer one arrives
        clock.advance_us(cfg.tick_period_us // 4)  # ticks catching up after a stall
        out = ctl.step(clock.now, m)
        assert out.state != FAULT, ctl.fault_code


def test_a_drive_that_keeps_its_current_is_a_runaway_after_the_set_samples():
    cfg = ControllerConfig(stall_check_ms=0.0)
    ctl, clock, m = _to_brake(cfg)
    states = []
    for _ in range(cfg.current_fault_ticks + 3):
        clock.advance_us(cfg.tick_period_us)
        m.set_drive(clock.now, 0, 0, 0x0237)  # a fresh sample each tick
        m.current_mA = cfg.current_mA  # beyond the zero command
        states.append(ctl.step(clock.now, m).state)
    assert ctl.fault_code == FAULT_CURRENT
    # samples received within the response time (two periods) of the drop are allowed
    # the old command; from then on cfg.current_fault_ticks samples over it fault
    assert states.index(FAULT) == 2 + cfg.current_fault_ticks - 1


def test_a_sample_over_then_one_under_resets_the_count():
    cfg = ControllerConfig(stall_check_ms=0.0)
    ctl, clock, m = _to_brake(cfg)
    for k in range(4 * cfg.current_fault_ticks):
        clock.advance_us(cfg.tick_period_us)
        m.set_drive(clock.now, 0, 0, 0x0237)
        m.current_mA = 0 if k % (cfg.current_fault_ticks - 1) == 0 else cfg.current_mA
        assert ctl.step(clock.now, m).state != FAULT
