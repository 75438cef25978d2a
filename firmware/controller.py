"""The hop controller: the paper's control law (sections II-C and V) as a state machine.

The loop calls ``step(now_us, meas)`` once per control tick with the tick time and the
latest measurement, and applies the returned commands. IDLE -> CHARGE (torque T until
the impulse that braking now would transfer reaches dzeta_lim) -> BRAKE (torque zero,
brake commanded) -> FLIGHT (torque zero, brake released, until the flight pause after
the brake command) -> CHARGE ... Any fault latches FAULT (torque zero, brake released)
until ``reset()``; ``stop()`` is the operator stop.

A brake command must stop the flywheel: unless the relative speed falls to
``brake_stop_rpm`` within ``brake_stop_ms`` of it, FAULT_BRAKE_STOP. The board cannot
tell (a hobby servo has no position feedback: its IN_PLACE is the prediction of its
travel model), so a stalled servo or a block that misses the pins shows only here.

With ``speed_hold`` (firmware/speed_hold.py) BRAKE holds the trigger speed by current
commands until the engagement, with the torque off around every pin passage that may
meet the block, and FLIGHT ends only once the board reports the block out of the gap.

``step`` allocates nothing and uses only small-int arithmetic so that CPython and
MicroPython take identical decisions.
"""

from firmware.states import (
    BRAKE,
    CHARGE,
    FAULT,
    FAULT_BOUNDS,
    FAULT_BRAKE_LINK,
    FAULT_BRAKE_STOP,
    FAULT_CURRENT,
    FAULT_DRIVE,
    FAULT_EXTERNAL,
    FAULT_MISSING,
    FAULT_NONE,
    FAULT_OVERSPEED,
    FAULT_SENSOR,
    FAULT_STALE,
    FLIGHT,
    IDLE,
    STOP,
)
from firmware.ticks import ticks_diff
from firmware.compat import const
from firmware.speed_hold import SpeedHold, block_out
from firmware.freshness import Freshness

_STATUS_FAULT_BIT = const(0x0008)  # CiA 402 statusword bit 3


class TickRecord:
    """What one tick decided; the controller reuses one instance for every tick."""

    def __init__(self):
        self.t_us = 0
        self.state = IDLE
        self.velocity_rpm = 0
        self.statusword = 0
        self.motor_torque_uNm = 0  # at the motor shaft, signed
        self.current_mA = 0  # motor current setpoint, signed
        self.brake = 0  # 1 while the brake is commanded
        self.impulse_uNms = 0  # impulse that braking now would transfer
        self.fault = FAULT_NONE


class HopController:
    """Impulse-limit hop controller; ``config`` is a ``firmware.config.ControllerConfig``."""

    def __init__(self, config):
        self.cfg = config
        self.out = TickRecord()
        self.state = IDLE
        self.fault_code = FAULT_NONE
        self.fault_detail = 0  # drive or brake code that caused the fault, if any
        self.brake_t_us = 0  # tick of the last brake command
        self.hops = 0  # brake commands since construction
        self.brake_impulse_uNms = 0  # impulse estimate at the last brake command
        n = config.rate_window_ticks
        self._hist_rpm = [0] * n
        self._hist_t = [0] * n
        self._hist_i = 0
        self._hist_n = 0
        self._charge_t_us = 0  # tick CHARGE began, and the speed then (stall check)
        self._charge_rpm = 0
        self._stall_checked = 0
        self._prev_rpm = 0  # |speed| at the previous tick with a valid sample (jump check)
        self._prev_valid = 0
        # current check: |command| in force, and a larger one it replaced (at tick
        # _cmd_drop_us) whose effect a sample may still show; consecutive samples over
        self._cmd_mA = 0
        self._cmd_hi_mA = 0
        self._cmd_drop_us = 0
        self._cur_stamp_us = 0
        self._cur_seen = 0
        self._over_ticks = 0
        self.hold = SpeedHold(config) if config.speed_hold else None
        self.probing = 0  # 1 while the pin probe runs (find_pins)
        self._response_us = 2 * config.tick_period_us
        # brake-stop check: armed at a brake command, until a sample shows the stop
        self._stop_armed = 0
        self._stop_t_us = 0  # the command that armed it
        self.freshness = Freshness(config)  # staleness: the drive's silence as heard
        self._stale_now = 0

    # --- operator events (between ticks) -----------------------------------------
    def start(self):
        """IDLE -> CHARGE. Returns False (and changes nothing) in any other state.

        After an earlier brake the controller enters FLIGHT instead, so that the flight
        pause after that brake command holds even across a reset."""
        if self.state != IDLE:
            return False
        # with the hold, through FLIGHT: no torque before the board reports the block out
        self.state = FLIGHT if (self.hops or self.hold is not None) else CHARGE
        self._hist_n = 0
        self._stop_armed = 0
        self._stall_checked = 1 if self.hops else 0
        self._charge_t_us = -1  # stamped at the first CHARGE tick
        return True

    def find_pins(self):
        """IDLE -> the pin probe (speed hold only): brake in, then the flywheel turned at
        ``pin_probe_rpm`` within ``pin_probe_mA`` until a pin rests on the block, whose
        counts then tell where the pins are; brake out, back to IDLE. Before a run, so
        that the first hop already knows when the pins pass. False (nothing changes)
        elsewhere or without the hold."""
        if self.state != IDLE or self.hold is None:
            return False
        self.state = BRAKE
        self.probing = 1
        self.brake_t_us = -1  # stamped at the first tick
        self._prev_valid = 0
        return True

    def set_servo_travel(self, travel_us):
        """The servo's travel from ACK to IN_PLACE [us], measured before the run (the
        lab's pre-flight engage test, on the board's clock): the speed hold's first
        estimate of when the block may be in, until it learns its own at an
        engagement. Returns False (and changes nothing) without the hold."""
        if self.hold is None:
            return False
        self.hold.travel_us = travel_us
        return True

    def stop(self):
        """Operator stop: torque zero, brake released, STOP until ``reset()``.
        A latched FAULT stays FAULT so that its cause is not lost."""
        if self.state != FAULT:
            self.state = STOP
        self.probing = 0
        self._stop_armed = 0
        self._safe_outputs()

    def reset(self):
        """FAULT or STOP -> IDLE, clearing the fault. Returns False elsewhere."""
        if self.state != FAULT and self.state != STOP:
            return False
        self.state = IDLE
        self.fault_code = FAULT_NONE
        self.fault_detail = 0
        self.out.fault = FAULT_NONE
        self._prev_valid = 0
        self.probing = 0
        self._stop_armed = 0
        if self.hold is not None:
            self.hold.forget()
        return True

    def fault(self, code, detail=0):
        """Latch FAULT for a cause found outside the controller (e.g. loop overrun)."""
        if code == FAULT_NONE:
            code = FAULT_EXTERNAL
        if self.state != FAULT:
            self.state = FAULT
            self.fault_code = code
            self.fault_detail = detail
        self._safe_outputs()
        self.out.state = FAULT
        self.out.fault = self.fault_code

    # --- the tick ------------------------------------------------------------------
    def step(self, now_us, meas):
        """One control tick at ``now_us`` (ticks) with measurement ``meas``; returns the
        TickRecord whose torque/current/brake fields the loop must apply."""
        cfg = self.cfg
        out = self.out
        state = self.state
        rpm = meas.velocity_rpm * cfg.motor_direction
        out.t_us = now_us
        out.velocity_rpm = meas.velocity_rpm
        out.statusword = meas.statusword
        self._stale_now = self.freshness.stale(now_us, meas)  # every tick, in any state

        if state != FAULT:
            code = self._check(now_us, meas, rpm, state)
            if code != FAULT_NONE:
                self.state = FAULT
                self.fault_code = code
                state = FAULT
        if state != FAULT and self._stop_armed:
            if -cfg.brake_stop_rpm <= rpm <= cfg.brake_stop_rpm:
                self._stop_armed = 0  # (an invalid sample faulted above)
            elif ticks_diff(now_us, self._stop_t_us) >= cfg.brake_stop_us:
                # still turning at the deadline: the block never met a pin
                self.state = FAULT
                self.fault_code = FAULT_BRAKE_STOP
                self.fault_detail = rpm if rpm >= 0 else -rpm
                state = FAULT

        if meas.valid and -cfg.speed_bound_rpm <= rpm <= cfg.speed_bound_rpm:
            out.impulse_uNms = (rpm * cfg.impulse_num) >> cfg.impulse_shift
        else:
            out.impulse_uNms = 0
        hold = self.hold
        if hold is not None and meas.valid and state != FAULT:
            hold.sample(now_us, meas, rpm, meas.position_counts * cfg.motor_direction)

        if state == CHARGE:
            self._remember(now_us, rpm)
            if self._charge_t_us == -1:
                self._charge_t_us = now_us
                self._charge_rpm = rpm
            if not self._stall_checked and cfg.stall_check_us > 0:
                if ticks_diff(now_us, self._charge_t_us) >= cfg.stall_check_us:
                    self._stall_checked = 1
                    if rpm - self._charge_rpm < cfg.stall_min_rise_rpm:
                        self.state = FAULT
                        self.fault_code = FAULT_SENSOR
                        state = FAULT
        if state == CHARGE:
            if self._brake_due(now_us, rpm):
                state = BRAKE
                self.brake_t_us = now_us
                self.hops += 1
                self.brake_impulse_uNms = out.impulse_uNms
                if hold is not None:
                    hold.begin(now_us)
                if cfg.brake_stop_us > 0 and not self._stop_armed:
                    # a re-brake before the stop keeps the first deadline: a brake that
                    # never stops cannot postpone its own fault
                    self._stop_armed = 1
                    self._stop_t_us = now_us
        elif state == BRAKE and self.probing:
            if self.brake_t_us == -1:
                self.brake_t_us = now_us
                hold.begin(now_us, 1)
            if hold.engaged(rpm):
                state = FLIGHT
                hold.collapsed(now_us)
            elif ticks_diff(now_us, self.brake_t_us) >= cfg.probe_us:
                state = FLIGHT  # no pin met the block: the pins stay unknown
        elif state == BRAKE:
            held = ticks_diff(now_us, self.brake_t_us)
            if hold is not None and hold.engaged(rpm):
                state = FLIGHT
                hold.collapsed(now_us)
            elif held >= cfg.brake_hold_us or (-cfg.brake_release_rpm <= rpm <= cfg.brake_release_rpm):
                state = FLIGHT
        if state == FLIGHT and self.probing:
            hold.learn(now_us, meas, rpm, meas.position_counts * cfg.motor_direction)
            if not hold.learning() and block_out(meas):
                state = IDLE
                self.probing = 0
        elif state == FLIGHT:
            since = ticks_diff(now_us, self.brake_t_us)
            if hold is not None:
                hold.learn(now_us, meas, rpm, meas.position_counts * cfg.motor_direction)
                hold.travel_after_collapse(now_us, meas)
            # since < 0 only when the brake is so old that the tick difference aliased;
            # with the hold, torque only once the block is out of the gap
            if (since >= cfg.flight_pause_us or since < 0) and (hold is None or block_out(meas)):
                state = CHARGE
                self._hist_n = 0
                self._remember(now_us, rpm)
                self._charge_t_us = now_us
                self._charge_rpm = rpm
                self._stall_checked = 0

        self.state = state
        out.state = state
        out.fault = self.fault_code
        if state == CHARGE:
            out.motor_torque_uNm = cfg.motor_torque_uNm
            out.current_mA = cfg.current_mA
            out.brake = 0
        elif state == BRAKE:
            cur = 0
            if hold is not None:
                cur = hold.current_mA(now_us, meas, rpm) * cfg.motor_direction
            out.current_mA = cur
            out.motor_torque_uNm = (cur * cfg.uNm_num) >> cfg.uNm_shift
            out.brake = 1
        else:
            out.motor_torque_uNm = 0
            out.current_mA = 0
            out.brake = 0
        new = out.current_mA if out.current_mA >= 0 else -out.current_mA
        if new < self._cmd_mA:
            # a drop: samples taken before the drive saw it still show the old current
            if self._cmd_mA > self._cmd_hi_mA or ticks_diff(now_us, self._cmd_drop_us) > self._response_us:
                self._cmd_hi_mA = self._cmd_mA
            self._cmd_drop_us = now_us
        self._cmd_mA = new
        return out

    # --- helpers (allocation-free) ---------------------------------------------------
    def _check(self, now_us, meas, rpm, state):
        cfg = self.cfg
        active = state == CHARGE or state == BRAKE or state == FLIGHT
        if not meas.valid:
            return FAULT_MISSING if active else FAULT_NONE
        if meas.drive_fault != 0 or (meas.statusword & _STATUS_FAULT_BIT):
            self.fault_detail = meas.drive_fault
            return FAULT_DRIVE
        if meas.brake_fault != 0:
            self.fault_detail = meas.brake_fault
            return FAULT_BRAKE_LINK
        if active and self._stale_now:
            return FAULT_STALE
        if rpm > cfg.speed_bound_rpm or rpm < -cfg.speed_bound_rpm:
            return FAULT_BOUNDS
        mag = rpm if rpm >= 0 else -rpm
        prev_valid = self._prev_valid
        prev = self._prev_rpm
        self._prev_rpm = mag
        self._prev_valid = 1
        # a brake engagement collapses the speed at once; only a rise can be a jump
        if active and prev_valid and mag - prev > cfg.speed_jump_rpm:
            return FAULT_SENSOR
        if cfg.current_margin_mA > 0 and (meas.stamp_us != self._cur_stamp_us or not self._cur_seen):
            # the drive's current follows the command within a tick or two; more, for
            # several samples, is a drive that no longer obeys (runaway, lost setpoints).
            # Each sample is judged once, against the command of its own time: a host
            # that stalls re-reads one old sample on several ticks, and ticks that catch
            # up after a stall are closer than a period (issue 16: counting ticks made
            # the charge current of one old sample a false "current beyond command")
            self._cur_stamp_us = meas.stamp_us
            self._cur_seen = 1
            cur = meas.current_mA if meas.current_mA >= 0 else -meas.current_mA
            allowed = self._cmd_mA
            if self._cmd_hi_mA > allowed and ticks_diff(meas.stamp_us, self._cmd_drop_us) <= self._response_us:
                allowed = self._cmd_hi_mA
            if cur > allowed + cfg.current_margin_mA:
                self._over_ticks += 1
                if self._over_ticks >= cfg.current_fault_ticks:
                    return FAULT_CURRENT
            else:
                self._over_ticks = 0
        if rpm > cfg.overspeed_rpm or rpm < -cfg.overspeed_rpm:
            return FAULT_OVERSPEED
        return FAULT_NONE

    def _remember(self, now_us, rpm):
        i = self._hist_i + 1
        if i >= len(self._hist_rpm):
            i = 0
        self._hist_i = i
        self._hist_rpm[i] = rpm
        self._hist_t[i] = now_us
        if self._hist_n < len(self._hist_rpm):
            self._hist_n += 1

    def _brake_due(self, now_us, rpm):
        cfg = self.cfg
        predicted = rpm
        lat_us = cfg.brake_latency_us
        cap = cfg.latency_max_rise_rpm
        if self.hold is not None:
            # the hold keeps the speed from the command on: lead only by the sample's age
            lat_us = cfg.hold_lead_us
            cap = cfg.hold_lead_max_rise_rpm
        if lat_us > 0 and self._hist_n >= 2:
            # Oldest remembered sample: the rate over the window, not one noisy tick.
            j = self._hist_i - self._hist_n + 1
            if j < 0:
                j += len(self._hist_rpm)
            dt = ticks_diff(now_us, self._hist_t[j])
            if dt > 0:
                rise = rpm - self._hist_rpm[j]
                if rise > 0:
                    # a transient (a touchdown, the block leaving) can fake a steep rate:
                    # never predict more than the torque can do in the latency
                    ahead = rise * lat_us // dt
                    if ahead > cap:
                        ahead = cap
                    predicted = rpm + ahead
        return ((predicted * cfg.impulse_num) >> cfg.impulse_shift) >= cfg.impulse_limit_uNms

    def _safe_outputs(self):
        out = self.out
        out.motor_torque_uNm = 0
        out.current_mA = 0
        out.brake = 0
        out.state = self.state
