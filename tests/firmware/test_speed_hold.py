"""The speed hold on the stand-in robot (tests/firmware/hold_world.py): the pin probe
finds the pins, each hop meets its pin at the trigger speed, the torque is never on
while a pin rests on the block, and the ticks allocate nothing (MicroPython)."""

import gc

from firmware.clock import VirtualClock
from firmware.config import ControllerConfig
from firmware.controller import HopController
from firmware.measurement import Measurement
from firmware.states import BRAKE, CHARGE, FAULT, FLIGHT, IDLE
from firmware.speed_hold import _PROBE_STILL_TICKS
from tests.firmware.hold_world import PITCH16, HoldWorld


def _cfg(**kw):
    d = dict(speed_hold=1, encoder_counts_per_rev=4096, stall_check_ms=0.0)
    for k in kw:
        d[k] = kw[k]
    return ControllerConfig(**d)


class _Rig:
    def __init__(self, cfg, pin_phase16=20000, drift16=-3, seed=5, travel_ticks=30):
        self.cfg = cfg
        self.ctl = HopController(cfg)
        self.meas = Measurement()
        self.clock = VirtualClock((1 << 30) - 700000)  # wraps 0.7 s in
        self.world = HoldWorld(self.meas, pin_phase16=pin_phase16, seed=seed, travel_ticks=travel_ticks)
        self.world.drift16 = drift16
        self.cur = 0
        self.brake = 0
        self.max_cur = 0
        self.states = [0] * 8

    def tick(self):
        w = self.world
        w.step(self.cur, self.brake, 1000)
        now = self.clock.advance_us(1000)
        w.publish(now, self.cfg.motor_direction)
        out = self.ctl.step(now, self.meas)
        self.cur = out.current_mA * self.cfg.motor_direction
        self.brake = out.brake
        a = self.cur if self.cur >= 0 else -self.cur
        if a > self.max_cur:
            self.max_cur = a
        self.states[out.state] += 1
        return out

    def run(self, n):
        k = 0
        while k < n:
            self.tick()
            k += 1

    def probe(self, limit=4000):
        assert self.ctl.find_pins()
        k = 0
        while k < limit:
            self.tick()
            k += 1
            if self.ctl.state == IDLE:
                return k
        return -1


def _phase_error16(rig):
    """Learned phase against the world's true one, in 1/16 counts (0 = exact)."""
    w = rig.world
    true = (w.pos16 - w.pin_phase16) % PITCH16
    d = (rig.ctl.hold.phase16 - true) % PITCH16
    return d if d < PITCH16 // 2 else d - PITCH16


def test_probe_finds_the_pins():
    for phase in (0, 7000, 33333, 52000):
        rig = _Rig(_cfg(), pin_phase16=phase)
        rig.run(5)
        ticks = rig.probe()
        assert ticks > 0, "the probe did not end"
        assert rig.ctl.hold.pin_known == 1
        assert rig.ctl.hops == 0  # the probe is no hop
        assert rig.world.locks == 1
        assert abs(_phase_error16(rig)) <= 16 * 4, _phase_error16(rig)
        # the probe may push a pin onto the block, at its small current, until it sees
        # the collapse or the counts standing still
        assert rig.max_cur <= rig.cfg.probe_limit_mA
        assert rig.world.driven_locked_max <= _PROBE_STILL_TICKS + 3


def _hops(rig, n_ticks):
    target16 = rig.cfg.hold_target_rpm * 16
    worst = 0
    locks = rig.world.locks
    k = 0
    while k < n_ticks:
        rig.tick()
        if rig.world.locks != locks:
            locks = rig.world.locks
            e = rig.world.lock_rpm16 - target16
            if e < 0:
                e = -e
            if e > worst:
                worst = e
        k += 1
    return worst


def test_hops_meet_the_pin_at_the_trigger_speed_undriven():
    for drift in (-4, 0, 4):
        for direction in (1, -1):
            cfg = _cfg(motor_direction=direction)
            rig = _Rig(cfg, drift16=drift, pin_phase16=11111 + 5000 * drift)
            rig.probe()
            rig.world.driven_locked_max = 0
            rig.ctl.start()
            worst16 = _hops(rig, 3000)
            assert rig.ctl.hops >= 4 and rig.world.locks >= rig.ctl.hops
            # within 1 % of the trigger speed as the pin meets the block
            assert worst16 * 100 <= cfg.hold_target_rpm * 16, (worst16, cfg.hold_target_rpm)
            assert rig.world.driven_locked_max == 0, "torque while a pin rested on the block"
            assert rig.max_cur <= cfg.hold_limit_mA <= cfg.current_limit_mA
            assert rig.states[FAULT] == 0


def test_without_the_probe_the_first_hop_coasts_onto_its_pin():
    rig = _Rig(_cfg(), drift16=2)
    rig.ctl.start()
    _hops(rig, 1500)
    assert rig.ctl.hops >= 2 and rig.ctl.hold.pin_known == 1
    assert rig.world.driven_locked_max == 0


def test_charge_waits_for_the_block_out():
    # a slow servo: the flight pause ends before the block leaves the gap
    rig = _Rig(_cfg(flight_pause_ms=20.0), travel_ticks=60)
    rig.probe()
    rig.ctl.start()
    k = 0
    while k < 2500:
        out = rig.tick()
        if out.state == CHARGE:
            assert not rig.world.block_in and not rig.world.locked
        k += 1
    assert rig.ctl.hops >= 2


def test_hold_off_keeps_todays_law():
    cfg = ControllerConfig(encoder_counts_per_rev=4096, stall_check_ms=0.0)
    rig = _Rig(cfg)
    assert not rig.ctl.find_pins()  # no probe without the hold
    rig.ctl.start()
    k = 0
    while k < 1500:
        out = rig.tick()
        if out.state == BRAKE or out.state == FLIGHT:
            assert out.current_mA == 0
        k += 1
    assert rig.ctl.hops >= 1


def _measure(rig, n):
    if not hasattr(gc, "mem_alloc"):
        rig.run(n)
        return 0
    gc.collect()
    gc.disable()
    try:
        a = gc.mem_alloc()
        rig.run(n)
        b = gc.mem_alloc()
    finally:
        gc.enable()
    return b - a


def test_hold_and_probe_allocate_nothing():
    rig = _Rig(_cfg(), drift16=-3)
    rig.run(20)
    assert rig.ctl.find_pins()
    grown = _measure(rig, 700)
    assert grown == 0, "%d bytes allocated in the probe" % grown
    assert rig.ctl.state == IDLE and rig.ctl.hold.pin_known
    rig.ctl.start()
    rig.run(300)
    rig.states = [0] * 8
    grown = _measure(rig, 1500)
    assert grown == 0, "%d bytes allocated in 1500 hold ticks" % grown
    assert rig.states[CHARGE] > 0 and rig.states[BRAKE] > 0 and rig.states[FLIGHT] > 0, rig.states


def test_the_check_sees_torque_against_the_block():
    # the same rig with the pin timing taken out: the hold then drives pins onto the block
    rig = _Rig(_cfg(), drift16=-4, pin_phase16=11111)
    rig.probe()
    rig.world.driven_locked_max = 0
    rig.ctl.hold._pin_near = lambda now_us, rpm: False
    rig.ctl.start()
    _hops(rig, 3000)
    assert rig.world.driven_locked_max >= 1


def test_unknown_travel_stops_the_torque_at_the_brake_command():
    """Issue 28.6: no pre-flight engage test (servo_travel_ms 0) and no probe: the travel
    is unknown, so the block may be in from the brake command on; the torque stops
    there and not once IN_PLACE has crossed the link (here 2 ticks after the block)."""
    rig = _Rig(_cfg(), drift16=2)
    rig.world.report_lag = 2
    assert rig.ctl.hold.travel_us == 0
    rig.ctl.start()
    k = 0
    while k < 3000 and rig.ctl.hops == 0:
        rig.tick()
        k += 1
    assert rig.ctl.hops == 1
    while k < 3000 and rig.ctl.hold.travel_us == 0:
        out = rig.tick()
        assert out.current_mA == 0, "torque with the travel unknown"
        k += 1
    assert rig.world.driven_in == 0



def test_travel_is_learned_when_the_speed_collapses_before_in_place():
    """Issue 28.6: no engage test, the travel unknown (0); the first hop's pin meets the
    block a tick after it is in, before the board's IN_PLACE has crossed the link (2
    ticks), so the controller is in FLIGHT with the RELEASE sent when the engage's
    IN_PLACE arrives. The client still counts it and the hold learns the ACK to
    IN_PLACE travel from it (the world's 30 ticks) for the next hop."""
    rig = _Rig(_cfg(), drift16=2, pin_phase16=6000)
    rig.world.report_lag = 2
    hold = rig.ctl.hold
    assert hold.travel_us == 0
    rig.ctl.start()
    k = 0
    while k < 3000 and rig.ctl.state != FLIGHT or rig.ctl.hops == 0:
        rig.tick()
        k += 1
    assert rig.ctl.hops == 1 and not rig.world.in_place, "the case: the collapse before IN_PLACE"
    assert rig.world.locks == 1
    while k < 3000 and rig.ctl.state == FLIGHT:
        rig.tick()
        k += 1
    assert rig.ctl.state == CHARGE
    assert hold.travel_us == rig.world.travel_ticks * 1000, "travel not learned after the collapse"
    while k < 3000 and rig.ctl.hops < 3:
        rig.tick()
        k += 1
    assert rig.ctl.hops == 3 and rig.world.driven_locked_max == 0 and rig.states[FAULT] == 0
