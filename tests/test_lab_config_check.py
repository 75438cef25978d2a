"""`robbit run --config F --check` and the lab file's rules: the default CAN channel is
the interface's own, a heartbeat timeout's bound and its message say the same number
(the drive's rule: a consumer's time exceeds its producer's period), and a misspelled
field gets the closest names, not the whole list."""

from __future__ import annotations

import re

import pytest

from firmware.config import ConfigError
from firmware.epos2.config import Epos2Config
from host.lab_config import LabConfig
from robbit.cli import main


@pytest.mark.parametrize("interface, channel, shown", [
    ("pcan", "PCAN_USBBUS1", '"PCAN_USBBUS1"'), ("kvaser", 0, "0"), ("socketcan", "can0", '"can0"')])
def test_a_channel_left_out_is_the_interfaces_own_default(tmp_path, capsys, interface, channel, shown):
    assert LabConfig({"can": {"interface": interface}}).can["channel"] == channel
    path = tmp_path / "lab.toml"
    path.write_text('[can]\ninterface = "%s"\n' % interface)
    assert main(["run", "--config", str(path), "--check"]) == 0
    assert re.search(r"^channel += %s +# default$" % re.escape(shown), capsys.readouterr().out, re.M)


def test_slcan_without_a_port_is_refused_naming_an_example():
    with pytest.raises(ConfigError) as e:
        LabConfig({"can": {"interface": "slcan"}})
    assert str(e.value).startswith("can.channel is needed with interface slcan: the adapter's serial port, "
                                   "e.g. /dev/ttyACM0")
    assert LabConfig({"can": {"interface": "slcan", "channel": "/dev/ttyACM1"}}).can["channel"] == "/dev/ttyACM1"


def _suggested(msg: str, unit: str) -> int:
    m = re.search(r"use more than (\d+) %s" % unit, msg)
    assert m, msg
    return int(m.group(1))


@pytest.mark.parametrize("period, too_short", [(10, 5000), (10, 10000), (20, 15000)])
def test_the_drives_heartbeat_bound_and_its_message_agree(period, too_short):
    with pytest.raises(ConfigError) as e:
        LabConfig({"drive": {"heartbeat_ms": period, "heartbeat_timeout_us": too_short}})
    bound = _suggested(str(e.value), "us")
    assert bound == period * 1000
    with pytest.raises(ConfigError):
        LabConfig({"drive": {"heartbeat_ms": period, "heartbeat_timeout_us": bound}})
    lab = LabConfig({"drive": {"heartbeat_ms": period, "heartbeat_timeout_us": bound + 1}})  # what it says works
    Epos2Config(heartbeat_ms=period, heartbeat_timeout_us=bound + 1)  # and the drive client takes it too
    m = re.search(r"e\.g\. (\d+) us", str(e.value))
    assert m and LabConfig({"drive": {"heartbeat_ms": period, "heartbeat_timeout_us": int(m.group(1))}})
    assert lab.drive["heartbeat_timeout_us"] == bound + 1


def test_the_drives_consumer_bound_and_its_message_agree():
    with pytest.raises(ConfigError) as e:
        LabConfig({"drive": {"master_heartbeat_ms": 20, "master_heartbeat_timeout_ms": 5}})
    assert "0x1016" in str(e.value)
    bound = _suggested(str(e.value), "ms")
    assert bound == 20
    LabConfig({"drive": {"master_heartbeat_ms": 20, "master_heartbeat_timeout_ms": bound + 1}})
    Epos2Config(master_heartbeat_ms=20, master_heartbeat_timeout_ms=bound + 1)


@pytest.mark.parametrize("data, words", [
    ({"control": {"motor_torque_nm": 0.1}}, "unknown field control.motor_torque_nm; did you mean motor_torque_Nm?"),
    ({"control": {"impulse_limit": 0.1}}, "unknown field control.impulse_limit; did you mean impulse_limit_Nms"),
    ({"can": {"chanel": "can0"}}, "unknown field can.chanel; did you mean channel?"),
    ({"drive": {"heartbeat_timout_us": 1}}, "unknown field drive.heartbeat_timout_us; did you mean heartbeat_timeout_us"),
    ({"cann": {}}, "unknown section [cann]; did you mean can?"),
])
def test_a_misspelled_name_gets_the_closest_one_not_the_whole_list(data, words):
    with pytest.raises(ConfigError) as e:
        LabConfig(data)
    msg = str(e.value)
    assert msg.startswith(words), msg
    assert len(msg) < 160 and "servo_travel_ms" not in msg, msg


def test_a_name_close_to_nothing_points_at_the_example():
    with pytest.raises(ConfigError) as e:
        LabConfig({"control": {"xyzzy": 1}})
    assert str(e.value) == ("unknown field control.xyzzy; no known one is close; lab.example.toml lists every "
                            "one with its unit and range")
