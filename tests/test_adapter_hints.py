"""Every command that opens a CAN adapter (``robbit epos2``, ``robbit run``, the probe)
goes through host.ports.can_open.open_bus: a missing vendor library or adapter is one
line naming the cause and the fix, exit status 3 (README: a device could not be
opened), and python-can's import-time warnings (pcan's "uptime library not
available", kvaser's "canlib is unavailable") are not printed. Run against the real
python-can: PEAK's and Kvaser's libraries are not installed here."""

from __future__ import annotations

import ctypes.util
import errno
import os
import subprocess
import sys

import can
import pytest

from host.ports.can_open import CanOpenError, open_bus
from tests.support.runs import ROOT

pytestmark = pytest.mark.skipif(ctypes.util.find_library("pcanbasic") is not None
                                or ctypes.util.find_library("canlib") is not None,
                                reason="a vendor CAN library is installed here: the failures are not real")


def _robbit(*argv: str) -> subprocess.CompletedProcess[str]:
    """``python -m robbit ARGV`` in a fresh process (python-can's modules imported anew)."""
    return subprocess.run([sys.executable, "-m", "robbit", *argv], cwd=ROOT, capture_output=True, text=True,
                          timeout=120, env=dict(os.environ, PYTHONPATH=ROOT))


def _one_line(r: subprocess.CompletedProcess[str]) -> str:
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "uptime" not in r.stderr and "Traceback" not in r.stderr
    return lines[0]


@pytest.mark.parametrize("interface, words", [
    ("pcan", ["PCAN-Basic library (libpcanbasic.so", "is not installed", "peak-system.com", "interface socketcan"]),
    ("kvaser", ["Kvaser's canlib (libcanlib.so", "is not installed", "linuxcan", "kvaser.com"]),
])
def test_epos2_without_the_vendor_library_is_one_line_with_the_install_hint_and_status_3(interface, words):
    r = _robbit("epos2", "--interface", interface, "info")
    assert r.returncode == 3, r.stderr
    line = _one_line(r)
    assert line.startswith("robbit epos2: CAN interface %s cannot be used here: " % interface)
    for w in words:
        assert w in line
    assert "canGetNumberOfChannels" not in line and "Kvaser canlib is unavailable" not in r.stderr


@pytest.mark.parametrize("interface", ["pcan", "kvaser"])
def test_run_and_epos2_say_the_same_for_a_missing_library(tmp_path, interface):
    cfg = tmp_path / "lab.toml"
    cfg.write_text('[can]\ninterface = "%s"\n[brake]\nport = "loop://"\n' % interface)
    run = _robbit("run", "--config", str(cfg), "--yes", "--folder", str(tmp_path / "rec"))
    epos2 = _robbit("epos2", "--config", str(cfg), "info")
    assert run.returncode == epos2.returncode == 3, run.stderr + epos2.stderr
    cause = _one_line(epos2).split(": ", 1)[1]
    assert _one_line(run) == "robbit run: cannot open the devices: " + cause


def test_the_probe_and_the_open_print_nothing_of_their_own():
    code = ("from host.ports.adapter_probe import probe_adapter\n"
            "from host.ports.can_open import CanOpenError, open_bus\n"
            "for s in ({'interface': 'pcan', 'channel': 'PCAN_USBBUS1', 'bitrate': 1000000},\n"
            "          {'interface': 'kvaser', 'channel': 0, 'bitrate': 1000000}):\n"
            "    probe_adapter(s)\n"
            "    try:\n"
            "        open_bus(s)\n"
            "    except CanOpenError:\n"
            "        pass\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, PYTHONPATH=ROOT))
    assert r.returncode == 0 and r.stderr == "", r.stderr


def test_only_the_named_python_can_warnings_are_dropped(caplog):
    import logging

    from host.ports.can_errors import quiet_python_can

    quiet_python_can()
    quiet_python_can()  # once is enough; twice adds nothing
    log = logging.getLogger("can.pcan")
    assert len(log.filters) == 1
    with caplog.at_level(logging.WARNING, logger="can.pcan"):
        log.warning("uptime library not available, timestamps are relative to boot time and not to Epoch UTC")
        log.warning("something else")
    assert [r.getMessage() for r in caplog.records] == ["something else"]


def _failing_bus(exc: BaseException):
    def bus(**kwargs):
        raise exc
    return bus


@pytest.mark.parametrize("interface, channel, exc, words", [
    ("socketcan", "can0", OSError(errno.EAFNOSUPPORT, "Address family not supported by protocol"),
     ["Address family not supported", "sudo modprobe can_raw"]),
    ("socketcan", "can0", OSError(errno.ENODEV, "No such device"), ["No such device", "ip link show"]),
    ("socketcan", "can0", OSError(errno.ENETDOWN, "Network is down"), ["sudo ip link set can0 up"]),
    ("slcan", "/dev/ttyACM0", can.CanInitializationError("[Errno 13] could not open port /dev/ttyACM0: "
                                                         "[Errno 13] Permission denied: '/dev/ttyACM0'"),
     ["Permission denied", "usermod -aG dialout"]),
    ("slcan", "/dev/ttyACM0", can.CanInitializationError("[Errno 16] could not open port /dev/ttyACM0: "
                                                         "[Errno 16] Device or resource busy"),
     ["busy", "fuser /dev/ttyACM0"]),
    ("pcan", "PCAN_USBBUS1", can.CanInitializationError("The hardware is not present"),
     ["hardware is not present", "PCAN-View"]),
    ("kvaser", 0, ImportError("no canlib"), ["Kvaser's canlib", "is not installed"]),
])
def test_each_interfaces_failure_is_named_with_its_fix(monkeypatch, interface, channel, exc, words):
    monkeypatch.setattr(can, "Bus", _failing_bus(exc))
    with pytest.raises(CanOpenError) as e:
        open_bus({"interface": interface, "channel": channel, "bitrate": 1000000}, bitrate_of=lambda ch: None)
    msg = str(e.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, msg


def test_epos2_takes_the_interfaces_own_default_channel_and_refuses_slcan_without_a_port(capsys):
    import argparse

    from robbit.commands import epos2

    parser = argparse.ArgumentParser()
    epos2.add_parsers(parser.add_subparsers())
    for interface, channel in (("pcan", "PCAN_USBBUS1"), ("kvaser", 0), ("socketcan", "can0")):
        assert epos2.settings(parser.parse_args(["epos2", "--interface", interface, "info"]))["channel"] == channel
    args = parser.parse_args(["epos2", "--interface", "slcan", "info"])
    assert args.func(args) == 2
    assert "--channel is needed with interface slcan: the adapter's serial port, e.g. /dev/ttyACM0" in \
        capsys.readouterr().err
