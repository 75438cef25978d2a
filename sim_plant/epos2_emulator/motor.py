"""Motor and shaft model of the emulated EPOS2: the first-order current loop,
overcurrent and heartbeat-consumer supervision per substep, encoder quantisation and
velocity averaging, heartbeat production; ``FreeShaft`` for tests without physics.

The encoder has ``cfg.encoder_lines`` (the motor's); position 0x6064 counts its edges,
velocity 0x606C is scaled with the pulse number the drive was given (0x2210:01), so a
drive set up for another encoder reports a wrongly scaled speed, as the real one does."""

import math

from firmware.epos2 import cia402

from sim_plant.epos2_emulator.dictionary import EMCY_OVERCURRENT


class FreeShaft:
    """A flywheel spinning freely relative to a fixed body (for tests without physics).

    ``inertia_kgm2`` is the flywheel's, on the flywheel side; ``friction_Nms`` a
    viscous loss there.
    """

    def __init__(self, inertia_kgm2=1.5e-3, gear=2.4, friction_Nms=0.0):
        self.inertia_kgm2 = inertia_kgm2
        self.gear = gear
        self.friction_Nms = friction_Nms
        self.rel_angle_rad = 0.0
        self.rel_speed_rad_s = 0.0
        self.motor_torque_Nm = 0.0
        self.flywheel_torque_Nm = 0.0

    def advance(self, dt_s):
        torque = self.gear * self.motor_torque_Nm - self.friction_Nms * self.rel_speed_rad_s
        self.rel_speed_rad_s += torque / self.inertia_kgm2 * dt_s
        self.rel_angle_rad += self.rel_speed_rad_s * dt_s



class MotorMixin:
    """Time and motor model part of ``Epos2Emulator``."""

    # -- time ------------------------------------------------------------------------
    def advance(self, t_s):
        """Run the drive model up to virtual time ``t_s`` (earlier times are ignored);
        the frames of an earlier bus instant are delivered first."""
        if self._bus and t_s > self._bus_t + 1e-12:
            self._settle_bus()
        substep_s = self.cfg.substep_s
        step = self._step_model
        while self.now_s < t_s - 1e-12:
            now = self.now_s
            dt = min(substep_s, t_s - now)
            # end a substep on the velocity sample instant, as the drive samples on its
            # own clock: an irregular real-time step must not stretch the window
            to_sample = self._next_vel_s - now
            if 1e-9 < to_sample < dt:
                dt = to_sample
            self.now_s = now + dt
            step(dt)
        self._event_tpdos()

    def _step_model(self, dt):
        cfg = self.cfg
        shaft_advance = getattr(self.shaft, "advance", None)
        if self.silent:
            if shaft_advance is not None:
                shaft_advance(dt)
            return
        if self._boot_at_s is not None and self.now_s >= self._boot_at_s:
            self._boot()
        state = self.state
        if state == cia402.OPERATION_ENABLED or state == cia402.QUICK_STOP_ACTIVE:
            target = self.setpoint_mA if (state == cia402.OPERATION_ENABLED and self.mode == -3) else 0
            if self.runaway_mA is not None and state == cia402.OPERATION_ENABLED:
                target = self.runaway_mA  # fault injection: the drive ignores its setpoint
            peak = cfg.peak_current_mA
            if target > peak:
                target = peak
            elif target < -peak:
                target = -peak
            if dt != self._exp_dt:  # the substep rarely changes: reuse the loop's decay
                self._exp_dt = dt
                self._exp_gain = 1.0 - math.exp(-dt / cfg.current_tau_s)
            self._current_mA += (target - self._current_mA) * self._exp_gain
            if abs(self._current_mA) > self._od(0x6410, 2):
                self._oc_time_s += dt
                if self._oc_time_s > cfg.overcurrent_time_s:
                    self.raise_fault(EMCY_OVERCURRENT)
            else:
                self._oc_time_s = 0.0
        else:
            self._current_mA = 0.0
            self._oc_time_s = 0.0
        self._set_torque()
        if shaft_advance is not None:
            shaft_advance(dt)
        now = self.now_s
        if self._fra_until_s is not None and now >= self._fra_until_s:
            self._fra_until_s = None
            self.state = cia402.FAULT
        if now >= self._next_vel_s - 1e-12:
            self._next_vel_s += cfg.velocity_sample_s
            counts = self._raw_counts()
            cpr = 4 * self._od(0x2210, 1)  # the drive scales with the pulse number it was given
            self._vel_rpm = int(round((counts - self._prev_counts) * 60.0 / (cpr * cfg.velocity_sample_s)))
            self._prev_counts = counts
            self._vel_hist.append(self._vel_rpm)
            self._cur_hist.append(self._current_mA)
        if self._next_hb_s is not None and now >= self._next_hb_s - 1e-12:
            self._emit(0x700 + self.node_id, bytes([self.nmt_state]))
            period = self._hb_period_s()
            self._next_hb_s = self._next_hb_s + period if period else None
        consumers = self._consumers
        if consumers:
            for node, time_ms in self._consumer_entries():
                last = consumers.get(node)
                if last is not None and now - last > time_ms / 1000.0:
                    consumers.clear()  # one loss, one reaction; watching restarts at the next heartbeat
                    self.connection_lost()
                    break

    def _hb_period_s(self):
        return self._od(0x1017, 0) / 1000.0

    def _raw_counts(self):
        cpr = 4 * self.cfg.encoder_lines
        return math.floor(self.cfg.gear * self.shaft.rel_angle_rad * cpr / (2 * math.pi))

    def _set_torque(self):
        torque = self.cfg.kt_Nm_per_A * self._current_mA / 1000.0
        self.shaft.motor_torque_Nm = torque
        self.shaft.flywheel_torque_Nm = self.cfg.gear * torque
