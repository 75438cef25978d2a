"""The controller through whole hop cycles on a scripted stand-in (plain asserts)."""

from firmware.clock import VirtualClock
from firmware.config import ControllerConfig
from firmware.controller import HopController
from firmware.measurement import Measurement
from firmware.states import BRAKE, CHARGE, FAULT, FAULT_STALE, FLIGHT, IDLE


def _run(cfg, ticks, rise_rpm=5, start_us=0):
    ctl = HopController(cfg)
    clock = VirtualClock(start_us)
    m = Measurement()
    rpm = 0
    m.set_drive(clock.now, 0, 0, 0x0237)
    ctl.start()
    trace = []
    for _ in range(ticks):
        clock.advance_us(cfg.tick_period_us)
        m.set_drive(clock.now, rpm * cfg.motor_direction, 0, 0x0237)
        out = ctl.step(clock.now, m)
        trace.append((clock.now, out.state, out.impulse_uNms))
        if out.motor_torque_uNm:
            rpm += rise_rpm
        elif out.brake:
            rpm = 0
    return ctl, trace


def _entries(trace, state):
    return [i for i in range(1, len(trace)) if trace[i][1] == state and trace[i - 1][1] != state]


def test_cycle_order_and_timing():
    cfg = ControllerConfig()
    ctl, trace = _run(cfg, 1500)
    brakes = _entries(trace, BRAKE)
    charges = _entries(trace, CHARGE)
    assert len(brakes) >= 3 and ctl.hops == len(brakes)
    trig_rpm = 0
    while cfg.impulse_uNms(trig_rpm) < cfg.impulse_limit_uNms:
        trig_rpm += 1
    # first charge from 0 rpm at 5 rpm per tick reaches the trigger speed
    assert brakes[0] == (trig_rpm + 4) // 5
    # torque resumes exactly the flight pause (100 ticks of 1 ms) after the brake
    assert charges[0] - brakes[0] == 100
    for i in brakes:
        assert trace[i][2] >= cfg.impulse_limit_uNms
    assert FLIGHT in [s for _, s, _ in trace]


def test_latency_compensation_brakes_earlier():
    plain, t0 = _run(ControllerConfig(), 600, rise_rpm=3)
    comp, t1 = _run(ControllerConfig(brake_latency_ms=20.0), 600, rise_rpm=3)
    b0 = _entries(t0, BRAKE)[0]
    b1 = _entries(t1, BRAKE)[0]
    # 20 ms of latency at 3 rpm per 1 ms tick is 60 rpm, i.e. 20 ticks earlier
    assert b0 - b1 == 20


def test_latency_compensation_never_predicts_more_than_the_torque_can_do():
    cfg = ControllerConfig(brake_latency_ms=20.0)
    # 0.16 Nm motor torque = 0.384 Nm at the flywheel; T (1/I_R + 1/I_S) = 384 rad/s^2:
    # 7.68 rad/s = 176 rpm at the motor in 20 ms
    assert cfg.latency_max_rise_rpm == 176
    _, t0 = _run(ControllerConfig(), 400, rise_rpm=10)
    _, t1 = _run(cfg, 400, rise_rpm=10)
    trig = 0
    while cfg.impulse_uNms(trig) < cfg.impulse_limit_uNms:
        trig += 1
    # 10 rpm per tick would predict 200 rpm ahead; the cap allows 176
    ceil10 = lambda v: (v + 9) // 10
    assert _entries(t0, BRAKE)[0] - _entries(t1, BRAKE)[0] == ceil10(trig) - ceil10(trig - 176)


def test_cycle_survives_clock_wrap():
    cfg = ControllerConfig()
    _, wrapped = _run(cfg, 800, start_us=(1 << 30) - 150000)
    _, plain = _run(cfg, 800)
    assert [s for _, s, _ in wrapped] == [s for _, s, _ in plain]


def test_stale_measurement_faults_in_the_same_tick():
    cfg = ControllerConfig()
    ctl = HopController(cfg)
    clock = VirtualClock(0)
    m = Measurement()
    m.set_drive(clock.now, 0, 0, 0x0237)
    ctl.start()
    clock.advance_us(cfg.stale_after_us)
    assert ctl.step(clock.now, m).state == CHARGE
    clock.advance_us(1)
    out = ctl.step(clock.now, m)
    assert out.state == FAULT and out.fault == FAULT_STALE and out.motor_torque_uNm == 0
    m.set_drive(clock.now, 0, 0, 0x0237)
    assert ctl.step(clock.now, m).state == FAULT  # latched
    assert ctl.reset() and ctl.state == IDLE
