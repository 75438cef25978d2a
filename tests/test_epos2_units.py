"""Unit checks of the firmware EPOS2 pieces: codecs, CiA 402, SDO client, EMCY,
heartbeat, torque conversion, the EDS, and that every firmware file compiles for
MicroPython."""

import glob
import os
import subprocess

import canopen
import pytest
from hypothesis import given, strategies as st

from firmware.epos2 import cia402, emcy, nmt, pdo, sdo
from firmware.epos2.client import Epos2Client, Epos2Config
from firmware.epos2.heartbeat import HeartbeatConsumer
from firmware.measurement import Measurement
from firmware.ports import NullCanPort
from sim_plant.epos2_emulator import EDS_PATH, STATUSWORD
from tests.support.drive import FakeCanPort

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MPY_CROSS = os.path.join(ROOT, ".venv", "bin", "mpy-cross")


@pytest.mark.parametrize("path", sorted(glob.glob(os.path.join(ROOT, "firmware", "epos2", "*.py")))
                         + [os.path.join(ROOT, "firmware", "measurement.py")])
def test_firmware_compiles_with_mpy_cross(path):
    r = subprocess.run([MPY_CROSS, "-o", "/dev/null", path], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_eds_parses_with_the_objects_we_use():
    od = canopen.import_od(EDS_PATH, 5)
    for index in (0x1000, 0x1001, 0x1003, 0x1010, 0x1016, 0x1017, 0x1018, 0x2027, 0x2028, 0x2030,
                  0x6040, 0x6041, 0x6060, 0x6061, 0x6064, 0x606C, 0x6078, 0x6410):
        assert index in od, hex(index)
    for n in range(4):
        for base in (0x1400, 0x1600, 0x1800, 0x1A00):
            assert base + n in od
    assert od[0x1400][1].default == 0x205  # $NODEID resolved
    assert od[0x1801][1].default == 0xC0000285  # TPDO2 not valid by default (bit 31), no RTR (bit 30)
    assert od[0x1A00][1].default == 0x60410010  # default TxPDO1 [6041]
    assert od[0x6041].pdo_mappable and not od[0x6041].writable
    assert od[0x2030].data_type == canopen.objectdictionary.INTEGER16
    assert od[0x6410][2].data_type == canopen.objectdictionary.UNSIGNED16


def test_statusword_decode_of_the_epos2_values():
    expect = {v: k for k, v in STATUSWORD.items()}
    for word, state in expect.items():
        assert cia402.state_of(word) == state
        assert cia402.state_of(word & ~0x0100) == state  # Maxon bit 8 irrelevant
        assert cia402.state_of(word | 0x4280) == state  # warning, remote, bit 14
    assert cia402.state_of(0x010F) == cia402.FAULT_REACTION_ACTIVE
    assert cia402.state_of(0x0000) == cia402.NOT_READY


def test_controlword_sequence_reaches_operation_enabled_and_resets_faults():
    assert cia402.next_controlword(cia402.SWITCH_ON_DISABLED, 0) == 0x0006
    assert cia402.next_controlword(cia402.READY_TO_SWITCH_ON, 6) == 0x0007
    assert cia402.next_controlword(cia402.SWITCHED_ON, 7) == 0x000F
    assert cia402.next_controlword(cia402.QUICK_STOP_ACTIVE, 0x0F) == 0x0000
    # rising edge of bit 7: alternate 0x0000 / 0x0080
    assert cia402.next_controlword(cia402.FAULT, 0x0000) == 0x0080
    assert cia402.next_controlword(cia402.FAULT, 0x0080) == 0x0000


@given(st.integers(0, 0xFFFF), st.integers(-32768, 32767))
def test_rpdo1_encoding_round_trips(cw, current):
    buf = bytearray(8)
    assert pdo.encode_rpdo1(buf, cw, current) == 4
    assert int.from_bytes(buf[0:2], "little") == cw
    assert int.from_bytes(buf[2:4], "little", signed=True) == current


@given(st.integers(0, 0xFFFF), st.integers(-(2 ** 31), 2 ** 31 - 1), st.integers(-(2 ** 31), 2 ** 31 - 1),
       st.integers(-32768, 32767))
def test_tpdo_decoding_matches_struct(sw, vel, pos, cur):
    m = Measurement()
    d1 = sw.to_bytes(2, "little") + vel.to_bytes(4, "little", signed=True)
    d2 = pos.to_bytes(4, "little", signed=True) + cur.to_bytes(2, "little", signed=True)
    assert pdo.decode_tpdo1(bytearray(d1 + b"\0\0"), 6, m)
    assert pdo.decode_tpdo2(bytearray(d2 + b"\0\0"), 6, m)
    assert (m.statusword, m.velocity_rpm, m.position_counts, m.current_mA) == (sw, vel, pos, cur)
    assert not pdo.decode_tpdo1(bytearray(8), 8, m) and not pdo.decode_tpdo2(bytearray(8), 5, m)


def test_mapping_script_disables_maps_and_reenables_each_pdo():
    steps = pdo.mapping_script(3, pdo.VELOCITY_AVERAGED)
    assert steps[0] == (0x1400, 1, 0x80000203, 4) and (0x1801, 1, 0x40000283, 4) in steps
    assert (0x1A00, 2, 0x20280020, 4) in steps
    assert (0x1600, 0, 2, 1) in steps and (0x1800, 2, 1, 1) in steps
    # RPDO1 asynchronous (a SYNC that wins arbitration cannot delay it), TPDO2 synchronous
    assert (0x1400, 2, 255, 1) in steps and (0x1801, 2, 1, 1) in steps
    # the factory drive's other PDOs end disabled (TPDO3/4 would send on every change)
    for comm, cob in ((0x1401, 0x303), (0x1402, 0x403), (0x1403, 0x503), (0x1802, 0x40000383), (0x1803, 0x40000483)):
        assert steps.index((comm, 1, 0x80000000 | cob, 4)) > steps.index((0x1801, 1, 0x40000283, 4))


@pytest.mark.parametrize(
    "code,name",
    [(0x06020000, "OBJECT_DOES_NOT_EXIST"), (0x06090011, "SUBINDEX_DOES_NOT_EXIST"), (0x06010002, "READ_ONLY_OBJECT"),
     (0x06090030, "VALUE_RANGE_EXCEEDED"), (0x06090031, "VALUE_TOO_HIGH"), (0x06090032, "VALUE_TOO_LOW"),
     (0x08000022, "WRONG_DEVICE_STATE"), (0x05040000, "SDO_TIMEOUT"), (0x0F00FFC0, "WRONG_NMT_STATE"),
     (0x12345678, "ABORT_0x12345678")],
)
def test_abort_names(code, name):
    assert sdo.abort_name(code) == name


def test_sdo_client_expedited_transfers_abort_and_timeout():
    port = FakeCanPort()
    c = sdo.SdoClient(port, 1, timeout_us=1000)
    c.download(0, 0x6060, 0, -3, 1)
    assert port.sent[-1] == (0x601, bytes([0x2F, 0x60, 0x60, 0x00, 0xFD, 0, 0, 0]))
    c.on_frame(bytearray([0x60, 0x60, 0x60, 0, 0, 0, 0, 0]), 8)
    assert c.poll(10) == sdo.DONE
    c.upload(0, 0x6041, 0)
    assert port.sent[-1] == (0x601, bytes([0x40, 0x41, 0x60, 0, 0, 0, 0, 0]))
    c.on_frame(bytearray([0x4B, 0x40, 0x60, 0, 0x37, 0x01, 0, 0]), 8)  # another object: ignored
    c.on_frame(bytearray([0x4B, 0x41, 0x60, 0, 0x37, 0x01]), 6)  # short: ignored
    assert c.poll(10) == sdo.BUSY
    c.on_frame(bytearray([0x4B, 0x41, 0x60, 0, 0x37, 0x01, 0xAA, 0xBB]), 8)
    assert c.poll(20) == sdo.DONE and c.value == 0x0137 and c.size == 2
    c.upload(0, 0x6064, 0)
    c.on_frame(bytearray([0x43, 0x64, 0x60, 0, 0xFE, 0xFF, 0xFF, 0xFF]), 8)
    assert c.signed(32) == -2
    c.upload(0, 0x5000, 0)
    c.on_frame(bytearray([0x80, 0x00, 0x50, 0, 0x00, 0x00, 0x02, 0x06]), 8)
    assert c.poll(5) == sdo.ABORTED and c.abort_code == 0x06020000
    assert "OBJECT_DOES_NOT_EXIST" in c.describe()
    c.upload(1 << 29, 0x1008, 0)  # near the tick wrap
    c.on_frame(bytearray([0x41, 0x08, 0x10, 0, 5, 0, 0, 0]), 8)  # segmented: unsupported
    assert c.poll(1 << 29) == sdo.PROTOCOL
    c.upload((1 << 30) - 100, 0x1000, 0)
    assert c.poll(500) == sdo.BUSY  # 600 us later, across the wrap
    assert c.poll(1000) == sdo.TIMEOUT and c.abort_code == 0x05040000
    assert port.sent[-1] == (0x601, bytes([0x80, 0x00, 0x10, 0x00, 0x00, 0x00, 0x04, 0x05]))
    assert sdo.SdoClient(FakeCanPort(status=-2), 1).upload(0, 0x1000, 0) == -2


def test_emcy_decode_and_names():
    assert emcy.decode(bytearray([0x10, 0x23, 0x03, 0, 0, 0, 0, 0]), 8) == 0x2310
    assert emcy.decode(bytearray([0x10]), 1) == -1
    assert emcy.fault_name(0x2310) == "OVERCURRENT"
    assert emcy.fault_name(0x8130) == "HEARTBEAT_ERROR"
    assert emcy.fault_name(0xFF03) == "ENCODER_RESOLUTION_ERROR"
    # the EPOS2's own codes (firmware specification's error list), by name
    for code, name in ((0x5113, "SUPPLY_5V_LOW"), (0x6320, "SOFTWARE_PARAMETER_ERROR"), (0x7320, "POSITION_SENSOR_ERROR"),
                       (0x8110, "CAN_OVERRUN_OBJECTS_LOST"), (0x8120, "CAN_PASSIVE"), (0x81FD, "CAN_BUS_OFF"),
                       (0x8210, "CAN_PDO_LENGTH_ERROR"), (0x8611, "FOLLOWING_ERROR"), (0xFF0B, "SYSTEM_OVERLOADED")):
        assert emcy.fault_name(code) == name
    # 0x8100 is CiA 301's class, not an EPOS2 code: shown as an unnamed communication code
    assert emcy.fault_name(0x8100) == "COMMUNICATION_0x8100" and not hasattr(emcy, "CAN_ERROR")
    assert emcy.fault_name(0xFF7E) == "MAXON_0xFF7E"
    assert emcy.fault_name(emcy.DRIVE_SILENT) == "DRIVE_SILENT"


def test_heartbeat_consumer_times_out_across_the_wrap():
    hb = HeartbeatConsumer(30000)
    assert not hb.lost(0)  # not armed
    hb.arm((1 << 30) - 10000)
    assert not hb.lost(20000 - 10000)
    assert hb.lost(20001)
    assert not hb.on_frame(25000, bytearray([0x85]), 1) and hb.nmt_state == 5  # toggle bit masked
    assert not hb.lost(50000)
    assert hb.on_frame(60000, bytearray([0]), 1) and hb.bootups == 1


def test_nmt_command_frame():
    port = FakeCanPort()
    assert nmt.send_command(port, bytearray(2), nmt.CMD_RESET_NODE, 4) == 0
    assert port.sent == [(0x000, b"\x81\x04")]
    assert nmt.state_name(0x7F) == "PRE-OPERATIONAL"


@pytest.mark.parametrize("gear,kt", [(2.4, 0.0534), (1.0, 0.1), (10.0, 0.02)])
def test_motor_torque_to_current_matches_the_formula(gear, kt):
    # the drive speaks motor torque: I = T_motor / k_t, whatever the gear
    c = Epos2Client(NullCanPort(), Epos2Config(gear=gear, kt_Nm_per_A=kt, current_limit_mA=10000))
    for t_uNm in (0, 1, 1000, 160000, 380000, -160000, 999999):
        want = t_uNm * 1e-6 / kt * 1000
        want = max(-10000, min(10000, want))
        assert abs(c.motor_torque_to_current_mA(t_uNm) - want) <= 0.5 + 1e-9
    assert isinstance(c.motor_torque_to_current_mA(160000), int)


def test_config_rejects_bad_values_by_name():
    with pytest.raises(ValueError, match="node_id"):
        Epos2Config(node_id=0)
    with pytest.raises(ValueError, match="current_limit_mA"):
        Epos2Config(current_limit_mA=40000)
    with pytest.raises(ValueError, match="velocity_index"):
        Epos2Config(velocity_index=0x6064)
    with pytest.raises(ValueError, match="exceed one heartbeat period"):
        Epos2Config(heartbeat_ms=10, heartbeat_timeout_us=10000)
    with pytest.raises(ValueError, match="must exceed master_heartbeat_ms"):
        Epos2Config(master_heartbeat_ms=20, master_heartbeat_timeout_ms=20)
    with pytest.raises(ValueError, match="0x6007"):
        Epos2Config(abort_connection_option=0)


def test_port_errors_are_statuses_and_a_lost_link_is_a_fault():
    port = FakeCanPort(status=-2)
    c = Epos2Client(port)
    c.phase = 2  # RUNNING, as if commissioned
    assert c.write(0, 100) == -2 and c.fault == 0 and c.send_errors == 1
    port.status = -1
    assert c.write(1000, 100) == -1
    assert c.fault == emcy.CAN_LINK
    m = Measurement()
    c.read(2000, m)
    assert m.drive_fault == emcy.CAN_LINK
    # while faulted, write() sends the safe frames: disable word, zero current, SYNC
    port.status = 0
    port.sent.clear()
    c.write(3000, 1500)
    assert port.sent == [(0x201, b"\x00\x00\x00\x00"), (0x080, b"")]
