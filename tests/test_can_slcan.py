"""LAWICEL slcan on a pty: python-can's ``slcan`` interface opens the emulator side
like a real USB-CAN adapter, and the firmware client runs the drive through it."""

import os
import select
import time

import can
import pytest

from firmware.epos2 import cia402
from sim_plant.slcan_adapter import SlcanAdapter
from sim_plant.epos2_emulator import EmulatorConfig
from tests.support.epos2_rig import started_rig


def _wait_frames(adapter, n, timeout_s=1.0):
    frames = []
    deadline = time.monotonic() + timeout_s
    while len(frames) < n and time.monotonic() < deadline:
        select.select([adapter._master], [], [], 0.01)
        frames += adapter.recv_frames()
    return frames


def test_python_can_slcan_talks_to_the_adapter():
    with SlcanAdapter() as ad:
        bus = can.Bus(interface="slcan", channel=ad.path, bitrate=500000, sleep_after_open=0)
        try:
            bus.send(can.Message(arbitration_id=0x601, data=b"\x40\x41\x60\x00\x00\x00\x00\x00", is_extended_id=False))
            bus.send(can.Message(arbitration_id=0x080, data=b"", is_extended_id=False))
            frames = _wait_frames(ad, 2)
            assert frames == [(0x601, b"\x40\x41\x60\x00\x00\x00\x00\x00"), (0x080, b"")]
            assert ad.is_open and ad.bitrate_code == "6"  # S6 = 500 kbit/s
            ad.send_frame(0x581, b"\x4b\x41\x60\x00\x37\x01\x00\x00")
            msg = bus.recv(timeout=1.0)
            while msg is not None and msg.arbitration_id != 0x581:  # skip z acks
                msg = bus.recv(timeout=1.0)
            assert msg is not None and bytes(msg.data) == b"\x4b\x41\x60\x00\x37\x01\x00\x00"
        finally:
            bus.shutdown()
        _wait_frames(ad, 1, 0.05)
        assert not ad.is_open  # python-can closes the channel with C on shutdown


def test_adapter_refuses_garbage_with_bel_and_keeps_going():
    with SlcanAdapter() as ad:
        fd = os.open(ad.path, os.O_RDWR | os.O_NOCTTY)
        try:
            os.write(fd, b"O\rt12\rtXYZ1AA\rt1232AA\rQ\rt1231AB\r" + b"x" * 100 + b"\rt7FF0\r")
            frames = _wait_frames(ad, 2)
            assert frames == [(0x123, b"\xab"), (0x7FF, b"")]
            assert ad.bad_commands >= 4
            time.sleep(0.01)
            replies = os.read(fd, 4096)
            assert replies.count(b"\a") >= 4 and replies.startswith(b"\r")
        finally:
            os.close(fd)


def test_adapter_refuses_ids_no_standard_or_extended_frame_has():
    """Regression (issue 28, item 7): ``int(.., 16)`` took ``tFFF``, ``t-7F``, ``t0x1``."""
    with SlcanAdapter() as ad:
        fd = os.open(ad.path, os.O_RDWR | os.O_NOCTTY)
        try:
            os.write(fd, b"O\rtFFF0\rt-7F0\rt0x11AB\rt 7F0\rT200000000\rT-12345670\rt7FF0\rT1FFFFFFF0\r")
            assert _wait_frames(ad, 2, 0.2) == [(0x7FF, b"")]  # (extended frames reach no drive)
            assert ad.bad_commands == 6
        finally:
            os.close(fd)


def test_frames_before_open_are_refused():
    with SlcanAdapter() as ad:
        fd = os.open(ad.path, os.O_RDWR | os.O_NOCTTY)
        try:
            os.write(fd, b"t1231AB\r")
            assert _wait_frames(ad, 1, 0.1) == []
            ad.send_frame(0x181, b"\x01")  # channel closed: nothing delivered
            time.sleep(0.01)
            assert os.read(fd, 100) == b"\a"
        finally:
            os.close(fd)


@pytest.fixture
def slcan_rig():
    r = started_rig(transport="slcan", emu_config=EmulatorConfig(powerup_fault=0x8120))
    yield r
    r.close()


def test_client_commissions_and_runs_over_slcan(slcan_rig):
    r = slcan_rig
    current = r.client.motor_torque_to_current_mA(66667)  # 0.16 Nm at the flywheel
    r.run(150, current)
    assert r.emu.state == cia402.OPERATION_ENABLED and r.emu.mode == -3
    assert r.meas.drive_fault == 0 and r.meas.valid == 1
    assert r.client.tpdo_count >= 140  # nearly every tick had a fresh sample
    assert r.emu.setpoint_mA == current
    assert r.meas.velocity_rpm == pytest.approx(r.emu.shaft.rel_speed_rad_s * 2.4 * 60 / 6.2832, abs=70)  # ~360 rpm
    r.emu.inject_fault(0x3210)
    r.run(5)
    assert r.meas.drive_fault == 0x3210


def test_remote_node_over_slcan_with_the_emulator_in_real_time():
    import canopen

    from robbit.commands import epos2 as cmd
    from sim_plant.epos2_emulator import EDS_PATH, Epos2Emulator, RealTimeRunner

    emu = Epos2Emulator()
    with SlcanAdapter() as ad:
        runner = RealTimeRunner(emu, ad).start()
        network = canopen.Network()
        network.NOTIFIER_CYCLE = 0.02
        try:
            network.connect(interface="slcan", channel=ad.path, bitrate=1000000, sleep_after_open=0)
            node = network.add_node(1, EDS_PATH)
            info = cmd.read_info(node)
            assert info["vendor_id"] == 0xFB and info["name"] == "EPOS2"
            cmd.configure_pdo(node)
            node.nmt.state = "OPERATIONAL"
            assert cmd.enable_current_mode(node) == 0x0137
        finally:
            network.disconnect()
            runner.stop()
    assert emu.internal_errors == 0 and ad.bad_commands == 0


def _settled_bytes(ser, timeout_s=1.0):
    """Wait until the tty's byte count stops growing (its flush worker has run)."""
    deadline = time.monotonic() + timeout_s
    last = -1
    while time.monotonic() < deadline:
        n = ser.in_waiting
        if n == last and n > 0:
            return n
        last = n
        time.sleep(0.02)
    return last


def test_a_backlog_behind_acknowledgements_is_drained_in_one_poll():
    """A delivery hiccup (the tty's flush worker late, a host stall) leaves several
    ticks of traffic waiting: per tick the adapter's acks of our two frames, then the
    drive's two TPDOs. Before the fix the port stopped at the first two acks in a row
    (two empty reads), so each tick read one tick's worth and the backlog never
    drained: measured under load, the controller ran on TPDOs 11 ms old and raised a
    false "motor current beyond command"."""
    from host.ports.can_port import CanBusPort

    ticks = 12
    with SlcanAdapter() as ad:
        bus = can.Bus(interface="slcan", channel=ad.path, bitrate=1000000, sleep_after_open=0)
        try:
            deadline = time.monotonic() + 1.0
            while not ad.is_open and time.monotonic() < deadline:  # python-can's S and O
                select.select([ad._master], [], [], 0.01)
                ad.recv_frames()
            assert ad.is_open
            port = CanBusPort(bus)
            msg = [0, 0, bytearray(8)]
            while port.recv_into(msg):  # the open's acknowledgements
                pass
            for k in range(ticks):
                ad._reply(b"z\r")
                ad._reply(b"z\r")
                ad.send_frame(0x181, bytes([0x37, 0x01, k, 0, 0, 0]))
                ad.send_frame(0x281, bytes([k, 0, 0, 0, 0xB4, 0x0B]))
            assert _settled_bytes(bus.serialPortOrig) > 0
            got = []
            while len(got) < 64 and port.recv_into(msg):  # one tick's drain (the client's loop)
                got.append((msg[0], bytes(msg[2][:msg[1]])))
            assert [g[0] for g in got] == [0x181, 0x281] * ticks
            assert [g[1][2] for g in got[::2]] == list(range(ticks))  # the newest sample is read too
            assert bus.serialPortOrig.in_waiting == 0
        finally:
            bus.shutdown()
