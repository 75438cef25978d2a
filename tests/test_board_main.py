"""The board entry point (firmware/board/main.py) end to end against emulated devices:
under CPython with ``run(...)`` and lock-step emulators, and under a real MicroPython
(host.micropython_runtime) driven one wait at a time through firmware.board.relay, with
the same command sequence. Also the board adapters and the configuration file.
Missing Node skips the MicroPython tests locally but fails them under CI=true.

Long module: one test module for the board entry point, its ports and its relays.
"""

import json

import pytest

from firmware.board import board_config
from firmware.board.main import (
    END_ERROR, END_FAULT, END_INTERRUPT, END_START_FAILED, END_STOP, END_TICKS, PHASE_CONTROL,
    run,
)
from firmware.board.relay import RelayBytePort, RelayCanPort
from firmware.brake import codes
from firmware.brake import protocol as P
from firmware.clock import VirtualClock
from firmware.config import ConfigError
from firmware.epos2 import cia402
from firmware.states import FAULT, FAULT_DRIVE, STOP
from firmware.ticks import ticks_add, ticks_diff
from host import micropython_runtime as mp
from host.board_relay import encode_step, parse_reply
from sim_plant.brake_emulator import BrakeEmulator
from sim_plant.epos2_emulator import EMCY_HEARTBEAT, EMCY_OVERCURRENT, Epos2Emulator, FreeShaft
from tests.support.need import need_micropython

START_US = (1 << 30) - 200000  # the tick counter wraps 200 ms into every run
MAX_TICKS = 4000
HOPS = 3
# Shorter charges than Table I (dzeta_lim 0.02 Nms: ~0.19 s of charging on a fixed body)
# and a brake hold longer than the servo's travel into the gap (40 deg at 3.2 ms/deg).
CONFIG = {
    "controller": {"impulse_limit_Nms": 0.02, "brake_hold_ms": 400.0},
    "brake": {"ready_timeout_us": 500000},
}


class BrakedShaft(FreeShaft):
    """A free flywheel that the brake block stops dead while it is in the gap."""

    def __init__(self, brake_emu):
        FreeShaft.__init__(self)
        self.brake_emu = brake_emu
        self.stops = 0

    def advance(self, dt_s):
        FreeShaft.advance(self, dt_s)
        if self.brake_emu.block_inserted and self.rel_speed_rad_s != 0.0:
            if abs(self.rel_speed_rad_s) > 1.0:
                self.stops += 1  # a hop: the flywheel's momentum went into the body
            self.rel_speed_rad_s = 0.0


class Plant:
    """EPOS2 and brake emulators in lock-step with the board; records what it sent."""

    def __init__(self, brake_boot_us=50000):
        self.brake = BrakeEmulator(boot_delay_us=brake_boot_us, start_us=START_US)
        self.shaft = BrakedShaft(self.brake)
        self.drive = Epos2Emulator(shaft=self.shaft)
        self.t_us = START_US
        self.elapsed_us = 0
        self.commands = []  # (elapsed_us, "can", can_id, bytes) / (elapsed_us, "uart", bytes)
        self.stop_after_hops = HOPS
        self.stop_requested = False
        self.interrupt_at_us = None  # elapsed time of a KeyboardInterrupt, if wanted
        self.fault_at_us = None  # elapsed time of an injected drive EMCY, if wanted

    def exchange(self, frames, data, deadline_us):
        """Deliver what the board sent now, run to ``deadline_us``, return what the
        devices sent meanwhile as ([(can_id, bytes)], bytes)."""
        t_s = self.elapsed_us * 1e-6
        for can_id, payload in frames:
            self.commands.append((self.elapsed_us, "can", can_id, bytes(payload)))
            self.drive.notify(can_id, payload, t_s)
        if data:
            self.commands.append((self.elapsed_us, "uart", bytes(data)))
            self.brake.feed(bytes(data))
        dt = ticks_diff(deadline_us, self.t_us)
        assert dt >= 0
        self.t_us = deadline_us
        self.elapsed_us += dt
        self.brake.advance(deadline_us)
        self.drive.advance(self.elapsed_us * 1e-6)
        if self.fault_at_us is not None and self.elapsed_us >= self.fault_at_us:
            self.drive.inject_fault(EMCY_OVERCURRENT)
            self.fault_at_us = None
        if self.shaft.stops >= self.stop_after_hops:
            self.stop_requested = True
        rx = [(cid, d) for _, cid, d in self.drive.take_frames()]
        return rx, self.brake.drain()

    def settle(self, frames, data, dt_us=400000):
        """The board has ended: deliver its last frames and let the devices act."""
        self.exchange(frames, data, ticks_add(self.t_us, dt_us))

    def interrupt_due(self):
        return self.interrupt_at_us is not None and self.elapsed_us >= self.interrupt_at_us


def cpython_run(plant, config=CONFIG, ticks=MAX_TICKS, can=None):
    """``run`` under CPython, its wait pumping the plant; returns the Outcome."""
    can = can if can is not None else RelayCanPort()
    uart = RelayBytePort()
    clock = VirtualClock(START_US)

    def sent():
        frames = [(can.take(i)[0], bytes(can.take(i)[2][: can.take(i)[1]])) for i in range(can.tx_n)]
        data = bytes(uart.tx[: uart.tx_n])
        can.clear_tx()
        uart.clear_tx()
        return frames, data

    def wait(deadline):
        frames, data = sent()
        rx, rx_bytes = plant.exchange(frames, data, deadline)
        for cid, d in rx:
            can.push(cid, d)
        uart.push(rx_bytes)
        clock.now = deadline
        if plant.interrupt_due():
            raise KeyboardInterrupt

    out = run(can, uart, clock, ticks=ticks, config=board_config.build(config),
              stop=lambda: plant.stop_requested, wait=wait)
    plant.settle(*sent())
    return out


def micropython_run(session, plant, config=CONFIG, ticks=MAX_TICKS, name="_bs"):
    """The same run inside MicroPython, one wait per call_ints; returns (outcome ints,
    per-step (phase, alloc) list)."""
    session.exec(
        "from firmware.board.relay import BoardSession\n"
        "%s = BoardSession(%r, %d, %d)\n"
        "def %s_step(*v):\n    return %s.step(v)\n" % (name, config, START_US, ticks, name, name)
    )
    now = START_US
    rx, rx_bytes = [], b""
    allocs = []
    while True:
        args = encode_step(now, 1 if plant.stop_requested else 0, 1 if plant.interrupt_due() else 0, rx, rx_bytes)
        r = parse_reply(session.call_ints(name + "_step", args))
        allocs.append((r.phase, r.alloc_bytes))
        if not r.alive:
            plant.settle(r.frames, r.data)
            return r.outcome, allocs
        rx, rx_bytes = plant.exchange(r.frames, r.data, r.deadline)
        now = r.deadline


def last_rpdo1(plant):
    frames = [c for c in plant.commands if c[1] == "can" and c[2] == 0x201]
    return frames[-1][3]


def brake_commands(plant):
    """Types of the ENGAGE/RELEASE frames the board wrote, in order."""
    parser = P.FrameParser()
    out = []
    for c in plant.commands:
        if c[1] != "uart":
            continue
        for b in c[2]:
            parser.push(b)
            while parser.next_frame():
                if parser.msg_type in (P.T_ENGAGE, P.T_RELEASE):
                    out.append(parser.msg_type)
    return out


def assert_safe(plant):
    rpdo = last_rpdo1(plant)
    assert rpdo[:2] == b"\x00\x00" and rpdo[2:4] == b"\x00\x00"  # disable voltage, 0 mA
    assert plant.commands[-1][1] in ("can", "uart")
    # the board left it switch-on disabled; the plant runs on after the board stopped,
    # and the drive, consuming the master heartbeat (on by default), then faults on its
    # loss (0x6007 = 1): that, and nothing else, may follow
    assert plant.drive.state in (cia402.SWITCH_ON_DISABLED, cia402.FAULT)
    if plant.drive.state == cia402.FAULT:
        assert plant.drive.emcy_sent == [EMCY_HEARTBEAT], plant.drive.emcy_sent
    assert plant.drive.setpoint_mA == 0 and plant.drive.current_mA == 0
    assert not plant.brake.block_inserted
    assert plant.brake.servo_angle_deg == plant.brake.servo.released_deg


# -- CPython ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def cpython_hops():
    plant = Plant()
    out = cpython_run(plant)
    return plant, out


def test_run_commissions_hops_and_stops_safe_under_cpython(cpython_hops):
    plant, out = cpython_hops
    assert out.error is None, out.text()
    assert out.reason == END_STOP and out.phase == PHASE_CONTROL, out.text()
    assert out.hops >= HOPS and plant.shaft.stops >= HOPS
    assert out.state == STOP and out.safed
    assert 0 < out.ticks < MAX_TICKS
    # the drive was commissioned into Current Mode before any torque was asked for
    assert plant.drive.mode == cia402.MODE_CURRENT
    # released at start, then one engage/release per hop
    assert brake_commands(plant)[:1 + 2 * HOPS] == [P.T_RELEASE] + [P.T_ENGAGE, P.T_RELEASE] * HOPS
    assert brake_commands(plant)[-1] == P.T_RELEASE
    assert_safe(plant)


def test_drive_untouched_until_the_brake_is_ready():
    plant = Plant(brake_boot_us=30000)
    out = cpython_run(plant, ticks=20)
    assert out.reason == END_TICKS and out.ticks == 20, out.text()
    can = [c for c in plant.commands if c[1] == "can"]
    assert can[0][2] == 0x000 and can[0][3] == b"\x81\x01"  # NMT reset node first ...
    assert can[0][0] >= 30000  # ... and only after the brake's READY
    assert_safe(plant)


def test_brake_never_ready_fails_start_up_safely():
    plant = Plant(brake_boot_us=10 ** 7)
    cfg = {"brake": {"ready_timeout_us": 50000, "ready_ping_after_us": 20000}}
    out = cpython_run(plant, config=cfg)
    assert out.reason == END_START_FAILED and out.brake_fault == codes.FAULT_NOT_READY, out.text()
    assert out.ticks == 0 and out.safed
    assert 50000 <= plant.elapsed_us - 400000 <= 52000
    assert "brake board not ready" in out.text()


def test_drive_fault_mid_run_ends_in_the_safe_state():
    plant = Plant()
    plant.fault_at_us = 250000
    out = cpython_run(plant)
    assert out.reason == END_FAULT and out.state == FAULT, out.text()
    assert out.fault == FAULT_DRIVE and out.detail == EMCY_OVERCURRENT
    rpdo = last_rpdo1(plant)
    assert rpdo == b"\x00\x00\x00\x00"
    assert plant.drive.setpoint_mA == 0
    assert not plant.brake.block_inserted


def test_interrupt_in_the_wait_ends_in_the_safe_state():
    plant = Plant()
    plant.interrupt_at_us = 200000
    out = cpython_run(plant)
    assert out.reason == END_INTERRUPT and out.safed, out.text()
    assert_safe(plant)


class _DeadBoardPlant(Plant):
    """Once the drive carries ``die_at_mA``, nothing the board sends reaches the devices:
    to the drive the board is dead (power loss, a hard fault), whatever it goes on doing."""

    def __init__(self, die_at_mA):
        Plant.__init__(self)
        self.die_at_mA = die_at_mA
        self.dead = False
        self.current = []  # (elapsed_us, drive current, mA) after the death

    def exchange(self, frames, data, deadline_us):
        self.dead = self.dead or abs(self.drive.current_mA) >= self.die_at_mA
        if not self.dead:
            return Plant.exchange(self, frames, data, deadline_us)
        if not self.current:
            self.current.append((self.elapsed_us, self.drive.current_mA))
        while ticks_diff(deadline_us, self.t_us) > 1000:  # watch the drive every 1 ms
            Plant.exchange(self, [], b"", ticks_add(self.t_us, 1000))
            self.current.append((self.elapsed_us, self.drive.current_mA))
        out = Plant.exchange(self, [], b"", deadline_us)
        self.current.append((self.elapsed_us, self.drive.current_mA))
        return out


def test_a_dead_board_leaves_no_torque_by_default():
    """The drive consumes the board's heartbeat with the defaults a user gets (no drive
    section in robbit.json): silence ends the torque within the 50 ms timeout."""
    assert board_config.build({}).drive.master_heartbeat_ms > 0
    plant = _DeadBoardPlant(die_at_mA=500)
    cpython_run(plant)
    t0, i0 = plant.current[0]
    assert abs(i0) >= 500, "the board should be charging the flywheel when it dies"
    off = [t for t, i in plant.current if i == 0]
    assert off, "the drive kept its current after the board died"
    assert off[0] - t0 <= 50000 + 10000 + 2000, off[0] - t0  # timeout + one period + a tick
    assert plant.drive.state == cia402.FAULT and plant.drive.emcy_sent == [EMCY_HEARTBEAT]


class _ExplodingCan(RelayCanPort):
    """A CAN port whose receive raises after a while (this test's seam)."""

    def __init__(self, after):
        RelayCanPort.__init__(self)
        self.after = after
        self.calls = 0

    def recv_into(self, msg):
        self.calls += 1
        if self.calls > self.after:
            raise RuntimeError("CAN controller gone")
        return RelayCanPort.recv_into(self, msg)


def test_exception_in_a_port_ends_in_the_safe_state():
    plant = Plant()
    out = cpython_run(plant, can=_ExplodingCan(after=400))
    assert out.reason == END_ERROR and isinstance(out.error, RuntimeError), out.text()
    assert "CAN controller gone" in out.text() and out.safed
    assert last_rpdo1(plant) == b"\x00\x00\x00\x00"


# -- MicroPython -------------------------------------------------------------------------

@pytest.fixture(scope="module")
def session():
    need_micropython()
    with mp.MicroPythonSession(timeout_s=30.0) as s:
        yield s


def test_board_run_under_micropython_matches_cpython(session, cpython_hops):
    cp_plant, cp_out = cpython_hops
    plant = Plant()
    out, allocs = micropython_run(session, plant)
    assert out["reason"] == END_STOP and out["safed"] == 1, out
    assert out["hops"] == cp_out.hops and out["ticks"] == cp_out.ticks
    assert plant.shaft.stops >= HOPS
    assert_safe(plant)
    # the very same frames and bytes, at the very same times
    assert len(plant.commands) == len(cp_plant.commands)
    assert plant.commands == cp_plant.commands
    # once warm, a control tick allocates nothing on the MicroPython heap
    control = [a for phase, a in allocs if phase == PHASE_CONTROL]
    assert len(control) > 500
    warm = control[50:-1]
    assert max(warm) == 0, "control ticks allocated: %s" % sorted(set(warm))


def test_keyboard_interrupt_under_micropython_ends_safe(session):
    plant = Plant()
    plant.interrupt_at_us = 150000
    out, allocs = micropython_run(session, plant, name="_bsi")
    assert out["reason"] == END_INTERRUPT and out["safed"] == 1, out
    assert out["phase"] == PHASE_CONTROL
    assert_safe(plant)


def test_real_clock_pacing_under_micropython():
    need_micropython()
    script = r"""
import time
from firmware.board import board_config
from firmware.board.main import run
from firmware.clock import MonotonicClock
from firmware.ports import NullBytePort, NullCanPort
cfg = board_config.build({"brake": {"ready_timeout_us": 30000, "ready_ping_after_us": 10000}})
t0 = time.ticks_us()
out = run(NullCanPort(), NullBytePort(), MonotonicClock(), config=cfg)
print("ELAPSED", time.ticks_diff(time.ticks_us(), t0))
print("OUT", out.reason, out.brake_fault, 1 if out.safed else 0)
print(out.text())
"""
    r = mp.run_script(script, timeout_s=60)
    assert r.returncode == 0, r.stderr
    lines = dict(line.split(" ", 1) for line in r.stdout.strip().splitlines() if " " in line)
    assert lines["OUT"].split() == ["%d" % END_START_FAILED, "%d" % codes.FAULT_NOT_READY, "1"]
    assert 30000 <= int(lines["ELAPSED"]) < 1000000
    assert "brake board not ready" in r.stdout


# -- the board's peripheral adapters (fakes of pyb.CAN and machine.UART) --------------------

FAKES = r"""
class FakeCan:
    # pyb.CAN's recv(fifo, list) / send(data, id) / any / info / state, no allocation
    def __init__(self):
        self.rx = [(0x181, False, False, bytearray(b"\x37\x01\xd6\xfa\xff\xff")),
                   (0x100, False, True, bytearray(b"")),           # RTR: skipped
                   (0x12345, True, False, bytearray(b"\x01")),     # extended: skipped
                   (0x701, False, False, bytearray(b"\x05"))]
        self.i = 0
        self.pending = 0
        self.tx_pending = 0
        self.bus_state = 1
        self.sent_id = -1
        self.sent_n = -1
        self.sent_sum = 0
    def any(self, fifo):
        return self.pending > 0
    def attach(self, port):
        # pyb.CAN resizes the list's memoryview in place to the DLC; views of every
        # length over the port's buffer do the same here without allocating
        buf = port._rx_buf
        self.views = [memoryview(buf)[:k] for k in range(9)]
    def recv(self, fifo, lst, timeout=5000):
        f = self.rx[self.i]
        self.i = (self.i + 1) % len(self.rx)
        self.pending -= 1
        lst[0] = f[0]; lst[1] = f[1]; lst[2] = f[2]; lst[3] = 0
        src = f[3]
        mv = self.views[8]
        for k in range(len(src)):
            mv[k] = src[k]
        lst[4] = self.views[len(src)]
        return lst
    def info(self, lst):
        lst[5] = self.tx_pending
        return lst
    def state(self):
        return self.bus_state
    def send(self, data, can_id, timeout=0):
        self.sent_id = can_id
        self.sent_n = len(data)
        s = 0
        for b in data:
            s += b
        self.sent_sum = s

class FakeUart:
    def __init__(self):
        self.rx = bytearray(b"\xa5\x01\x02\x03")
        self.avail = 0
        self.accept = 1000
        self.written = 0
    def any(self):
        return self.avail
    def readinto(self, buf):
        n = min(self.avail, len(buf), len(self.rx))
        for k in range(n):
            buf[k] = self.rx[k]
        self.avail -= n
        return n
    def write(self, mv):
        n = min(len(mv), self.accept)
        self.written += n
        return n
"""

PORTS_SCRIPT = FAKES + r"""
import gc
from firmware.board.board_ports import PybCanPort, UartBytePort, StopPin
from firmware.ports import ERR_ARG, ERR_FULL, ERR_LINK

can = FakeCan()
port = PybCanPort(can)
can.attach(port)
msg = [0, 0, bytearray(8)]
can.pending = 4
got = []
while port.recv_into(msg):
    got.append((msg[0], msg[1], bytes(msg[2][:msg[1]])))
print("RX", got, port.rx_skipped)
data = bytearray(b"\x0f\x00\xe0\x04\x00\x00\x00\x00")
print("TX", port.send(0x201, data, 4), can.sent_id, can.sent_n, can.sent_sum)
print("ARG", port.send(0x201, data, 9), port.send(0x800, data, 1))
can.tx_pending = 3
print("FULL", port.send(0x80, data, 0), port.tx_full)
can.tx_pending = 0
can.bus_state = 4
print("OFF", port.send(0x80, data, 0))
can.bus_state = 1

# allocation: the fast path (no resize) of recv and send, 1000 times
can2 = FakeCan()
port2 = PybCanPort(can2)
can2.attach(port2)
can2.rx = [(0x181, False, False, bytearray(b"\x37\x01\xd6\xfa\xff\xff\x00\x00"))]
def loop(n):
    k = 0
    while k < n:
        can2.pending = 1
        port2.recv_into(msg)
        port2.send(0x201, data, 4)
        k += 1
loop(10)
gc.collect()
a = gc.mem_alloc()
loop(1000)
print("CANALLOC", gc.mem_alloc() - a)

u = FakeUart()
up = UartBytePort(u, capacity=4)
buf = bytearray(16)
print("URX0", up.readinto(buf))
u.avail = 4
print("URX", up.readinto(buf), bytes(buf[:4]))
frame = bytearray(b"\x01\x02\x03\x04\x05\x06\x07\x08\x09\x0a")
print("UTX", up.write(frame, 10), u.written)
u.accept = 2
print("USHORT", up.write(frame, 10), up.short_writes)
u.accept = 1000
print("UARG", up.write(frame, 11))
def uloop(n):
    k = 0
    while k < n:
        u.avail = 4
        up.readinto(buf)
        up.write(frame, 10)
        k += 1
uloop(10)
gc.collect()
a = gc.mem_alloc()
uloop(1000)
print("UALLOC", gc.mem_alloc() - a)

class Pin:
    def __init__(self):
        self.v = 1
    def value(self):
        return self.v
p = Pin()
stop = StopPin(p, 0)
a = stop()
p.v = 0
print("STOP", 1 if a else 0, 1 if stop() else 0)
"""


def _parse(stdout):
    return dict(line.split(" ", 1) for line in stdout.strip().splitlines() if " " in line)


def test_board_ports_on_micropython():
    need_micropython()
    r = mp.run_script(PORTS_SCRIPT, timeout_s=60)
    assert r.returncode == 0, r.stderr
    out = _parse(r.stdout)
    assert out["RX"] == "[(385, 6, b'7\\x01\\xd6\\xfa\\xff\\xff'), (1793, 1, b'\\x05')] 2"
    assert out["TX"].split() == ["0", "513", "4", "%d" % (0x0F + 0xE0 + 0x04)]
    assert out["ARG"].split() == ["-3", "-3"]
    assert out["FULL"].split() == ["-2", "1"]
    assert out["OFF"] == "-1"
    assert out["CANALLOC"] == "0"
    assert out["URX0"] == "0"
    assert out["URX"] == "4 b'\\xa5\\x01\\x02\\x03'"
    assert out["UTX"].split() == ["10", "10"]
    assert out["USHORT"].split() == ["2", "1"]
    assert out["UARG"] == "-3"
    assert out["UALLOC"] == "0"
    assert out["STOP"].split() == ["0", "1"]


# -- the configuration file -------------------------------------------------------------

def test_config_defaults_and_single_source_of_drive_units():
    cfg = board_config.build(None)
    assert cfg.controller.motor_torque_Nm == 0.16 and cfg.can_bitrate == 1000000 and cfg.stop_pin is None
    cfg = board_config.loads(json.dumps({
        "controller": {"gear_ratio": 3.0, "current_limit_mA": 3000},
        "drive": {"node_id": 5, "reset_node": False},
        "brake": {"max_retries": 4},
        "board": {"stop_pin": "X1", "uart_id": 3},
    }))
    assert cfg.drive.gear == 3.0 and cfg.drive.current_limit_mA == 3000 and cfg.drive.node_id == 5
    assert cfg.drive.reset_node is False and cfg.brake.max_retries == 4
    assert cfg.stop_pin == "X1" and cfg.uart_id == 3


@pytest.mark.parametrize("data, words", [
    ({"controler": {}}, "unknown key config.controler"),
    ({"controller": {"motor_torque_Nm": 5.0}}, "controller: motor_torque_Nm"),
    ({"controller": {"torqe_Nm": 0.1}}, "unknown configuration field 'torqe_Nm'"),
    ({"drive": {"gear": 2.4}}, "unknown key drive.gear"),
    ({"drive": {"node_id": 200}}, "drive: node_id must be 1..127"),
    ({"drive": {"node_id": "1"}}, "drive.node_id must be an integer"),
    ({"brake": {"ack_timeout_us": 0}}, "brake: BrakeConfig.ack_timeout_us"),
    ({"board": {"stop_active": 2}}, "board.stop_active must be 0 or 1"),
    ({"board": {"stop_pin": [1]}}, "board.stop_pin"),
    ({"drive": 3}, "section 'drive' must be an object"),
])
def test_config_refusals_name_the_key(data, words):
    with pytest.raises(ConfigError) as e:
        board_config.build(data)
    assert words in str(e.value)


def test_config_file_errors(tmp_path):
    with pytest.raises(ConfigError, match="not valid JSON"):
        board_config.loads("{'controller': {}}")
    with pytest.raises(ConfigError, match="must be a JSON object"):
        board_config.loads("[1, 2]")
    assert board_config.load(str(tmp_path / "missing.json")).controller.impulse_limit_Nms == 0.059
    f = tmp_path / "robbit.json"
    f.write_text(json.dumps({"controller": {"impulse_limit_Nms": 0.05}}))
    assert board_config.load(str(f)).controller.impulse_limit_Nms == 0.05


def test_config_parses_the_same_under_micropython():
    need_micropython()
    text = json.dumps({"controller": {"impulse_limit_Nms": 0.05, "motor_torque_Nm": 0.2}, "drive": {"node_id": 3}})
    script = (
        "from firmware.board import board_config\n"
        "from firmware.config import ConfigError\n"
        "c = board_config.loads(%r)\n"
        "print('CFG', c.controller.impulse_limit_uNms, c.controller.current_mA, c.drive.node_id)\n"
        "try:\n    board_config.build({'drive': {'gear': 1}})\n"
        "except ConfigError as e:\n    print('ERR', e)\n" % text
    )
    r = mp.run_script(script, timeout_s=60)
    assert r.returncode == 0, r.stderr
    out = _parse(r.stdout)
    c = board_config.loads(text)
    assert out["CFG"].split() == ["%d" % c.controller.impulse_limit_uNms, "%d" % c.controller.current_mA, "3"]
    assert out["ERR"].startswith("unknown key drive.gear")


class _DeadCan(RelayCanPort):
    """A CAN port whose send raises once the brake block is in the gap (this test's seam)."""

    def __init__(self, plant):
        RelayCanPort.__init__(self)
        self.plant = plant

    def send(self, can_id, data, n):
        if self.plant.brake.block_inserted:
            raise OSError(5, "EIO")
        return RelayCanPort.send(self, can_id, data, n)


def test_a_port_raising_in_the_safe_state_still_releases_the_brake():
    plant = Plant()
    out = cpython_run(plant, can=_DeadCan(plant))
    assert out.reason == END_ERROR and isinstance(out.error, OSError), out.text()
    assert out.hops == 1 and out.phase == PHASE_CONTROL
    assert not out.safed and "SAFE STATE NOT SENT" in out.text()
    assert brake_commands(plant) == [P.T_RELEASE, P.T_ENGAGE, P.T_RELEASE]
    assert not plant.brake.block_inserted  # released by the safe state although the drive port died


def test_main_refuses_a_bad_config_and_a_board_without_pyb(tmp_path, capsys):
    from firmware.board.main import main

    bad = tmp_path / "robbit.json"
    bad.write_text('{"controller": {"motor_torque_Nm": -1}}')
    assert main(str(bad)) is None
    assert "configuration %s refused: controller: motor_torque_Nm" % bad in capsys.readouterr().out
    assert main(str(tmp_path / "none.json")) is None  # defaults; CPython has no pyb.CAN
    printed = capsys.readouterr().out
    assert "cannot open the board's ports" in printed and "pyb" in printed
