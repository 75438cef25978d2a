"""Rule-based state machine over the hop controller, against a model of its contract.

Invariants are checked after every tick: torque only in CHARGE and equal to T there;
never torque and brake together; one brake per cycle; the flight pause between a brake
command and the next torque; every fault reaches FAULT in the same tick and stays until
reset; no command beyond a limit; the impulse estimate at each brake within the
resolution implied by the tick period and the measurement quantization.
"""

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

from firmware.clock import VirtualClock
from firmware.config import ControllerConfig
from firmware.controller import HopController
from firmware.measurement import Measurement
from firmware.states import BRAKE, CHARGE, FAULT, FLIGHT, IDLE, STOP
from firmware.ticks import ticks_diff
from tests.firmware.hold_world import PITCH16, HoldWorld
from tests.silence_model import SilenceModel

MAX_RISE_RPM = 12  # largest per-tick speed rise the stand-in produces while charging
RARE = st.integers(0, 5)


class ControllerMachine(RuleBasedStateMachine):
    @initialize(
        torque=st.floats(0.1, 0.3),
        limit=st.floats(0.04, 0.07),
        latency_ms=st.sampled_from([0.0, 0.0, 5.0, 20.0]),
        pause_ms=st.sampled_from([50.0, 100.0, 150.0]),
        hold_ms=st.sampled_from([20.0, 80.0, 200.0]),
        start_us=st.integers(0, (1 << 30) - 1),
        direction=st.sampled_from([1, -1]),
    )
    def setup(self, torque, limit, latency_ms, pause_ms, hold_ms, start_us, direction):
        self.cfg = ControllerConfig(
            motor_torque_Nm=torque,
            impulse_limit_Nms=limit,
            brake_latency_ms=latency_ms,
            flight_pause_ms=pause_ms,
            brake_hold_ms=hold_ms,
            motor_direction=direction,
            stall_check_ms=0.0,  # the stand-in's random rise may legitimately stall: tested apart
        )
        self.ctl = HopController(self.cfg)
        self.clock = VirtualClock(start_us)
        self.meas = Measurement()
        self.meas.set_drive(self.clock.now, 0, 0, 0x0237)
        self.speed = 0  # charging-direction speed of the stand-in, rpm
        self.published_speed = 0  # the speed in the last sample given to the controller
        self.last_jump = 0  # its rise over the sample before: several ticks' rises if some were not fresh
        self.latched = False
        self.last_brake_us = None
        self.stop_armed_us = None  # the brake command the brake-stop check waits on
        self.prev_brake = 0
        self.prev_hops = 0
        self.out = None
        self.silence = SilenceModel(self.cfg)
        self.ctl.start()

    # --- the world ---------------------------------------------------------------------
    def _publish(self):
        self.meas.set_drive(self.clock.now, self.speed * self.cfg.motor_direction, 0, self.meas.statusword)
        self.last_jump = self.speed - self.published_speed
        self.published_speed = self.speed

    @rule(dt=st.integers(500, 1500), rise=st.integers(0, MAX_RISE_RPM), fresh=st.booleans(),
          collapse=st.booleans())
    def tick(self, dt, rise, fresh, collapse):
        self.clock.advance_us(dt)
        out = self.out
        if out is not None and out.motor_torque_uNm != 0:
            self.speed += rise
        elif out is not None and out.brake and collapse:
            self.speed = 0  # a pin met the block
        if fresh or self.ctl.state in (IDLE, STOP, FAULT):
            self._publish()
        self._step()

    @rule(steps=st.integers(1, 600))
    def run_cycles(self, steps):
        """Many regular ticks: enough to charge, brake and fly."""
        for _ in range(steps):
            self.clock.advance_us(self.cfg.tick_period_us)
            out = self.out
            if out is not None and out.motor_torque_uNm != 0:
                self.speed += MAX_RISE_RPM
            elif out is not None and out.brake:
                self.speed = 0
            self._publish()
            self.ctl.start()
            self._step()

    # Disruptions fire on one draw in RARE so that most runs also see whole hop cycles.
    @rule(code=st.integers(1, 0xFFFF), draw=RARE)
    def drive_fault(self, code, draw):
        if draw == 0:
            self.meas.drive_fault = code

    @rule(draw=RARE)
    def statusword_fault(self, draw):
        if draw == 0:
            self.meas.statusword = 0x0108

    @rule(code=st.integers(1, 20), draw=RARE)
    def brake_fault(self, code, draw):
        if draw == 0:
            self.meas.brake_fault = code

    @rule(extra=st.integers(1, 5000), draw=RARE)
    def overspeed(self, extra, draw):
        if draw == 0:
            self.speed = self.cfg.overspeed_rpm + extra

    @rule(draw=RARE)
    def measurement_lost(self, draw):
        if draw == 0:
            self.meas.valid = 0

    @rule(gap=st.integers(1, 20000), draw=RARE)
    def stale(self, gap, draw):
        """The host stalls beyond the staleness bound; the drive's answer is not in yet
        at its first tick (a fault only when the sample is older than twice the bound)."""
        if draw == 0:
            self.clock.advance_us(self.cfg.stale_after_us + gap)
            self._step()

    @rule(extra=st.integers(1, 5), draw=RARE)
    def drive_silent(self, extra, draw):
        """The drive stops answering while the host ticks on time: FAULT once the
        silence passes the bound."""
        if draw != 0:
            return
        active = self.ctl.state in (CHARGE, BRAKE, FLIGHT)
        for _ in range(self.cfg.stale_after_us // self.cfg.tick_period_us + extra):
            self.clock.advance_us(self.cfg.tick_period_us)
            self._step()
        if active:
            assert self.latched, "a drive silent for more than stale_after_us did not fault"

    @rule()
    def start(self):
        was = self.ctl.state
        started = self.ctl.start()
        assert started == (was == IDLE)

    @rule(draw=RARE)
    def stop(self, draw):
        if draw != 0:
            return
        self.ctl.stop()
        self.stop_armed_us = None
        if not self.latched:
            assert self.ctl.state == STOP
        assert self.ctl.out.motor_torque_uNm == 0 and self.ctl.out.brake == 0

    @rule()
    def reset(self):
        was = self.ctl.state
        ok = self.ctl.reset()
        assert ok == (was in (FAULT, STOP))
        if ok:
            self.latched = False
            self.stop_armed_us = None
            self.meas.drive_fault = 0
            self.meas.brake_fault = 0
            self.meas.statusword = 0x0237
            self.speed = 0
            self._publish()
            self.ctl.start()

    # --- the model's expectations, checked at every tick ---------------------------------
    def _expected_fault(self, state_before):
        m, cfg = self.meas, self.cfg
        active = state_before in (CHARGE, BRAKE, FLIGHT)
        if not m.valid:
            return active
        rpm = m.velocity_rpm * cfg.motor_direction
        if self.stop_armed_us is not None and abs(rpm) <= cfg.brake_stop_rpm:
            self.stop_armed_us = None  # the brake stopped the flywheel
        not_stopped = (self.stop_armed_us is not None
                       and ticks_diff(self.clock.now, self.stop_armed_us) >= cfg.brake_stop_us)
        return (
            m.drive_fault != 0
            or (m.statusword & 0x8) != 0
            or m.brake_fault != 0
            or (active and self.stale_now)
            or abs(rpm) > cfg.overspeed_rpm
            or not_stopped
        )

    def _step(self):
        cfg = self.cfg
        before = self.ctl.state
        self.stale_now = self.silence.stale(self.clock.now, self.meas.stamp_us)  # every tick, as the controller
        expect_fault = self.latched or self._expected_fault(before)
        out = self.ctl.step(self.clock.now, self.meas)
        now = self.clock.now
        if expect_fault:
            assert out.state == FAULT, "fault condition did not reach FAULT in the same tick"
            self.latched = True
        else:
            assert out.state != FAULT
        # torque only in CHARGE, equal to the set value there
        if out.state == CHARGE:
            assert out.motor_torque_uNm == cfg.motor_torque_uNm and out.current_mA == cfg.current_mA
        else:
            assert out.motor_torque_uNm == 0 and out.current_mA == 0
        assert not (out.motor_torque_uNm != 0 and out.brake)
        assert abs(out.current_mA) <= cfg.current_limit_mA
        assert abs(out.motor_torque_uNm) <= round(cfg.motor_torque_limit_Nm * 1e6)
        # one brake per cycle: a brake command starts only from CHARGE, one hop at a time
        if out.brake and not self.prev_brake:
            assert before == CHARGE
            assert self.ctl.hops == self.prev_hops + 1
            self.last_brake_us = now
            if self.stop_armed_us is None:
                self.stop_armed_us = now  # a re-brake keeps the first deadline
            self._check_brake_impulse(out)
        else:
            assert self.ctl.hops == self.prev_hops
        if out.motor_torque_uNm != 0 and self.last_brake_us is not None:
            assert ticks_diff(now, self.last_brake_us) >= cfg.flight_pause_us
        self.prev_brake = out.brake
        self.prev_hops = self.ctl.hops
        self.out = out

    def _check_brake_impulse(self, out):
        cfg = self.cfg
        per_rpm = cfg.impulse_uNms(1 << 10) / float(1 << 10)
        # the sample that crossed the limit rose over the one before by one tick's rise,
        # or by several when samples in between were not fresh (the same value seen again)
        jump = max(self.last_jump, 0)
        if cfg.brake_latency_us == 0:
            assert out.impulse_uNms >= cfg.impulse_limit_uNms
            # that rise plus one rpm of quantization, plus rounding of the estimate
            assert out.impulse_uNms - cfg.impulse_limit_uNms <= per_rpm * (jump + 1) + 1
        else:
            # compensation triggers early, never after the uncompensated trigger point
            assert out.impulse_uNms <= cfg.impulse_limit_uNms + per_rpm * (jump + 1) + 1

    @invariant()
    def fault_latched(self):
        if self.latched:
            assert self.ctl.state == FAULT

    @invariant()
    def state_is_known(self):
        assert self.ctl.state in (IDLE, CHARGE, BRAKE, FLIGHT, FAULT, STOP)


ControllerMachine.TestCase.settings = settings(
    max_examples=150, stateful_step_count=60, deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
TestControllerStateMachine = ControllerMachine.TestCase


class HoldMachine(RuleBasedStateMachine):
    """The speed hold against a stand-in robot with a brake board and pins
    (tests/firmware/hold_world.py). Invariants after every tick: the torque is never on
    while a pin rests on the block for more than one tick (outside the pin probe, which
    pushes a pin onto the block at its small current on purpose); the current never
    exceeds the hold's limit (the probe's in the probe); torque in CHARGE is T, in BRAKE
    the hold's, zero elsewhere; CHARGE only with the block out of the gap; faults as in
    ControllerMachine."""

    @initialize(
        torque=st.floats(0.1, 0.3),
        limit=st.floats(0.04, 0.07),
        pause_ms=st.sampled_from([20.0, 100.0]),
        direction=st.sampled_from([1, -1]),
        start_us=st.integers(0, (1 << 30) - 1),
        pin_phase16=st.integers(0, PITCH16 - 1),
        travel_ticks=st.integers(15, 60),
        seed=st.integers(0, 65535),
        probe=st.booleans(),
    )
    def setup(self, torque, limit, pause_ms, direction, start_us, pin_phase16, travel_ticks, seed, probe):
        self.cfg = ControllerConfig(motor_torque_Nm=torque, impulse_limit_Nms=limit, flight_pause_ms=pause_ms,
                                    motor_direction=direction, stall_check_ms=0.0, speed_hold=1,
                                    encoder_counts_per_rev=4096)
        self.ctl = HopController(self.cfg)
        self.clock = VirtualClock(start_us)
        self.meas = Measurement()
        self.world = HoldWorld(self.meas, pin_phase16=pin_phase16, travel_ticks=travel_ticks, seed=seed)
        self.world.publish(self.clock.now, direction)
        self.cur = 0  # last command, charging direction
        self.brake = 0
        self.prev_state = IDLE
        self.driven = 0
        self.latched = False
        self.silence = SilenceModel(self.cfg)
        self.ctl.find_pins() if probe else self.ctl.start()

    def _expected_fault(self, state_before):
        m, cfg = self.meas, self.cfg
        active = state_before in (CHARGE, BRAKE, FLIGHT)
        rpm = m.velocity_rpm * cfg.motor_direction
        return (m.drive_fault != 0 or m.brake_fault != 0 or (m.statusword & 0x8) != 0
                or (active and self.stale_now) or abs(rpm) > cfg.overspeed_rpm)

    def _tick(self, dt_us, fresh, drift16):
        w, cfg = self.world, self.cfg
        w.drift16 = drift16
        w.step(self.cur, self.brake, dt_us)
        now = self.clock.advance_us(dt_us)
        if fresh:
            sw, df, bf = self.meas.statusword, self.meas.drive_fault, self.meas.brake_fault
            w.publish(now, cfg.motor_direction, sw)
            self.meas.drive_fault, self.meas.brake_fault = df, bf
        else:
            self.meas.brake_engaged, self.meas.brake_in_place = w.engaged, w.in_place
        before = self.ctl.state
        probing = self.ctl.probing
        self.stale_now = self.silence.stale(now, self.meas.stamp_us)
        expect_fault = self.latched or self._expected_fault(before)
        out = self.ctl.step(now, self.meas)
        if expect_fault:
            assert out.state == FAULT
            self.latched = True
        else:
            assert out.state != FAULT
        cur = out.current_mA * cfg.motor_direction
        lim = cfg.probe_limit_mA if (probing or self.ctl.probing) else cfg.hold_limit_mA
        assert abs(cur) <= lim <= cfg.current_limit_mA
        if out.state == CHARGE:
            assert out.current_mA == cfg.current_mA and out.brake == 0
            if self.prev_state != CHARGE:
                assert not w.block_in and not w.locked, "torque resumed with the block in the gap"
        elif out.state != BRAKE:
            assert out.current_mA == 0 and out.motor_torque_uNm == 0
        # the pin met the block in the last world step, or rests on it now
        if w.locked and cur != 0 and not self.ctl.probing and not probing:
            self.driven += 1
            assert self.driven <= 1, "torque against the engaged block for more than one tick"
        else:
            self.driven = 0
        self.cur, self.brake = cur, out.brake
        self.prev_state = out.state

    @rule(n=st.integers(1, 400), drift16=st.integers(-6, 6))
    def run_ticks(self, n, drift16):
        for _ in range(n):
            self._tick(self.cfg.tick_period_us, True, drift16)

    @rule(dt=st.integers(500, 1500), fresh=st.booleans(), drift16=st.integers(-6, 6))
    def tick(self, dt, fresh, drift16):
        self._tick(dt, fresh, drift16)

    @rule(code=st.integers(1, 0xFFFF), draw=RARE)
    def drive_fault(self, code, draw):
        if draw == 0:
            self.meas.drive_fault = code

    @rule(gap=st.integers(1, 20000), draw=RARE)
    def stale(self, gap, draw):
        if draw == 0 and self.ctl.state in (CHARGE, BRAKE, FLIGHT):
            self.clock.advance_us(self.cfg.stale_after_us + gap)
            self._tick(self.cfg.tick_period_us, False, 0)

    @rule(draw=RARE)
    def stop(self, draw):
        if draw == 0:
            self.ctl.stop()
            assert self.ctl.probing == 0 and self.ctl.out.current_mA == 0

    @rule()
    def reset_and_start(self):
        if self.ctl.reset():
            self.latched = False
            self.meas.drive_fault = 0
            self.meas.brake_fault = 0
            self.meas.statusword = 0x0237
        self.ctl.start()

    @rule()
    def find_pins(self):
        was = self.ctl.state
        assert self.ctl.find_pins() == (was == IDLE)

    @invariant()
    def fault_latched(self):
        if self.latched:
            assert self.ctl.state == FAULT


HoldMachine.TestCase.settings = settings(
    max_examples=60, stateful_step_count=40, deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
TestHoldStateMachine = HoldMachine.TestCase
