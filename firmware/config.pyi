"""Type stub of firmware/config.py, read only by mypy (the firmware is MicroPython and
carries no type hints; nothing imports or packages this file at run time).

ControllerConfig sets the FIELDS table's attributes with setattr, which mypy cannot see:
they are declared here. tests/test_types.py checks that this list matches FIELDS and the
attributes derive() computes, name for name and type for type."""

FIELDS: tuple[tuple[str, str, str, float, float, float, str], ...]
RATE_WINDOW_MAX: int
HOLD_DERIVED: tuple[str, ...]

class ConfigError(ValueError): ...

def round_half_up(x: float) -> int: ...
def field(name: str) -> tuple[str, str, str, float, float, float, str]: ...
def short_repr(value: object, limit: int = ...) -> str: ...
def check_value(name: str, value: object) -> float: ...
def flywheel_torque_Nm(motor_torque_Nm: float, gear_ratio: float) -> float: ...
def motor_torque_Nm(flywheel_torque_Nm_: float, gear_ratio: float) -> float: ...
def motor_torque_to_current_mA(motor_torque_Nm_: float, torque_constant_Nm_per_A: float) -> int: ...
def impulse_per_rpm_Nms(inertia_body_kgm2: float, inertia_flywheel_kgm2: float, gear_ratio: float) -> float: ...
def fixed_point(factor: float, max_input: float) -> tuple[int, int]: ...

class ControllerConfig:
    # the FIELDS table, set with setattr in __init__ (kind 'f': float, 'i': int)
    motor_torque_Nm: float  # Nm
    impulse_limit_Nms: float  # Nms
    gear_ratio: float  # no unit
    inertia_body_kgm2: float  # kg m^2
    inertia_flywheel_kgm2: float  # kg m^2
    torque_constant_Nm_per_A: float  # Nm/A
    motor_torque_limit_Nm: float  # Nm
    current_limit_mA: int  # mA
    overspeed_rpm: int  # rpm
    speed_bound_rpm: int  # rpm
    flight_pause_ms: float  # ms
    brake_hold_ms: float  # ms
    brake_release_rpm: int  # rpm
    brake_stop_ms: float  # ms
    brake_stop_rpm: int  # rpm
    brake_latency_ms: float  # ms
    rate_window_ticks: int  # ticks
    tick_period_us: int  # us
    stale_after_us: int  # us
    motor_direction: int  # no unit
    stall_check_ms: float  # ms
    speed_jump_rpm: int  # rpm
    current_margin_mA: int  # mA
    current_fault_ticks: int  # ticks
    speed_hold: int  # no unit
    hold_gain_mA_per_rpm: float  # mA/rpm
    hold_integral_ms: float  # ms
    hold_window_ticks: int  # ticks
    encoder_counts_per_rev: int  # counts
    brake_pins: int  # no unit
    hold_lead_ms: float  # ms
    pin_coast_ms: float  # ms
    pin_probe_rpm: int  # rpm
    pin_probe_mA: int  # mA
    pin_probe_ms: float  # ms
    servo_travel_ms: float  # ms
    # computed by derive()
    flywheel_torque_Nm: float
    motor_torque_uNm: int
    current_mA: int
    impulse_shift: int
    impulse_num: int
    impulse_limit_uNms: int
    flight_pause_us: int
    brake_hold_us: int
    brake_latency_us: int
    brake_stop_us: int
    latency_max_rise_rpm: int
    stall_check_us: int
    stall_min_rise_rpm: int
    # computed by _derive_hold() (HOLD_DERIVED; zero while speed_hold is 0)
    hold_target_rpm: int
    hold_limit_mA: int
    hold_kp_num: int
    hold_kp_shift: int
    hold_acc_max: int
    hold_ki_num: int
    hold_ki_shift: int
    pin_pitch16: int
    pin_k_num: int
    pin_k_shift: int
    pin_coast_us: int
    probe_limit_mA: int
    probe_us: int
    hold_lead_us: int
    hold_lead_max_rise_rpm: int
    servo_travel_us: int
    uNm_num: int
    uNm_shift: int

    def __init__(self, **values: float) -> None: ...
    def derive(self) -> None: ...
    def impulse_uNms(self, rpm: int) -> int: ...
    def as_dict(self) -> dict[str, float]: ...
