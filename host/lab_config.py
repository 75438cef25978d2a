"""The lab configuration (TOML): CAN adapter, drive, brake port, control and limits.

Every value is validated; an error names the section and field, its unit and the
allowed range. Control fields are those of ``firmware.config.ControllerConfig``.

Example::

    [can]
    interface = "pcan"          # any python-can interface: socketcan, pcan, kvaser, slcan, virtual ...
    channel = "PCAN_USBBUS1"
    bitrate = 1000000           # bit/s
    node_id = 1                 # EPOS2 CANopen node id
    [can.options]               # further keyword arguments for can.Bus, passed as they are

The full, commented example is lab.example.toml at the repository root.

    [brake]
    port = "/dev/ttyACM0"       # a device path or any pyserial URL
    baudrate = 115200

    [control]
    motor_torque_Nm = 0.16      # Nm at the motor shaft (the flywheel gets gear_ratio x)
    impulse_limit_Nms = 0.059

    [drive]
    heartbeat_ms = 10           # the drive's heartbeat, which the PC watches
    master_heartbeat_ms = 10    # the PC's heartbeat, which the drive watches (0x1016)
    motor_type = 10             # what pre-flight expects the drive set up for
    pole_pairs = 7
    encoder_pulses = 500

    [run]
    duration_s = 6.0
    record = "runs"

    [tracking]                  # OptiTrack Motive's CSV export (robbit report --tracking-motive)
    rigid_body = "robbit"
    forward_axis = "+X"         # the Motive world axis that is the robot's forward x
    up_axis = "+Y"              # Motive is Y up
    phi_sign = 1
    folder = "motive"           # where the takes are exported (robbit campaign report)
"""

from __future__ import annotations

import math
import os
import tomllib
from typing import Any

from firmware.config import ConfigError, ControllerConfig, short_repr

BITRATES = (10000, 20000, 50000, 100000, 125000, 250000, 500000, 800000, 1000000)

# section -> field -> (kind, unit, lo, hi, default); kind: 'str', 'int', 'float', 'bool'
# ('channel': text or a number); lo and hi are None where the kind has no range
Spec = tuple[str, str, float | None, float | None, object]
SCHEMA: dict[str, dict[str, Spec]] = {
    "can": {
        "interface": ("str", "", None, None, "socketcan"),
        # text, or a number (kvaser: 0); None: python-can's default for the interface
        # (PCAN_USBBUS1, 0, can0), and the serial-port ones (slcan) need it given
        "channel": ("channel", "", None, None, None),
        "bitrate": ("int", "bit/s", 10000, 1000000, 1000000),
        "node_id": ("int", "", 1, 127, 1),
    },
    "brake": {
        "port": ("str", "", None, None, "/dev/ttyACM0"),
        "baudrate": ("int", "baud", 1200, 2000000, 115200),
        "ready_timeout_s": ("float", "s", 0.1, 30.0, 4.0),
    },
    # Supervision is on by default both ways: the PC watches the drive's heartbeat
    # (0x1017) and TPDOs, the drive watches the PC's (0x1016) and reacts by 0x6007
    # (1 fault, 2 disable voltage, 3 quick stop). Ranges are the EPOS2 70/10's own
    # (sim_plant/epos2_emulator/factory.py): 0x6410:01 <= 10000 mA, 0x6410:02 <=
    # 25000 mA, 0x2210:01 16..2500000 pulses (UNSIGNED32 on the EPOS2, REFERENCE.md third
    # round; 16..7500 was the older EPOS's); 0 for a current means "leave the drive's".
    # motor_type, pole_pairs, encoder_pulses, sensor_type: what pre-flight expects the
    # drive to be set up for (EPOS Studio or `robbit epos2 write-motor`).
    "drive": {
        "heartbeat_ms": ("int", "ms", 1, 1000, 10),
        "heartbeat_timeout_us": ("int", "us", 1000, 10000000, 35000),
        "tpdo_timeout_us": ("int", "us", 0, 10000000, 20000),
        "output_current_mA": ("int", "mA", 0, 25000, 0),
        "continuous_current_mA": ("int", "mA", 0, 10000, 0),
        "master_heartbeat_ms": ("int", "ms", 0, 1000, 10),
        "master_heartbeat_timeout_ms": ("int", "ms", 1, 65535, 50),
        "abort_connection_option": ("int", "", 1, 3, 1),
        # an SDO answer later than this fails commissioning (canopen's own default is 300 ms)
        "sdo_timeout_ms": ("int", "ms", 10, 5000, 100),
        "motor_type": ("int", "", 1, 11, 10),
        "pole_pairs": ("int", "", 1, 255, 7),
        "encoder_pulses": ("int", "", 16, 2500000, 500),
        "sensor_type": ("int", "", 1, 3, 1),
    },
    "run": {
        "duration_s": ("float", "s", 0.01, 3600.0, 6.0),
        "record": ("str", "", None, None, "runs"),
        "display_hz": ("float", "Hz", 0.0, 50.0, 5.0),
        "overrun_ms": ("float", "ms", 1.0, 1000.0, 5.0),
        # SCHED_FIFO priority of the control loop (0: do not ask); below the kernel's
        # interrupt threads (50 on PREEMPT_RT), which carry the USB adapters' traffic
        "rt_priority": ("int", "", 0, 99, 40),
        "lock_memory": ("bool", "", None, None, True),
    },
    # Motion capture (OptiTrack Motive's CSV export, analysis/tracking/motive.py): the
    # rigid body's name, which world axis is the robot's forward x and which its up y
    # (Motive is Y up), and the sign of its phi about forward x up (right-handed)
    "tracking": {
        "rigid_body": ("str", "", None, None, "robbit"),
        "forward_axis": ("axis", "", None, None, "+X"),
        "up_axis": ("axis", "", None, None, "+Y"),
        "phi_sign": ("int", "", -1, 1, 1),
        # where the Motive exports of a series are saved (robbit campaign report looks for
        # each run's take there; relative: to the working directory). The rig writes its
        # plant truth there
        "folder": ("str", "", None, None, "motive"),
    },
}
AXES = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")  # a [tracking] axis: a sign and a Motive world axis


class LabConfig:
    """Validated lab configuration: ``can``, ``brake``, ``drive``, ``run`` dicts and
    ``control`` (a ControllerConfig)."""

    # the SCHEMA sections, set with setattr: {field: value of the field's kind}
    can: dict[str, Any]
    brake: dict[str, Any]
    drive: dict[str, Any]
    run: dict[str, Any]
    tracking: dict[str, Any]

    def __init__(self, data: dict[str, Any]) -> None:
        if not isinstance(data, dict):
            raise ConfigError("lab configuration must be a table of sections, got %r" % type(data).__name__)
        self.given = {k: dict(v) for k, v in data.items() if isinstance(v, dict)}  # as written, for --check
        known = list(SCHEMA) + ["control"]
        for section in data:
            if section not in known:
                raise ConfigError("unknown section [%s]; %s" % (section, _suggest(section, known, "sections")))
        for section, fields in SCHEMA.items():
            setattr(self, section, self._section(section, fields, data.get(section, {})))
        _check_relations(self)
        if self.can["bitrate"] not in BITRATES:
            raise ConfigError("can.bitrate = %d bit/s is not a CAN bitrate; use one of %s"
                              % (self.can["bitrate"], ", ".join(str(b) for b in BITRATES)))
        _check_drive(self.drive)
        _check_tracking(self.tracking)
        self.control = _control(data.get("control", {}))
        self.control_fields = dict(data.get("control", {}))
        _check_tpdo_timeout(self.drive, self.control.tick_period_us)

    def _section(self, section: str, fields: dict[str, Spec], given: object) -> dict[str, Any]:
        """The checked values of one SCHEMA ``section`` from the table ``given`` (the
        defaults for what it leaves out; [can]'s options kept in ``can_options``)."""
        if not isinstance(given, dict):
            raise ConfigError("[%s] must be a table" % section)
        if section == "can":
            given = dict(given)
            self.can_options = _can_options(given.pop("options", {}))
        for name in given:
            if name not in fields:
                raise ConfigError("unknown field %s.%s; %s" % (section, name, _suggest(name, list(fields), "fields")))
        values: dict[str, Any] = {}
        for name, spec in fields.items():
            value = given.get(name, spec[4])
            values[name] = None if value is None else _check("%s.%s" % (section, name), value, spec)
        return values

    def as_dict(self) -> dict[str, dict[str, Any]]:
        """The configuration as the tables of a lab file (what was written of [control])."""
        out = {s: dict(getattr(self, s)) for s in SCHEMA}
        out["can"]["options"] = dict(self.can_options)
        out["control"] = dict(self.control_fields)
        return out


def _check_drive(d: dict[str, Any]) -> None:
    """Cross-field rules of [drive]: each heartbeat consumer's timeout must exceed its
    producer's period, the rule of the drive's own consumer (0x1016, CiA 301: the
    consumer time is longer than the producer time); the PC's watch of the drive's
    0x1017 heartbeat follows the same rule (as firmware.epos2.config.Epos2Config)."""
    period_us, timeout_us = d["heartbeat_ms"] * 1000, d["heartbeat_timeout_us"]
    if timeout_us <= period_us:
        raise ConfigError("drive.heartbeat_timeout_us = %d us must exceed drive.heartbeat_ms = %d ms, the drive's "
                          "heartbeat period (0x1017): use more than %d us, e.g. %d us (3.5 periods, as the defaults)"
                          % (timeout_us, d["heartbeat_ms"], period_us, period_us * 7 // 2))
    period_ms, timeout_ms = d["master_heartbeat_ms"], d["master_heartbeat_timeout_ms"]
    if period_ms and timeout_ms <= period_ms:
        raise ConfigError("drive.master_heartbeat_timeout_ms = %d ms must exceed drive.master_heartbeat_ms = %d ms, "
                          "the PC's heartbeat period that the drive's consumer (0x1016) watches: use more than %d ms, "
                          "e.g. %d ms (5 periods, as the defaults)" % (timeout_ms, period_ms, period_ms,
                                                                      min(5 * period_ms, 65535)))
    if d["output_current_mA"] and d["continuous_current_mA"] > d["output_current_mA"]:
        raise ConfigError("drive.continuous_current_mA = %d mA is above drive.output_current_mA = %d mA"
                          % (d["continuous_current_mA"], d["output_current_mA"]))


def _check_tracking(t: dict[str, Any]) -> None:
    """Cross-field rules of [tracking]: phi has a sign, and the forward and up axes
    are two different world axes (they span the robot's plane)."""
    if t["phi_sign"] == 0:
        raise ConfigError("tracking.phi_sign = 0 must be +1 or -1: the sign of the robot's phi about forward x up")
    if t["forward_axis"][1] == t["up_axis"][1]:
        raise ConfigError("tracking.forward_axis = %s and tracking.up_axis = %s are the same world axis; give two "
                          "different ones (Motive is Y up: up_axis = \"+Y\", forward_axis = \"+X\" or \"-Z\")"
                          % (t["forward_axis"], t["up_axis"]))


def _check_tpdo_timeout(d: dict[str, Any], tick_period_us: int) -> None:
    """drive.tpdo_timeout_us [us] must exceed the control tick [us] (0: no check): the
    drive sends TPDO1 once a tick (on each SYNC), so a timeout of one tick or less
    fires on the first late frame, and every run ended drive silent."""
    t = d["tpdo_timeout_us"]
    if 0 < t <= tick_period_us:
        raise ConfigError("drive.tpdo_timeout_us = %d us must exceed control.tick_period_us = %d us (TPDO1 comes "
                          "once a tick); use more than %d us (default %s us), or 0 for no TPDO timeout"
                          % (t, tick_period_us, tick_period_us, SCHEMA["drive"]["tpdo_timeout_us"][4]))


def _check(path: str, value: object, spec: Spec) -> Any:
    kind, unit, lo, hi, _ = spec
    unit_s = (" " + unit) if unit else ""
    if kind == "str":
        if not isinstance(value, str) or not value:
            raise ConfigError("%s must be a non-empty string, got %s" % (path, short_repr(value)))
        return value
    if kind == "axis":
        text = value.strip().upper() if isinstance(value, str) else ""
        text = text if text[:1] in ("+", "-") else "+" + text
        if text not in AXES:
            raise ConfigError("%s must be one of %s (a Motive world axis with its sign), got %s"
                              % (path, ", ".join('"%s"' % a for a in AXES), short_repr(value)))
        return text
    if kind == "channel":
        if isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= 255:
            return value
        if not isinstance(value, str) or not value:
            raise ConfigError("%s must be a channel name (text) or number 0..255, got %s" % (path, short_repr(value)))
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError("%s must be true or false, got %s" % (path, short_repr(value)))
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError("%s must be a number%s, got %s" % (path, unit_s and " in" + unit_s, short_repr(value)))
    if kind == "int":
        if isinstance(value, float):
            if not value.is_integer():
                raise ConfigError("%s must be a whole number%s, got %r" % (path, unit_s, value))
            value = int(value)
    else:
        try:
            value = float(value)
        except OverflowError:  # an integer too large for a float
            raise ConfigError("%s = %s%s is out of range [%s, %s]%s" % (path, short_repr(value), unit_s, lo, hi, unit_s))
        if not math.isfinite(value):
            raise ConfigError("%s must be finite, got %r" % (path, value))
    assert lo is not None and hi is not None, "SCHEMA gives every number kind a range"
    if not lo <= value <= hi:
        raise ConfigError("%s = %s%s is out of range [%s, %s]%s" % (path, short_repr(value), unit_s, lo, hi, unit_s))
    return value


def _can_options(options: object) -> dict[str, Any]:
    """``[can.options]``: further can.Bus keyword arguments (names and plain values)."""
    if not isinstance(options, dict):
        raise ConfigError("can.options must be a table of python-can keyword arguments, got %r" % (options,))
    reserved = {"interface", "channel", "bitrate"}
    for k, v in options.items():
        if k in reserved:
            raise ConfigError("can.options.%s: set it as can.%s, not as an option" % (k, k))
        if isinstance(v, float) and not math.isfinite(v):
            raise ConfigError("can.options.%s must be finite, got %r" % (k, v))
        if not isinstance(v, (bool, int, float, str)):
            raise ConfigError("can.options.%s must be a number, string or true/false, got %r" % (k, v))
    return dict(options)


def _check_relations(cfg: LabConfig) -> None:
    """Checks across fields of [can]: the interface is one python-can has, and a
    channel left out is that interface's default (refused where it has none, as
    slcan's serial port); the [drive] timeouts against their periods: _check_drive."""
    from host.ports.can_names import channel_needed, check_interface, default_channel

    bad = check_interface(cfg.can["interface"])
    if bad:
        raise ConfigError(bad)
    if cfg.can["channel"] is None:
        cfg.can["channel"] = default_channel(cfg.can["interface"])
        if cfg.can["channel"] is None:
            raise ConfigError(channel_needed(cfg.can["interface"]))


def _control(control: object) -> ControllerConfig:
    """[control] as a ControllerConfig; a misspelled field is named with the closest
    field names (not the whole list of them)."""
    from firmware.config import FIELDS

    if not isinstance(control, dict):
        raise ConfigError("[control] must be a table")
    names = [row[0] for row in FIELDS]
    for name in control:
        if name not in names:
            raise ConfigError("unknown field control.%s; %s" % (name, _suggest(name, names, "fields")))
    try:
        return ControllerConfig(**control)
    except ConfigError as e:
        raise ConfigError("control.%s" % e) from None


def _suggest(name: object, known: list[str], what: str) -> str:
    """"did you mean X or Y?" for the one or two ``known`` names closest to ``name``
    (difflib, case ignored); with none close, the known ones when they are few, else
    where they are listed."""
    import difflib

    lower = {k.lower(): k for k in known}
    key = str(name).lower()
    close = [lower[key]] if key in lower else [  # a field in the wrong case: that one alone
        lower[k] for k in difflib.get_close_matches(key, list(lower), n=2, cutoff=0.6)]
    if close:
        return "did you mean %s?" % " or ".join(close)
    if len(known) <= 8:
        return "known %s: %s" % (what, ", ".join(known))
    return "no known one is close; lab.example.toml lists every one with its unit and range"


def load_lab_config(path: str | os.PathLike) -> LabConfig:
    """Read and validate a TOML lab configuration file; every failure is a ConfigError
    naming the file and the fix."""
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError("lab configuration %s not found; check the path (lab.example.toml is a template)"
                          % path) from None
    except IsADirectoryError:
        raise ConfigError("lab configuration %s cannot be read: it is a folder; give the .toml file" % path) from None
    except PermissionError:
        raise ConfigError("lab configuration %s cannot be read: permission denied" % path) from None
    except OSError as e:
        raise ConfigError("lab configuration %s cannot be read: %s" % (path, e.strerror or e)) from None
    except UnicodeDecodeError as e:
        raise ConfigError("lab configuration %s is not UTF-8 text (byte at offset %d); save it as UTF-8"
                          % (path, e.start)) from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError("lab configuration %s is not valid TOML: %s" % (path, e)) from None
    except RecursionError:
        raise ConfigError("lab configuration %s is nested too deeply to read" % path) from None
    except ValueError as e:  # e.g. an integer of thousands of digits (int() refuses it)
        raise ConfigError("lab configuration %s has a value that cannot be read: %s" % (path, e)) from None
    return LabConfig(data)
