"""The brake-stop check ("brake not stopping the flywheel"): after a brake command the
relative speed must fall to ``brake_stop_rpm`` within ``brake_stop_ms``, whatever the
board reports (a hobby servo has no position feedback, so its IN_PLACE is a prediction).

Plain asserts only: these run under pytest on CPython and inside MicroPython."""

from firmware.clock import VirtualClock
from firmware.config import ControllerConfig
from firmware.controller import HopController
from firmware.measurement import Measurement
from firmware.states import BRAKE, CHARGE, FAULT, FAULT_BRAKE_STOP, FAULT_NONE, fault_name
from firmware.ticks import ticks_add, ticks_diff
from tests.firmware.test_config import _refused

ENABLED = 0x0237
WRAP_START_US = (1 << 30) - 100000  # the clock wraps 100 ms into the run


class _Rig:
    """The controller against a stand-in: the speed rises 20 rpm per tick under torque
    (to 1500 rpm at most),
    and the brake stops it ``stop_after_ticks`` ticks after the command (None: never, a
    stalled servo). The board's replies (ACK, IN_PLACE) are given as a real image gives
    them: at its predicted times, whether the block moved or not."""

    def __init__(self, cfg, stop_after_ticks=None, start_us=0, residual_rpm=0):
        self.cfg = cfg
        self.ctl = HopController(cfg)
        self.clock = VirtualClock(start_us)
        self.m = Measurement()
        self.rpm = 0
        self.stop_after = stop_after_ticks
        self.residual = residual_rpm  # what a stopped flywheel reads (encoder noise, creep)
        self.braked_ticks = -1
        self.m.set_drive(self.clock.now, 0, 0, ENABLED)
        self.ctl.start()

    def tick(self):
        cfg = self.cfg
        out = self.ctl.out
        self.clock.advance_us(cfg.tick_period_us)
        if out.motor_torque_uNm != 0 and self.rpm < 1500:  # the trigger speed is 1352 rpm
            self.rpm += 20
        if out.brake:
            self.braked_ticks += 1
            self.m.brake_engaged = 1
            self.m.brake_in_place = 1 if self.braked_ticks >= 20 else 0  # the prediction
            if self.stop_after is not None and self.braked_ticks >= self.stop_after:
                self.rpm = self.residual
        else:
            self.braked_ticks = -1
            self.m.brake_engaged = 0
        self.m.set_drive(self.clock.now, self.rpm * cfg.motor_direction, 0, ENABLED)
        return self.ctl.step(self.clock.now, self.m)

    def run_until_fault(self, max_ticks=1000):
        """Ticks until FAULT (AssertionError if none within ``max_ticks``)."""
        for _ in range(max_ticks):
            if self.tick().state == FAULT:
                return self.ctl.out
        raise AssertionError("no fault within %d ticks" % max_ticks)

    def run_until_brake(self, max_ticks=2000):
        for k in range(max_ticks):
            if self.tick().state == BRAKE:
                return self.clock.now
        raise AssertionError("no brake command")


def test_the_default_is_the_brake_hold_and_the_release_speed():
    cfg = ControllerConfig()
    assert cfg.brake_stop_ms == cfg.brake_hold_ms == 250.0
    assert cfg.brake_stop_us == 250000 and cfg.brake_stop_rpm == 50
    assert ControllerConfig(brake_hold_ms=180.0).brake_stop_us == 180000  # follows the hold
    assert ControllerConfig(brake_release_rpm=80).brake_stop_rpm == 80
    assert ControllerConfig(brake_stop_ms=0.0).brake_stop_us == 0  # off
    assert fault_name(FAULT_BRAKE_STOP) == "brake not stopping the flywheel"


def test_bad_brake_stop_settings_are_refused_with_the_reason():
    assert "brake_stop_ms = 5001.0 ms is out of range [0.0, 5000.0] ms" in _refused(brake_stop_ms=5001.0)
    assert "brake_stop_ms = 300.0 ms exceeds brake_hold_ms = 250.0 ms" in _refused(brake_stop_ms=300.0)
    assert "brake_stop_rpm = 0 rpm is out of range" in _refused(brake_stop_rpm=0)
    assert "must be below half the trigger speed" in _refused(brake_stop_rpm=1000)
    assert "must not be below brake_release_rpm = 60 rpm" in _refused(brake_release_rpm=60, brake_stop_rpm=40)


def test_a_stalled_servo_faults_at_the_stop_time_with_the_safe_outputs():
    cfg = ControllerConfig(stall_check_ms=0.0)
    rig = _Rig(cfg, stop_after_ticks=None)
    t_brake = rig.run_until_brake()
    last = None
    for _ in range(400):
        out = rig.tick()
        if out.state == FAULT:
            break
        last = out.state
    assert out.state == FAULT and rig.ctl.fault_code == FAULT_BRAKE_STOP, fault_name(rig.ctl.fault_code)
    assert last == BRAKE  # caught before the hold ran out and released the brake
    assert ticks_diff(rig.clock.now, t_brake) == cfg.brake_stop_us
    assert out.motor_torque_uNm == 0 and out.current_mA == 0 and out.brake == 0
    assert rig.ctl.fault_detail == rig.rpm  # the speed it still had
    assert rig.m.brake_in_place == 1  # the board said the block was in all the while


def test_a_brake_that_stops_the_flywheel_never_faults_over_many_hops():
    for stop_after in (2, 60, 200):  # at once, a slow servo, just inside the 250 ms
        cfg = ControllerConfig(stall_check_ms=0.0)
        rig = _Rig(cfg, stop_after_ticks=stop_after)
        for _ in range(5000):
            assert rig.tick().state != FAULT, (stop_after, fault_name(rig.ctl.fault_code))
        assert rig.ctl.hops >= 5


def test_one_tick_too_late_faults_one_tick_in_time_does_not():
    ticks = 250  # the stop time in ticks of the default configuration
    for stop_after, faults in ((ticks - 1, False), (ticks, True)):
        cfg = ControllerConfig(stall_check_ms=0.0)
        rig = _Rig(cfg, stop_after_ticks=stop_after)
        rig.run_until_brake()
        states = [rig.tick().state for _ in range(ticks + 5)]
        assert (FAULT in states) == faults, (stop_after, fault_name(rig.ctl.fault_code))


def test_a_residual_speed_at_the_threshold_counts_as_stopped():
    for residual, code in ((50, FAULT_NONE), (51, FAULT_BRAKE_STOP)):
        cfg = ControllerConfig(stall_check_ms=0.0, brake_release_rpm=10)
        rig = _Rig(cfg, stop_after_ticks=5, residual_rpm=residual)
        rig.run_until_brake()
        for _ in range(300):
            if rig.tick().state == FAULT:
                break
        assert rig.ctl.fault_code == code, (residual, fault_name(rig.ctl.fault_code))


def test_the_check_works_with_the_other_motor_direction_and_across_the_clock_wrap():
    cfg = ControllerConfig(stall_check_ms=0.0, motor_direction=-1)
    rig = _Rig(cfg, stop_after_ticks=None, start_us=WRAP_START_US)
    t_brake = rig.run_until_brake()
    assert rig.m.velocity_rpm < 0
    rig.run_until_fault()
    assert rig.ctl.fault_code == FAULT_BRAKE_STOP
    assert rig.clock.now == ticks_add(t_brake, cfg.brake_stop_us)
    # with the wrap in the window: the brake came before it, the fault after
    assert t_brake > (1 << 29) and rig.clock.now < (1 << 29)


def test_off_means_never():
    cfg = ControllerConfig(stall_check_ms=0.0, brake_stop_ms=0.0)
    rig = _Rig(cfg, stop_after_ticks=None)
    rig.run_until_brake()
    states = [rig.tick().state for _ in range(1000)]
    # without the check the controller gives the brake up at each hold and brakes again
    assert FAULT not in states and CHARGE in states and rig.ctl.hops >= 4


def test_a_quick_re_brake_does_not_postpone_the_fault():
    # a hold shorter than the stop time: BRAKE ends, the speed is still high, CHARGE
    # brakes again at once; the deadline stays the first command's
    cfg = ControllerConfig(stall_check_ms=0.0, brake_hold_ms=250.0, brake_stop_ms=200.0, flight_pause_ms=20.0)
    rig = _Rig(cfg, stop_after_ticks=None)
    t_brake = rig.run_until_brake()
    hops = rig.ctl.hops
    rig.run_until_fault()
    assert ticks_diff(rig.clock.now, t_brake) == 200000 and rig.ctl.hops == hops


def test_reset_clears_the_fault_and_a_good_brake_runs_on():
    cfg = ControllerConfig(stall_check_ms=0.0)
    rig = _Rig(cfg, stop_after_ticks=None)
    rig.run_until_brake()
    rig.run_until_fault()
    assert rig.ctl.reset() and rig.ctl.fault_code == FAULT_NONE
    rig.stop_after = 3  # the servo works again
    rig.rpm = 0
    assert rig.ctl.start()
    for _ in range(2000):
        assert rig.tick().state != FAULT
