"""The shipped lab.example.toml, `robbit run --check`, and opening the CAN adapters:
each failure one line naming cause and fix."""

import os
import re

import can
import pytest

from firmware.config import FIELDS, ConfigError
from host.lab_config import SCHEMA, LabConfig, load_lab_config
from host.ports.can_open import CanOpenError, StampedRecorder, open_bus
from robbit.cli import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLE = os.path.join(ROOT, "lab.example.toml")


def _fmt(x):
    return str(int(x)) if float(x).is_integer() else repr(x)


def test_example_is_valid_with_heartbeat_supervision_on():
    lab = load_lab_config(EXAMPLE)
    assert lab.drive["heartbeat_ms"] > 0 and lab.drive["heartbeat_timeout_us"] > lab.drive["heartbeat_ms"] * 1000
    assert 0 < lab.drive["master_heartbeat_ms"] < lab.drive["master_heartbeat_timeout_ms"]


def test_every_field_of_the_example_is_commented_with_unit_and_range():
    ranges = {n: (spec[1], spec[2], spec[3]) for sec in SCHEMA.values() for n, spec in sec.items()}
    ranges.update({r[0]: (r[1], r[3], r[4]) for r in FIELDS})
    seen = 0
    for line in open(EXAMPLE, encoding="utf-8"):
        m = re.match(r"^(\w+) = (.+?)\s+# (.+)$", line.strip())
        if not m:
            assert not re.match(r"^\w+ =", line), "field without a comment: " + line
            continue
        name, comment = m.group(1), m.group(3)
        unit, lo, hi = ranges[name]
        seen += 1
        if lo is None:
            assert "text" in comment, line
            continue
        assert "[%s, %s]" % (_fmt(lo), _fmt(hi)) in comment, line
        assert unit in comment, line
    assert seen >= len(ranges) - 12  # the controller's rarely changed fields are left to their defaults


def test_check_prints_the_resolved_settings_and_touches_no_device(capsys):
    # the example names socketcan can0 and /dev/ttyACM0, neither of which exists here
    assert main(["run", "--config", EXAMPLE, "--check"]) == 0
    out = capsys.readouterr().out
    for section in ("[can]", "[brake]", "[drive]", "[control]", "[run]"):
        assert section in out
    assert re.search(r"^tpdo_timeout_us += 20000 +# us$", out, re.M)
    assert re.search(r"^stall_check_ms += 150\.0 +# ms, default$", out, re.M)  # not in the file: marked
    assert "next: robbit run --config" in out


def test_check_refuses_a_bad_file_with_one_line(tmp_path, capsys):
    p = tmp_path / "lab.toml"
    p.write_text("[can]\ninterface = \"pcann\"\n")
    assert main(["run", "--config", str(p), "--check"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "'pcann' is not a python-can interface; valid: pcan, socketcan, kvaser, slcan, virtual" in err


@pytest.mark.parametrize("drive, words", [
    ({"heartbeat_ms": 10, "heartbeat_timeout_us": 10000}, "heartbeat_timeout_us = 10000 us must exceed"),
    ({"master_heartbeat_ms": 20, "master_heartbeat_timeout_ms": 20}, "master_heartbeat_timeout_ms = 20 ms must exceed"),
])
def test_heartbeat_timeout_at_or_below_its_period_is_refused(drive, words):
    with pytest.raises(ConfigError, match=words):
        LabConfig({"drive": drive})


def test_can_options_pass_through_and_reserved_names_are_refused():
    lab = LabConfig({"can": {"interface": "virtual", "channel": "x", "options": {"receive_own_messages": True}}})
    assert lab.can_options == {"receive_own_messages": True}
    bus = open_bus(dict(lab.can, options=lab.can_options))
    try:
        bus.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))
        assert bus.recv(1.0).arbitration_id == 0x123  # python-can honoured the option
    finally:
        bus.shutdown()
    with pytest.raises(ConfigError, match="set it as can.bitrate"):
        LabConfig({"can": {"options": {"bitrate": 5}}})
    assert LabConfig({"can": {"interface": "kvaser", "channel": 0}}).can["channel"] == 0


def test_socketcan_bitrate_is_checked_against_the_kernel():
    section = {"interface": "socketcan", "channel": "can0", "bitrate": 1000000}
    with pytest.raises(CanOpenError, match=r"can0 runs at 500000 bit/s.*bitrate 1000000"):
        open_bus(section, bitrate_of=lambda ch: 500000)


def test_a_missing_interface_or_library_is_named_with_how_to_install():
    with pytest.raises(CanOpenError, match="PCAN-Basic"):
        open_bus({"interface": "pcan", "channel": "PCAN_USBBUS1", "bitrate": 1000000})
    with pytest.raises(CanOpenError, match="canlib"):
        open_bus({"interface": "kvaser", "channel": 0, "bitrate": 1000000})
    with pytest.raises(CanOpenError, match="ls /dev/ttyACM"):
        open_bus({"interface": "slcan", "channel": "/nonexistent/ttyACM9", "bitrate": 1000000})


def test_can_log_frames_carry_one_clock_and_the_channel(tmp_path):
    path = str(tmp_path / "can.log")
    ticks = iter([100.5, 100.75])
    rec = StampedRecorder(can.Logger(path), "PCAN_USBBUS1", clock=lambda: next(ticks))
    rec(can.Message(arbitration_id=0x181, data=b"\x37\x01", is_extended_id=False, timestamp=1e9, is_rx=True))
    rec(can.Message(arbitration_id=0x201, data=b"\x0f\x00", is_extended_id=False, is_rx=False))
    rec.stop()
    frames = list(can.LogReader(path))
    assert [(m.timestamp, m.channel, m.arbitration_id) for m in frames] == [
        (100.5, "PCAN_USBBUS1", 0x181), (100.75, "PCAN_USBBUS1", 0x201)]


def test_check_output_is_itself_a_lab_configuration_with_the_same_settings(capsys, tmp_path):
    import tomllib

    assert main(["run", "--config", EXAMPLE, "--check"]) == 0
    resolved = LabConfig(tomllib.loads(capsys.readouterr().out))
    lab = load_lab_config(EXAMPLE)
    for section in SCHEMA:
        assert getattr(resolved, section) == getattr(lab, section)
    assert all(getattr(resolved.control, r[0]) == getattr(lab.control, r[0]) for r in FIELDS)


def test_sdo_timeout_is_a_lab_field_in_ms_and_reaches_the_drive_client(tmp_path):
    from host.lab import LabSession

    assert LabConfig({}).drive["sdo_timeout_ms"] == 100
    with pytest.raises(ConfigError, match=r"drive\.sdo_timeout_ms = 5 ms is out of range"):
        LabConfig({"drive": {"sdo_timeout_ms": 5}})
    lab = LabConfig({"can": {"interface": "virtual", "channel": "sdo-timeout-%d" % os.getpid()},
                     "brake": {"port": "loop://"}, "drive": {"sdo_timeout_ms": 300}})
    with LabSession(lab, str(tmp_path / "rec")) as session:
        assert session.drive.sdo.timeout_us == 300000
