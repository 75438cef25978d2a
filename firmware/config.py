"""Controller configuration: validated physical values and their device-unit forms.

Every field is validated once, here; an out-of-range or wrong-typed value raises
``ConfigError`` naming the field, its unit and the allowed range. The control tick
then works only on the integer device-unit values computed here (``derive``), so that
CPython and MicroPython take identical decisions.

Torque convention: the lab configuration and the drive speak MOTOR torque (at the
motor shaft, current = torque / k_t; the paper's experiment T = 0.16 Nm is motor
torque); the flywheel gets gear_ratio times it (0.384 Nm), which is the torque the
paper's model and our analysis speak. ``flywheel_torque_Nm`` below is the one
conversion between the two.
"""

import math

from firmware.compat import const

_SMALL_INT_SAFE = const(1 << 29)  # products in the tick stay below this (MicroPython small int)

# name, unit, kind ('f' float, 'i' int), minimum, maximum, default, meaning
FIELDS = (
    ("motor_torque_Nm", "Nm", "f", 0.0, 1.0, 0.16,
     "set torque T at the motor shaft while charging (the flywheel gets gear_ratio x T)"),
    ("impulse_limit_Nms", "Nms", "f", 0.001, 0.2, 0.059, "impulse limit dzeta_lim that triggers the brake"),
    ("gear_ratio", "", "f", 0.1, 100.0, 2.4, "motor turns per flywheel turn"),
    ("inertia_body_kgm2", "kg m^2", "f", 1e-5, 1.0, 3e-3, "I_S, main body about its CoM"),
    ("inertia_flywheel_kgm2", "kg m^2", "f", 1e-5, 1.0, 1.5e-3, "I_R, flywheel about its axis"),
    ("torque_constant_Nm_per_A", "Nm/A", "f", 1e-3, 10.0, 0.0534, "motor torque constant k_t"),
    ("motor_torque_limit_Nm", "Nm", "f", 0.0, 2.0, 0.32, "largest motor torque ever commanded"),
    # at most the EPOS2 70/10's output current limit (0x6410:02 <= 25000 mA): a higher one the drive rejects
    ("current_limit_mA", "mA", "i", 0, 25000, 6000, "largest motor current ever commanded"),
    ("overspeed_rpm", "rpm", "i", 1, 10000, 3000, "motor speed relative to the body that is a fault"),
    ("speed_bound_rpm", "rpm", "i", 1, 10000, 6000, "motor speed beyond which a reading is not physical"),
    ("flight_pause_ms", "ms", "f", 0.0, 10000.0, 100.0, "torque-free time after each brake command"),
    ("brake_hold_ms", "ms", "f", 1.0, 5000.0, 250.0, "longest time the brake stays commanded (beyond the brake deadline)"),
    ("brake_release_rpm", "rpm", "i", 0, 10000, 50, "speed below which the brake is released early"),
    # a hobby servo reports no position: its board's IN_PLACE is only a prediction, so
    # the flywheel itself must show that the block stopped it (FAULT_BRAKE_STOP)
    ("brake_stop_ms", "ms", "f", 0.0, 5000.0, 250.0,
     "time from a brake command by which the speed must have collapsed (default: brake_hold_ms; 0: off)"),
    ("brake_stop_rpm", "rpm", "i", 1, 10000, 50,
     "motor speed relative to the body below which the brake stopped it (default: 50, at least brake_release_rpm)"),
    ("brake_latency_ms", "ms", "f", 0.0, 50.0, 0.0, "brake latency to compensate for (0: off)"),
    ("rate_window_ticks", "ticks", "i", 1, 16, 4, "samples back for the rate used in compensation"),
    ("tick_period_us", "us", "i", 100, 100000, 1000, "control tick period"),
    ("stale_after_us", "us", "i", 100, 1000000, 10000, "drive silence, as the host's ticks heard it, after which its sample is stale (on the clock: twice this)"),
    ("motor_direction", "", "i", -1, 1, 1, "+1 or -1: sign of the motor speed that charges"),
    # 150 ms: with the experiment's torque (0.384 Nm at the flywheel) 300 ms of torque against
    # a stuck encoder spun the flywheel to 3128 rpm at the motor, past overspeed_rpm unseen
    ("stall_check_ms", "ms", "f", 0.0, 5000.0, 150.0, "time into CHARGE by which the speed must rise (0: off)"),
    ("speed_jump_rpm", "rpm", "i", 1, 10000, 1500, "rise of |speed| between two ticks that is not physical"),
    ("current_margin_mA", "mA", "i", 0, 30000, 400, "measured current beyond the commanded that is a fault (0: off)"),
    ("current_fault_ticks", "ticks", "i", 1, 1000, 10, "consecutive drive samples beyond the margin before the fault"),
    # speed hold (firmware/speed_hold.py): from the brake command to the engagement
    ("speed_hold", "", "i", 0, 1, 0, "1: hold the trigger speed by current commands until the pin meets the block"),
    ("hold_gain_mA_per_rpm", "mA/rpm", "f", 0.0, 1000.0, 60.0, "hold: proportional gain on the motor speed error"),
    ("hold_integral_ms", "ms", "f", 0.0, 10000.0, 10.0, "hold: integral time (0: proportional only)"),
    ("hold_window_ticks", "ticks", "i", 1, 16, 8, "hold: speed samples averaged (encoder resolution)"),
    ("encoder_counts_per_rev", "counts", "i", 4, 65536, 2000, "quadrature counts per motor revolution (4 x lines)"),
    ("brake_pins", "", "i", 1, 12, 3, "pins on the flywheel, equally spaced"),
    ("hold_lead_ms", "ms", "f", 0.0, 20.0, 2.0, "hold: brake this much early (the age of the speed sample)"),
    ("pin_coast_ms", "ms", "f", 0.0, 20.0, 2.5, "hold: torque off this long either side of a predicted pin passage"),
    ("pin_probe_rpm", "rpm", "i", 10, 1000, 100, "pin probe: motor speed at which a pin is pushed onto the block"),
    ("pin_probe_mA", "mA", "i", 10, 5000, 300, "pin probe: largest |current| while finding the pins"),
    ("pin_probe_ms", "ms", "f", 100.0, 10000.0, 2500.0, "pin probe: give up after this long"),
    ("servo_travel_ms", "ms", "f", 0.0, 1000.0, 0.0, "first estimate of ACK to block in the gap (learned every hop; 0: none)"),
)

# fraction of the rise T / I_R would give that the stall check demands: the body's
# own rotation only adds to it, a brake block still retracting takes some of it
_STALL_FRACTION = 0.25

RATE_WINDOW_MAX = const(16)

# the integers _derive_hold computes (zero while speed_hold is 0)
HOLD_DERIVED = ("hold_target_rpm", "hold_limit_mA", "hold_kp_num", "hold_kp_shift",
                "hold_acc_max", "hold_ki_num", "hold_ki_shift", "pin_pitch16", "pin_k_num", "pin_k_shift",
                "pin_coast_us", "probe_limit_mA", "probe_us", "hold_lead_us", "hold_lead_max_rise_rpm", "servo_travel_us", "uNm_num", "uNm_shift")


class ConfigError(ValueError):
    """A configuration value that is refused; the message names field, unit and range."""


def _fmt(value, unit):
    return ("%s %s" % (value, unit)) if unit else ("%s" % (value,))


def round_half_up(x):
    """Nearest integer, halves away from zero, identical on CPython and MicroPython."""
    if x >= 0:
        return int(math.floor(x + 0.5))
    return -int(math.floor(-x + 0.5))


def field(name):
    """The FIELDS row for ``name``; ConfigError listing the known names otherwise."""
    for row in FIELDS:
        if row[0] == name:
            return row
    raise ConfigError(
        "unknown configuration field %r; known fields: %s" % (name, ", ".join(r[0] for r in FIELDS))
    )


def short_repr(value, limit=60):
    """repr(value), cut to ``limit`` characters: an error line never echoes a huge value whole."""
    r = repr(value)
    return r if len(r) <= limit else r[:limit - 3] + "..."


def check_value(name, value):
    """Validate one value against its FIELDS row; returns it as float or int."""
    row = field(name)
    unit, kind, lo, hi = row[1], row[2], row[3], row[4]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(
            "%s must be a number in %s, got %s (%s)" % (name, unit or "no unit", short_repr(value), type(value).__name__)
        )
    if isinstance(value, float) and (value != value or value in (float("inf"), float("-inf"))):
        raise ConfigError("%s must be a finite number of %s, got %r" % (name, unit or "units", value))
    if kind == "i":
        if isinstance(value, float):
            if value != math.floor(value):
                raise ConfigError("%s must be a whole number of %s, got %r" % (name, unit or "units", value))
            value = int(value)
    else:
        try:
            value = float(value)
        except OverflowError:  # an integer too large for a float
            value = float("inf") if value > 0 else float("-inf")
        if value != value or value in (float("inf"), float("-inf")):
            raise ConfigError("%s = %s is out of range [%s, %s]%s"
                              % (name, short_repr(value), lo, hi, (" " + unit) if unit else ""))
    if value < lo or value > hi:
        raise ConfigError(
            "%s = %s is out of range [%s, %s]%s" % (name, _fmt(value, unit), lo, hi, (" " + unit) if unit else "")
        )
    return value


def flywheel_torque_Nm(motor_torque_Nm, gear_ratio):
    """Torque at the flywheel (N m) for a motor torque (N m): the gear multiplies it.

    The one motor -> flywheel conversion of the project (see the module docstring)."""
    return motor_torque_Nm * gear_ratio


def motor_torque_Nm(flywheel_torque_Nm_, gear_ratio):
    """Motor torque (N m) that puts flywheel_torque_Nm_ (N m) on the flywheel."""
    return flywheel_torque_Nm_ / gear_ratio


def motor_torque_to_current_mA(motor_torque_Nm_, torque_constant_Nm_per_A):
    """Motor current in mA for a motor torque: I = T_motor / k_t."""
    return round_half_up(motor_torque_Nm_ / torque_constant_Nm_per_A * 1000.0)


def impulse_per_rpm_Nms(inertia_body_kgm2, inertia_flywheel_kgm2, gear_ratio):
    """Impulse (Nms) that braking transfers per rpm of relative motor speed (eqs. 8-9).

    dzeta = I_S I_R / (I_S + I_R) * w_rel, with w_rel the flywheel speed relative to the
    body in rad/s, which is the motor speed in rpm times 2 pi / 60 / gear.
    """
    i_eff = inertia_body_kgm2 * inertia_flywheel_kgm2 / (inertia_body_kgm2 + inertia_flywheel_kgm2)
    return i_eff * 2.0 * math.pi / 60.0 / gear_ratio


def fixed_point(factor, max_input):
    """(num, shift) with num / 2**shift ~ factor and max_input * num a small int."""
    if factor < 0.0:
        raise ConfigError("fixed_point: factor must be >= 0, got %r" % (factor,))
    shift = 0
    while shift < 24 and (max_input + 1) * factor * (1 << (shift + 1)) < _SMALL_INT_SAFE:
        shift += 1
    num = round_half_up(factor * (1 << shift))
    if (max_input + 1) * num >= _SMALL_INT_SAFE:
        raise ConfigError("fixed_point: %r x %d does not fit a small int" % (factor, max_input))
    return num, shift


class ControllerConfig:
    """Validated controller configuration. Keyword arguments override the defaults of
    FIELDS (Table I of the paper; the experiment's T = 0.16 Nm motor torque,
    dzeta_lim = 0.059 Nms)."""

    def __init__(self, **values):
        for row in FIELDS:
            setattr(self, row[0], row[5])
        for name in values:
            setattr(self, name, check_value(name, values[name]))
        if "brake_stop_ms" not in values:
            # the flywheel must have stopped by the time the controller gives the brake
            # up: the hold is meant to cover the board's engage deadline (pulse, travel;
            # 200 ms in BrakeConfig) plus a pin pitch at the trigger speed (~37 ms)
            self.brake_stop_ms = self.brake_hold_ms
        if "brake_stop_rpm" not in values and self.brake_release_rpm > self.brake_stop_rpm:
            self.brake_stop_rpm = self.brake_release_rpm  # a speed that releases early is a stop
        self._check_together()
        self._check_hold()
        self.derive()

    def _check_together(self):
        if self.motor_direction == 0:
            raise ConfigError("motor_direction must be +1 or -1, got 0")
        if self.motor_torque_Nm > self.motor_torque_limit_Nm:
            raise ConfigError(
                "motor_torque_Nm = %s Nm exceeds motor_torque_limit_Nm = %s Nm"
                % (self.motor_torque_Nm, self.motor_torque_limit_Nm)
            )
        need_mA = motor_torque_to_current_mA(self.motor_torque_Nm, self.torque_constant_Nm_per_A)
        if need_mA > self.current_limit_mA:
            raise ConfigError(
                "motor_torque_Nm = %s Nm needs %d mA, above current_limit_mA = %d mA"
                % (self.motor_torque_Nm, need_mA, self.current_limit_mA)
            )
        if self.overspeed_rpm >= self.speed_bound_rpm:
            raise ConfigError(
                "overspeed_rpm = %d rpm must be below speed_bound_rpm = %d rpm"
                % (self.overspeed_rpm, self.speed_bound_rpm)
            )
        per_rpm = impulse_per_rpm_Nms(self.inertia_body_kgm2, self.inertia_flywheel_kgm2, self.gear_ratio)
        trigger_rpm = self.impulse_limit_Nms / per_rpm
        if trigger_rpm >= self.overspeed_rpm:
            raise ConfigError(
                "impulse_limit_Nms = %s Nms needs %d rpm, at or above overspeed_rpm = %d rpm"
                % (self.impulse_limit_Nms, int(trigger_rpm), self.overspeed_rpm)
            )
        if self.brake_release_rpm * 2 > trigger_rpm:
            raise ConfigError(
                "brake_release_rpm = %d rpm must be below half the trigger speed (%d rpm)"
                % (self.brake_release_rpm, int(trigger_rpm))
            )
        if self.brake_stop_rpm * 2 > trigger_rpm:
            raise ConfigError(
                "brake_stop_rpm = %d rpm must be below half the trigger speed (%d rpm)"
                % (self.brake_stop_rpm, int(trigger_rpm))
            )
        if self.brake_stop_rpm < self.brake_release_rpm:
            # BRAKE may end early at any speed below brake_release_rpm: that is a stop
            raise ConfigError(
                "brake_stop_rpm = %d rpm must not be below brake_release_rpm = %d rpm"
                % (self.brake_stop_rpm, self.brake_release_rpm)
            )
        if self.brake_stop_ms > self.brake_hold_ms:
            raise ConfigError(
                "brake_stop_ms = %s ms exceeds brake_hold_ms = %s ms: the flywheel must have stopped "
                "before the brake is given up" % (self.brake_stop_ms, self.brake_hold_ms)
            )

    def _check_hold(self):
        if not self.speed_hold:
            return
        # pin times: pitch (1/16 counts) x us*rpm per 1/16 count = gear * 60e6 / pins
        if self.gear_ratio * 60e6 / self.brake_pins >= _SMALL_INT_SAFE:
            raise ConfigError("speed_hold: gear_ratio = %s over brake_pins = %d is too large for the pin "
                              "timing (gear_ratio / brake_pins must be below %.2f)"
                              % (self.gear_ratio, self.brake_pins, _SMALL_INT_SAFE / 60e6))

    def derive(self):
        """Compute the device-unit integers that the control tick uses."""
        self.flywheel_torque_Nm = flywheel_torque_Nm(self.motor_torque_Nm, self.gear_ratio)
        self.motor_torque_uNm = round_half_up(self.motor_torque_Nm * 1e6) * self.motor_direction
        self.current_mA = (
            motor_torque_to_current_mA(self.motor_torque_Nm, self.torque_constant_Nm_per_A)
            * self.motor_direction
        )
        per_rpm_uNms = impulse_per_rpm_Nms(
            self.inertia_body_kgm2, self.inertia_flywheel_kgm2, self.gear_ratio
        ) * 1e6
        # impulse_uNms = (rpm * impulse_num) >> impulse_shift, with the product kept a small int
        shift = 0
        while shift < 24 and self.speed_bound_rpm * per_rpm_uNms * (1 << (shift + 1)) < _SMALL_INT_SAFE:
            shift += 1
        self.impulse_shift = shift
        self.impulse_num = round_half_up(per_rpm_uNms * (1 << shift))
        self.impulse_limit_uNms = round_half_up(self.impulse_limit_Nms * 1e6)
        self.flight_pause_us = round_half_up(self.flight_pause_ms * 1000.0)
        self.brake_hold_us = round_half_up(self.brake_hold_ms * 1000.0)
        self.brake_latency_us = round_half_up(self.brake_latency_ms * 1000.0)
        self.brake_stop_us = round_half_up(self.brake_stop_ms * 1000.0)
        # the largest speed rise the torque can give over the latency (body free, the
        # least inertia): the compensation never predicts more than this
        accel_rad_s2 = self.flywheel_torque_Nm * (1.0 / self.inertia_flywheel_kgm2 + 1.0 / self.inertia_body_kgm2)
        self.latency_max_rise_rpm = round_half_up(
            accel_rad_s2 * self.brake_latency_ms * 1e-3 * self.gear_ratio * 60.0 / (2.0 * math.pi))
        self.stall_check_us = round_half_up(self.stall_check_ms * 1000.0)
        rise_rad_s = self.flywheel_torque_Nm / self.inertia_flywheel_kgm2 * self.stall_check_ms * 1e-3
        self.stall_min_rise_rpm = round_half_up(
            _STALL_FRACTION * rise_rad_s * self.gear_ratio * 60.0 / (2.0 * math.pi))

        self._derive_hold()

    def _derive_hold(self):
        """Integers of the speed hold (firmware/speed_hold.py); zeros while it is off."""
        w = self.hold_window_ticks
        if not self.speed_hold:
            for name in HOLD_DERIVED:
                setattr(self, name, 0)
            return
        per_rpm_uNms = self.impulse_num / float(1 << self.impulse_shift)
        # the trigger speed in rpm; the hold's estimate is in rpm x w (w + 1) (its
        # least-squares weights' denominator, firmware/speed_hold.py)
        den = w * (w + 1)
        self.hold_target_rpm = round_half_up(self.impulse_limit_uNms / per_rpm_uNms)
        self.hold_limit_mA = min(self.current_limit_mA, motor_torque_to_current_mA(
            self.motor_torque_limit_Nm, self.torque_constant_Nm_per_A))
        # largest |target - estimate| the tick sees: the weights sum to den, their
        # magnitudes to less than 3 den
        err_max = 3 * self.speed_bound_rpm * den
        self.hold_kp_num, self.hold_kp_shift = fixed_point(self.hold_gain_mA_per_rpm / den, err_max)
        if self.hold_integral_ms > 0.0:
            ki = self.hold_gain_mA_per_rpm / den * self.tick_period_us / (self.hold_integral_ms * 1000.0)
            # the integral never asks for more than the limit alone (anti-windup)
            self.hold_acc_max = round_half_up(self.hold_limit_mA / ki) if ki > 0.0 else 0
            self.hold_ki_num, self.hold_ki_shift = fixed_point(ki, self.hold_acc_max + err_max)
        else:
            self.hold_acc_max = 0
            self.hold_ki_num, self.hold_ki_shift = 0, 0
        # pins: the pitch in 1/16 counts, and us*rpm per 1/16 count for the pin times
        self.pin_pitch16 = round_half_up(self.encoder_counts_per_rev * self.gear_ratio * 16.0 / self.brake_pins)
        k = 60e6 / (self.encoder_counts_per_rev * 16.0)
        self.pin_k_num, self.pin_k_shift = fixed_point(k, self.pin_pitch16)
        self.pin_coast_us = round_half_up(self.pin_coast_ms * 1000.0)
        self.hold_lead_us = round_half_up(self.hold_lead_ms * 1000.0)
        self.probe_limit_mA = min(self.pin_probe_mA, self.hold_limit_mA)
        self.probe_us = round_half_up(self.pin_probe_ms * 1000.0)
        accel_rad_s2 = self.flywheel_torque_Nm * (1.0 / self.inertia_flywheel_kgm2 + 1.0 / self.inertia_body_kgm2)
        self.hold_lead_max_rise_rpm = round_half_up(
            accel_rad_s2 * self.hold_lead_ms * 1e-3 * self.gear_ratio * 60.0 / (2.0 * math.pi))
        self.servo_travel_us = round_half_up(self.servo_travel_ms * 1000.0)
        # motor torque (uNm) per mA of motor current, for the tick record
        self.uNm_num, self.uNm_shift = fixed_point(self.torque_constant_Nm_per_A * 1000.0,
                                                   self.hold_limit_mA)

    def impulse_uNms(self, rpm):
        """Impulse estimate in uNms for a relative motor speed in rpm (the tick's formula)."""
        return (rpm * self.impulse_num) >> self.impulse_shift

    def as_dict(self):
        """The physical fields, as given or defaulted."""
        out = {}
        for row in FIELDS:
            out[row[0]] = getattr(self, row[0])
        return out
