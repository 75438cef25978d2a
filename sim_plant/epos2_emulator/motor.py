# cython: annotation_typing=False
"""Motor and shaft model of the emulated EPOS2 (``MotorModel``, a part of
``Epos2Emulator``): the first-order current loop with overcurrent supervision per
substep, the torque on the shaft, encoder quantisation and velocity averaging;
``FreeShaft`` for tests without physics.

The encoder has ``cfg.encoder_lines`` (the motor's); position 0x6064 counts its edges,
velocity 0x606C is scaled with the pulse number the drive was given (0x2210:01), so a
drive set up for another encoder reports a wrongly scaled speed, as the real one does.
The model serves 0x6064, 0x606C, 0x2028, 0x6078 and 0x2027 and takes 0x2030 (the
current setpoint, by SDO or RPDO) through the dictionary's registries.

(``annotation_typing=False``: see dictionary.py.)
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from typing import Any

from firmware.epos2 import cia402

from sim_plant.epos2_emulator.dictionary import EMCY_OVERCURRENT, DriveDictionary, EmulatorConfig


def _i32(v):
    v = int(v)
    return ((v + 0x80000000) & 0xFFFFFFFF) - 0x80000000


class FreeShaft:
    """A flywheel spinning freely relative to a fixed body (for tests without physics).

    ``inertia_kgm2`` is the flywheel's, on the flywheel side; ``friction_Nms`` a
    viscous loss there.
    """

    def __init__(self, inertia_kgm2: float = 1.5e-3, gear: float = 2.4, friction_Nms: float = 0.0) -> None:
        self.inertia_kgm2 = inertia_kgm2
        self.gear = gear
        self.friction_Nms = friction_Nms
        self.rel_angle_rad = 0.0
        self.rel_speed_rad_s = 0.0
        self.motor_torque_Nm = 0.0
        self.flywheel_torque_Nm = 0.0

    def advance(self, dt_s: float) -> None:
        """Integrate ``dt_s`` [s] with the torque the drive set (explicit Euler)."""
        torque = self.gear * self.motor_torque_Nm - self.friction_Nms * self.rel_speed_rad_s
        self.rel_speed_rad_s += torque / self.inertia_kgm2 * dt_s
        self.rel_angle_rad += self.rel_speed_rad_s * dt_s


class MotorModel:
    """Current loop, encoder and shaft of one emulated drive (see module docstring).

    ``shaft``: any object with ``rel_angle_rad`` and ``rel_speed_rad_s`` (flywheel
    relative to the body); the model writes its ``motor_torque_Nm`` and
    ``flywheel_torque_Nm`` and, when it has ``advance(dt_s)``, integrates it.
    ``current_mA``: the current now [mA]; ``setpoint_mA``: 0x2030 [mA];
    ``runaway_mA``: None, or the current driven whatever the setpoint (fault
    injection); ``next_sample_s``: the next velocity sample instant [s];
    ``on_overcurrent(code, now_s)``: called when the current stayed above 0x6410:02
    for longer than ``cfg.overcurrent_time_s`` (the state machine's ``raise_fault``).
    """

    def __init__(self, cfg: EmulatorConfig, shaft: Any, dictionary: DriveDictionary) -> None:
        self.cfg = cfg
        self.shaft = shaft
        self._od = dictionary.value
        self.on_overcurrent: Callable[[int, float], None] | None = None
        self.runaway_mA: float | None = None
        self._exp_dt: float | None = None
        self._exp_gain = 0.0
        self.reset(0.0)
        dictionary.readers.update({0x6064: self.read_position, 0x606C: self.read_velocity,
                                   0x2028: self.read_velocity_avg, 0x6078: self.read_current,
                                   0x2027: self.read_current_avg})
        dictionary.writers[0x2030] = self._write_setpoint
        dictionary.direct_writers[0x2030] = self.apply_raw_setpoint

    def reset(self, now_s: float) -> None:
        """Power-on state at ``now_s`` [s]: no current, position 0 where the shaft is."""
        cfg = self.cfg
        self.setpoint_mA = 0
        self.current_mA = 0.0
        self._oc_time_s = 0.0
        self._counts_offset = self.raw_counts()
        self._prev_counts = 0
        self.next_sample_s = now_s + cfg.velocity_sample_s
        self._vel_rpm = 0
        self._vel_hist = deque([0] * cfg.velocity_average_n, maxlen=cfg.velocity_average_n)
        self._cur_hist = deque([0] * cfg.velocity_average_n, maxlen=cfg.velocity_average_n)
        self.apply_torque()

    def step(self, dt: float, now: float, state: int, mode: int) -> None:
        """One substep of ``dt`` [s] ending at ``now`` [s] in CiA 402 ``state`` and mode
        of operation ``mode``: the current loop, the torque, the shaft, the velocity sample."""
        cfg = self.cfg
        if state == cia402.OPERATION_ENABLED or state == cia402.QUICK_STOP_ACTIVE:
            target: float = self.setpoint_mA if (state == cia402.OPERATION_ENABLED and mode == -3) else 0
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
            self.current_mA += (target - self.current_mA) * self._exp_gain
            if abs(self.current_mA) > self._od(0x6410, 2):
                self._oc_time_s += dt
                if self._oc_time_s > cfg.overcurrent_time_s:
                    report = self.on_overcurrent
                    assert report is not None, "the drive sets on_overcurrent before it steps"
                    report(EMCY_OVERCURRENT, now)
            else:
                self._oc_time_s = 0.0
        else:
            self.current_mA = 0.0
            self._oc_time_s = 0.0
        shaft = self.shaft
        torque = cfg.kt_Nm_per_A * self.current_mA / 1000.0
        shaft.motor_torque_Nm = torque
        shaft.flywheel_torque_Nm = cfg.gear * torque
        shaft_advance = getattr(shaft, "advance", None)
        if shaft_advance is not None:
            shaft_advance(dt)
        if now >= self.next_sample_s - 1e-12:
            self._sample_velocity()

    def _sample_velocity(self):
        cfg = self.cfg
        self.next_sample_s += cfg.velocity_sample_s
        counts = self.raw_counts()
        cpr = 4 * self._od(0x2210, 1)  # the drive scales with the pulse number it was given
        self._vel_rpm = int(round((counts - self._prev_counts) * 60.0 / (cpr * cfg.velocity_sample_s)))
        self._prev_counts = counts
        self._vel_hist.append(self._vel_rpm)
        self._cur_hist.append(self.current_mA)

    def zero_current(self) -> None:
        """Power stage off: no current (the shaft's torque follows at the next substep)."""
        self.current_mA = 0.0

    def zero_torque(self) -> None:
        """Power stage off at once: no current and no torque on the shaft."""
        self.current_mA = 0.0
        self.apply_torque()

    def apply_torque(self) -> None:
        """Write the torque of the present current to the shaft."""
        torque = self.cfg.kt_Nm_per_A * self.current_mA / 1000.0
        self.shaft.motor_torque_Nm = torque
        self.shaft.flywheel_torque_Nm = self.cfg.gear * torque

    def raw_counts(self) -> int:
        """Encoder edges of the shaft's angle since it was at 0 (not the position offset)."""
        cpr = 4 * self.cfg.encoder_lines
        return math.floor(self.cfg.gear * self.shaft.rel_angle_rad * cpr / (2 * math.pi))

    def apply_raw_setpoint(self, raw: bytes) -> None:
        """0x2030 from the little-endian bytes an RPDO carries [mA]."""
        self.setpoint_mA = int.from_bytes(raw, "little", signed=True)

    def _write_setpoint(self, index, subindex, value):
        self.setpoint_mA = value

    # -- the objects it serves -------------------------------------------------------
    def read_position(self) -> int:
        """0x6064, position actual value [counts]."""
        return _i32(self.raw_counts() - self._counts_offset)

    def read_velocity(self) -> int:
        """0x606C, velocity actual value [rpm, scaled by 0x2210:01]."""
        return _i32(self._vel_rpm)

    def read_velocity_avg(self) -> int:
        """0x2028, velocity actual value averaged [rpm]."""
        return _i32(round(sum(self._vel_hist) / len(self._vel_hist)))

    def read_current(self) -> int:
        """0x6078, current actual value [mA]."""
        return max(-32768, min(32767, int(round(self.current_mA))))

    def read_current_avg(self) -> int:
        """0x2027, current actual value averaged [mA]."""
        return max(-32768, min(32767, int(round(sum(self._cur_hist) / len(self._cur_hist)))))
