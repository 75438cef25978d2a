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
        self.prev_brake = 0
        self.prev_hops = 0
        self.out = None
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
        if draw == 0:
            self.clock.advance_us(self.cfg.stale_after_us + gap)
            self._step()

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
        age = ticks_diff(self.clock.now, m.stamp_us)
        return (
            m.drive_fault != 0
            or (m.statusword & 0x8) != 0
            or m.brake_fault != 0
            or (active and abs(age) > cfg.stale_after_us)
            or abs(rpm) > cfg.overspeed_rpm
        )

    def _step(self):
        cfg = self.cfg
        before = self.ctl.state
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
