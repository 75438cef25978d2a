"""Staleness (firmware/freshness.py): a silent drive faults in time, a stalled host
whose answer is not in yet does not (plain asserts: CPython and MicroPython)."""

from firmware.clock import VirtualClock
from firmware.config import ControllerConfig
from firmware.controller import HopController
from firmware.measurement import Measurement
from firmware.states import CHARGE, FAULT, FAULT_STALE, IDLE
from firmware.ticks import ticks_diff

SW_ENABLED = 0x0237


def _started(cfg=None):
    cfg = cfg or ControllerConfig(stall_check_ms=0.0)
    ctl = HopController(cfg)
    clock = VirtualClock(1000)
    m = Measurement()
    m.set_drive(clock.now, 0, 0, SW_ENABLED)
    ctl.start()
    return cfg, ctl, clock, m


def _tick(ctl, clock, m, dt_us, fresh):
    clock.advance_us(dt_us)
    if fresh:
        m.set_drive(clock.now, 0, 0, SW_ENABLED)
    return ctl.step(clock.now, m)


def _on_time(ctl, clock, m, n):
    for _ in range(n):
        out = _tick(ctl, clock, m, ctl.cfg.tick_period_us, True)
        assert out.state == CHARGE, out.fault


def test_a_silent_drive_faults_just_past_the_bound_when_the_host_ticks_on_time():
    cfg, ctl, clock, m = _started()
    _on_time(ctl, clock, m, 20)
    last = m.stamp_us
    n = 0
    while True:
        n += 1
        out = _tick(ctl, clock, m, cfg.tick_period_us, False)
        if out.state == FAULT:
            break
        assert n < 100
    assert out.fault == FAULT_STALE and out.motor_torque_uNm == 0 and out.current_mA == 0
    # the first tick more than stale_after_us after the last sample, as before
    assert ticks_diff(clock.now, last) == cfg.stale_after_us + cfg.tick_period_us


def test_a_host_stall_whose_answer_is_not_in_yet_is_no_fault():
    cfg, ctl, clock, m = _started()
    _on_time(ctl, clock, m, 20)
    stall_us = 15000  # beyond stale_after_us (10 ms), within twice it
    out = _tick(ctl, clock, m, stall_us, False)  # the host comes back; the drive's answer is on its way
    assert ticks_diff(clock.now, m.stamp_us) > cfg.stale_after_us  # the old rule: "stale measurement"
    assert out.state == CHARGE, out.fault
    out = _tick(ctl, clock, m, 50, False)  # a tick catching up, still nothing in
    assert out.state == CHARGE, out.fault
    out = _tick(ctl, clock, m, cfg.tick_period_us, True)  # the answer
    assert out.state == CHARGE, out.fault
    _on_time(ctl, clock, m, 50)


def test_a_drive_still_silent_after_a_host_stall_faults_by_twice_the_bound():
    cfg, ctl, clock, m = _started()
    _on_time(ctl, clock, m, 20)
    last = m.stamp_us
    out = _tick(ctl, clock, m, 15000, False)
    assert out.state == CHARGE
    while out.state != FAULT:
        out = _tick(ctl, clock, m, cfg.tick_period_us, False)
    assert out.fault == FAULT_STALE
    assert ticks_diff(clock.now, last) <= 2 * cfg.stale_after_us + cfg.tick_period_us


def test_a_slow_host_and_a_dead_drive_fault_by_twice_the_bound():
    cfg, ctl, clock, m = _started()
    _on_time(ctl, clock, m, 20)
    last = m.stamp_us
    out = None
    for _ in range(20):  # every tick 3 periods late (an overrun bound above that lets it run)
        out = _tick(ctl, clock, m, 4 * cfg.tick_period_us, False)
        if out.state == FAULT:
            break
    assert out.state == FAULT and out.fault == FAULT_STALE
    # at the first tick past twice the bound
    assert ticks_diff(clock.now, last) <= 2 * cfg.stale_after_us + 4 * cfg.tick_period_us


def test_repeated_host_stalls_with_the_drive_answering_every_tick_are_no_fault():
    cfg, ctl, clock, m = _started()
    for i in range(300):
        late = i % 7 == 3
        # a stall of 12 ms: its tick finds nothing new, the one after finds the answer
        out = _tick(ctl, clock, m, 12000 if late else cfg.tick_period_us, not late)
        assert out.state == CHARGE, (i, out.fault)


def test_silence_heard_while_idle_counts_when_the_run_starts():
    cfg = ControllerConfig(stall_check_ms=0.0)
    ctl = HopController(cfg)
    clock = VirtualClock(1000)
    m = Measurement()
    m.set_drive(clock.now, 0, 0, SW_ENABLED)
    for _ in range(cfg.stale_after_us // cfg.tick_period_us + 2):  # IDLE: no fault, but heard
        clock.advance_us(cfg.tick_period_us)
        assert ctl.step(clock.now, m).state == IDLE
    ctl.start()
    clock.advance_us(cfg.tick_period_us)
    out = ctl.step(clock.now, m)
    assert out.state == FAULT and out.fault == FAULT_STALE


def test_a_sample_stamped_in_the_future_is_stale():
    cfg, ctl, clock, m = _started()
    _on_time(ctl, clock, m, 5)
    clock.advance_us(cfg.tick_period_us)
    m.set_drive(clock.now + cfg.stale_after_us + 1, 0, 0, SW_ENABLED)
    out = ctl.step(clock.now, m)
    assert out.state == FAULT and out.fault == FAULT_STALE


def test_staleness_survives_the_clock_wrap():
    cfg = ControllerConfig(stall_check_ms=0.0)
    ctl = HopController(cfg)
    clock = VirtualClock((1 << 30) - 5000)  # firmware.ticks wraps at 2**30 us
    m = Measurement()
    m.set_drive(clock.now, 0, 0, SW_ENABLED)
    ctl.start()
    _on_time(ctl, clock, m, 20)  # across the wrap
    out = _tick(ctl, clock, m, 15000, False)
    assert out.state == CHARGE
    n = 0
    while out.state != FAULT:
        out = _tick(ctl, clock, m, cfg.tick_period_us, False)
        n += 1
    assert out.fault == FAULT_STALE and n <= 6
