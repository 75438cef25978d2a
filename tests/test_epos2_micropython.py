"""The EPOS2 client's control tick on a real MicroPython (WebAssembly port under Node):
TPDO/EMCY/heartbeat decode and RPDO+SYNC encode give the same values as on CPython
and allocate nothing once warm. Missing Node skips locally but fails under CI=true."""

import os

import pytest

from host import micropython_runtime as mp

SCRIPT = r"""
import gc
from firmware.epos2.client import Epos2Client, Epos2Config, RUNNING
from firmware.measurement import Measurement

class RingPort:
    # this test's seam: hands out preallocated frames, records nothing, allocates nothing
    def __init__(self, frames):
        self.frames = frames
        self.i = 0
        self.pending = 0
        self.sent = 0
    def send(self, can_id, data, n):
        self.sent += 1
        return 0
    def recv_into(self, msg):
        if self.pending == 0:
            return False
        self.pending -= 1
        f = self.frames[self.i]
        self.i = (self.i + 1) % len(self.frames)
        msg[0] = f[0]
        msg[1] = f[1]
        d = msg[2]
        src = f[2]
        k = 0
        while k < 8:
            d[k] = src[k]
            k += 1
        return True

frames = [
    (0x181, 6, bytearray(b"\x37\x01\xd6\xfa\xff\xff\x00\x00")),   # sw 0x0137, -1322 rpm
    (0x281, 6, bytearray(b"\x40\xe2\x01\x00\xe1\x04\x00\x00")),   # 123456 counts, 1249 mA
    (0x701, 1, bytearray(b"\x05\x00\x00\x00\x00\x00\x00\x00")),   # heartbeat operational
    (0x123, 2, bytearray(8)),                                   # unknown: counted
]
port = RingPort(frames)
client = Epos2Client(port, Epos2Config())
meas = Measurement()
client.start_up(0)
client.startup.step = len(client.startup.script) - 1   # as if commissioned
client.start_up_step(0, meas)
assert client.phase == RUNNING

def ticks(n, now):
    k = 0
    while k < n:
        now += 1000
        port.pending = 4
        client.read(now, meas)
        client.write(now, client.motor_torque_to_current_mA(66667))
        k += 1
    return now

now = ticks(20, 0)
gc.collect()
gc.disable()
a = gc.mem_alloc()
now = ticks(1000, now)
b = gc.mem_alloc()
gc.enable()
print("ALLOC", b - a)
print("MEAS", meas.statusword, meas.velocity_rpm, meas.position_counts, meas.current_mA, meas.valid, meas.drive_fault)
print("CUR", client.motor_torque_to_current_mA(66667), client.motor_torque_to_current_mA(-158333))
print("COUNT", client.tpdo_count, client.unknown_frames, client.bad_frames, port.sent)
"""


def test_tick_path_on_micropython_allocates_nothing():
    if not mp.available():
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail("MicroPython under Node is required under CI: " + mp.INSTALL_HINT)
        pytest.skip(mp.INSTALL_HINT)
    r = mp.run_script(SCRIPT, timeout_s=60)
    assert r.returncode == 0, r.stderr
    lines = dict(line.split(" ", 1) for line in r.stdout.strip().splitlines())
    assert lines["MEAS"].split() == ["311", "-1322", "123456", "1249", "1", "0"]
    assert lines["CUR"].split() == ["1248", "-2965"]
    # RPDO1 and SYNC every 1 ms tick, and the master heartbeat (on by default) every 10 ms
    assert lines["COUNT"].split() == ["1020", "1020", "0", str(2 * 1020 + 1020 // 10)]
    assert int(lines["ALLOC"]) == 0, "the tick allocated %s bytes in 1000 ticks" % lines["ALLOC"]
