"""The plant file: everything physical the simulation assumes, in one TOML file.

Four tables: ``[robot]`` (``sim_plant.physics.RobotParams``: masses, inertias, friction,
disc, pins), ``[drive]`` (the emulated EPOS2's motor: torque per ampere, gear, flywheel
bearing friction, current loop), ``[brake]`` (the servo: speed, travel to the gap, pulse
period) and ``[encoder]`` (the motor's encoder). Units are in the names; ``SPECS`` gives
each field's quantity, unit and allowed range.

This module holds the schema, the reading and checking (``parse_plant``, ``load_plant``)
and the writing (``format_plant``). It holds no default values of its own: they are the
parts the simulated robot is built from today, gathered by ``plant_from_parts`` (the
harness's ``hil.robot.default_plant``), so that the default file cannot drift from the
code. A file may give any subset of the fields; the rest keep the defaults.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from dataclasses import dataclass, field, fields
from typing import Any

from sim_plant.brake_emulator import ServoParams
from sim_plant.epos2_emulator import EmulatorConfig
from sim_plant.physics import RobotParams

Value = float | int
Tables = dict[str, dict[str, Value]]


class PlantFileError(ValueError):
    """A plant file refused: one line naming the file, the field, its value, unit and range."""


@dataclass(frozen=True)
class FieldSpec:
    """One field of the plant file: its ``table`` and ``name``, the ``unit`` ("1": none),
    the allowed range [``lo``, ``hi``] in that unit, ``kind`` (float or int) and what
    it is (``doc``)."""

    table: str
    name: str
    unit: str
    lo: float
    hi: float
    kind: type
    doc: str


def _f(table: str, name: str, unit: str, lo: float, hi: float, doc: str, kind: type = float) -> FieldSpec:
    return FieldSpec(table, name, unit, lo, hi, kind, doc)


# The ranges: what the models accept and a lab robot of this kind can have.
SPECS: tuple[FieldSpec, ...] = (
    _f("robot", "m_S_kg", "kg", 0.01, 100.0, "body mass"),
    _f("robot", "m_R_kg", "kg", 0.01, 100.0, "flywheel mass"),
    _f("robot", "I_S_kgm2", "kg m^2", 1e-6, 10.0, "body moment of inertia about the CoM"),
    _f("robot", "I_R_kgm2", "kg m^2", 1e-6, 10.0, "flywheel moment of inertia about its axle"),
    _f("robot", "g_m_s2", "m/s^2", 0.0, 100.0, "gravity"),
    _f("robot", "mu", "1", 0.0, 10.0, "Coulomb friction coefficient of the foot on the ground"),
    _f("robot", "R_m", "m", 0.01, 10.0, "disc radius of the foot (the default disc shape)"),
    _f("robot", "a_m", "m", 0.0, 10.0, "CoM offset: CoM to disc centre, below R_m"),
    _f("robot", "n_pins", "1", 1, 36, "brake pins on the flywheel, equally spaced", int),
    _f("robot", "pin_phase_rad", "rad", -10.0, 10.0, "relative angle at which pin 0 sits at the block"),
    _f("drive", "kt_Nm_per_A", "Nm/A", 1e-3, 10.0, "motor torque per ampere (the controller keeps its own)"),
    _f("drive", "gear", "1", 0.1, 100.0, "motor turns per flywheel turn"),
    _f("drive", "bearing_friction_Nms", "Nm s/rad", 0.0, 0.5,
       "viscous flywheel bearing friction, at the flywheel"),
    _f("drive", "current_tau_s", "s", 1e-6, 0.1, "time constant of the first-order current loop"),
    _f("drive", "peak_current_mA", "mA", 100, 25000, "most current the power stage can drive", int),
    _f("brake", "servo_us_per_deg", "us/deg", 100, 100000, "servo speed: time per degree of horn travel", int),
    _f("brake", "servo_travel_deg", "deg", 1, 60, "servo travel from released until the block is in the gap", int),
    _f("brake", "pulse_period_us", "us", 1000, 1000000, "servo pulse period (the board acts at its pulses)", int),
    _f("encoder", "lines", "1", 16, 2500000, "encoder lines per motor revolution (4 counts each)", int),
)
TABLES: tuple[str, ...] = ("robot", "drive", "brake", "encoder")
TABLE_DOCS = {"robot": "the rigid-body robot (sim_plant.physics.RobotParams) and its contact",
              "drive": "the drive's motor and current loop (the emulated EPOS2)",
              "brake": "the brake servo (the board's twin and the AVR image)",
              "encoder": "the motor's encoder"}
SPEC = {(s.table, s.name): s for s in SPECS}


@dataclass(frozen=True)
class PlantFile:
    """A checked plant: ``tables`` maps each of TABLES to every one of its fields' values
    (in the units of SPECS); ``source``: the file it was read from ("" for the default)."""

    tables: Tables
    source: str = field(default="", compare=False)

    def value(self, table: str, name: str) -> Value:
        """One field's value, in its unit (SPECS)."""
        return self.tables[table][name]

    def integer(self, table: str, name: str) -> int:
        """A whole-number field's value (SPECS kind int), in its unit."""
        v = self.tables[table][name]
        assert isinstance(v, int), "%s.%s is not a whole-number field" % (table, name)
        return v

    def number(self, table: str, name: str) -> float:
        """A field's value as a float, in its unit."""
        return float(self.tables[table][name])

    def as_dict(self) -> Tables:
        """The values as plain nested dicts (for summary.json), a copy."""
        return {t: dict(self.tables[t]) for t in TABLES}

    def robot_params(self) -> RobotParams:
        """The rigid-body robot of this plant."""
        return RobotParams(**self.tables["robot"])  # type: ignore[arg-type]

    def differences(self, other: PlantFile) -> list[str]:
        """``table.name = value (default d)`` of each field where this plant differs from ``other``."""
        return ["%s.%s = %r (default %r)" % (t, n, v, other.tables[t][n])
                for t in TABLES for n, v in self.tables[t].items() if v != other.tables[t][n]]


def plant_from_parts(robot: RobotParams, drive: EmulatorConfig, servo: ServoParams,
                     bearing_friction_Nms: float) -> PlantFile:
    """The plant of the simulated robot's parts: ``robot``, the emulated ``drive``'s
    motor and encoder, the brake ``servo``, the flywheel bearing's viscous friction
    [Nm s/rad]. (The default plant file: the parts as the harness builds them.)"""
    tables: Tables = {
        "robot": {f.name: getattr(robot, f.name) for f in fields(robot)},
        "drive": {"kt_Nm_per_A": drive.kt_Nm_per_A, "gear": drive.gear, "bearing_friction_Nms": bearing_friction_Nms,
                  "current_tau_s": drive.current_tau_s, "peak_current_mA": drive.peak_current_mA},
        "brake": {"servo_us_per_deg": servo.us_per_deg, "servo_travel_deg": servo.engage_travel_deg,
                  "pulse_period_us": servo.pulse_period_us},
        "encoder": {"lines": drive.encoder_lines},
    }
    return check_tables(tables, "the default plant")


def load_plant(path: str, defaults: PlantFile) -> PlantFile:
    """The plant file at ``path`` over ``defaults`` (fields it leaves out keep them).
    PlantFileError (one line) when it cannot be read or a value is refused."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as e:
        raise PlantFileError("plant file %s: %s; give the path of a TOML file (robbit plant --default > plant.toml "
                             "writes one)" % (path, e.strerror or e)) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise PlantFileError("plant file %s is not UTF-8 text; save it as UTF-8 TOML" % path) from None
    return parse_plant(text, defaults, source=path)


def parse_plant(text: str, defaults: PlantFile, source: str = "<text>") -> PlantFile:
    """The plant file ``text`` over ``defaults``; PlantFileError naming ``source``."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise PlantFileError("plant file %s is not valid TOML: %s" % (source, e)) from None
    tables = {t: dict(defaults.tables[t]) for t in TABLES}
    for key, body in doc.items():
        if not isinstance(body, dict):
            raise PlantFileError("plant file %s: %s" % (source, _outside_table(key, body)))
        if key not in tables:
            raise PlantFileError("plant file %s: unknown table [%s]%s (tables: %s)"
                                 % (source, key, _did_you_mean(key, TABLES, "[%s]"), ", ".join(TABLES)))
        for name, value in body.items():
            tables[key][name] = _checked_value(key, name, value, source)
    return check_tables(tables, "plant file %s" % source, source)


def check_tables(tables: Tables, what: str, source: str = "") -> PlantFile:
    """``tables`` checked field by field and across fields; PlantFileError naming ``what``."""
    for (table, name), spec in SPEC.items():
        if name not in tables.get(table, {}):
            raise PlantFileError("%s: %s.%s is missing" % (what, table, name))
        tables[table][name] = _checked_value(table, name, tables[table][name], what)
    robot = tables["robot"]
    if not robot["a_m"] < robot["R_m"]:
        raise PlantFileError("%s: robot.a_m = %r m must be smaller than robot.R_m = %r m (the CoM inside the disc)"
                             % (what, robot["a_m"], robot["R_m"]))
    return PlantFile(tables=tables, source=source)


def _checked_value(table: str, name: str, value: Any, source: str) -> Value:
    """``value`` of ``table.name`` in its kind, or PlantFileError with unit and range."""
    spec = SPEC.get((table, name))
    if spec is None:
        names = [s.name for s in SPECS if s.table == table]
        raise PlantFileError("%s: unknown key %s.%s%s (keys of [%s]: %s)" % (
            _where(source), table, name, _did_you_mean(name, names, table + ".%s"), table, ", ".join(names)))
    where, shown = _where(source), _toml(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise PlantFileError("%s: %s.%s = %s is not a number; give %s" % (where, table, name, shown, _allowed(spec)))
    if spec.kind is int and not isinstance(value, int):
        raise PlantFileError("%s: %s.%s = %s is not a whole number; give %s" % (where, table, name, shown,
                                                                               _allowed(spec)))
    if not math.isfinite(value) or not spec.lo <= value <= spec.hi:
        raise PlantFileError("%s: %s.%s = %s%s is out of range; give %s" % (
            where, table, name, shown, "" if spec.unit == "1" else " " + spec.unit, _allowed(spec)))
    return int(value) if spec.kind is int else float(value)


def _allowed(spec: FieldSpec) -> str:
    """"a number in [lo, hi] unit (what it is)" for the messages."""
    unit, doc = ("", "no unit: " + spec.doc) if spec.unit == "1" else (" " + spec.unit, spec.doc)
    return "%s in [%s, %s]%s (%s)" % ("a whole number" if spec.kind is int else "a number", _num(spec.lo),
                                     _num(spec.hi), unit, doc)


def _toml(value: Any) -> str:
    """``value`` as TOML writes it (true, "text", 1.5)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"%s"' % value
    if isinstance(value, dict):
        return "a table"
    return repr(value)


def _where(source: str) -> str:
    return source if source.startswith(("plant file", "the default")) else "plant file %s" % source


def _outside_table(key: str, value: Any) -> str:
    """The message for a ``key = value`` outside any table: where it belongs."""
    if key in TABLES:
        return "%s = %s: [%s] is a table; write its fields as key = value lines under [%s]" % (
            key, _toml(value), key, key)
    owners = [s.table for s in SPECS if s.name == key]
    if owners:
        return "%s = %s is outside any table; put it under [%s]" % (key, _toml(value), owners[0])
    names = [s.name for s in SPECS]
    return "%s = %s is outside any table and no field of the plant file%s" % (
        key, _toml(value), _did_you_mean(key, names, "%s"))


def _did_you_mean(word: str, choices: Any, form: str) -> str:
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return "; did you mean %s?" % (form % close[0]) if close else ""


def _num(v: float) -> str:
    return "%d" % v if float(v).is_integer() and abs(v) < 1e7 else "%.6g" % v


def format_plant(plant: PlantFile, header: str = "") -> str:
    """``plant`` as a TOML plant file: a table per part, ``key = value`` lines, each
    commented with its quantity, unit and allowed range. Reading it back with
    ``parse_plant`` gives exactly ``plant`` (floats written by repr: shortest exact)."""
    lines = []
    if header:
        lines += ["# " + h if h else "#" for h in header.splitlines()]
    for table in TABLES:
        lines += ["", "[%s]  # %s" % (table, TABLE_DOCS[table])]
        for spec in (s for s in SPECS if s.table == table):
            v = plant.tables[table][spec.name]
            lines.append("%s = %s  # [%s] %s; range [%s, %s]" % (
                spec.name, repr(v) if spec.kind is float else "%d" % v, spec.unit, spec.doc,
                _num(spec.lo), _num(spec.hi)))
    return "\n".join(lines).lstrip("\n") + "\n"
