"""The plant file (issue 25): today's robot as its default, every field checked with unit
and range, and ``--plant FILE`` on robbit hil / simulate running the robot it names."""

from __future__ import annotations

import glob
import json
import os
import tomllib
from pathlib import Path

import pytest

from hil.robot import controller_config, default_plant, drive_config, servo_params
from hil.scenario import Scenario
from robbit.cli import main
from sim_plant.brake_emulator import ServoParams
from sim_plant.physics import RobotParams
from sim_plant.plant_file import SPECS, TABLES, PlantFileError, format_plant, parse_plant

DURATION = "1.5"  # s of hopping: a few hops, enough to tell two robots apart


def _cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def _write(tmp_path: Path, text: str, name: str = "plant.toml") -> str:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return str(path)


# -- the default ---------------------------------------------------------------------------
def test_default_is_todays_robot() -> None:
    """The default plant holds the very values the harness builds its robot from."""
    from firmware.config import ControllerConfig

    plant, sc = default_plant(), Scenario()
    assert plant.robot_params() == RobotParams()
    cfg = ControllerConfig(**controller_config(sc))
    emu = drive_config(sc, cfg.gear_ratio, cfg.torque_constant_Nm_per_A)
    assert plant.tables["drive"] == {"kt_Nm_per_A": emu.kt_Nm_per_A, "gear": emu.gear, "bearing_friction_Nms": 0.0,
                                     "current_tau_s": emu.current_tau_s, "peak_current_mA": emu.peak_current_mA}
    servo = servo_params(sc)
    assert plant.tables["brake"] == {"servo_us_per_deg": servo.us_per_deg, "servo_travel_deg": servo.engage_travel_deg,
                                     "pulse_period_us": servo.pulse_period_us}
    assert plant.tables["encoder"] == {"lines": emu.encoder_lines}
    assert (emu.kt_Nm_per_A, emu.gear, servo.engage_travel_deg) == (0.0534, 2.4, 12)  # Table I's robot


def test_printed_default_parses_back_to_exactly_today(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = _cli(capsys, "plant", "--default")
    assert rc == 0 and "next: robbit plant --check plant.toml" in err
    default = default_plant()
    assert tomllib.loads(out) == default.tables  # every field written, nothing else
    back = parse_plant(out, default)
    assert back.tables == default.tables and back.robot_params() == RobotParams()
    for name in ("m_S_kg", "I_S_kgm2", "I_R_kgm2", "mu", "R_m", "a_m", "servo_us_per_deg", "servo_travel_deg",
                 "kt_Nm_per_A"):
        assert any(line.startswith(name + " = ") for line in out.splitlines()), name


def test_every_field_is_commented_with_unit_and_range() -> None:
    text = format_plant(default_plant())
    lines = {line.split(" = ")[0]: line for line in text.splitlines() if " = " in line and not line.startswith("#")}
    assert set(lines) == {s.name for s in SPECS}
    for spec in SPECS:
        assert "# [%s] " % spec.unit in lines[spec.name] and "; range [" in lines[spec.name], lines[spec.name]


def test_the_ranges_take_the_default() -> None:
    default = default_plant()
    for spec in SPECS:
        assert spec.lo <= default.value(spec.table, spec.name) <= spec.hi, spec
    assert {s.table for s in SPECS} == set(TABLES)


def test_a_partial_file_keeps_the_other_defaults() -> None:
    default = default_plant()
    plant = parse_plant("[robot]\nmu = 1\n[brake]\nservo_travel_deg = 20\n", default)
    assert plant.value("robot", "mu") == 1.0 and isinstance(plant.value("robot", "mu"), float)
    assert plant.differences(default) == ["brake.servo_travel_deg = 20 (default 12)"]


# -- refused files: one line, exit 2 ---------------------------------------------------------
BAD = [
    ('[robot]\nmu = "high"\n', 'robot.mu = "high" is not a number; give a number in [0, 10]'),
    ("[robot]\nmu = 20\n", "robot.mu = 20 is out of range; give a number in [0, 10] (no unit"),
    ("[robot]\nm_S_kg = 200.0\n", "robot.m_S_kg = 200.0 kg is out of range; give a number in [0.01, 100] kg"),
    ("[robot]\nmu = nan\n", "robot.mu = nan is out of range"),
    ("[robot]\nn_pins = true\n", "robot.n_pins = true is not a number; give a whole number in [1, 36]"),
    ("[brake]\nservo_travel_deg = 12.5\n", "brake.servo_travel_deg = 12.5 is not a whole number; give a whole "
                                           "number in [1, 60] deg"),
    ("[robot]\nmus = 1\n", "unknown key robot.mus; did you mean robot.mu?"),
    ("[drive]\nkt_Nm_A = 0.05\n", "unknown key drive.kt_Nm_A; did you mean drive.kt_Nm_per_A?"),
    ("[robt]\nmu = 1\n", "unknown table [robt]; did you mean [robot]?"),
    ("mu = 1\n", "mu = 1 is outside any table; put it under [robot]"),
    ("[robot]\na_m = 0.25\n", "robot.a_m = 0.25 m must be smaller than robot.R_m = 0.2 m"),
    ("[robot\n", "is not valid TOML"),
]


@pytest.mark.parametrize("text, expected", BAD)
def test_check_refuses_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str,
                                     expected: str) -> None:
    path = _write(tmp_path, text)
    rc, out, err = _cli(capsys, "plant", "--check", path)
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("robbit plant: plant file %s: " % path) or \
        err.startswith("robbit plant: plant file %s is not" % path), err
    assert expected in err, err


def test_check_names_a_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, err = _cli(capsys, "plant", "--check", str(tmp_path / "none.toml"))
    assert rc == 2 and err.count("\n") == 1 and "No such file" in err and "robbit plant --default" in err


def test_check_lists_the_changes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = _cli(capsys, "plant", "--check", _write(tmp_path, "[robot]\nmu = 0.7\n"))
    assert rc == 0 and "differs from the default in 1 field" in out and "robot.mu = 0.7 (default 1.0)" in out
    assert "next: robbit hil --plant " in out


def test_parse_raises_plant_file_error() -> None:
    with pytest.raises(PlantFileError, match="encoder.lines = 8 is out of range"):
        parse_plant("[encoder]\nlines = 8\n", default_plant())


# -- robbit hil --plant ----------------------------------------------------------------------
def _hil(capsys: pytest.CaptureFixture[str], out: Path, *extra: str) -> tuple[str, dict]:
    rc, _, err = _cli(capsys, "hil", "--no-plots", "--duration-s", DURATION, "--out", str(out), *extra)
    assert rc == 0, err
    (folder,) = glob.glob(str(out / "*"))
    with open(os.path.join(folder, "summary.json")) as f:
        return folder, json.load(f)


def test_default_plant_file_records_the_same_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """default -> file -> --plant: the same recordings as no option; summary.json adds the plant."""
    _, out, _ = _cli(capsys, "plant", "--default")
    path = _write(tmp_path, out)
    plain, s_plain = _hil(capsys, tmp_path / "plain")
    filed, s_filed = _hil(capsys, tmp_path / "filed", "--plant", path)
    assert "plant" not in s_plain and "plant_file" not in s_plain
    assert s_filed.pop("plant") == default_plant().as_dict() and s_filed.pop("plant_file") == path
    assert s_filed == s_plain
    names = sorted(os.listdir(plain))
    assert names == sorted(os.listdir(filed))
    for name in names:
        if name not in ("summary.json", "timing.json"):
            assert Path(plain, name).read_bytes() == Path(filed, name).read_bytes(), name


@pytest.mark.parametrize("table, text", [
    ("robot", "[robot]\nmu = 0.3\n"),
    ("brake", "[brake]\nservo_us_per_deg = 6000\n"),
    ("drive", "[drive]\nkt_Nm_per_A = 0.045\nbearing_friction_Nms = 0.002\n"),
])
def test_a_changed_field_changes_the_run(tmp_path: Path, capsys: pytest.CaptureFixture[str], table: str,
                                         text: str) -> None:
    _, nominal = _hil(capsys, tmp_path / "nominal")
    _, changed = _hil(capsys, tmp_path / "changed", "--plant", _write(tmp_path, text))
    for key, value in tomllib.loads(text)[table].items():
        assert changed["plant"][table][key] == value
    assert (changed["mean_speed_m_per_s"], changed["impulse_error_median_Nms"]) != \
        (nominal["mean_speed_m_per_s"], nominal["impulse_error_median_Nms"])
    if table == "brake":
        assert changed["servo_us_per_deg"] == 6000


def test_hil_refuses_a_bad_plant_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, err = _cli(capsys, "hil", "--no-plots", "--out", str(tmp_path / "runs"),
                      "--plant", _write(tmp_path, "[robot]\nI_R_kgm2 = -1\n"))
    assert rc == 2 and err.count("\n") == 1
    assert err.startswith("robbit hil: --plant: plant file ") and "robot.I_R_kgm2 = -1 kg m^2 is out of range" in err
    assert not (tmp_path / "runs").exists()  # refused before any folder


def test_avr_board_refuses_another_pulse_period(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, err = _cli(capsys, "hil", "--no-plots", "--brake-board", "avr", "--out", str(tmp_path / "runs"),
                      "--plant", _write(tmp_path, "[brake]\npulse_period_us = 10000\n"))
    assert rc == 2 and err.count("\n") == 1
    assert "brake.pulse_period_us = 10000 us" in err and "%d us" % ServoParams().pulse_period_us in err


# -- robbit simulate --plant -----------------------------------------------------------------
def _simulate(capsys: pytest.CaptureFixture[str], model: str, *extra: str) -> dict:
    rc, out, err = _cli(capsys, "simulate", "--model", model, "--duration-s", "3", "--json", *extra)
    assert rc == 0, err
    return json.loads(out)


@pytest.mark.parametrize("model, text", [("full", "[robot]\nmu = 0.3\n"), ("reduced", "[robot]\nI_R_kgm2 = 0.002\n")])
def test_simulate_takes_the_plant(tmp_path: Path, capsys: pytest.CaptureFixture[str], model: str, text: str) -> None:
    nominal = _simulate(capsys, model)
    _, default_text, _ = _cli(capsys, "plant", "--default")
    same = _simulate(capsys, model, "--plant", _write(tmp_path, default_text, "default.toml"))
    assert same.pop("plant") == default_plant().as_dict() and same.pop("plant_file")
    assert same == nominal
    changed = _simulate(capsys, model, "--plant", _write(tmp_path, text))
    assert changed["mean_speed_m_per_s"] != nominal["mean_speed_m_per_s"]


def test_simulate_refuses_a_bad_plant_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = _cli(capsys, "simulate", "--plant", _write(tmp_path, "[robot]\nmu = -1\n"))
    assert rc == 2 and out == "" and err.count("\n") == 1 and err.startswith("robbit simulate: --plant: ")


# -- robbit rig --plant ----------------------------------------------------------------------
def test_rig_builds_the_plant_files_robot(tmp_path: Path) -> None:
    """The wall-clock robot (robbit rig, the real-time HIL) is the plant file's too."""
    from hil.robot import scenario_with_plant_file
    from hil.wall_devices import WallDevices

    path = _write(tmp_path, "[robot]\nmu = 0.4\n[drive]\nkt_Nm_per_A = 0.05\n[brake]\nservo_us_per_deg = 5000\n"
                            "pulse_period_us = 10000\n[encoder]\nlines = 512\n")
    devices = WallDevices(scenario_with_plant_file(Scenario(duration_s=1.0), path))
    try:
        robot = devices.robot
        assert robot.plant.params.mu == 0.4
        assert (robot.drive.cfg.kt_Nm_per_A, robot.drive.cfg.encoder_lines) == (0.05, 512)
        assert devices.control["encoder_counts_per_rev"] == 4 * 512  # the controller is told the robot's encoder
        servo = robot.brake.emu.servo
        assert (servo.us_per_deg, servo.pulse_period_us) == (5000, 10000)
    finally:
        devices.close()


def test_rig_refuses_a_bad_plant_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = _cli(capsys, "rig", "--plant", _write(tmp_path, "[brake]\nservo_travel = 12\n"))
    assert rc == 2 and out == "" and err.count("\n") == 1
    assert "unknown key brake.servo_travel; did you mean brake.servo_travel_deg?" in err


# -- robbit sweep --plant --------------------------------------------------------------------
def test_sweep_takes_the_plant_files_robot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _, default_text, _ = _cli(capsys, "plant", "--default")

    def sweep(name: str, *extra: str) -> dict:
        rc, out, err = _cli(capsys, "sweep", "--grid", "2", "--duration-s", "1", "--controls", "box", "--no-figures",
                            "--no-progress", "--workers", "0", "--out", str(tmp_path / name), "--json", *extra)
        assert rc == 0, err
        return json.loads(out)

    nominal = sweep("nominal")
    same = sweep("same", "--plant", _write(tmp_path, default_text, "default.toml"))
    changed = sweep("changed", "--plant", _write(tmp_path, "[robot]\nmu = 0.3\n"))
    assert "plant" not in nominal and same["plant"] == {"robot": default_plant().as_dict()["robot"]}
    assert same["mean_speed_m_per_s"] == nominal["mean_speed_m_per_s"]
    assert changed["plant"]["robot"]["mu"] == 0.3
    assert changed["mean_speed_m_per_s"] != nominal["mean_speed_m_per_s"]
    rc, _, err = _cli(capsys, "sweep", "--out", str(tmp_path / "bad"), "--plant", _write(tmp_path, "[robot]\nmu = x\n"))
    assert rc == 2 and err.count("\n") == 1 and err.startswith("robbit sweep: --plant: ")


def test_an_encoder_the_controller_cannot_take_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, err = _cli(capsys, "hil", "--no-plots", "--out", str(tmp_path / "runs"),
                      "--plant", _write(tmp_path, "[encoder]\nlines = 100000\n"))
    assert rc == 2 and err.count("\n") == 1 and "the controller refuses this robot: encoder_counts_per_rev" in err
