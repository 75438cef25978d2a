"""The lab configuration's [drive] section and the pre-flight's drive checks, with the
defaults a user gets: supervision on both ways, ranges that are the EPOS2 70/10's, the
drive's motor and sensor setup compared field by field, and `robbit run` refusing to
arm a drive that would not notice a dead PC (unless explicitly, loudly overridden)."""

import json
import os
import time

import pytest

from firmware.config import ConfigError
from firmware.epos2 import cia402
from host.lab_config import LabConfig
from robbit.cli import main
from sim_plant.epos2_emulator import EMCY_HEARTBEAT, EmulatorConfig
from tests.support.drive import DriveOptions, running_drive
from tests.support.runs import lab_config, read_events


@pytest.fixture(params=["studio"])
def drive_options(request):
    return DriveOptions(config=EmulatorConfig(setup=request.param))


@pytest.fixture
def factory_drive():
    with running_drive(DriveOptions(config=EmulatorConfig(setup="factory"))) as d:
        yield d


def test_the_default_lab_file_supervises_both_ways():
    d = LabConfig({}).drive
    assert d["master_heartbeat_ms"] > 0 and d["master_heartbeat_timeout_ms"] > d["master_heartbeat_ms"]
    assert d["heartbeat_ms"] > 0 and d["heartbeat_timeout_us"] > 1000 * d["heartbeat_ms"]
    assert d["abort_connection_option"] in (1, 2, 3)


@pytest.mark.parametrize("timeout_us, tick_us, ok", [
    (1000, 1000, False), (500, 1000, False), (2000, 2000, False), (1001, 1000, True), (0, 1000, True),
])
def test_tpdo_timeout_must_exceed_the_tick(timeout_us, tick_us, ok):
    """Regression (issue 28, item 9): a TPDO timeout of one tick or less was accepted and
    every run then ended drive silent."""
    data = {"drive": {"tpdo_timeout_us": timeout_us}, "control": {"tick_period_us": tick_us}}
    if ok:
        assert LabConfig(data).drive["tpdo_timeout_us"] == timeout_us
        return
    with pytest.raises(ConfigError) as e:
        LabConfig(data)
    msg = str(e.value)
    assert "drive.tpdo_timeout_us = %d us" % timeout_us in msg
    assert "control.tick_period_us = %d us" % tick_us in msg and "more than %d us" % tick_us in msg


@pytest.mark.parametrize("bad, words", [
    ({"output_current_mA": 25001}, ["drive.output_current_mA", "[0, 25000]"]),  # 0x6410:02's limit
    ({"continuous_current_mA": 10001}, ["drive.continuous_current_mA", "[0, 10000]"]),  # 0x6410:01's
    ({"encoder_pulses": 2500001}, ["drive.encoder_pulses", "[16, 2500000]"]),  # 0x2210:01's (EPOS2)
    ({"heartbeat_ms": 10, "heartbeat_timeout_us": 10000}, ["drive.heartbeat_timeout_us", "must exceed"]),
    ({"master_heartbeat_ms": 20, "master_heartbeat_timeout_ms": 20}, ["drive.master_heartbeat_timeout_ms",
                                                                     "must exceed"]),
    ({"abort_connection_option": 0}, ["drive.abort_connection_option", "[1, 3]"]),
    ({"continuous_current_mA": 5000, "output_current_mA": 4000}, ["continuous_current_mA", "above"]),
])
def test_drive_ranges_follow_the_drives_limits(bad, words):
    with pytest.raises(ConfigError) as e:
        LabConfig({"drive": bad})
    for w in words:
        assert w in str(e.value)


def test_default_lab_file_makes_the_drive_watch_the_pc(tmp_path, capsys, monkeypatch, drive, brake, run_folder):
    channel, emu = drive.channel, drive.emu
    cfg = lab_config(tmp_path, channel, brake.path)  # no [drive] section: the defaults
    watched = []
    od = emu.dictionary
    monkeypatch.setattr("builtins.input", lambda prompt: watched.append((od.value(0x1016, 1), od.value(0x6007, 0)))
                        or "no")
    assert main(["run", "--config", cfg, "--folder", str(run_folder)]) == 5
    err = capsys.readouterr().err
    assert "[ok] drive-side supervision" in err and "[ok] drive motor and sensor setup" in err
    assert watched == [((0x7F << 16) | 50, 1)]  # armed while the operator decides
    # an orderly end switched the watch off before the PC went quiet (issue 23): no
    # heartbeat fault; a PC that dies mid-run is test_realtime_stop's SIGKILL case
    assert emu.dictionary.value(0x1016, 1) == 0
    time.sleep(0.3)
    assert EMCY_HEARTBEAT not in emu.emcy_sent and emu.state == cia402.SWITCH_ON_DISABLED


def test_preflight_names_every_setup_mismatch_of_a_factory_drive(tmp_path, capsys, factory_drive, brake, run_folder):
    channel, emu = factory_drive.channel, factory_drive.emu
    cfg = lab_config(tmp_path, channel, brake.path, drive={"encoder_pulses": 1024, "output_current_mA": 8000})
    assert main(["run", "--config", cfg, "--yes", "--folder", str(run_folder)]) == 4
    err = capsys.readouterr().err
    assert "[FAILED] drive motor and sensor setup" in err
    assert "pole_pairs: drive 1, expected 7" in err  # factory 0x6410:03 = 1, the EC 60 flat has 7
    assert "encoder_pulses: drive 500, expected 1024" in err
    assert "motor_type" not in err.split("drive motor and sensor setup")[1].split("\n")[0]
    assert "drive commissioning" in err and "not attempted" in err
    assert emu.state != cia402.OPERATION_ENABLED and emu.setpoint_mA == 0  # nothing was enabled


def test_run_refuses_to_arm_an_unsupervised_drive_unless_overridden_loudly(tmp_path, capsys, monkeypatch, drive,
                                                                           brake):
    channel, emu = drive.channel, drive.emu
    cfg = lab_config(tmp_path, channel, brake.path, drive={"master_heartbeat_ms": 0})
    assert main(["run", "--config", cfg, "--yes", "--folder", str(tmp_path / "a")]) == 4
    err = capsys.readouterr().err
    assert "[FAILED] drive-side supervision" in err and "--allow-unsupervised-drive" in err
    assert emu.setpoint_mA == 0 and emu.state != cia402.OPERATION_ENABLED
    monkeypatch.setattr("builtins.input", lambda prompt: "no")
    assert main(["run", "--config", cfg, "--allow-unsupervised-drive", "--folder", str(tmp_path / "b")]) == 5
    err = capsys.readouterr().err
    assert "WARNING: drive-side supervision OFF by explicit override" in err
    events = read_events(tmp_path / "b")
    assert any(e.get("event") == "unsupervised_override" or "unsupervised_override" in json.dumps(e) for e in events)


def test_setup_mismatches_name_field_drive_value_and_expectation():
    from host.drive_setup import setup_mismatches

    d = LabConfig({}).drive
    good = {"motor_type": 10, "pole_pairs": 7, "encoder_pulses": 500, "sensor_type": 1,
            "continuous_current_mA": 4000, "output_current_mA": 8000}
    assert setup_mismatches(good, d, 1248) == []
    bad = dict(good, motor_type=1, sensor_type=3, output_current_mA=1000)
    assert setup_mismatches(bad, d, 1248) == [("motor_type", 1, 10), ("sensor_type", 3, 1),
                                              ("output_current_mA", 1000, ">= 1248 (the controller's current)")]
    # a current the lab file sets is written at commissioning: the drive's present value does not matter
    assert setup_mismatches(bad, dict(d, output_current_mA=3000), 1248) == [("motor_type", 1, 10),
                                                                            ("sensor_type", 3, 1)]


def test_a_current_the_drive_rejects_is_refused_when_the_file_loads(tmp_path):
    """The EPOS2 70/10 takes at most 25000 mA as its output current limit (0x6410:02)."""
    from host.lab_config import load_lab_config

    p = tmp_path / "lab.toml"
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    p.write_text(open(os.path.join(root, "lab.example.toml")).read().replace(
        "current_limit_mA = 6000", "current_limit_mA = 30000"))
    with pytest.raises(ConfigError, match="current_limit_mA"):
        load_lab_config(str(p))
