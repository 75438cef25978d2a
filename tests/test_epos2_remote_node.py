"""canopen's RemoteNode with our EDS commissions the emulated EPOS2 (running in real
time on a python-can virtual bus), and the ``robbit epos2`` commands work on it."""

import argparse
import time

import pytest
from canopen.sdo import SdoAbortedError

from firmware.epos2 import cia402
from robbit.commands import epos2 as cmd
from sim_plant.epos2_emulator import OPERATIONAL, EmulatorConfig
from tests.support.drive import DriveOptions
from tests.support.epos2_rig import POWERUP_FAULT


@pytest.fixture
def drive_options():
    return DriveOptions(config=EmulatorConfig(powerup_fault=POWERUP_FAULT))


def _abort(fn):
    with pytest.raises(SdoAbortedError) as e:
        fn()
    return e.value.code


def test_remote_node_commissions_the_emulator(node):
    emu, node, network = node.drive.emu, node.remote, node.network
    info = cmd.read_info(node)
    assert info["vendor_id"] == 0xFB and info["device_type"] & 0xFFFF == 0x0192
    assert info["name"] == "EPOS2"  # a segmented SDO upload
    assert info["state"] == "FAULT"  # the spurious power-up error
    assert cmd.read_faults(node) == (0x11, [0x8120])
    sw = cmd.clear_faults(node)
    assert cia402.state_of(sw) == cia402.SWITCH_ON_DISABLED
    assert cmd.read_faults(node)[1] == []
    cmd.write_motor(node, continuous_mA=3000, output_mA=6000, pole_pairs=7)
    assert node.sdo[0x6410][2].raw == 6000
    cmd.configure_pdo(node)
    assert emu.dictionary.mapping(0x1A00) == [(0x6041, 0, 16), (0x606C, 0, 32)]
    assert emu.dictionary.mapping(0x1600) == [(0x6040, 0, 16), (0x2030, 0, 16)]
    node.nmt.state = "OPERATIONAL"
    sw = cmd.enable_current_mode(node)
    assert sw == 0x0137 and node.sdo[0x6061].raw == -3
    assert emu.nmt_state == OPERATIONAL
    # PDO traffic through the library: RPDO1 applies on SYNC, TPDO1 answers it
    node.rpdo[1]["Controlword"].raw = 0x000F
    node.rpdo[1]["Current Mode Setting Value"].raw = 700
    node.rpdo[1].transmit()
    network.sync.transmit()
    assert node.tpdo[1].wait_for_reception(1.0) is not None
    deadline = time.monotonic() + 1.0
    while emu.setpoint_mA != 700 and time.monotonic() < deadline:
        time.sleep(0.005)
    assert emu.setpoint_mA == 700
    network.sync.transmit()
    node.tpdo[1].wait_for_reception(1.0)
    assert node.tpdo[1]["Statusword"].raw == 0x0137


def test_drive_refuses_what_the_real_one_refuses(node):
    emu, node, network = node.drive.emu, node.remote, node.network
    assert _abort(lambda: setattr(node.sdo[0x6041], "raw", 1)) == 0x06010002  # read-only
    assert _abort(lambda: node.sdo.upload(0x5FFF, 0)) == 0x06020000  # no object
    assert _abort(lambda: node.sdo.upload(0x6410, 9)) == 0x06090011  # no sub-index
    assert _abort(lambda: setattr(node.sdo[0x6060], "raw", 5)) == 0x06090030  # no such mode
    # the EPOS2 70/10's own limits: 0x6410:01 <= 10000 mA, 0x6410:02 <= 25000 mA, 0x6410:05 in 1..5400
    assert _abort(lambda: setattr(node.sdo[0x6410][1], "raw", 10001)) == 0x06090031
    assert _abort(lambda: setattr(node.sdo[0x6410][2], "raw", 25001)) == 0x06090031
    assert _abort(lambda: setattr(node.sdo[0x6410][5], "raw", 0)) == 0x06090032
    assert _abort(lambda: setattr(node.sdo[0x6410][5], "raw", 5401)) == 0x06090031
    assert _abort(lambda: node.sdo.upload(0x1009, 0)) == 0x06020000  # no hardware version object
    assert _abort(lambda: node.sdo.upload(0x100A, 0)) == 0x06020000  # nor software version
    for index, sub in ((0x1016, 5), (0x1003, 9), (0x1010, 3), (0x1011, 9)):
        assert _abort(lambda: node.sdo.upload(index, sub)) == 0x06090011, (index, sub)
    assert _abort(lambda: setattr(node.sdo[0x1010][1], "raw", 1234)) == 0x08000020  # wrong signature
    cmd.clear_faults(node)
    node.nmt.state = "OPERATIONAL"
    time.sleep(0.01)
    assert _abort(lambda: setattr(node.sdo[0x1800][2], "raw", 1)) == 0x0F00FFC0  # PDO in operational
    cmd.enable_current_mode(node)
    assert _abort(lambda: setattr(node.sdo[0x6410][2], "raw", 5000)) == 0x08000022  # stage enabled
    node.nmt.state = "PRE-OPERATIONAL"
    time.sleep(0.01)
    assert _abort(lambda: setattr(node.sdo[0x1A00][1], "raw", 0x60640020)) == 0x08000022  # PDO still valid
    assert _abort(lambda: setattr(node.sdo[0x1800][1], "raw", 0x191)) == 0x06090030  # COB-ID of a valid PDO
    node.sdo[0x1800][1].raw = 0x80000181
    node.sdo[0x1A00][1].raw = 0x60410010
    node.sdo[0x1A00][2].raw = 0x12340010
    assert _abort(lambda: setattr(node.sdo[0x1A00][0], "raw", 2)) == 0x06040041  # unknown object mapped


def test_store_survives_a_power_cycle(node):
    emu, node, network = node.drive.emu, node.remote, node.network
    node.sdo[0x6410][1].raw = 2500
    node.sdo[0x1017].raw = 20
    cmd.store(node)
    node.sdo[0x6410][1].raw = 3000  # not stored
    emu.reboot()
    time.sleep(0.02)
    assert node.sdo[0x6410][1].raw == 2500
    assert node.sdo[0x1017].raw == 20


def _cli(channel, *argv):
    parser = argparse.ArgumentParser()
    cmd.add_parsers(parser.add_subparsers())
    args = parser.parse_args(["epos2", "--interface", "virtual", "--channel", channel, *argv])
    return args.func(args)


def test_cli_commands_against_the_emulator(drive, capsys):
    emu, channel = drive.emu, drive.channel
    assert _cli(channel, "scan", "--wait-s", "0.1") == 0
    assert capsys.readouterr().out == "node id 1 answers (0x1000 read)\n"
    assert _cli(channel, "faults") == 0
    assert "0x8120" in capsys.readouterr().out
    assert _cli(channel, "clear-faults") == 0
    assert "SWITCH_ON_DISABLED" in capsys.readouterr().out
    assert _cli(channel, "write-motor", "--continuous-mA", "2000", "--output-mA", "4000") == 0
    assert emu.dictionary.value(0x6410, 2) == 4000
    assert _cli(channel, "write-motor", "--output-mA", "26000") == 1  # the 70/10 allows 25000 mA
    err = capsys.readouterr().err
    assert "VALUE_TOO_HIGH" in err and "0x6410:02" in err and "26000" in err
    assert _cli(channel, "write-motor") == 2
    assert _cli(channel, "configure-pdo", "--velocity", "averaged") == 0
    assert emu.dictionary.mapping(0x1A00) == [(0x6041, 0, 16), (0x2028, 0, 32)]
    assert _cli(channel, "store") == 0
    assert _cli(channel, "info") == 0
    out = capsys.readouterr().out
    assert "0x000000FB" in out and "output_mA" in out and "4000" in out


def test_cli_reports_a_missing_drive(capsys):
    parser = argparse.ArgumentParser()
    cmd.add_parsers(parser.add_subparsers())
    args = parser.parse_args(["epos2", "--interface", "virtual", "--channel", "empty-bus", "--sdo-timeout-s", "0.05", "info"])
    assert args.func(args) == 1
    assert "no answer from node 1" in capsys.readouterr().err
    args = parser.parse_args(["epos2", "--interface", "no-such-interface", "info"])
    assert args.func(args) == 2
