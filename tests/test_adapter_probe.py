"""The CAN adapter asked who it is before anything else (host/ports/adapter_probe.py):
the emulated LAWICEL adapter answers; a path that is gone, a pty where nothing answers
and a pty that is a shell's terminal are refused with one line, nothing written into
the terminal; `robbit run` on a stale configuration touches no other port."""

import contextlib
import os
import subprocess
import sys
import time

import pytest

from host.ports.adapter_probe import (AdapterAbsentError, BrakePortAbsentError, check_serial_port,
                                      probe_adapter, terminal_users)
from sim_plant.slcan_adapter import SlcanAdapter


def _slcan(channel):
    return {"interface": "slcan", "channel": channel, "bitrate": 1000000}


def test_the_emulated_adapter_answers_the_version_query_as_lawicel_adapters_do():
    import threading

    with SlcanAdapter() as adapter:
        stop = threading.Event()
        pump = threading.Thread(target=lambda: [adapter.recv_frames() or time.sleep(0.001)
                                                for _ in iter(lambda: stop.is_set(), True)], daemon=True)
        pump.start()
        try:
            assert probe_adapter(_slcan(adapter.path)) == "V1013"
        finally:
            stop.set()
            pump.join()


def test_a_missing_port_is_one_line_naming_the_rig():
    with pytest.raises(AdapterAbsentError) as e:
        probe_adapter(_slcan("/tmp/robbit-test-nothing/can"))
    assert str(e.value) == ("no CAN adapter answers on /tmp/robbit-test-nothing/can (no such device): "
                            "is the rig running? robbit rig")


def test_a_pty_where_nothing_answers_is_refused_within_the_timeout():
    master, slave = os.openpty()
    try:
        path = os.ttyname(slave)
        t0 = time.monotonic()
        with pytest.raises(AdapterAbsentError) as e:
            probe_adapter(_slcan(path), timeout_s=0.2)
        assert time.monotonic() - t0 < 1.0
        assert str(e.value).startswith("no CAN adapter answers on %s" % path)
        assert "is the rig running? robbit rig" in str(e.value)
    finally:
        os.close(master)
        os.close(slave)


def test_a_shells_terminal_is_refused_without_a_byte_written_into_it():
    """A pty whose other side is a shell (its controlling terminal): as the terminal
    windows that got a stale rig.toml's pty numbers."""
    with _shell_on_pty() as (master, path, shell):
        assert any(pid == shell.pid for pid, _ in terminal_users(path))
        with pytest.raises(AdapterAbsentError) as e:
            probe_adapter(_slcan(path))
        assert "it is a terminal, of bash pid %d; nothing was written to it" % shell.pid in str(e.value)
        time.sleep(0.2)
        assert _drain(master) == b""  # the shell got nothing: no V, no echo of one


@contextlib.contextmanager
def _shell_on_pty():
    """(master fd, pty path, bash) with bash on the pty as its controlling terminal, as
    the terminal windows that got a stale rig.toml's pty numbers; its prompt drained."""
    master, slave = os.openpty()
    path = os.ttyname(slave)
    shell = subprocess.Popen(["bash", "--norc", "--noprofile", "-i"], stdin=slave, stdout=slave, stderr=slave,
                             start_new_session=True, preexec_fn=lambda: __import__("fcntl").ioctl(
                                 0, __import__("termios").TIOCSCTTY, 0))
    try:
        deadline = time.monotonic() + 10
        while not terminal_users(path) and time.monotonic() < deadline:
            time.sleep(0.05)
        _drain(master)  # the shell's prompt
        yield master, path, shell
    finally:
        shell.kill()
        shell.wait()
        os.close(master)
        os.close(slave)


def _drain(fd):
    import select

    got = b""
    while select.select([fd], [], [], 0.2)[0]:
        try:
            chunk = os.read(fd, 4096)
        except OSError:
            break
        if not chunk:
            break
        got += chunk
    return got


def test_a_virtual_bus_is_not_probed():
    assert probe_adapter({"interface": "virtual", "channel": "x", "bitrate": 1000000}) is None


def test_a_socketcan_channel_that_is_no_network_interface_is_one_line():
    t0 = time.monotonic()
    with pytest.raises(AdapterAbsentError) as e:
        probe_adapter({"interface": "socketcan", "channel": "robbitnocan0", "bitrate": 1000000})
    assert time.monotonic() - t0 < 1.0
    assert str(e.value) == ("no CAN adapter answers on robbitnocan0 (no such network interface; ip link show): "
                            "is the adapter plugged in? ls /dev/ttyACM* /dev/ttyUSB*")
    assert probe_adapter({"interface": "socketcan", "channel": "lo", "bitrate": 1000000}) is None  # it exists


def test_a_channel_python_can_does_not_find_is_refused_and_an_empty_scan_is_no_proof(monkeypatch):
    import can

    found = [{"interface": "pcan", "channel": "PCAN_USBBUS1"}]
    monkeypatch.setattr(can, "detect_available_configs", lambda interfaces: found)
    assert probe_adapter({"interface": "pcan", "channel": "PCAN_USBBUS1"}) is None
    with pytest.raises(AdapterAbsentError, match="on PCAN_USBBUS2 \\(python-can's pcan finds only PCAN_USBBUS1\\)"):
        probe_adapter({"interface": "pcan", "channel": "PCAN_USBBUS2"})
    found = []
    assert probe_adapter({"interface": "pcan", "channel": "PCAN_USBBUS2"}) is None


def test_a_missing_brake_port_is_one_line_naming_the_rig():
    with pytest.raises(BrakePortAbsentError) as e:
        check_serial_port("/dev/pts/999999")
    assert str(e.value) == "no brake board on /dev/pts/999999 (no such device): is the rig running? robbit rig"
    check_serial_port("loop://")  # a pyserial URL: left to its open


def test_a_brake_port_that_is_a_shells_terminal_is_refused_without_a_byte_written_into_it():
    with _shell_on_pty() as (master, path, shell):
        with pytest.raises(BrakePortAbsentError) as e:
            check_serial_port(path)
        assert str(e.value) == ("no brake board on %s (it is a terminal, of bash pid %d; nothing was written "
                                "to it): is the rig running? robbit rig" % (path, shell.pid))
        time.sleep(0.2)
        assert _drain(master) == b""


def test_run_with_a_stale_brake_port_says_one_line_and_opens_no_port(tmp_path):
    """The CAN adapter is there (virtual); the brake port is gone: refused by its line."""
    from tests.support.runs import ROOT, lab_config

    cfg = lab_config(tmp_path, "stale-brake-%d" % os.getpid(), "/dev/pts/999999")
    r = subprocess.run([sys.executable, "-m", "robbit", "run", "--config", cfg, "--yes"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120, env=dict(os.environ, PYTHONPATH=ROOT))
    assert r.returncode == 3, r.stderr
    assert r.stderr.strip().splitlines() == [
        "robbit run: no brake board on /dev/pts/999999 (no such device): is the rig running? robbit rig"]


def test_run_on_a_stale_configuration_says_one_line_and_touches_no_port(tmp_path):
    """The brake port is a pty whose other side is watched: nothing may arrive there."""
    from tests.support.runs import ROOT, lab_config

    master, slave = os.openpty()
    try:
        cfg = lab_config(tmp_path, "x", os.ttyname(slave), can={"interface": "slcan",
                                                                "channel": "/tmp/robbit-test-nothing/can"})
        r = subprocess.run([sys.executable, "-m", "robbit", "run", "--config", cfg, "--yes"], cwd=ROOT,
                           capture_output=True, text=True, timeout=120, env=dict(os.environ, PYTHONPATH=ROOT))
        assert r.returncode == 3, r.stderr
        assert r.stderr.strip().splitlines() == [
            "robbit run: no CAN adapter answers on /tmp/robbit-test-nothing/can (no such device): "
            "is the rig running? robbit rig"]
        assert _drain(master) == b""
        assert not os.path.exists(os.path.join(tmp_path, "runs")) or not os.listdir(os.path.join(tmp_path, "runs"))
    finally:
        os.close(master)
        os.close(slave)
