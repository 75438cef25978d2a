"""Configuration validation and the impulse arithmetic of eqs. 8-9.

Plain asserts only: these run under pytest on CPython and inside MicroPython."""

from firmware.config import (ConfigError, ControllerConfig, flywheel_torque_Nm, impulse_per_rpm_Nms,
                             motor_torque_Nm, motor_torque_to_current_mA)

TABLE_I_IEFF = 3e-3 * 1.5e-3 / (3e-3 + 1.5e-3)  # kg m^2


def _refused(**kwargs):
    try:
        ControllerConfig(**kwargs)
    except ConfigError as e:
        return str(e)
    raise AssertionError("accepted %r" % (kwargs,))


def test_defaults_are_the_paper_experiment():
    c = ControllerConfig()
    # the experiment's T = 0.16 Nm is motor torque: 0.384 Nm at the flywheel (issue 12)
    assert c.motor_torque_Nm == 0.16 and c.impulse_limit_Nms == 0.059
    assert c.gear_ratio == 2.4 and c.flight_pause_ms == 100.0
    assert c.motor_torque_uNm == 160000 and c.impulse_limit_uNms == 59000
    assert abs(c.flywheel_torque_Nm - 0.384) < 1e-12
    assert c.flight_pause_us == 100000


def test_impulse_of_58_rad_s_is_0_058_Nms():
    # eq. 8-9: dzeta = I_S I_R / (I_S + I_R) * w_rel; 58 rad/s relative flywheel speed
    dzeta = TABLE_I_IEFF * 58.0
    assert abs(dzeta - 0.058) < 1e-12
    # the same through the controller's rpm path: 58 rad/s at the flywheel is
    # 58 * 2.4 rad/s at the motor = 1329.3 rpm
    per_rpm = impulse_per_rpm_Nms(3e-3, 1.5e-3, 2.4)
    motor_rpm = 58.0 * 2.4 * 60.0 / (2.0 * 3.141592653589793)
    assert abs(per_rpm * motor_rpm - 0.058) < 1e-9
    c = ControllerConfig()
    est = c.impulse_uNms(1329)
    assert abs(est - 0.058e6 * 1329 / motor_rpm) <= 1.0  # within one uNms of rounding


def test_integer_impulse_estimate_tracks_the_float_formula():
    c = ControllerConfig()
    per_rpm_uNms = impulse_per_rpm_Nms(3e-3, 1.5e-3, 2.4) * 1e6
    for rpm in (0, 1, 7, 100, 1353, 2999, 5999, -1353):
        exact = rpm * per_rpm_uNms
        assert abs(c.impulse_uNms(rpm) - exact) <= 1.0 + abs(rpm) * 1e-4


def test_motor_torque_to_current():
    # I = T_motor / k_t: 0.16 Nm / 0.0534 Nm/A = 2.996 A (EC 60 flat k_t)
    assert motor_torque_to_current_mA(0.16, 0.0534) == 2996
    assert ControllerConfig().current_mA == 2996
    assert ControllerConfig(motor_direction=-1).current_mA == -2996


def test_the_one_gear_conversion():
    assert abs(flywheel_torque_Nm(0.16, 2.4) - 0.384) < 1e-12
    assert abs(motor_torque_Nm(0.384, 2.4) - 0.16) < 1e-12
    assert abs(ControllerConfig(gear_ratio=3.0).flywheel_torque_Nm - 0.48) < 1e-12


def test_the_experiment_range_fits_the_default_limits():
    # Fig. 12 spans motor torque 0.1-0.3 Nm: the top needs 5.6 A
    c = ControllerConfig(motor_torque_Nm=0.3)
    assert c.current_mA == 5618


def test_out_of_range_names_field_unit_and_range():
    msg = _refused(motor_torque_Nm=2.0)
    assert "motor_torque_Nm" in msg and "Nm" in msg and "[0.0, 1.0]" in msg
    msg = _refused(flight_pause_ms=-1)
    assert "flight_pause_ms" in msg and "ms" in msg


def test_wrong_type_refused():
    assert "gear_ratio" in _refused(gear_ratio="2.4")
    assert "tick_period_us" in _refused(tick_period_us=True)
    assert "current_limit_mA" in _refused(current_limit_mA=12.5)
    assert "impulse_limit_Nms" in _refused(impulse_limit_Nms=float("nan"))


def test_unknown_field_refused():
    msg = _refused(torque=0.1)
    assert "unknown" in msg and "motor_torque_Nm" in msg
    assert "unknown" in _refused(torque_Nm=0.16)  # the old name says nowhere where it acts


def test_inconsistent_fields_refused():
    assert "motor_torque_limit_Nm" in _refused(motor_torque_Nm=0.3, motor_torque_limit_Nm=0.2)
    assert "current_limit_mA" in _refused(motor_torque_Nm=0.3, current_limit_mA=1000)
    assert "overspeed_rpm" in _refused(impulse_limit_Nms=0.2, overspeed_rpm=2000)
    assert "speed_bound_rpm" in _refused(overspeed_rpm=7000)
    assert "motor_direction" in _refused(motor_direction=0)
