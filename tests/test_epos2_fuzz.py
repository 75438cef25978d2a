"""Fuzzing the parsers: arbitrary CAN frames into the firmware client's decode and into
the emulator never raise, and never touch what they do not document."""

import struct

from hypothesis import HealthCheck, given, settings, strategies as st

from firmware.epos2 import cia402
from firmware.epos2.client import RUNNING, Epos2Client, Epos2Config
from firmware.measurement import Measurement
from sim_plant.epos2_emulator import OPERATIONAL, PRE_OPERATIONAL, STOPPED, Epos2Emulator
from tests.support.drive import FakeCanPort

NODE = 1
INTERESTING_IDS = [0x000, 0x080, 0x080 + NODE, 0x180 + NODE, 0x280 + NODE, 0x200 + NODE, 0x580 + NODE,
                   0x600 + NODE, 0x700 + NODE, 0x77F, 0x182, 0x7FF]
can_ids = st.one_of(st.sampled_from(INTERESTING_IDS), st.integers(0, 0x7FF))
frames = st.lists(st.tuples(can_ids, st.binary(min_size=0, max_size=8)), min_size=1, max_size=30)
FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


class _RawPort(FakeCanPort):
    """Hands out frames with any dlc, even ones a port should never report."""

    def recv_into(self, msg):
        if not self.rx:
            return False
        can_id, dlc, data = self.rx.pop(0)
        msg[0] = can_id
        msg[1] = dlc
        msg[2][:] = data
        return True


@FUZZ
@given(frames, st.booleans())
def test_client_decode_never_raises_and_stays_in_its_fields(fs, running):
    port = FakeCanPort()
    client = Epos2Client(port, Epos2Config(node_id=NODE))
    if running:
        client.start_up(0)
        client.startup.step = len(client.startup.script) - 1  # straight to FINISH: as if commissioned
        client.start_up_step(0, Measurement())
        assert client.phase == RUNNING
    m = Measurement()
    m.brake_fault = 77
    m.brake_engaged = 1
    now = 1000
    for can_id, data in fs:
        before = (m.velocity_rpm, m.position_counts, m.statusword, m.current_mA, m.stamp_us)
        port.rx = [(can_id, data)]  # one frame per read, to check each on its own
        assert client.read(now, m) == 1
        assert m.brake_fault == 77 and m.brake_engaged == 1  # not ours
        if can_id == 0x180 + NODE and len(data) == 6:
            sw, vel = struct.unpack("<Hi", data)
            assert (m.statusword, m.velocity_rpm, m.stamp_us, m.valid) == (sw, vel, now, 1)
        elif can_id == 0x280 + NODE and len(data) == 6:
            pos, cur = struct.unpack("<ih", data)
            assert (m.position_counts, m.current_mA) == (pos, cur)
        else:
            assert (m.velocity_rpm, m.position_counts, m.statusword, m.current_mA, m.stamp_us) == before
        assert m.drive_fault == client.fault
        assert isinstance(m.velocity_rpm, int) and isinstance(m.position_counts, int)
        now += 500
    # a fault, if any, is one the documented paths explain
    if not running:
        assert client.fault == 0


@FUZZ
@given(st.lists(st.tuples(can_ids, st.integers(-3, 15), st.binary(min_size=8, max_size=8)), min_size=1, max_size=20))
def test_client_survives_impossible_dlc(fs):
    port = _RawPort()
    client = Epos2Client(port)
    port.rx = list(fs)
    m = Measurement()
    assert client.read(0, m) == len(fs)  # drained in one call (bound 32 > 20)
    bad = sum(1 for _, dlc, _ in fs if dlc < 0 or dlc > 8)
    assert client.bad_frames >= bad
    assert m.valid == 0 or any(i == 0x181 and dlc == 6 for i, dlc, _ in fs)


@FUZZ
@given(frames, st.sampled_from([PRE_OPERATIONAL, OPERATIONAL, STOPPED]), st.booleans())
def test_emulator_survives_arbitrary_frames_and_still_answers(fs, nmt_state, enabled):
    emu = Epos2Emulator()
    emu.nmt_state = nmt_state
    if enabled:
        emu.state_machine.mode = -3
        emu.state_machine.state = cia402.OPERATION_ENABLED
    t = 0.0
    for can_id, data in fs:
        t += 1e-4
        emu.notify(can_id, data, t)
    emu.advance(t + 0.01)
    assert emu.internal_errors == 0
    for _, can_id, data in emu.take_frames():
        assert 0 <= can_id <= 0x7FF and len(data) <= 8
    # still alive: a reset node gives a boot-up, then it answers an SDO read of 0x1000
    emu.cfg.powerup_fault = 0
    emu.notify(0x000, b"\x81\x01", t + 0.02)
    emu.notify(0x601, b"\x40\x00\x10\x00\x00\x00\x00\x00", t + 0.03)
    out = [(i, d) for _, i, d in emu.take_frames()]
    assert (0x701, b"\x00") in out
    assert (0x581, b"\x43\x00\x10\x00\x92\x01\x02\x00") in out
