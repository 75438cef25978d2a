"""host.lab.LabSession as a context manager: a port that fails to open closes what was
opened before it; close() closes every part even when one fails (and logs it), and
closing twice is harmless. No device is needed: python-can's virtual bus and a
pyserial loop:// port stand in for the adapters."""

import logging
import os

import pytest

from host.lab import DeviceOpenError, LabSession
from host.lab_config import LabConfig
from robbit.cli import main


def _lab(tmp_path, brake_port="loop://"):
    return LabConfig({"can": {"interface": "virtual", "channel": "lab-session-%d" % os.getpid()},
                      "brake": {"port": brake_port}, "run": {"record": str(tmp_path / "runs"), "rt_priority": 0,
                                                             "lock_memory": False}})


def test_a_port_that_fails_to_open_closes_what_was_opened_before_it(tmp_path):
    # a port that passes the probe (a URL) but refuses the connection: opened after the bus
    session = LabSession(_lab(tmp_path, brake_port="socket://127.0.0.1:1"), str(tmp_path / "rec"))
    with pytest.raises(DeviceOpenError, match="cannot open brake port") as e:
        with session:
            pytest.fail("the body must not run")  # pragma: no cover
    assert e.value.cause is not None
    assert session.bus is None and session.can_log is None and session._brake_log is None  # all closed


def test_close_closes_every_part_even_when_one_fails_and_logs_it(tmp_path, caplog):
    with LabSession(_lab(tmp_path), str(tmp_path / "rec")) as session:
        brake_log = session._brake_log

        def broken():
            raise OSError("port gone")

        session.brake_port.close = broken
    assert "closing the brake port failed: OSError: port gone" in caplog.text
    assert brake_log.closed and session.bus is None and session.rec is None  # the parts after it closed too
    session.close()  # again: nothing left to close, nothing raised


def test_a_failed_safe_path_is_recorded_and_logged(tmp_path, caplog):
    with LabSession(_lab(tmp_path), str(tmp_path / "rec")) as session:
        def broken():
            raise RuntimeError("drive gone")

        session.loop.safe = broken
        with caplog.at_level(logging.WARNING, logger="host.lab"):
            session.safe()
        assert "making the robot safe failed: RuntimeError: drive gone" in caplog.text
        session.loop = None  # the real safe path for the exit
    with open(tmp_path / "rec" / "events.jsonl") as f:
        assert "safe_error" in f.read()


def test_robbit_run_says_which_device_did_not_open_and_leaves_no_empty_folder(tmp_path, capsys):
    from hil.realtime import write_lab_toml

    path = str(tmp_path / "lab.toml")
    write_lab_toml(path, {"can": {"interface": "virtual", "channel": "lab-session-run-%d" % os.getpid()},
                          "brake": {"port": "socket://127.0.0.1:1"}, "run": {"record": str(tmp_path / "runs")}})
    assert main(["run", "--config", path, "--yes", "--no-display"]) == 3
    assert "robbit run: cannot open the devices: cannot open brake port" in capsys.readouterr().err
    assert os.listdir(tmp_path / "runs") == []  # the run's folder of empty files is gone
