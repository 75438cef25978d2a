"""The EPOS2 client's control tick as a MicroPython script (host.micropython_runtime.
run_script): 20 warm-up ticks, then 1000 counted, each reading four frames (TPDO1, TPDO2,
a heartbeat, an unknown frame) and writing RPDO1 + SYNC. It prints ALLOC (bytes the
1000 ticks allocated), MEAS (the measurement's fields), CUR (two torque conversions)
and COUNT (TPDOs, unknown and bad frames, frames sent). ``Epos2Config()`` in it is the
place to give the client another configuration."""

TICK_SCRIPT = r"""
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
