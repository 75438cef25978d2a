"""The on-board configuration file: JSON with up to four sections, read at boot.

::

    {"controller": {"motor_torque_Nm": 0.16, "impulse_limit_Nms": 0.059, ...},
     "drive": {"node_id": 1, "heartbeat_ms": 10, ...},
     "brake": {"ack_timeout_us": 40000, ...},
     "board": {"can_bus": 1, "can_bitrate": 1000000, "uart_id": 2,
               "uart_baudrate": 115200, "stop_pin": "X1", "stop_active": 0,
               "can_driver": "auto"}}

Every section and key is optional; missing ones take the defaults. ``controller`` is
validated by ``firmware.config.ControllerConfig``; the drive's gear, torque constant and
current limit are the controller's (one source of truth), the rest of ``drive`` goes
to ``Epos2Config`` and ``brake`` to ``BrakeConfig``. Any refusal is a ``ConfigError``
naming ``section.key``. The same code validates a file on the host before deploying it.
"""

import json

from firmware.brake.client import BrakeConfig
from firmware.config import ConfigError, ControllerConfig
from firmware.epos2.client import Epos2Config

CONFIG_PATH = "robbit.json"  # in the working directory at boot (/ or /flash)

# Epos2Config arguments a file may set (gear, kt and the current limit come from
# the controller section); the values are ints, reset_node a bool.
DRIVE_KEYS = (
    "node_id", "output_current_mA", "continuous_current_mA", "heartbeat_ms", "heartbeat_timeout_us",
    "tpdo_timeout_us", "velocity_index", "master_node_id", "master_heartbeat_ms",
    "master_heartbeat_timeout_ms", "sdo_timeout_us", "reset_node", "bootup_timeout_us",
    "enable_timeout_us", "start_up_timeout_us", "vendor_id", "disable_controlword",
)
BRAKE_KEYS = (
    "ack_timeout_us", "max_retries", "engage_deadline_us", "release_deadline_us",
    "heartbeat_period_us", "heartbeat_timeout_us", "ready_timeout_us", "ready_ping_after_us",
)
# board key, default, allowed types (int, or str for a pin name), meaning
BOARD_FIELDS = (
    ("can_bus", 1, "i", "CAN bus number (machine.CAN or pyb.CAN id)"),
    ("can_driver", "auto", "d", "auto (machine.CAN if the board has it, else pyb.CAN), machine or pyb"),
    ("can_bitrate", 1000000, "i", "CAN bit rate, bit/s"),
    ("uart_id", 2, "i", "machine.UART id of the brake link"),
    ("uart_baudrate", 115200, "i", "brake link baud rate, bit/s"),
    ("stop_pin", None, "p", "operator stop input (pin name or number), null: none"),
    ("stop_active", 0, "i", "stop pin level that means stop (0 or 1)"),
)
SECTIONS = ("controller", "drive", "brake", "board")


class BoardConfig:
    """Validated configuration: ``controller`` (ControllerConfig), ``drive``
    (Epos2Config), ``brake`` (BrakeConfig) and the board fields as attributes."""

    def __init__(self, controller, drive, brake, board):
        self.controller = controller
        self.drive = drive
        self.brake = brake
        for row in BOARD_FIELDS:
            setattr(self, row[0], board[row[0]])


def _section(data, name):
    value = data.get(name, {})
    if not isinstance(value, dict):
        raise ConfigError("section %r must be an object of key: value, got %r" % (name, value))
    return value


def _check_keys(section, name, known):
    for key in section:
        if key not in known:
            raise ConfigError("unknown key %s.%s; known keys: %s" % (name, key, ", ".join(known)))


def _int_value(name, value):
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError("%s must be an integer, got %r" % (name, value))
    return value


def _drive(section, ctl):
    _check_keys(section, "drive", DRIVE_KEYS)
    kw = {}
    for key in section:
        value = section[key]
        if key == "reset_node":
            if not isinstance(value, bool):
                raise ConfigError("drive.reset_node must be true or false, got %r" % (value,))
        else:
            _int_value("drive." + key, value)
        kw[key] = value
    try:
        return Epos2Config(
            gear=ctl.gear_ratio, kt_Nm_per_A=ctl.torque_constant_Nm_per_A,
            current_limit_mA=ctl.current_limit_mA, **kw
        )
    except ValueError as e:
        raise ConfigError("drive: %s" % e)


def _brake(section):
    _check_keys(section, "brake", BRAKE_KEYS)
    for key in section:
        _int_value("brake." + key, section[key])
    try:
        return BrakeConfig(**section)
    except ValueError as e:
        raise ConfigError("brake: %s" % e)


def _board(section):
    known = [row[0] for row in BOARD_FIELDS]
    _check_keys(section, "board", known)
    out = {}
    for key, default, kind, meaning in BOARD_FIELDS:
        value = section.get(key, default)
        if kind == "i":
            _int_value("board." + key, value)
        elif kind == "d":
            if value not in ("auto", "machine", "pyb"):
                raise ConfigError("board.%s must be auto, machine or pyb, got %r" % (key, value))
        elif value is not None and (isinstance(value, bool) or not isinstance(value, (int, str))):
            raise ConfigError("board.%s (%s) must be a pin name, a pin number or null, got %r" % (key, meaning, value))
        out[key] = value
    if out["stop_active"] not in (0, 1):
        raise ConfigError("board.stop_active must be 0 or 1, got %r" % (out["stop_active"],))
    if out["can_bitrate"] <= 0 or out["uart_baudrate"] <= 0:
        raise ConfigError("board.can_bitrate and board.uart_baudrate must be positive")
    return out


def build(data=None):
    """BoardConfig from a dict (None: all defaults); ConfigError naming the key."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError("the configuration must be a JSON object, got %r" % (data,))
    _check_keys(data, "config", SECTIONS)
    ctl_section = _section(data, "controller")
    try:
        ctl = ControllerConfig(**ctl_section)
    except ConfigError as e:
        raise ConfigError("controller: %s" % e)
    except TypeError as e:  # a key that is not a string
        raise ConfigError("controller: %s" % e)
    drive = _drive(_section(data, "drive"), ctl)
    brake = _brake(_section(data, "brake"))
    return BoardConfig(ctl, drive, brake, _board(_section(data, "board")))


def loads(text):
    """BoardConfig from JSON text; ConfigError for malformed JSON or a refused value."""
    try:
        data = json.loads(text)
    except ValueError as e:
        raise ConfigError("configuration is not valid JSON: %s" % e)
    return build(data)


def load(path=CONFIG_PATH):
    """BoardConfig from the file at ``path``; all defaults when there is no such file."""
    try:
        f = open(path)
    except OSError:
        return build(None)
    try:
        text = f.read()
    finally:
        f.close()
    return loads(text)
