"""The emulator against the EPOS2 70/10's own reference, through the real canopen
library (RemoteNode/SdoClient), in factory state and set up with EPOS Studio; what the
drive does on heartbeat loss (0x6007); bus arbitration; start-up that trusts only the
drive's TPDO. The expected values are the reference's (REFERENCE.md, "Added facts"),
written here as literals, not read from the emulator's own table."""

import argparse
import time

import canopen
import pytest
from canopen.sdo import SdoAbortedError

from firmware.epos2 import cia402
from firmware.epos2.client import DONE, ERR_ENABLE_TIMEOUT, FAILED, Epos2Config
from robbit.commands import epos2 as cmd
from sim_plant.epos2_emulator import (
    EDS_PATH,
    EMCY_HEARTBEAT,
    OPERATIONAL,
    BusTransport,
    EmulatorConfig,
    Epos2Emulator,
    FreeShaft,
)
from tests.support.drive import DriveOptions
from tests.support.epos2_rig import Rig, started_rig


@pytest.fixture(params=["factory", "studio"])
def drive_options(request):
    return DriveOptions(config=EmulatorConfig(setup=request.param, encoder_lines=1024))


def _abort(fn):
    with pytest.raises(SdoAbortedError) as e:
        fn()
    return e.value.code


def test_identity_versions_and_missing_objects_are_the_drives(node):
    emu, node, setup = node.drive.emu, node.remote, node.drive.setup
    assert node.sdo[0x1018][1].raw == 0x000000FB
    assert node.sdo[0x1018][2].raw == 0x64200000  # EPOS2 70/10
    assert node.sdo[0x1018][3].raw == 0x21220000
    assert node.sdo[0x2003][1].raw and node.sdo[0x2003][2].raw  # versions live in 0x2003
    assert _abort(lambda: node.sdo.upload(0x1009, 0)) == 0x06020000
    assert _abort(lambda: node.sdo.upload(0x100A, 0)) == 0x06020000
    assert node.sdo[0x1016][0].raw == 2  # two consumer entries
    assert node.sdo.upload(0x100C, 0) == b"\x00\x00" and node.sdo.upload(0x100D, 0) == b"\x00"
    for index, sub in ((0x1016, 5), (0x1003, 9), (0x1010, 3), (0x1011, 9), (0x2003, 6)):
        assert _abort(lambda: node.sdo.upload(index, sub)) == 0x06090011, (index, sub)


def test_factory_pdos_and_motor_data(node):
    emu, node, setup = node.drive.emu, node.remote, node.drive.setup
    node.tpdo.read()  # canopen's own PDO reader, from the drive
    node.rpdo.read()
    assert [[v.index for v in node.rpdo[n].map] for n in (1, 2, 3, 4)] == [
        [0x6040], [0x6040, 0x6060], [0x6040, 0x607A], [0x6040, 0x60FF]]
    assert [[v.index for v in node.tpdo[n].map] for n in (1, 2, 3, 4)] == [
        [0x6041], [0x6041, 0x6061], [0x6041, 0x6064], [0x6041, 0x606C]]
    assert all(node.rpdo[n].enabled for n in (1, 2, 3, 4))
    # TPDO COB-IDs with bit 30 set (no RTR); TPDO2-4 with bit 31 too: not valid on the EPOS2
    assert node.tpdo[1].enabled and not any(node.tpdo[n].enabled for n in (2, 3, 4))
    assert [node.sdo[0x1800 + n][1].raw for n in range(4)] == [0x40000181, 0xC0000281, 0xC0000381, 0xC0000481]
    for index in (0x6040, 0x6060, 0x2030):  # rww: written by SDO and by RPDO
        assert emu.node.object_dictionary[index].access_type == "rww"
        assert emu.node.object_dictionary[index].pdo_mappable
    motor = [node.sdo[0x6410][s].raw for s in range(1, 6)]
    if setup == "factory":
        assert motor == [10000, 25000, 1, 25000, 40]
        assert node.sdo[0x2210][1].raw == 500
    else:  # set up for an EC 60 flat (7 pole pairs) with the emulator's 1024-line encoder
        assert motor[2] == 7 and motor[1] <= 25000 and motor[0] <= 10000
        assert node.sdo[0x2210][1].raw == 1024
    # the drive's limits: sub 1 <= 10000, sub 2 <= 25000, sub 5 in 1..5400
    assert _abort(lambda: setattr(node.sdo[0x6410][1], "raw", 10001)) == 0x06090031
    assert _abort(lambda: setattr(node.sdo[0x6410][2], "raw", 25001)) == 0x06090031
    assert _abort(lambda: setattr(node.sdo[0x6410][5], "raw", 0)) == 0x06090032
    node.sdo[0x6410][1].raw = 10000
    node.sdo[0x6410][5].raw = 5400
    assert _abort(lambda: setattr(node.sdo[0x6007], "raw", 4)) == 0x06090031


def _cli(*argv):
    parser = argparse.ArgumentParser()
    cmd.add_parsers(parser.add_subparsers())
    args = parser.parse_args(["epos2", *argv])
    return args.func(args)


def test_cli_on_factory_and_set_up_drive_reads_the_lab_file(drive, tmp_path, capsys):
    emu, channel, setup = drive.emu, drive.channel, drive.setup
    lab = tmp_path / "lab.toml"
    lab.write_text('[can]\ninterface = "virtual"\nchannel = "%s"\nnode_id = 1\n' % channel)
    assert _cli("scan", "--config", str(lab), "--wait-s", "0.1") == 0  # options after the action
    assert capsys.readouterr().out == "node id 1 answers (0x1000 read)\n"
    assert _cli("info", "--config", str(lab)) == 0
    out = capsys.readouterr().out
    # every number says what it is (issue 28, item 3)
    assert "thermal_ds           %d x 0.1 s = " % (40 if setup == "factory" else 400) in out
    assert "continuous_mA" in out and " mA, 0x6410:01 continuous current limit" in out
    assert "max_rpm" in out and " rpm, 0x6410:04" in out and "heartbeat_ms" in out and " ms, 0x1017" in out
    assert "0x6007, on heartbeat loss: fault" in out
    assert "0x64200000" in out and "0x21220000" in out and "EPOS2" in out
    assert "software_version" in out and "absent" not in out
    assert ("encoder_pulses       %d" % (500 if setup == "factory" else 1024)) in out
    assert _cli("--config", str(lab), "faults") == 0
    assert "no errors in history" in capsys.readouterr().out
    assert _cli("write-motor", "--config", str(lab), "--motor-type", "10", "--pole-pairs", "7",
                "--continuous-mA", "4000", "--output-mA", "8000", "--encoder-pulses", "1024") == 0
    assert [emu.dictionary.value(0x6410, s) for s in (1, 2, 3)] == [4000, 8000, 7] and emu.dictionary.value(0x2210, 1) == 1024
    capsys.readouterr()
    assert _cli("write-motor", "--config", str(lab), "--pole-pairs", "8", "--thermal-ds", "6000") == 1
    err = capsys.readouterr().err
    assert "0x6410:05" in err and "6000" in err and "VALUE_TOO_HIGH" in err and "0x6410:03 = 8" in err
    assert _cli("configure-pdo", "--config", str(lab)) == 0
    assert emu.dictionary.mapping(0x1600) == [(0x6040, 0, 16), (0x2030, 0, 16)]
    assert emu.dictionary.value(0x1400, 2) == 255 and emu.dictionary.value(0x1801, 2) == 1
    assert all(emu.dictionary.value(i, 1) & 0x80000000 for i in (0x1401, 0x1402, 0x1403, 0x1802, 0x1803))
    assert _cli("store", "--config", str(lab)) == 0
    emu.reboot()
    time.sleep(0.02)
    assert emu.dictionary.value(0x6410, 3) == 8 and emu.dictionary.value(0x1400, 2) == 255  # stored over the power cycle
    # the interface named on the command line wins over the file
    assert _cli("info", "--config", str(lab), "--interface", "no-such-interface") == 2
    assert "--interface 'no-such-interface' is not a python-can interface" in capsys.readouterr().err


@pytest.mark.parametrize("argv, text", [
    (["info", "--node-id", "0"], "--node-id must be in [1, 127]"),
    (["info", "--sdo-timeout-s", "nan"], "--sdo-timeout-s must be in"),
    (["scan", "--wait-s", "1e9"], "--wait-s must be in"),
    (["write-motor", "--output-mA", "-5"], "--output-mA must be in [0, 65535]"),
    (["info", "--bitrate", "123456"], "is not a CAN bitrate"),
])
def test_cli_refuses_bad_options_in_one_line(argv, text, capsys):
    with pytest.raises(SystemExit) as e:
        _cli(*argv)
    assert e.value.code == 2
    assert text in capsys.readouterr().err


def test_cli_names_a_bad_lab_file(tmp_path, capsys):
    bad = tmp_path / "lab.toml"
    bad.write_text("[can]\nnode_id = 0\n")
    assert _cli("info", "--config", str(bad)) == 2
    err = capsys.readouterr().err
    assert "can.node_id" in err and "\n" == err[-1] and err.count("\n") == 1
    assert _cli("info", "--config", str(tmp_path)) == 2  # a directory
    assert "cannot be read" in capsys.readouterr().err
    assert _cli("info", "--eds", str(tmp_path / "none.eds")) == 2
    assert "--eds" in capsys.readouterr().err


@pytest.mark.parametrize("spare_tpdo_cob", [None, 0x40000000])
def test_client_commissions_a_factory_drive_and_silences_its_spare_pdos(spare_tpdo_cob):
    """Whether TPDO2-4 come valid (a drive set up elsewhere) or not (the EPOS2's factory
    0xC0000280/380/480 + node), the client ends with TPDO1-2 on and TPDO3-4 off."""
    r = Rig(emu_config=EmulatorConfig(setup="factory"),
            client_config=Epos2Config(master_heartbeat_ms=10, master_heartbeat_timeout_ms=50))
    try:
        if spare_tpdo_cob is not None:
            for n, base in ((1, 0x280), (2, 0x380), (3, 0x480)):
                r.emu.dictionary.stored.setdefault(0x1800 + n, {})[1] = (spare_tpdo_cob | (base + 1)).to_bytes(4, "little")
            r.emu.reboot()
        assert r.commission() == DONE
        frames = []  # what the drive puts on the bus from here (pump drains its outbox)
        send = r.transport.send_frame
        r.transport.send_frame = lambda cid, data: (frames.append(cid), send(cid, data))[1]
        for _ in range(20):
            r.tick(0)
        assert r.meas.drive_fault == 0 and r.emu.state == cia402.OPERATION_ENABLED
        assert r.emu.dictionary.value(0x6007, 0) == 1 and r.emu.dictionary.value(0x1016, 1) >> 16 == 0x7F
        assert r.emu.dictionary.value(0x1802, 1) & 0x80000000 and r.emu.dictionary.value(0x1803, 1) & 0x80000000
        assert 0x381 not in frames and 0x481 not in frames
        assert 0x181 in frames and 0x281 in frames  # TPDO2 on, whatever the drive came with
    finally:
        r.close()


@pytest.mark.parametrize("option, state, current_kept", [
    (0, cia402.OPERATION_ENABLED, True),  # no action: the drive keeps its last current
    (1, cia402.FAULT, False),
    (2, cia402.SWITCH_ON_DISABLED, False),
    (3, cia402.QUICK_STOP_ACTIVE, False),
])
def test_heartbeat_loss_reaction_follows_0x6007(option, state, current_kept):
    cfg = Epos2Config(master_heartbeat_ms=10, master_heartbeat_timeout_ms=30,
                      abort_connection_option=option if option else 1)
    r = started_rig(client_config=cfg)
    try:
        if option == 0:  # never written by the client: a drive set so by someone else
            r.emu.node.set_data(0x6007, 0, (0).to_bytes(2, "little"))
            r.emu.dictionary.invalidate()
        r.run(50, 1500)
        assert abs(r.emu.current_mA - 1500) < 20
        r.emu.advance(r.elapsed_us * 1e-6 + 0.1)  # the controller falls silent for 100 ms
        assert EMCY_HEARTBEAT in r.emu.emcy_sent
        assert r.emu.error_history[0] == EMCY_HEARTBEAT
        assert r.emu.state == state
        assert (abs(r.emu.current_mA - 1500) < 20) if current_kept else abs(r.emu.current_mA) < 1.0
    finally:
        r.close()


def test_a_sync_overtakes_the_rpdo_queued_before_it():
    """On the bus the SYNC (0x080) wins arbitration over RPDO1 (0x201): a synchronous
    RPDO1 sent first in the same instant is applied one SYNC late."""
    r = started_rig()
    try:
        emu = r.emu
        emu.notify(0, b"\x80\x01", 0.5)  # pre-operational to remap
        emu.deliver()
        emu.node.set_data(0x1400, 2, b"\x01")  # RPDO1 synchronous (what the client used to install)
        emu.dictionary.invalidate()
        emu.notify(0, b"\x01\x01", 0.5)
        t = 0.501
        emu.notify(0x201, bytes([0x0F, 0, 0xE8, 0x03]), t)  # 1000 mA, queued first
        emu.notify(0x080, b"", t)
        emu.advance(t + 0.001)
        assert emu.setpoint_mA == 0  # the SYNC went first: the setpoint waits for the next one
        emu.notify(0x080, b"", t + 0.001)
        emu.deliver()
        assert emu.setpoint_mA == 1000
    finally:
        r.close()


def test_every_setpoint_applies_within_its_period_whatever_wins_arbitration():
    r = started_rig()
    try:
        for k in range(1, 30):
            r.tick(100 * k)
            assert r.emu.setpoint_mA == 100 * k  # applied in the period it was sent in
        assert r.meas.drive_fault == 0
    finally:
        r.close()


class _ForgingTransport(BusTransport):
    """Rewrites the drive's SDO answers for 0x6041 to 'Operation Enabled' on the wire."""

    def send_frame(self, can_id, data):
        data = bytes(data)
        if can_id == 0x581 and data[1:4] == b"\x41\x60\x00" and data[0] & 0xE0 == 0x40:
            data = data[:4] + b"\x37\x01" + data[6:]
        super().send_frame(can_id, data)


def test_a_forged_statusword_answer_cannot_finish_start_up():
    """Regression (issue 16, defect 4): start-up reported DONE on a forged 0x6041 SDO
    answer with the drive not enabled; it must confirm from the drive's TPDO1."""
    r = Rig(client_config=Epos2Config(enable_timeout_us=200000))
    r.transport = _ForgingTransport(r.emu_bus)
    try:
        result = r.commission()
        assert r.emu.state != cia402.OPERATION_ENABLED
        assert result == FAILED, "start-up trusted a forged SDO answer: DONE with the drive %s" % (
            cia402.state_name(r.emu.state))
        assert r.client.error == ERR_ENABLE_TIMEOUT
        assert "TPDO1 says SWITCH_ON_DISABLED" in r.client.error_text()
        r.tick(500)  # whatever follows sends only the safe frames
        assert r.emu.setpoint_mA == 0 and r.emu.state != cia402.OPERATION_ENABLED
    finally:
        r.close()


def test_start_up_done_means_the_drive_said_enabled_in_its_tpdo():
    r = Rig()
    try:
        assert r.commission() == DONE
        assert r.emu.state == cia402.OPERATION_ENABLED and r.emu.nmt_state == OPERATIONAL
        assert cia402.state_of(r.meas.statusword) == cia402.OPERATION_ENABLED and r.client.tpdo_count >= 1
    finally:
        r.close()


@pytest.mark.parametrize("setup, scale", [("studio", 1.0), ("factory", 1024 / 500)])
def test_velocity_is_scaled_with_the_pulse_number_the_drive_was_given(setup, scale):
    shaft = FreeShaft()
    shaft.rel_speed_rad_s = 20.0  # flywheel, 48 rad/s at the motor
    emu = Epos2Emulator(shaft=shaft, config=EmulatorConfig(setup=setup, encoder_lines=1024))
    shaft.advance = lambda dt: setattr(shaft, "rel_angle_rad", shaft.rel_angle_rad + shaft.rel_speed_rad_s * dt)
    emu.advance(0.05)
    true_rpm = 20.0 * 2.4 * 60 / (2 * 3.141592653589793)
    assert emu.motor.read_velocity() == pytest.approx(true_rpm * scale, rel=0.01)


def test_a_refused_start_up_names_the_object_the_value_and_what_was_written():
    r = Rig(client_config=Epos2Config(continuous_current_mA=4000, output_current_mA=25001))
    try:
        assert r.commission() == FAILED
        text = r.client.error_text()
        assert "0x6410:02 = 25001" in text and "VALUE_TOO_HIGH" in text
        assert "written before it: 0x6040:00 0x6060:00 0x6410:01" in text
        r.tick(800)  # a client that failed start-up sends only the disable word and 0 mA
        assert r.emu.state != cia402.OPERATION_ENABLED and r.emu.setpoint_mA == 0
    finally:
        r.close()


def _client_objects():
    """(index, sub, written) of every object our side reads or writes on the drive."""
    from firmware.epos2 import pdo as pdo_mod
    from firmware.epos2 import startup
    from firmware.epos2.client import Epos2Client
    from firmware.ports import NullCanPort
    from host.drive_setup import DRIVE_SETUP

    client = Epos2Client(NullCanPort(), Epos2Config(master_heartbeat_ms=10, continuous_current_mA=1000,
                                                    output_current_mA=2000, required_output_current_mA=1))
    client.start_up(0)
    out = set()
    for step in client.startup.script:
        if step[0] in (startup._WRITE, startup._READ_EXPECT, startup._READ_AT_LEAST):
            out.add((step[1], step[2], step[0] == startup._WRITE))
    out |= {(0x6041, 0, False), (0x6040, 0, True)}  # the enable sequence
    out |= {(i, s, True) for i, s, _, _ in pdo_mod.mapping_script(1)}
    out |= {(o.index, o.sub, False) for o in DRIVE_SETUP if o.lab_field}  # the pre-flight's reads
    out |= {(i, s or 0, False) for _, i, s in cmd.INFO}
    out |= {(o.index, o.sub, True) for o in DRIVE_SETUP}  # write-motor
    return out


def test_every_object_we_use_is_in_the_drives_dictionary_with_our_type():
    """The defect class of 0x1009/0x100A: our side must use only objects the EPOS2 has,
    with the type and access the drive gives them (our EDS against the drive's)."""
    from sim_plant.epos2_emulator import factory

    drive_od = factory.build_dictionary(1)
    our_od = canopen.import_od(EDS_PATH, 1)
    for index, sub, written in sorted(_client_objects()):
        assert index in drive_od, "0x%04X is not an EPOS2 object" % index
        obj = drive_od[index] if sub == 0 and not hasattr(drive_od[index], "subindices") else drive_od[index][sub]
        ours = our_od[index] if sub == 0 and not hasattr(our_od[index], "subindices") else our_od[index][sub]
        assert ours.data_type == obj.data_type, "0x%04X:%02X type" % (index, sub)
        if written:
            assert obj.writable, "0x%04X:%02X is not writable on the drive" % (index, sub)
    assert 0x1009 not in our_od and 0x100A not in our_od
